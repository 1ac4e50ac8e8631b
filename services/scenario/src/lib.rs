//! A scenario (`configs/scenarios/*.ron`): what the world is and what happens in it — the
//! terrain, the simulator's settings, sensor noise, pushes, and the command timeline the planner
//! follows. [`TerrainMap`] turns the terrain description into heights; the simulator builds its
//! colliders from the same map, so the planner's height patch and the physics agree exactly.

mod path;
mod terrain;

use std::path::Path as FilePath;

use config_io::{ConfigError, Invalid, Validate, check};
use serde::Deserialize;

pub use path::{Curve, Path, PathPoint, PathSpec, TimeLaw};
pub use terrain::{SLOPE_HALF_WIDTH_M, TerrainMap, TerrainMesh};

/// The scenario file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Simulated duration of the run, s.
    pub duration_s: f64,
    /// Seed of every random choice (sensor noise, rough terrain).
    pub seed: u64,
    pub sim: SimSettings,
    pub terrain: Terrain,
    /// Ground friction coefficient; a contact takes the smaller of the ground's and the foot's
    /// (a slippery ground is slippery whatever the feet).
    #[serde(default = "default_friction")]
    pub ground_friction: f64,
    #[serde(default)]
    pub initial: Initial,
    #[serde(default)]
    pub sensors: SensorNoise,
    /// Pushes on the trunk.
    #[serde(default)]
    pub disturbances: Vec<Push>,
    /// The command timeline: each entry holds from its time until the next.
    #[serde(default)]
    pub commands: Vec<CommandPoint>,
    /// A path to follow (path-following mode of the planner) from its start time on.
    #[serde(default)]
    pub path: Option<PathSpec>,
    /// Time after start-up from which the stand figures (trunk height) are measured, s.
    #[serde(default = "default_settle")]
    pub settle_s: f64,
    /// Time from which the locomotion figures (velocity, attitude, CoT, stability) are
    /// measured, s; default `settle_s`.
    #[serde(default)]
    pub measure_from_s: Option<f64>,
}

fn default_friction() -> f64 {
    0.8
}

fn default_settle() -> f64 {
    1.0
}

/// Simulator settings.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimSettings {
    /// Physics and control period, s (1 kHz: 0.001).
    pub dt_s: f64,
    /// Solver substeps per step (rapier's `num_solver_iterations`).
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// How the legs' joints are simulated.
    #[serde(default)]
    pub joints: JointModel,
    /// Stiffness of the feet's contact with the ground: the natural frequency of rapier's contact
    /// constraint against a fixed body, Hz (rapier's default: 60). At 2000 a loaded foot sits
    /// 0.01 mm deep and settles within a tick of its touchdown; at 60 it sank 1–2 mm over the
    /// first 150 ms of every stance, which the leg kinematics cannot see (sine path with impulse
    /// joints: the estimate drifted 70 mm, against 1.1 mm at 2000).
    #[serde(default = "default_contact_frequency")]
    pub contact_frequency_hz: f64,
    /// Whether the solver starts each substep's joint impulses from the last step's (rapier's
    /// `warmstart_joints`; impulse joints only).
    #[serde(default)]
    pub warmstart_joints: bool,
    /// Gauss–Seidel sweeps of the constraints within each substep (rapier's
    /// `num_internal_pgs_iterations`; its default 1).
    #[serde(default = "default_one")]
    pub pgs_iterations: usize,
    /// Hardware watchdog: after this long without a fresh command the drives apply damping, s.
    #[serde(default = "default_watchdog")]
    pub watchdog_s: f64,
    /// Joint damping the drives apply under the watchdog, N·m·s/rad.
    #[serde(default = "default_watchdog_damping")]
    pub watchdog_damping_nms_rad: f64,
    /// Rate of the terrain height patch, Hz.
    #[serde(default = "default_patch_rate")]
    pub patch_rate_hz: f64,
    /// Cell size of the terrain height patch, m.
    #[serde(default = "default_patch_cell")]
    pub patch_cell_m: f64,
    /// MuJoCo's friction options, for `sim_mujoco` (rapier has no counterpart).
    #[serde(default)]
    pub mujoco: MujocoFriction,
}

/// MuJoCo's friction cone and its impedance ratio (MJCF `<option cone=… impratio=…>`).
///
/// The default is what MuJoCo Menagerie's own models of the Unitree A1 and Go1 use (`a1.xml`,
/// `go1.xml`: `cone="elliptic" impratio="100"`, "increased impratio to reduce slippage"): with a
/// high ratio MuJoCo's soft friction holds a loaded foot as a rubber foot holds, where its
/// default (pyramidal, 1) let the stance feet creep under the trot's forward load. Measured with
/// the stack unchanged, on MuJoCo's default the A1 fell on `slippery.ron` at 4.6 s and the Go1 at
/// 3.3 s, and the Go1's 0.3 m/s trot rolled ±0.42 rad; with this one every launch file
/// completes (`docs/sim2sim.md`). The contact's softness (MuJoCo's `solref`/`solimp`) stays
/// MuJoCo's default: the compliant contact the controllers must stand.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MujocoFriction {
    pub cone: FrictionCone,
    /// Ratio of the frictional to the normal constraint impedance (MuJoCo's `impratio`, ≥ 1
    /// with an elliptic cone to matter).
    pub impratio: f64,
}

impl Default for MujocoFriction {
    fn default() -> Self {
        Self {
            cone: FrictionCone::Elliptic,
            impratio: 100.0,
        }
    }
}

/// MuJoCo's friction cone (MJCF `cone`).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
pub enum FrictionCone {
    /// MuJoCo's default: the cone approximated by a pyramid.
    Pyramidal,
    #[default]
    Elliptic,
}

impl FrictionCone {
    /// The MJCF attribute value.
    pub fn mjcf(self) -> &'static str {
        match self {
            FrictionCone::Pyramidal => "pyramidal",
            FrictionCone::Elliptic => "elliptic",
        }
    }
}

/// The default solver substeps: the fastest setting that is faithful on the A1 and the Go1
/// (`sim_vs_mujoco` bench and the settings table of ARCHITECTURE.md, "What the simulator
/// promises"): over every trot launch file the joints' error stays ≤ 0.019 mm at p95 and
/// ≤ 0.16 mm at worst, and the trot's cost of transport within 2 % of 12 substeps and of the
/// multibody at 8. At 2 (the old default) the Go1's joints came 1.8 mm apart and the A1's cost
/// of transport was 14 % high; 6 substeps is 4–5 % high, at the edge of what holds.
pub const DEFAULT_SUBSTEPS: usize = 8;

fn default_substeps() -> usize {
    DEFAULT_SUBSTEPS
}

fn default_one() -> usize {
    1
}
fn default_contact_frequency() -> f64 {
    2000.0
}
fn default_watchdog() -> f64 {
    0.05
}
fn default_watchdog_damping() -> f64 {
    1.0
}
fn default_patch_rate() -> f64 {
    10.0
}
fn default_patch_cell() -> f64 {
    0.05
}

/// How the simulator joins the robot's links.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
pub enum JointModel {
    /// Rigid bodies held together by the solver's joint constraints (rapier's impulse joints):
    /// at the default 8 substeps, 72–74 µs a step, 10 × MuJoCo 4.2's on the same robot
    /// (`sim_vs_mujoco` bench, fastest batches); the feet within 0.16 mm of where the joint
    /// angles put them in every trot. The constraints are solved iteratively: with fewer
    /// substeps the links come apart under the trot's torques (2 substeps, 24 µs: 1.8 mm).
    #[default]
    Impulse,
    /// One reduced-coordinate multibody (rapier's multibody joints), the trunk its free root:
    /// articulated dynamics, at the cost of a dense 18 × 18 mass matrix every substep (56 µs a
    /// step at 1 substep, 350 at 8: 7.7 and 48 × MuJoCo's). Its links' poses, as rapier reports
    /// them, sit up to 0.6 mm from the kinematics of its own joint coordinates in a trot
    /// (0.002 mm standing): not a separation, which its joints cannot have; the cause is in how
    /// rapier 0.36 updates a multibody's link poses, not found.
    Multibody,
}

impl SimSettings {
    /// Ticks between two terrain patches.
    pub fn patch_period_ticks(&self) -> u64 {
        ((1.0 / (self.patch_rate_hz * self.dt_s)).round() as u64).max(1)
    }
}

/// The ground.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum Terrain {
    /// Flat ground at z = 0.
    Flat,
    /// Piecewise-linear profile along world x: flat at z = 0 before `start_x_m`, then each segment
    /// rises (or falls, for a negative angle) at its angle over its horizontal length, then flat.
    Slopes {
        start_x_m: f64,
        segments: Vec<SlopeSegment>,
    },
    /// Seeded random heights in ±`amplitude_m` on a grid of `cell_m`, over a square of `size_m`
    /// centred on the origin; flat within `flat_radius_m` of the origin so the robot starts level.
    Rough {
        amplitude_m: f64,
        cell_m: f64,
        size_m: f64,
        #[serde(default)]
        flat_radius_m: f64,
    },
    /// Boxes standing on flat ground.
    Steps { boxes: Vec<BoxStep> },
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SlopeSegment {
    pub name: String,
    /// Horizontal length, m.
    pub length_m: f64,
    /// Inclination, rad (positive uphill in +x).
    pub angle_rad: f64,
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoxStep {
    /// Centre of the box's footprint, world (x, y), m.
    pub center_m: [f64; 2],
    /// Footprint (length along x, width along y), m.
    pub size_m: [f64; 2],
    pub height_m: f64,
}

/// Where and how the robot starts.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Initial {
    /// Trunk (x, y) in the world, m.
    pub xy_m: [f64; 2],
    pub yaw_rad: f64,
    /// Gap between the lowest foot and the terrain at start, m.
    pub clearance_m: f64,
    /// Joint angles of every leg at start (hip roll, hip pitch, knee); the robot's home posture
    /// when absent.
    pub q_rad: Option<[f64; 3]>,
    /// The trunk is held fixed where it starts (a test stand: the paper's one-leg comparison,
    /// §VII-D); the legs move freely.
    pub trunk_held: bool,
}

impl Default for Initial {
    fn default() -> Self {
        Self {
            xy_m: [0.0; 2],
            yaw_rad: 0.0,
            clearance_m: 0.01,
            q_rad: None,
            trunk_held: false,
        }
    }
}

/// Sensor noise (Gaussian, standard deviations) and constant biases.
#[derive(Clone, Debug, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    pub joint_position_std_rad: f64,
    pub joint_velocity_std_rad_s: f64,
    pub gyro_std_rad_s: f64,
    pub gyro_bias_rad_s: [f64; 3],
    pub accel_std_mps2: f64,
    pub accel_bias_mps2: [f64; 3],
    /// Orientation noise, applied as a small random rotation, rad.
    pub orientation_std_rad: f64,
    pub foot_force_std_n: f64,
}

/// A push on the trunk: a constant world-frame force at a point of the trunk over a duration.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Push {
    pub at_s: f64,
    pub duration_s: f64,
    pub force_n: [f64; 3],
    /// Point of application in the trunk frame, m.
    #[serde(default)]
    pub point_m: [f64; 3],
}

impl Push {
    /// Whether the push acts at sim time `t_s`.
    pub fn acts_at(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.at_s + self.duration_s
    }
}

/// Gait named in a command.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default)]
pub enum GaitCommand {
    #[default]
    Stand,
    Trot,
}

/// One entry of the command timeline.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CommandPoint {
    pub at_s: f64,
    #[serde(default)]
    pub gait: GaitCommand,
    #[serde(default)]
    pub forward_mps: f64,
    #[serde(default)]
    pub lateral_mps: f64,
    #[serde(default)]
    pub yaw_rate_rad_s: f64,
}

impl Scenario {
    pub fn load(path: &FilePath) -> Result<Self, ConfigError> {
        config_io::load(path)
    }

    /// Number of ticks of the run (the last published tick is `ticks()`).
    pub fn ticks(&self) -> u64 {
        (self.duration_s / self.sim.dt_s).round() as u64
    }

    /// Start of the locomotion figures' window, s.
    pub fn measure_from(&self) -> f64 {
        self.measure_from_s.unwrap_or(self.settle_s)
    }

    /// The command in force at `t_s`.
    pub fn command_at(&self, t_s: f64) -> Option<&CommandPoint> {
        self.commands.iter().rev().find(|c| c.at_s <= t_s)
    }
}

/// The physical ranges of a scenario.
pub mod ranges {
    /// The longest scenario, s (a day).
    pub const MAX_DURATION_S: f64 = 86_400.0;
    /// The finest sim period, s (100 kHz).
    pub const MIN_DT_S: f64 = 1e-5;
    /// The coarsest, s: a legged robot's contacts need at least 100 Hz.
    pub const MAX_DT_S: f64 = 0.01;
    /// The most substeps of one tick.
    pub const MAX_SUBSTEPS: usize = 1_000;
    /// The farthest any point of the world is from the origin, m.
    pub const MAX_WORLD_M: f64 = 1e4;
    /// The longest path, m: it is sampled every centimetre.
    pub const MAX_PATH_M: f64 = 1e4;
    /// The fastest commanded speed, m/s, or turn, rad/s.
    pub const MAX_SPEED: f64 = 20.0;
    /// The largest push, N.
    pub const MAX_PUSH_N: f64 = 1e5;
    /// The largest noise or bias of a sensor, in its unit.
    pub const MAX_SENSOR_ERROR: f64 = 1e3;
}

impl Validate for Scenario {
    fn validate(&self) -> Result<(), Invalid> {
        use ranges::*;
        let time = |f: &str, v: f64| check::within(f, v, 0.0, MAX_DURATION_S);
        let world = |f: &str, v: &[f64]| {
            for (i, x) in v.iter().enumerate() {
                check::within(&format!("{f}[{i}]"), *x, -MAX_WORLD_M, MAX_WORLD_M)?;
            }
            Ok::<(), Invalid>(())
        };
        check::up_to("duration_s", self.duration_s, MAX_DURATION_S)?;
        let s = &self.sim;
        check::up_to("sim.dt_s", s.dt_s, MAX_DT_S).map_err(|_| {
            Invalid::new(
                "sim.dt_s",
                format!(
                    "{} s: must be > 0 and at most {MAX_DT_S} (coarser is too coarse for a legged robot)",
                    s.dt_s
                ),
            )
        })?;
        check::within("sim.dt_s", s.dt_s, MIN_DT_S, MAX_DT_S)?;
        check::within("sim.substeps", s.substeps as f64, 1.0, MAX_SUBSTEPS as f64)?;
        check::within(
            "sim.pgs_iterations",
            s.pgs_iterations as f64,
            1.0,
            MAX_SUBSTEPS as f64,
        )?;
        check::up_to("sim.contact_frequency_hz", s.contact_frequency_hz, 1e5)?;
        check::within("sim.mujoco.impratio", s.mujoco.impratio, 1e-3, 1e4)?;
        check::up_to("sim.watchdog_s", s.watchdog_s, 60.0)?;
        check::within(
            "sim.watchdog_damping_nms_rad",
            s.watchdog_damping_nms_rad,
            0.0,
            1e4,
        )?;
        check::up_to("sim.patch_rate_hz", s.patch_rate_hz, 1.0 / s.dt_s)?;
        check::within("sim.patch_cell_m", s.patch_cell_m, 1e-3, 10.0)?;
        check::within("ground_friction", self.ground_friction, 0.0, 10.0)?;
        time("settle_s", self.settle_s)?;
        if let Some(m) = self.measure_from_s {
            time("measure_from_s", m)?;
        }
        match &self.terrain {
            Terrain::Flat => {}
            Terrain::Slopes {
                start_x_m,
                segments,
            } => {
                world("terrain.start_x_m", &[*start_x_m])?;
                for (i, seg) in segments.iter().enumerate() {
                    let f = format!("terrain.segments[{i}].length_m");
                    check::up_to(&f, seg.length_m, MAX_WORLD_M)?;
                    if !(seg.angle_rad.is_finite() && seg.angle_rad.abs() < 1.0) {
                        return Err(Invalid::new(
                            format!("terrain.segments[{i}].angle_rad"),
                            format!("must be within ±1 rad, got {}", seg.angle_rad),
                        ));
                    }
                }
            }
            Terrain::Rough {
                amplitude_m,
                cell_m,
                size_m,
                flat_radius_m,
            } => {
                check::within("terrain.amplitude_m", *amplitude_m, 0.0, 10.0)?;
                check::within("terrain.cell_m", *cell_m, 1e-3, 100.0)?;
                check::up_to("terrain.size_m", *size_m, MAX_WORLD_M)?;
                check::within("terrain.flat_radius_m", *flat_radius_m, 0.0, MAX_WORLD_M)?;
                if size_m / cell_m > 2000.0 {
                    return Err(Invalid::new(
                        "terrain.cell_m",
                        "more than 2000 cells per side; use larger cells",
                    ));
                }
            }
            Terrain::Steps { boxes } => {
                for (i, b) in boxes.iter().enumerate() {
                    world(&format!("terrain.boxes[{i}].center_m"), &b.center_m)?;
                    for k in 0..2 {
                        let f = format!("terrain.boxes[{i}].size_m[{k}]");
                        check::up_to(&f, b.size_m[k], MAX_WORLD_M)?;
                    }
                    check::up_to(&format!("terrain.boxes[{i}].height_m"), b.height_m, 100.0)?;
                }
            }
        }
        world("initial.xy_m", &self.initial.xy_m)?;
        check::within("initial.yaw_rad", self.initial.yaw_rad, -100.0, 100.0)?;
        // A drop of a metre is a fall, not a start.
        check::within("initial.clearance_m", self.initial.clearance_m, 0.0, 1.0)?;
        if let Some(q) = &self.initial.q_rad {
            for (i, v) in q.iter().enumerate() {
                let f = format!("initial.q_rad[{i}]");
                check::within(&f, *v, -std::f64::consts::TAU, std::f64::consts::TAU)?;
            }
        }
        let n = &self.sensors;
        for (f, v) in [
            ("sensors.joint_position_std_rad", n.joint_position_std_rad),
            (
                "sensors.joint_velocity_std_rad_s",
                n.joint_velocity_std_rad_s,
            ),
            ("sensors.gyro_std_rad_s", n.gyro_std_rad_s),
            ("sensors.accel_std_mps2", n.accel_std_mps2),
            ("sensors.orientation_std_rad", n.orientation_std_rad),
            ("sensors.foot_force_std_n", n.foot_force_std_n),
        ] {
            check::within(f, v, 0.0, MAX_SENSOR_ERROR)?;
        }
        for (f, bias) in [
            ("sensors.gyro_bias_rad_s", n.gyro_bias_rad_s),
            ("sensors.accel_bias_mps2", n.accel_bias_mps2),
        ] {
            for (i, v) in bias.iter().enumerate() {
                let f = format!("{f}[{i}]");
                check::within(&f, *v, -MAX_SENSOR_ERROR, MAX_SENSOR_ERROR)?;
            }
        }
        for (i, p) in self.disturbances.iter().enumerate() {
            time(&format!("disturbances[{i}].at_s"), p.at_s)?;
            check::up_to(&format!("disturbances[{i}].duration_s"), p.duration_s, 1e3)?;
            for k in 0..3 {
                let f = format!("disturbances[{i}].force_n[{k}]");
                check::within(&f, p.force_n[k], -MAX_PUSH_N, MAX_PUSH_N)?;
                let f = format!("disturbances[{i}].point_m[{k}]");
                check::within(&f, p.point_m[k], -10.0, 10.0)?;
            }
        }
        if let Some(p) = &self.path {
            time("path.start_s", p.start_s)?;
            check::up_to("path.speed_mps", p.speed_mps, MAX_SPEED)?;
            match &p.curve {
                Curve::Line { from_m, to_m } => {
                    world("path.curve.from_m", from_m)?;
                    world("path.curve.to_m", to_m)?;
                }
                Curve::Arc {
                    center_m,
                    radius_m,
                    start_angle_rad,
                    end_angle_rad,
                } => {
                    world("path.curve.center_m", center_m)?;
                    check::up_to("path.curve.radius_m", *radius_m, MAX_WORLD_M)?;
                    check::within(
                        "path.curve.start_angle_rad",
                        *start_angle_rad,
                        -100.0,
                        100.0,
                    )?;
                    check::within("path.curve.end_angle_rad", *end_angle_rad, -100.0, 100.0)?;
                }
                Curve::Sine {
                    origin_m,
                    amplitude_m,
                    wavelength_m,
                    x_end_m,
                } => {
                    world("path.curve.origin_m", origin_m)?;
                    let a = *amplitude_m;
                    check::within("path.curve.amplitude_m", a, -MAX_WORLD_M, MAX_WORLD_M)?;
                    check::within("path.curve.wavelength_m", *wavelength_m, 0.01, MAX_WORLD_M)?;
                    world("path.curve.x_end_m", &[*x_end_m])?;
                }
                Curve::Waypoints(w) => {
                    if w.len() < 2 {
                        return Err(Invalid::new("path.curve", "needs at least two waypoints"));
                    }
                    for (i, p) in w.iter().enumerate() {
                        world(&format!("path.curve[{i}]"), p)?;
                    }
                }
            }
            let length = p.curve.length_bound_m();
            if length > MAX_PATH_M {
                return Err(Invalid::new(
                    "path.curve",
                    format!(
                        "up to {length:.0} m long: at most {MAX_PATH_M} m (it is sampled every centimetre)"
                    ),
                ));
            }
        }
        let mut last = f64::NEG_INFINITY;
        for (i, c) in self.commands.iter().enumerate() {
            let field = format!("commands[{i}]");
            time(&format!("{field}.at_s"), c.at_s)?;
            if c.at_s < last {
                return Err(Invalid::new(
                    format!("{field}.at_s"),
                    "commands must be in time order",
                ));
            }
            last = c.at_s;
            for (f, v) in [
                ("forward_mps", c.forward_mps),
                ("lateral_mps", c.lateral_mps),
                ("yaw_rate_rad_s", c.yaw_rate_rad_s),
            ] {
                check::within(&format!("{field}.{f}"), v, -MAX_SPEED, MAX_SPEED)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "Scenario(name: \"t\", duration_s: 1.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat)";

    #[test]
    fn minimal_scenario_gets_defaults() {
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), MINIMAL).unwrap();
        assert_eq!(s.ticks(), 1000);
        assert_eq!(s.sim.patch_period_ticks(), 100);
        assert_eq!(s.ground_friction, 0.8);
    }

    #[test]
    fn zero_dt_is_refused() {
        let e =
            config_io::parse::<Scenario>(FilePath::new("t.ron"), &MINIMAL.replace("0.001", "0.0"))
                .unwrap_err()
                .to_string();
        assert!(e.contains("`sim.dt_s`"), "{e}");
    }

    #[test]
    fn mujocos_friction_defaults_to_menageries_and_a_zero_impratio_is_refused() {
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), MINIMAL).unwrap();
        assert_eq!(s.sim.mujoco.cone, FrictionCone::Elliptic);
        assert_eq!(s.sim.mujoco.impratio, 100.0);
        let text = MINIMAL.replace(
            "substeps: 4)",
            "substeps: 4, mujoco: (cone: Pyramidal, impratio: 0.0))",
        );
        let e = config_io::parse::<Scenario>(FilePath::new("t.ron"), &text)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`sim.mujoco.impratio`"), "{e}");
    }

    #[test]
    fn command_timeline_holds_until_the_next_entry() {
        let text = MINIMAL.replace(
            "terrain: Flat",
            "terrain: Flat, commands: [(at_s: 0.0), (at_s: 2.0, gait: Trot, forward_mps: 0.3)]",
        );
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), &text).unwrap();
        assert_eq!(s.command_at(1.0).unwrap().gait, GaitCommand::Stand);
        assert_eq!(s.command_at(2.5).unwrap().forward_mps, 0.3);
    }
}
