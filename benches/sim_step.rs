//! µs per simulator step of the standing robot, on flat ground and on the rough heightfield.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::NUM_JOINTS;
use sim::{Simulation, StepInput};

fn scenario(terrain: &str, substeps: usize) -> Scenario {
    let text = format!(
        "Scenario(name: \"bench\", duration_s: 10.0, seed: 3, sim: (dt_s: 0.001, substeps: {substeps}), terrain: {terrain})"
    );
    config_io::parse(Path::new("bench.ron"), &text).expect("bench scenario")
}

fn bench(c: &mut Criterion) {
    let robot = RobotDescription::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/robots/a1.ron"
    )))
    .expect("a1.ron");
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
    let terrains = [
        ("flat", "Flat"),
        (
            "rough",
            "Rough(amplitude_m: 0.02, cell_m: 0.1, size_m: 10.0, flat_radius_m: 0.0)",
        ),
    ];
    for (name, terrain) in terrains {
        for substeps in [1, 4] {
            let mut sim = Simulation::new(&robot, &scenario(terrain, substeps));
            // Settle into a stand first so contacts are established.
            let pd = |sim: &Simulation| {
                let s = sim.ground_truth().joints;
                std::array::from_fn(|k| {
                    180.0 * (home[k] - s.position_rad[k]) - 3.0 * s.velocity_rad_s[k]
                })
            };
            for _ in 0..1000 {
                let tau = pd(&sim);
                sim.step(StepInput::Torques(tau), false);
            }
            let tau = pd(&sim);
            c.bench_function(
                &format!("sim step, standing, {name}, {substeps} substeps"),
                |b| b.iter(|| sim.step(StepInput::Torques(tau), false)),
            );
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
