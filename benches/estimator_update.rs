//! µs per estimator update (Kalman filter: prediction + update with four legs' kinematics).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use estimator::{Estimator, EstimatorConfig};
use robot_model::RobotDescription;
use shm_types::{NUM_JOINTS, SensorSample};

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let robot = RobotDescription::load(&dir.join("robots/a1.ron")).expect("a1.ron");
    let cfg = EstimatorConfig::load(&dir.join("controllers/estimator.ron")).expect("estimator.ron");
    let mut est = Estimator::new(cfg, &robot, [0.0, 0.0]);
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
    let mut s = SensorSample::default();
    s.joints.position_rad = home;
    s.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
    s.imu.linear_acceleration_mps2 = [0.1, 0.0, 9.81];
    // Trot contact pattern: one diagonal loaded.
    s.foot_force_n = [60.0, 0.0, 0.0, 60.0];
    let mut t = 0.0;
    c.bench_function(
        "estimator update (Kalman, 18 states, 24 measurements)",
        |b| {
            b.iter(|| {
                t += 0.001;
                s.header.sim_time_s = t;
                black_box(est.update(black_box(&s)))
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
