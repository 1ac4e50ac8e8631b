//! Cost of the leg kinematics used every control cycle.
use criterion::{Criterion, criterion_group, criterion_main};
use robot_model::{Kinematics, RobotDescription};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/robots/a1.ron");
    let robot = RobotDescription::load(std::path::Path::new(path)).expect("a1.ron");
    let k = Kinematics::new(&robot);
    let q = robot.home.q_rad;
    c.bench_function("fk+jacobian, four legs", |b| {
        b.iter(|| {
            for leg in &k.legs {
                black_box(leg.foot(black_box(&q)));
                black_box(leg.jacobian(black_box(&q)));
            }
        })
    });
    let feet: Vec<_> = k.legs.iter().map(|l| l.foot(&q)).collect();
    c.bench_function("ik, four legs", |b| {
        b.iter(|| {
            for (leg, p) in k.legs.iter().zip(&feet) {
                let _ = black_box(leg.inverse(black_box(p)));
            }
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
