//! ns per whole-body VMC cycle: four legs, state machine, attitude control (the paper reports
//! 0.51 ms per cycle in MATLAB on an i7-8750H).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use robot_model::{Kinematics, RobotDescription};
use shm_types::{Gait, Leg, NUM_JOINTS, PlanSample, StateEstimate, WireEnum};
use vmc::{Controller, Phase, VmcConfig};

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let robot = RobotDescription::load(&dir.join("robots/a1.ron")).expect("a1.ron");
    let cfg = VmcConfig::load(&dir.join("controllers/vmc.ron")).expect("vmc.ron");
    let kin = Kinematics::new(&robot);
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
    let mut estimate = StateEstimate {
        position_m: [0.0, 0.0, robot.home.trunk_height_m],
        orientation_wxyz: [0.999, 0.02, -0.01, 0.03],
        linear_velocity_mps: [0.3, 0.01, 0.0],
        angular_velocity_rad_s: [0.05, -0.02, 0.01],
        contact: [1, 0, 0, 1],
        ..Default::default()
    };
    estimate.joints.position_rad = home;
    for leg in Leg::ALL {
        let p = kin.leg(leg).foot(&robot.home.q_rad);
        estimate.foot_position_body_m[leg.index()] = [p.x, p.y, p.z];
    }
    let plan = PlanSample {
        gait: Gait::Trot.to_wire(),
        forward_mps: 0.3,
        height_m: robot.home.trunk_height_m,
        step_height_m: 0.06,
        stance_s: 0.25,
        swing_s: 0.25,
        valid_for_s: 0.05,
        ..Default::default()
    };
    let mut controller = Controller::new(cfg, &robot);
    // Through the start-up stand into the trot.
    let mut t = 0.0;
    while controller.phase() != Phase::Trot {
        estimate.header.sim_time_s = t;
        controller.update(&estimate, Some(&plan));
        t += 0.001;
    }
    c.bench_function("whole-body VMC cycle (trot, 4 legs)", |b| {
        b.iter(|| {
            t += 0.001;
            estimate.header.sim_time_s = t;
            black_box(controller.update(black_box(&estimate), Some(&plan)))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
