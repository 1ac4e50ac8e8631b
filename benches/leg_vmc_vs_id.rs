//! One leg's control law per cycle, the paper's §VII-D comparison: the swing VMC (eq. 8–9,
//! τ = Jᵀ F) against computed torque (inverse kinematics of the target, then recursive
//! Newton–Euler). Paper: 0.51 ms VMC, 0.75 ms ID per cycle (MATLAB, i7-8750H, whole loop).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use robot_model::{LegKinematics, RobotDescription};
use shm_types::{GRAVITY_MPS2, Leg};
use vmc::leg_test::{self, LegDynamics, LegTestConfig};

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let robot = RobotDescription::load(&dir.join("robots/a1.ron")).expect("a1.ron");
    let cfg = LegTestConfig::load(&dir.join("controllers/leg_vmc_vs_id.ron")).expect("leg test");
    let kin = LegKinematics::new(&robot, Leg::LF);
    let dynamics = LegDynamics::new(&robot, Leg::LF);
    let home = kin.foot_from_hip(&robot.home.q_rad);
    let t = cfg.file.start_s + 0.37;
    let (q, qd) = ([0.02, 0.75, -1.55], [0.1, -0.8, 1.2]);
    let gravity = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
    c.bench_function("leg law: VMC (target + Jᵀ F)", |b| {
        b.iter(|| {
            let target = leg_test::gait_target(&cfg.gait, home, black_box(t));
            leg_test::vmc_torques(&cfg.vmc, &kin, &target, black_box(&q), black_box(&qd))
        })
    });
    c.bench_function("leg law: inverse dynamics (target + IK + RNEA)", |b| {
        b.iter(|| {
            let target = leg_test::gait_target(&cfg.gait, home, black_box(t));
            leg_test::id_torques(
                &cfg.file.id,
                &kin,
                &dynamics,
                &target,
                black_box(&q),
                black_box(&qd),
                gravity,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
