//! µs per planner update: path following on the paper's sine (eq. 31–35) with S_TCI (eq. 32).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use planner::{Planner, PlannerConfig};
use scenario::Scenario;
use shm_types::{StateEstimate, TerrainPatch};

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let cfg = PlannerConfig::load(&dir.join("controllers/planner.ron")).expect("planner.ron");
    let scenario = Scenario::load(&dir.join("scenarios/sine.ron")).expect("sine.ron");
    let mut planner = Planner::new(cfg, &scenario);
    let mut patch = TerrainPatch {
        cell_m: 0.05,
        ..Default::default()
    };
    for (i, h) in patch.height_m.iter_mut().enumerate() {
        *h = ((i * 7919) % 41) as f64 * 0.001 - 0.02;
    }
    let e = StateEstimate {
        position_m: [1.0, 0.45, 0.27],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    c.bench_function("planner update (sine path, eq. 31-35)", |b| {
        b.iter(|| black_box(planner.plan(black_box(&scenario), black_box(&e), 16.0)))
    });
    c.bench_function("terrain complexity S_TCI (eq. 32)", |b| {
        b.iter(|| planner.set_terrain(black_box(&patch)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
