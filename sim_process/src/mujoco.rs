//! The robot on MuJoCo (PyPI `mujoco`), for `sim_mujoco`: the second simulator the controllers
//! are held to. MuJoCo steps in a Python child process (the script below, run with
//! `QV_MUJOCO_PYTHON`, else the project's `.venv/bin/python`, else `python3`) on the MJCF of
//! [`crate::mjcf`] built from the same robot file; this side keeps everything else the rapier
//! world does — the drives' torque rule ([`drive_torques`]), the pushes, the sensors' model
//! ([`SensorModel`]), the ground truth — so the two simulators differ only in their physics.
//! MuJoCo's contact is its default (soft: `solref` 0.02 s, damping ratio 1), its integrator its
//! default (semi-implicit Euler) at the scenario's period.
//!
//! One exchange per tick over the child's stdin/stdout, little-endian f64: the torques and the
//! push go in, the state comes out. The terrain is the scenario's (`mjcf::robot_on_terrain`); a
//! trunk held in place is not built on MuJoCo and is refused at start with the reason.

use std::io::{BufReader, BufWriter, Read, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use anyhow::{Context, Result, bail};
use robot_model::RobotDescription;
use scenario::{Scenario, TerrainMap};
use shm_types::{GroundTruth, JointState, NUM_JOINTS, NUM_LEGS, SensorSample, TerrainPatch};

use crate::drives::DriveRecord;
use crate::hardware::World;
use crate::mjcf::{self, Drive};
use crate::sensors::{SensorModel, rotate};
use crate::world::start_height_m;
use crate::{StepInput, terrain_patch};

/// The MuJoCo side: loads the model, places the robot, then answers one step per request.
const SCRIPT: &str = r#"
import struct, sys
import mujoco
import numpy as np
inp, out = sys.stdin.buffer, sys.stdout.buffer
def read(n):
    b = inp.read(8 * n)
    if len(b) < 8 * n:
        sys.exit(0)
    return struct.unpack("<%dd" % n, b)
(length,) = struct.unpack("<Q", inp.read(8))
m = mujoco.MjModel.from_xml_string(inp.read(int(length)).decode())
d = mujoco.MjData(m)
d.qpos[:] = read(19)
mujoco.mj_forward(m, d)
trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n + "_foot") for n in ("RF", "LF", "RH", "LH")]
f6 = np.zeros(6)
def state():
    forces = np.zeros((4, 3))
    for i in range(d.ncon):
        c = d.contact[i]
        for leg, g in enumerate(feet):
            if g in (c.geom1, c.geom2):
                mujoco.mj_contactForce(m, d, i, f6)
                # In the contact frame (rows: normal, two tangents), the force geom1 exerts on
                # geom2; the normal points from geom1 to geom2.
                f = c.frame.reshape(3, 3).T @ f6[:3]
                forces[leg] += f if g == c.geom2 else -f
    # mj_step leaves the poses (xpos, geom_xpos) of the state before its integration: they are
    # brought to the new joint coordinates (the contacts stay the step's).
    mujoco.mj_kinematics(m, d)
    w = np.zeros(3)
    mujoco.mju_rotVecQuat(w, d.qvel[3:6], d.qpos[3:7])
    v = list(d.qpos[0:3]) + list(d.qpos[3:7]) + list(d.qvel[0:3]) + list(w)
    v += list(d.qpos[7:19]) + list(d.qvel[6:18])
    v += [x for g in feet for x in d.geom_xpos[g]] + list(forces.reshape(-1))
    out.write(struct.pack("<%dd" % len(v), *v))
    out.flush()
state()
while True:
    r = read(18)
    d.ctrl[:] = r[:12]
    # The push: its force, and its torque about the trunk frame's origin moved to the centre of
    # mass, where MuJoCo applies it.
    f, t = np.array(r[12:15]), np.array(r[15:18])
    d.xfrc_applied[trunk, :3] = f
    d.xfrc_applied[trunk, 3:] = t + np.cross(d.xpos[trunk] - d.xipos[trunk], f)
    mujoco.mj_step(m, d)
    state()
"#;

/// Values in one state frame: trunk position 3, orientation 4, velocity 3, angular velocity 3
/// (world), joint angles 12 and rates 12, foot centres 12, foot contact forces 12.
const STATE_LEN: usize = 3 + 4 + 3 + 3 + 2 * NUM_JOINTS + 6 * NUM_LEGS;

/// The Python that runs MuJoCo.
fn python() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("QV_MUJOCO_PYTHON") {
        return p.into();
    }
    // The project's venv (`.ci/run` installs MuJoCo there), above target/<profile>/[deps/].
    let exe = std::env::current_exe().unwrap_or_default();
    exe.ancestors()
        .skip(1)
        .take(4)
        .map(|dir| dir.join(".venv/bin/python"))
        .find(|p| p.exists())
        .unwrap_or_else(|| "python3".into())
}

/// The robot on MuJoCo.
pub struct MujocoWorld {
    child: Child,
    to_mujoco: BufWriter<ChildStdin>,
    from_mujoco: BufReader<ChildStdout>,
    state: [f64; STATE_LEN],
    robot: RobotDescription,
    scenario: Scenario,
    terrain: TerrainMap,
    sensors: SensorModel,
    tick: u64,
    drives: DriveRecord,
}

impl MujocoWorld {
    fn read_state(&mut self) -> Result<()> {
        let mut bytes = [0u8; 8 * STATE_LEN];
        self.from_mujoco
            .read_exact(&mut bytes)
            .context("MuJoCo's process stopped answering")?;
        for (i, v) in self.state.iter_mut().enumerate() {
            *v = f64::from_le_bytes(bytes[8 * i..8 * i + 8].try_into()?);
        }
        if self.state.iter().any(|v| !v.is_finite()) {
            bail!("MuJoCo's state is not finite at tick {}", self.tick);
        }
        Ok(())
    }

    fn write(&mut self, values: &[f64]) -> Result<()> {
        for v in values {
            self.to_mujoco.write_all(&v.to_le_bytes())?;
        }
        self.to_mujoco
            .flush()
            .context("writing to MuJoCo's process")
    }

    fn slice<const N: usize>(&self, at: usize) -> [f64; N] {
        std::array::from_fn(|i| self.state[at + i])
    }

    fn joints(&self) -> ([f64; NUM_JOINTS], [f64; NUM_JOINTS]) {
        (self.slice(13), self.slice(13 + NUM_JOINTS))
    }
}

impl World for MujocoWorld {
    const ENGINE: &'static str = "MuJoCo";

    fn open(robot: &RobotDescription, scenario: &Scenario) -> Result<Self> {
        if scenario.initial.trunk_held {
            bail!(
                "sim_mujoco: scenario `{}`: initial.trunk_held is not built on MuJoCo yet",
                scenario.name
            );
        }
        // A contact's friction is the smaller of the ground's and the foot's, as on rapier
        // (MuJoCo would take the larger of two geoms' own).
        let friction = scenario.ground_friction.min(robot.foot_friction);
        let terrain = TerrainMap::new(&scenario.terrain, scenario.seed);
        let xml = mjcf::robot_on_terrain(
            robot,
            &terrain,
            scenario.sim.dt_s,
            friction,
            scenario.sim.mujoco,
            Drive::Torque,
        );
        // The start pose: as on rapier, the lowest foot `clearance_m` above the ground.
        let q_leg = scenario.initial.q_rad.unwrap_or(robot.home.q_rad);
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|k| q_leg[k % shm_types::JOINTS_PER_LEG]);
        let [x, y] = scenario.initial.xy_m;
        let z = start_height_m(robot, &terrain, scenario, &q);
        let half_yaw = scenario.initial.yaw_rad / 2.0;
        let mut qpos = vec![x, y, z, half_yaw.cos(), 0.0, 0.0, half_yaw.sin()];
        qpos.extend_from_slice(&q);

        let python = python();
        let mut child = Command::new(&python)
            .args(["-c", SCRIPT])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("sim_mujoco: cannot run {} (set QV_MUJOCO_PYTHON to a Python with `pip install mujoco`)", python.display()))?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            bail!("sim_mujoco: no pipes to MuJoCo's process");
        };
        let mut world = Self {
            child,
            to_mujoco: BufWriter::new(stdin),
            from_mujoco: BufReader::new(stdout),
            state: [0.0; STATE_LEN],
            robot: robot.clone(),
            scenario: scenario.clone(),
            terrain,
            sensors: SensorModel::new(scenario),
            tick: 0,
            drives: DriveRecord::default(),
        };
        world
            .to_mujoco
            .write_all(&(xml.len() as u64).to_le_bytes())?;
        world.to_mujoco.write_all(xml.as_bytes())?;
        world.write(&qpos)?;
        world.read_state().with_context(|| {
            format!("sim_mujoco: {} could not load MuJoCo (`pip install mujoco`, or set QV_MUJOCO_PYTHON)", python.display())
        })?;
        Ok(world)
    }

    fn tick(&self) -> u64 {
        self.tick
    }

    fn time_s(&self) -> f64 {
        self.tick as f64 * self.scenario.sim.dt_s
    }

    fn ground_truth(&self) -> GroundTruth {
        let p: [f64; 3] = self.slice(0);
        let (q, qd) = self.joints();
        let mut truth = GroundTruth {
            trunk_position_m: p,
            trunk_orientation_wxyz: self.slice(3),
            trunk_linear_velocity_mps: self.slice(7),
            trunk_angular_velocity_rad_s: self.slice(10),
            foot_position_m: std::array::from_fn(|i| self.slice(13 + 2 * NUM_JOINTS + 3 * i)),
            foot_normal_force_n: std::array::from_fn(|i| {
                self.slice(13 + 2 * NUM_JOINTS + 3 * NUM_LEGS + 3 * i)
            }),
            joints: JointState {
                position_rad: q,
                velocity_rad_s: qd,
                ..Default::default()
            },
            terrain_height_m: self.terrain.height_at(p[0], p[1]),
            ..Default::default()
        };
        self.drives.fill(&mut truth);
        truth
    }

    fn terrain_patch(&self) -> TerrainPatch {
        let p: [f64; 3] = self.slice(0);
        terrain_patch(&self.terrain, [p[0], p[1]], self.scenario.sim.patch_cell_m)
    }

    fn sensors(&mut self, truth: &GroundTruth) -> SensorSample {
        self.sensors.read(truth, &self.scenario)
    }

    fn step(&mut self, input: StepInput, held: bool) -> Result<()> {
        let (_, qd) = self.joints();
        let tau = self
            .drives
            .apply(input, held, &qd, &self.robot, &self.scenario);
        // The pushes of this tick (forces in the world at points of the trunk frame), summed
        // into one force and its torque about the trunk frame's origin.
        let t = self.time_s();
        let (mut force, mut torque) = ([0.0; 3], [0.0; 3]);
        for push in self.scenario.disturbances.iter().filter(|p| p.acts_at(t)) {
            let [rx, ry, rz] = rotate(self.slice(3), push.point_m);
            let [fx, fy, fz] = push.force_n;
            let moment = [ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx];
            for i in 0..3 {
                force[i] += push.force_n[i];
                torque[i] += moment[i];
            }
        }
        let mut request = tau.to_vec();
        request.extend_from_slice(&force);
        request.extend_from_slice(&torque);
        self.write(&request)?;
        self.read_state()?;
        self.tick += 1;
        let v: [f64; 3] = self.slice(7);
        self.sensors.stepped(v, self.scenario.sim.dt_s);
        Ok(())
    }

    fn count_late_command(&mut self) {
        self.drives.count_late_command();
    }
}

impl Drop for MujocoWorld {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a1() -> RobotDescription {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/robots/a1.ron");
        RobotDescription::load(std::path::Path::new(path)).unwrap()
    }

    /// The ground's height under (x, y) in MuJoCo's model of `map`, by a ray from above, for
    /// each point; None without MuJoCo.
    fn mujoco_heights(map: &TerrainMap, points: &[[f64; 2]]) -> Option<Vec<f64>> {
        let xml = mjcf::robot_on_terrain(&a1(), map, 0.001, 0.8, Default::default(), Drive::Torque);
        let dir = std::env::temp_dir().join(format!("qv-mjcf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok()?;
        let path = dir.join("terrain.xml");
        std::fs::write(&path, xml).ok()?;
        let probe = r#"
import sys, numpy as np, mujoco
m = mujoco.MjModel.from_xml_path(sys.argv[1]); d = mujoco.MjData(m); mujoco.mj_forward(m, d)
trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
g = np.zeros(1, dtype=np.int32)
for a in sys.argv[2:]:
    x, y = map(float, a.split(","))
    # Only the world's geoms (the ground), not the robot standing at the origin.
    print(5.0 - mujoco.mj_ray(m, d, np.array([x, y, 5.0]), np.array([0, 0, -1.0]), None, 1, trunk, g))
"#;
        let args: Vec<String> = points
            .iter()
            .map(|p| format!("{},{}", p[0], p[1]))
            .collect();
        let out = Command::new(python())
            .args(["-c", probe])
            .arg(&path)
            .args(&args)
            .output();
        let _ = std::fs::remove_dir_all(&dir);
        let out = out.ok().filter(|o| o.status.success())?;
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| l.trim().parse().ok())
            .collect()
    }

    #[test]
    fn mujocos_slope_and_rough_ground_are_the_terrain_maps_heights() {
        let scenario = |terrain: &str| -> TerrainMap {
            let text = format!(
                "Scenario(name: \"t\", duration_s: 1.0, seed: 3, sim: (dt_s: 0.001), terrain: {terrain})"
            );
            let s: Scenario = config_io::parse(std::path::Path::new("t.ron"), &text).unwrap();
            TerrainMap::new(&s.terrain, s.seed)
        };
        let slope = scenario(
            "Slopes(start_x_m: 0.5, segments: [(name: \"up\", length_m: 1.5, angle_rad: 0.2), (name: \"top\", length_m: 1.0, angle_rad: 0.0), (name: \"down\", length_m: 1.5, angle_rad: -0.2)])",
        );
        let rough =
            scenario("Rough(amplitude_m: 0.02, cell_m: 0.1, size_m: 16.0, flat_radius_m: 0.4)");
        // Off the robot's footprint at the origin; on cell corners and inside cells.
        let points: Vec<[f64; 2]> = (0..40)
            .map(|i| [1.0 + 0.137 * i as f64, -1.3 + 0.071 * i as f64])
            .collect();
        for (name, map, tolerance_m) in [("slope", &slope, 1e-6), ("rough", &rough, 0.004)] {
            let Some(heights) = mujoco_heights(map, &points) else {
                eprintln!("skipped: no MuJoCo");
                return;
            };
            for (p, h) in points.iter().zip(&heights) {
                let want = map.height_at(p[0], p[1]);
                // A cell's two triangles may split along the other diagonal: within the
                // cell's height range, which at ±2 cm is a few mm.
                assert!(
                    (h - want).abs() <= tolerance_m,
                    "{name} at {p:?}: MuJoCo {h}, map {want}"
                );
            }
        }
    }

    #[test]
    fn the_robot_on_mujoco_stands_on_its_feet_with_its_weight_on_them() {
        let robot = a1();
        let text = "Scenario(name: \"stand\", duration_s: 2.0, seed: 1, sim: (dt_s: 0.001), terrain: Flat)";
        let scenario: Scenario = config_io::parse(std::path::Path::new("stand.ron"), text).unwrap();
        let mut world = match MujocoWorld::open(&robot, &scenario) {
            Ok(w) => w,
            Err(e) => {
                eprintln!("skipped: no MuJoCo ({e:#})");
                return;
            }
        };
        let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
        for _ in 0..1500 {
            let t = world.ground_truth().joints;
            let tau = std::array::from_fn(|k| {
                180.0 * (home[k] - t.position_rad[k]) - 3.0 * t.velocity_rad_s[k]
            });
            world.step(StepInput::Torques(tau), false).unwrap();
        }
        let truth = world.ground_truth();
        let weight = robot.total_mass_kg() * shm_types::GRAVITY_MPS2;
        let carried: f64 = truth.foot_normal_force_n.iter().map(|f| f[2]).sum();
        assert!(
            (carried - weight).abs() < 0.02 * weight,
            "feet carry {carried} N of {weight}"
        );
        // Every foot on the ground (soft contact: a little below its radius), the trunk at
        // the home height, level.
        for f in truth.foot_position_m {
            assert!(
                (f[2] - robot.legs.foot_radius_m).abs() < 0.003,
                "foot at {f:?}"
            );
        }
        let z = truth.trunk_position_m[2];
        assert!(
            (z - robot.home.trunk_height_m).abs() < 0.01,
            "trunk at {z} m"
        );
        assert!((truth.trunk_orientation_wxyz[0] - 1.0).abs() < 1e-3);
    }
}
