//! `supervisor sim2sim`: the same launch files on each robot and each simulator, one table. A cell is
//! a launch file of the project's: `configs/launch/NAME.ron` (the A1 on rapier),
//! `go1/NAME.ron`, `mujoco/NAME.ron` and `mujoco/go1_NAME.ron`, each run as processes
//! (`supervisor run`, lockstep). Writes OUT/sim2sim.md (and prints it) and each run's folder
//! beside it. Not part of the test suite.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use crate::Sim2SimArgs;

/// The launch files run when none is named: the trots, the paper's three simulations (sine,
/// hits, slope), rough and slippery ground.
const DEFAULT_LAUNCHES: [&str; 11] = [
    "trot_forward_0_3",
    "trot_forward_1_0",
    "trot_forward_1_5",
    "trot_lateral_0_5",
    "trot_turn_1_0",
    "trot_combined",
    "sine",
    "hits",
    "slope",
    "rough",
    "slippery",
];

/// Robot, simulator, and where their launch files are under configs/launch/.
const CELLS: [(&str, &str, &str); 4] = [
    ("A1", "rapier3d", ""),
    ("Go1", "rapier3d", "go1/"),
    ("A1", "MuJoCo", "mujoco/"),
    ("Go1", "MuJoCo", "mujoco/go1_"),
];

pub fn run(args: &Sim2SimArgs) -> Result<()> {
    let root = std::env::current_dir()?;
    let out = crate::output_dir(&args.out, "sim2sim")?;
    let launches: Vec<String> = if args.launches.is_empty() {
        DEFAULT_LAUNCHES.iter().map(|s| s.to_string()).collect()
    } else {
        args.launches.clone()
    };
    let mut table = String::from(
        "| launch | robot | sim | fell | forward, lateral m/s (command) | yaw rate rad/s (command) | roll, rad | pitch, rad | est. RMSE m/s | est. drift m (of distance) | CoT | joint error p95 / max mm |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for name in &launches {
        for (robot, sim, prefix) in CELLS {
            let launch = root.join(format!("configs/launch/{prefix}{name}.ron"));
            let cell = format!("| {name} | {robot} | {sim} |");
            if !launch.exists() {
                let _ = writeln!(table, "{cell} no launch file | | | | | | | | |");
                continue;
            }
            let dir = out.join(format!("{}{name}", prefix.replace('/', "_")));
            eprintln!("sim2sim: {name} on the {robot}, {sim} …");
            crate::run_processes(
                launch,
                &dir,
                runtime::ClockMode::Lockstep,
                args.bin_dir.clone(),
            );
            let _ = writeln!(table, "{cell} {}", row(&dir));
        }
    }
    let path = out.join("sim2sim.md");
    std::fs::write(&path, &table).with_context(|| format!("writing {}", path.display()))?;
    println!("{table}");
    eprintln!("sim2sim: {}", path.display());
    Ok(())
}

/// The figures of the run in `dir`, as the rest of a table row.
fn row(dir: &Path) -> String {
    let Ok(s) = results::Summary::read(dir) else {
        return "the run wrote no summary | | | | | | | | |".into();
    };
    let fell = match s.fell_at_s {
        Some(t) if s.fell => format!("**at {t:.1} s**"),
        _ => "no".into(),
    };
    let Some(l) = s.locomotion.as_ref() else {
        return format!("{fell} | | | | | | | | |");
    };
    let v = &l.velocity;
    let (rmse, drift) = s.estimator.as_ref().map_or((f64::NAN, f64::NAN), |e| {
        (e.velocity_rmse_mps, e.position_drift_m)
    });
    let joints = s
        .sim
        .joint_error_mm
        .map_or("—".into(), |j| format!("{:.4} / {:.3}", j.p95, j.max));
    format!(
        "{fell} | {:.3}, {:.3} ({:.2}, {:.2}) | {:.3} ({:.2}) | {:+.3}…{:+.3} | {:+.3}…{:+.3} | {rmse:.4} | {drift:.3} ({:.1}) | {} | {joints} |",
        v.mean_forward_mps,
        v.mean_lateral_mps,
        v.command_mps,
        v.command_lateral_mps,
        v.mean_yaw_rate_rad_s,
        v.command_yaw_rate_rad_s,
        l.attitude_rad.roll[0],
        l.attitude_rad.roll[1],
        l.attitude_rad.pitch[0],
        l.attitude_rad.pitch[1],
        l.distance_m,
        l.cot.map_or("—".into(), |c| format!("{c:.3}")),
    )
}
