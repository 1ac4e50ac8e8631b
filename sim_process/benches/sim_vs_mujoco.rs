//! The simulator's step beside MuJoCo's on the same robot and ground, in one run: the A1 of
//! `configs/robots/a1.ron` standing on flat ground under a joint PD (kp 180 N·m/rad, kd 3
//! N·m·s/rad, within the torque limit), 1 kHz. MuJoCo computes the PD inside its step
//! (position actuators), rapier's caller before each step (a few ns). MuJoCo runs from its Python package on an MJCF built from the
//! same file (`sim::mjcf`); set `MUJOCO_PYTHON` to a Python that has it (`python3 -m venv v &&
//! v/bin/pip install mujoco`), else the MuJoCo row is skipped with a message.
//!
//! `cargo bench -p sim_process --bench sim_vs_mujoco`

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::NUM_JOINTS;
use sim::{Simulation, StepInput};

/// Steps timed in one batch, and batches (after a second of settling).
const STEPS: usize = 2_000;
const BATCHES: usize = 10;
const KP: f64 = 180.0;
const KD: f64 = 3.0;

fn scenario(substeps: usize, joints: &str) -> Scenario {
    let text = format!(
        "Scenario(name: \"bench\", duration_s: 100.0, seed: 3, sim: (dt_s: 0.001, substeps: {substeps}, joints: {joints}), terrain: Flat)"
    );
    config_io::parse(Path::new("bench.ron"), &text).expect("bench scenario")
}

/// Median µs per rapier step over the batches, and the lowest trunk height at a batch's end.
fn rapier(robot: &RobotDescription, substeps: usize, joints: &str) -> (f64, f64) {
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
    let mut sim = Simulation::new(robot, &scenario(substeps, joints));
    let pd = |sim: &Simulation| {
        let s = sim.ground_truth().joints;
        std::array::from_fn(|k| KP * (home[k] - s.position_rad[k]) - KD * s.velocity_rad_s[k])
    };
    for _ in 0..1000 {
        let tau = pd(&sim);
        sim.step(StepInput::Torques(tau), false);
    }
    let mut lowest = f64::INFINITY;
    let mut times: Vec<f64> = (0..BATCHES)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..STEPS {
                let tau = pd(&sim);
                sim.step(StepInput::Torques(tau), false);
            }
            let us = t0.elapsed().as_secs_f64() / STEPS as f64 * 1e6;
            lowest = lowest.min(sim.trunk_pose().0[2]);
            us
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[BATCHES / 2], lowest)
}

/// MuJoCo's µs per step and trunk height, or why it was not measured.
fn mujoco(robot: &RobotDescription) -> Result<(String, f64, f64), String> {
    let python = std::env::var("MUJOCO_PYTHON").unwrap_or_else(|_| "python3".into());
    let dir = std::env::temp_dir().join(format!("qv-mujoco-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let xml = dir.join("a1.xml");
    let friction = robot.foot_friction;
    std::fs::write(
        &xml,
        sim::mjcf::robot_on_flat_ground(
            robot,
            0.001,
            friction,
            sim::mjcf::Drive::Pd { kp: KP, kd: KD },
        ),
    )
    .map_err(|e| e.to_string())?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/mujoco_step.py");
    let home: Vec<String> = (0..NUM_JOINTS)
        .map(|k| robot.home.q_rad[k % 3].to_string())
        .collect();
    let out = Command::new(&python)
        .arg(&script)
        .arg(&xml)
        .arg(home.join(","))
        .args([STEPS, BATCHES].map(|n| n.to_string()))
        .output()
        .map_err(|e| format!("cannot run `{python}`: {e}"))?;
    let _ = std::fs::remove_dir_all(&dir);
    if !out.status.success() {
        return Err(format!(
            "`{python}` could not run MuJoCo ({}); set MUJOCO_PYTHON to a Python with `pip install mujoco`",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let f: Vec<&str> = text.split_whitespace().collect();
    match f.as_slice() {
        ["mujoco", version, us, z] => Ok((
            version.to_string(),
            us.parse().map_err(|_| text.to_string())?,
            z.parse().map_err(|_| text.to_string())?,
        )),
        _ => Err(format!("unexpected output: {text}")),
    }
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is taken.
    let robot = RobotDescription::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/robots/a1.ron"),
    )
    .expect("a1.ron");
    let reference = mujoco(&robot);
    println!(
        "| simulator | µs per step (median of {BATCHES} × {STEPS}) | lowest trunk height, m | × MuJoCo |"
    );
    println!("| --- | --- | --- | --- |");
    let mj_us = match &reference {
        Ok((version, us, z)) => {
            println!("| MuJoCo {version} (Python, mj_step with nstep) | {us:.2} | {z:.4} | 1 |");
            Some(*us)
        }
        Err(why) => {
            println!("| MuJoCo | skipped: {why} | | |");
            None
        }
    };
    for joints in ["Impulse", "Multibody"] {
        for substeps in [1, 2, 4] {
            let (us, z) = rapier(&robot, substeps, joints);
            let ratio = mj_us.map_or("—".into(), |m| format!("{:.2}", us / m));
            println!(
                "| rapier3d 0.36, {joints} joints, {substeps} substep(s) | {us:.2} | {z:.4} | {ratio} |"
            );
        }
    }
}
