//! The simulator's step beside MuJoCo's on the same robot and ground, in one run, for each robot
//! of `configs/robots/` (the A1, the Go1) standing on flat ground under a joint PD (kp 180
//! N·m/rad, kd 3 N·m·s/rad, within the torque limits), 1 kHz, at each setting of [`SETTINGS`]. MuJoCo runs from its Python package on an MJCF
//! built from the same file (`sim::mjcf`; it computes the PD inside its step, position
//! actuators), rapier's caller before each step (a few ns). Batches of the two alternate, so
//! that both see the same machine; each is reported by its fastest batch (the least disturbed)
//! and its median. Set `MUJOCO_PYTHON` to a Python that has MuJoCo (`python3 -m venv v &&
//! v/bin/pip install mujoco`), else the MuJoCo column is skipped with a message.
//!
//! `cargo bench -p benches --bench sim_vs_mujoco`

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::NUM_JOINTS;
use sim::{Simulation, StepInput};

/// Steps in one batch, and batches of each simulator.
const STEPS: usize = 2_000;
const BATCHES: usize = 15;
const KP: f64 = 180.0;
const KD: f64 = 3.0;

/// The simulator settings measured (a scenario's `sim:` fields after `dt_s`): the old default,
/// the faithful candidates of the settings table (issue 29), and the multibody.
const SETTINGS: &[&str] = &[
    "substeps: 2",
    "substeps: 2, pgs_iterations: 4",
    "substeps: 3, pgs_iterations: 3",
    "substeps: 4, pgs_iterations: 2",
    "substeps: 6",
    "substeps: 8",
    "substeps: 1, joints: Multibody",
    "substeps: 8, joints: Multibody",
];

fn scenario(settings: &str) -> Scenario {
    let text = format!(
        "Scenario(name: \"bench\", duration_s: 1000.0, seed: 3, sim: (dt_s: 0.001, {settings}), terrain: Flat)"
    );
    config_io::parse(Path::new("bench.ron"), &text).expect("bench scenario")
}

/// The rapier robot standing under the PD.
struct Rapier {
    sim: Simulation,
    home: [f64; NUM_JOINTS],
}

impl Rapier {
    fn new(robot: &RobotDescription, settings: &str) -> Self {
        let home = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
        let mut r = Self {
            sim: Simulation::new(robot, &scenario(settings)),
            home,
        };
        r.batch(1000);
        r
    }

    /// µs per step over `n` steps.
    fn batch(&mut self, n: usize) -> f64 {
        let t0 = Instant::now();
        for _ in 0..n {
            let s = self.sim.ground_truth().joints;
            let tau = std::array::from_fn(|k| {
                KP * (self.home[k] - s.position_rad[k]) - KD * s.velocity_rad_s[k]
            });
            self.sim.step(StepInput::Torques(tau), false);
        }
        t0.elapsed().as_secs_f64() / n as f64 * 1e6
    }

    fn height(&self) -> f64 {
        self.sim.trunk_pose().0[2]
    }
}

/// MuJoCo in its Python process, answering batch by batch.
struct MuJoCo {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    version: String,
}

impl MuJoCo {
    fn start(robot: &RobotDescription) -> Result<Self, String> {
        let python = std::env::var("MUJOCO_PYTHON").unwrap_or_else(|_| "python3".into());
        let dir = std::env::temp_dir().join(format!("qv-mujoco-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        let xml = dir.join(format!("{}.xml", robot.name));
        let drive = sim::mjcf::Drive::Pd { kp: KP, kd: KD };
        // MuJoCo as `sim_mujoco` runs it: the scenario default friction options.
        let options = scenario::MujocoFriction::default();
        let text =
            sim::mjcf::robot_on_flat_ground(robot, 0.001, robot.foot_friction, options, drive);
        std::fs::write(&xml, text).map_err(|e| e.to_string())?;
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("mujoco_step.py");
        let home: Vec<String> = (0..NUM_JOINTS)
            .map(|k| robot.home.q_rad[k % 3].to_string())
            .collect();
        let mut child = Command::new(&python)
            .arg(&script)
            .arg(&xml)
            .arg(home.join(","))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot run `{python}`: {e}"))?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            return Err("no pipes to the MuJoCo process".into());
        };
        let mut stdout = BufReader::new(stdout);
        let mut first = String::new();
        let _ = stdout.read_line(&mut first);
        let _ = std::fs::remove_dir_all(&dir);
        let version = match first.split_whitespace().collect::<Vec<_>>().as_slice() {
            ["mujoco", v] => v.to_string(),
            _ => {
                let mut err = String::new();
                if let Some(mut e) = child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                let _ = child.wait();
                return Err(format!(
                    "`{python}` could not run MuJoCo ({}); set MUJOCO_PYTHON to a Python with `pip install mujoco`",
                    err.lines().last().unwrap_or("")
                ));
            }
        };
        Ok(Self {
            child,
            stdin,
            stdout,
            version,
        })
    }

    fn ask(&mut self, line: &str) -> f64 {
        let mut answer = String::new();
        let ok =
            writeln!(self.stdin, "{line}").is_ok() && self.stdout.read_line(&mut answer).is_ok();
        if ok {
            answer.trim().parse().unwrap_or(f64::NAN)
        } else {
            f64::NAN
        }
    }
}

impl Drop for MuJoCo {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Fastest and median of `times`.
fn summary(mut times: Vec<f64>) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[0], times[times.len() / 2])
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is taken.
    let robots = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/robots");
    for name in ["a1", "go1"] {
        let path = robots.join(format!("{name}.ron"));
        let robot = RobotDescription::load(&path).expect("a robot file of the project");
        bench(&robot);
    }
}

fn bench(robot: &RobotDescription) {
    let mut mujoco = MuJoCo::start(robot);
    println!("\n{}:\n", robot.name);
    println!(
        "| simulator | µs per step, fastest of {BATCHES} × {STEPS} | median | trunk height, m | × MuJoCo (fastest, median) |"
    );
    println!("| --- | --- | --- | --- | --- |");
    let mut rows = Vec::new();
    let mut mj_times = Vec::new();
    for settings in SETTINGS {
        let mut r = Rapier::new(robot, settings);
        let mut times = Vec::new();
        for _ in 0..BATCHES {
            if let Ok(m) = mujoco.as_mut() {
                mj_times.push(m.ask(&format!("step {STEPS}")));
            }
            times.push(r.batch(STEPS));
        }
        rows.push((settings, summary(times), r.height()));
    }
    let mj = match mujoco.as_mut() {
        Ok(m) => {
            let (fast, median) = summary(mj_times);
            let z = m.ask("height");
            println!(
                "| MuJoCo {} (Python, mj_step with nstep) | {fast:.2} | {median:.2} | {z:.4} | 1 |",
                m.version
            );
            Some((fast, median))
        }
        Err(why) => {
            println!("| MuJoCo | skipped: {why} | | | |");
            None
        }
    };
    for (settings, (fast, median), z) in rows {
        let ratio = mj.map_or("—".into(), |(f, m)| {
            format!("{:.2}, {:.2}", fast / f, median / m)
        });
        println!("| rapier3d 0.36, {settings} | {fast:.2} | {median:.2} | {z:.4} | {ratio} |");
    }
}
