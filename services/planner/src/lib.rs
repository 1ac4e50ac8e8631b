//! The upper controller, without IPC (§IV–§V): velocity planning, eq. (31), with the terrain
//! complexity index of eq. (32); trajectory tracking, eq. (33), with turning planning, eq.
//! (34)–(35), and slanting, eq. (36); and the anti-disturbance settings the bottom controller
//! executes: step length, eq. (26), exploratory swing, eq. (27), attitude adjustment, eq.
//! (28)–(29), virtual force adjustment, eq. (30). Two modes: the scenario's command timeline
//! (velocities and yaw rate), or following the scenario's path.

pub mod node;
pub mod operator;
pub mod task;

pub use self::node::PlannerNode;
pub use task::PlannerTask;

use std::path::Path as FilePath;

use config_io::{ConfigError, Invalid, Validate, check};
use scenario::{GaitCommand, Path, Scenario};

pub use operator::Steer;
use serde::Deserialize;
use shm_types::{
    Gait, PATCH_CELLS, PlanSample, StateEstimate, TerrainPatch, WireEnum, roll_pitch_yaw,
};

/// Velocity planning, eq. (31): V_tp = min(k_TCI / S_TCI, k_R √R, k_X |X_t X_f|, V_max).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VelocityPlanning {
    /// k_TCI, m²/s.
    pub k_tci: f64,
    /// k_R, m^½/s.
    pub k_r: f64,
    /// k_X, 1/s.
    pub k_x: f64,
    /// V_max, m/s.
    pub v_max_mps: f64,
    /// Area around the RBO whose heights make S_TCI, eq. (32): (length along x, width), m.
    pub tci_area_m: [f64; 2],
}

/// Trajectory tracking, eq. (33): the desired velocity points at the path's tangent, turned by
/// the angle φ that brings the robot back to the desired point.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Tracking {
    /// Gain from position error to corrective velocity, 1/s.
    pub k_position_per_s: f64,
    /// Largest corrective velocity, m/s.
    pub max_correction_mps: f64,
    /// Gain on the integral of the position error (ours, beyond eq. (33)): it removes the lag
    /// the proportional return leaves while the robot's speed falls short of the command, 1/s².
    pub k_integral_per_s2: f64,
    /// Largest corrective velocity of the integral term (anti-windup), m/s.
    pub max_integral_mps: f64,
}

/// `configs/controllers/planner.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Planning rate, Hz.
    pub rate_hz: f64,
    /// How long a plan stays valid after its sim time, s.
    pub valid_for_s: f64,
    pub height_m: f64,
    pub step_height_m: f64,
    /// T_sp0 of eq. (26), s.
    pub stance_s: f64,
    pub swing_s: f64,
    /// k_sp of eq. (26).
    pub k_sp: f64,
    /// Eq. (27): end the swing on an early touchdown, descend at k_sw on a late one.
    pub exploratory: bool,
    pub k_sw_mps: f64,
    /// Eq. (28)–(29): shift the footholds by (z_d tan β, −z_d tan α).
    pub attitude_adjustment: bool,
    /// Eq. (30): k_Fx, k_Fy ∈ [0, 1].
    pub k_fx: f64,
    pub k_fy: f64,
    pub velocity: VelocityPlanning,
    pub tracking: Tracking,
    /// Gait timing by speed: T_sp0 and T_sw at increasing speeds, interpolated on the
    /// estimated horizontal speed; below the first point, `stance_s` and `swing_s`. Empty:
    /// those at every speed.
    #[serde(default)]
    pub gait_by_speed: Vec<GaitAtSpeed>,
    /// The speed `gait_by_speed` is read at: the estimate's low-passed at this frequency, Hz;
    /// without it, the estimate's own.
    #[serde(default)]
    pub gait_speed_cutoff_hz: Option<f64>,
}

/// The gait at one speed.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GaitAtSpeed {
    pub speed_mps: f64,
    /// T_sp0 of eq. (26) at this speed, s.
    pub stance_s: f64,
    pub swing_s: f64,
    /// H of eq. (23), m.
    pub step_height_m: f64,
}

impl PlannerConfig {
    /// The gait (T_sp0, T_sw, H) at the horizontal speed `speed_mps`: `gait_by_speed`
    /// interpolated, from the file's own timing at rest.
    pub fn gait_at(&self, speed_mps: f64) -> GaitAtSpeed {
        let mut from = GaitAtSpeed {
            speed_mps: 0.0,
            stance_s: self.stance_s,
            swing_s: self.swing_s,
            step_height_m: self.step_height_m,
        };
        for to in &self.gait_by_speed {
            if speed_mps <= to.speed_mps {
                let span = to.speed_mps - from.speed_mps;
                let s = if span > 0.0 {
                    ((speed_mps - from.speed_mps) / span).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let mix = |a: f64, b: f64| a + s * (b - a);
                return GaitAtSpeed {
                    speed_mps,
                    stance_s: mix(from.stance_s, to.stance_s),
                    swing_s: mix(from.swing_s, to.swing_s),
                    step_height_m: mix(from.step_height_m, to.step_height_m),
                };
            }
            from = *to;
        }
        GaitAtSpeed { speed_mps, ..from }
    }

    pub fn load(path: &FilePath) -> Result<Self, ConfigError> {
        config_io::load(path)
    }

    /// Ticks between two plans at the simulation period `dt_s`.
    pub fn period_ticks(&self, dt_s: f64) -> u64 {
        ((1.0 / (self.rate_hz * dt_s)).round() as u64).max(1)
    }
}

/// The fastest plan rate: the sim's tick rate (a plan per tick).
pub const MAX_RATE_HZ: f64 = 1_000.0;
/// The slowest: a plan every 10 s outlives any gait cycle.
pub const MIN_RATE_HZ: f64 = 0.1;
/// The highest trunk a legged robot of this stack stands at, m (the A1's is 0.3).
pub const MAX_HEIGHT_M: f64 = 2.0;
/// The fastest a plan may ask for, m/s (the fastest quadrupeds run at ~4).
pub const MAX_SPEED_MPS: f64 = 20.0;
/// The longest stance or swing phase, s.
pub const MAX_PHASE_S: f64 = 10.0;

impl Validate for PlannerConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check::within("rate_hz", self.rate_hz, MIN_RATE_HZ, MAX_RATE_HZ)?;
        check::up_to("valid_for_s", self.valid_for_s, 60.0)?;
        check::up_to("height_m", self.height_m, MAX_HEIGHT_M)?;
        check::within("step_height_m", self.step_height_m, 0.0, MAX_HEIGHT_M)?;
        check::up_to("stance_s", self.stance_s, MAX_PHASE_S)?;
        check::up_to("swing_s", self.swing_s, MAX_PHASE_S)?;
        let mut last = 0.0;
        for (i, g) in self.gait_by_speed.iter().enumerate() {
            check::up_to(
                &format!("gait_by_speed[{i}].speed_mps"),
                g.speed_mps,
                MAX_SPEED_MPS,
            )?;
            if g.speed_mps <= last {
                return Err(Invalid::new(
                    format!("gait_by_speed[{i}].speed_mps"),
                    format!("{}: speeds must rise from above 0", g.speed_mps),
                ));
            }
            check::up_to(
                &format!("gait_by_speed[{i}].stance_s"),
                g.stance_s,
                MAX_PHASE_S,
            )?;
            check::up_to(
                &format!("gait_by_speed[{i}].swing_s"),
                g.swing_s,
                MAX_PHASE_S,
            )?;
            check::within(
                &format!("gait_by_speed[{i}].step_height_m"),
                g.step_height_m,
                0.0,
                MAX_HEIGHT_M,
            )?;
            last = g.speed_mps;
        }
        if let Some(f) = self.gait_speed_cutoff_hz {
            check::up_to("gait_speed_cutoff_hz", f, MAX_RATE_HZ)?;
        }
        check::within("k_sp", self.k_sp, 0.0, 100.0)?;
        check::within("k_sw_mps", self.k_sw_mps, 0.0, MAX_SPEED_MPS)?;
        check::within("k_fx", self.k_fx, 0.0, 1.0)?;
        check::within("k_fy", self.k_fy, 0.0, 1.0)?;
        let v = &self.velocity;
        check::up_to("velocity.k_tci", v.k_tci, 1e3)?;
        check::up_to("velocity.k_r", v.k_r, 1e3)?;
        check::up_to("velocity.k_x", v.k_x, 1e3)?;
        check::up_to("velocity.v_max_mps", v.v_max_mps, MAX_SPEED_MPS)?;
        check::up_to("velocity.tci_area_m[0]", v.tci_area_m[0], 10.0)?;
        check::up_to("velocity.tci_area_m[1]", v.tci_area_m[1], 10.0)?;
        let t = &self.tracking;
        check::within("tracking.k_position_per_s", t.k_position_per_s, 0.0, 100.0)?;
        check::within(
            "tracking.max_correction_mps",
            t.max_correction_mps,
            0.0,
            MAX_SPEED_MPS,
        )?;
        check::within(
            "tracking.k_integral_per_s2",
            t.k_integral_per_s2,
            0.0,
            100.0,
        )?;
        check::within(
            "tracking.max_integral_mps",
            t.max_integral_mps,
            0.0,
            MAX_SPEED_MPS,
        )
    }
}

/// Terrain complexity index, eq. (32): the standard deviation of the heights of the patch cells
/// inside `area` (length, width) around the patch centre. The best-fit plane is removed first
/// (ours): a uniform slope is not complex terrain, and must not slow the robot the way
/// roughness does.
pub fn terrain_complexity(patch: &TerrainPatch, area_m: [f64; 2]) -> f64 {
    let half = PATCH_CELLS as f64 / 2.0;
    let mut pts = Vec::with_capacity(PATCH_CELLS * PATCH_CELLS);
    for i in 0..PATCH_CELLS {
        for j in 0..PATCH_CELLS {
            let x = (j as f64 - half + 0.5) * patch.cell_m;
            let y = (i as f64 - half + 0.5) * patch.cell_m;
            if x.abs() <= area_m[0] / 2.0 && y.abs() <= area_m[1] / 2.0 {
                pts.push((x, y, patch.height_m[i * PATCH_CELLS + j]));
            }
        }
    }
    let n = pts.len() as f64;
    if n < 3.0 {
        return 0.0;
    }
    let (mx, my, mh) = pts.iter().fold((0.0, 0.0, 0.0), |a, p| {
        (a.0 + p.0 / n, a.1 + p.1 / n, a.2 + p.2 / n)
    });
    // Least-squares plane through the centred points (the grid is symmetric, so x and y
    // decouple up to the window).
    let (sxx, syy, sxy, sxh, syh) = pts.iter().fold((0.0, 0.0, 0.0, 0.0, 0.0), |a, p| {
        let (x, y, h) = (p.0 - mx, p.1 - my, p.2 - mh);
        (
            a.0 + x * x,
            a.1 + y * y,
            a.2 + x * y,
            a.3 + x * h,
            a.4 + y * h,
        )
    });
    let det = sxx * syy - sxy * sxy;
    let (b, c) = if det.abs() > 1e-12 {
        ((sxh * syy - syh * sxy) / det, (syh * sxx - sxh * sxy) / det)
    } else {
        (0.0, 0.0)
    };
    let var = pts
        .iter()
        .map(|p| (p.2 - mh - b * (p.0 - mx) - c * (p.1 - my)).powi(2))
        .sum::<f64>()
        / n;
    var.sqrt()
}

/// What the scenario asks at sim time `t_s`: its command timeline's velocity, or its path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Asked {
    Steer(Steer),
    Path,
}

/// The scenario's ask at `t_s` (the planner plans it where no operator command holds).
pub fn asked_at(scenario: &Scenario, t_s: f64) -> Asked {
    if scenario.path.as_ref().is_some_and(|p| t_s >= p.start_s) {
        return Asked::Path;
    }
    Asked::Steer(scenario.command_at(t_s).map_or(Steer::STAND, |c| Steer {
        gait: match c.gait {
            GaitCommand::Trot => Gait::Trot,
            GaitCommand::Stand => Gait::Stand,
        },
        forward_mps: c.forward_mps,
        lateral_mps: c.lateral_mps,
        yaw_rate_rad_s: c.yaw_rate_rad_s,
    }))
}

/// The planner's state between plans.
#[derive(Clone, Debug)]
pub struct Planner {
    cfg: PlannerConfig,
    path: Option<Path>,
    s_tci_m: f64,
    /// ∫ (desired − position) dt while following the path (world x, y), m·s.
    error_integral_m_s: [f64; 2],
    /// Sim time of the last path-following plan, s.
    last_follow_s: Option<f64>,
    /// The speed the gait follows (the estimate's, low-passed) and its sim time, m/s and s.
    gait_speed: Option<(f64, f64)>,
}

/// Longest step of the planner's states (the error integral, the gait's speed filter): a gap in
/// the plans (a restart) does not wind them up, s.
const MAX_STATE_STEP_S: f64 = 0.05;

impl Planner {
    pub fn new(cfg: PlannerConfig, scenario: &Scenario) -> Self {
        Self {
            path: scenario.path.as_ref().map(Path::new),
            cfg,
            s_tci_m: 0.0,
            error_integral_m_s: [0.0; 2],
            last_follow_s: None,
            gait_speed: None,
        }
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Takes the newest terrain patch: S_TCI of eq. (32).
    pub fn set_terrain(&mut self, patch: &TerrainPatch) {
        self.s_tci_m = terrain_complexity(patch, self.cfg.velocity.tci_area_m);
    }

    pub fn terrain_complexity_m(&self) -> f64 {
        self.s_tci_m
    }

    /// The terrain and speed limit terms of eq. (31): min(k_TCI / S_TCI, V_max).
    fn speed_cap(&self) -> f64 {
        let v = &self.cfg.velocity;
        let tci = if self.s_tci_m > 0.0 {
            v.k_tci / self.s_tci_m
        } else {
            f64::INFINITY
        };
        tci.min(v.v_max_mps)
    }

    /// The plan at sim time `t_s` for the state `estimate` (header left for the caller).
    pub fn plan(&mut self, scenario: &Scenario, estimate: &StateEstimate, t_s: f64) -> PlanSample {
        self.plan_steered(scenario, estimate, t_s, None)
    }

    /// [`Planner::plan`], with the operator's `steer` (while one holds) in place of the
    /// scenario's commands and path.
    pub fn plan_steered(
        &mut self,
        scenario: &Scenario,
        estimate: &StateEstimate,
        t_s: f64,
        steer: Option<Steer>,
    ) -> PlanSample {
        let cfg = &self.cfg;
        let [roll, pitch, yaw] = roll_pitch_yaw(&estimate.orientation_wxyz);
        // The gait's timing follows the speed the robot has (not the command, which may jump),
        // low-passed: the trot's sway and a turn's side-slip move the estimate by ±0.1 m/s
        // within a step.
        let speed = estimate.linear_velocity_mps[0].hypot(estimate.linear_velocity_mps[1]);
        let gait_speed = match (self.gait_speed, cfg.gait_speed_cutoff_hz) {
            (Some((last, at_s)), Some(cutoff_hz)) => {
                let dt = (t_s - at_s).clamp(0.0, MAX_STATE_STEP_S);
                let alpha = 1.0 - (-std::f64::consts::TAU * cutoff_hz * dt).exp();
                last + alpha * (speed - last)
            }
            _ => speed,
        };
        self.gait_speed = Some((gait_speed, t_s));
        let gait = cfg.gait_at(gait_speed);
        let mut plan = PlanSample {
            height_m: cfg.height_m,
            step_height_m: gait.step_height_m,
            // Step length adjustment, eq. (26): shorter stance on slopes.
            stance_s: gait.stance_s * (cfg.k_sp * pitch).cos(),
            swing_s: gait.swing_s,
            valid_for_s: cfg.valid_for_s,
            exploratory: u32::from(cfg.exploratory),
            k_sw_mps: cfg.k_sw_mps,
            k_fx: cfg.k_fx,
            k_fy: cfg.k_fy,
            s_tci_m: self.s_tci_m,
            ..Default::default()
        };
        if cfg.attitude_adjustment {
            // Eq. (28): Δx = z_d tan β, Δy = −z_d tan α.
            plan.foothold_offset_m = [cfg.height_m * pitch.tan(), -cfg.height_m * roll.tan()];
        }
        // Out of `self` while `follow` updates the error integral (no copy of the path's points
        // per plan); put back below.
        let path = self.path.take();
        // The operator's steer, else the scenario's ask (its path from its start on).
        match (
            steer.map_or_else(|| asked_at(scenario, t_s), Asked::Steer),
            &path,
        ) {
            (Asked::Steer(steer), _) => self.steer(steer, &mut plan),
            (Asked::Path, Some(path)) => self.follow(path, estimate, yaw, t_s, &mut plan),
            // No path object although the scenario has one: cannot happen (made at new).
            (Asked::Path, None) => self.steer(Steer::STAND, &mut plan),
        }
        self.path = path;
        plan
    }

    /// A velocity command (the scenario's or the operator's) under the speed limits of eq. (31).
    fn steer(&self, steer: Steer, plan: &mut PlanSample) {
        plan.gait = steer.gait.to_wire();
        let (f, l) = (steer.forward_mps, steer.lateral_mps);
        let speed = f.hypot(l);
        let cap = self.speed_cap();
        let scale = if speed > cap { cap / speed } else { 1.0 };
        plan.forward_mps = f * scale;
        plan.lateral_mps = l * scale;
        plan.yaw_rate_rad_s = steer.yaw_rate_rad_s;
        plan.planned_speed_mps = speed * scale;
    }

    /// Trajectory tracking, eq. (31)–(35), with an integral of the position error (ours).
    fn follow(
        &mut self,
        path: &Path,
        estimate: &StateEstimate,
        yaw: f64,
        t_s: f64,
        plan: &mut PlanSample,
    ) {
        let cfg = &self.cfg;
        let d = path.desired_at(t_s);
        let p = [estimate.position_m[0], estimate.position_m[1]];
        let end = path.end();
        let to_end = (end[0] - p[0]).hypot(end[1] - p[1]);
        let radius = if d.curvature_per_m.abs() > 1e-6 {
            1.0 / d.curvature_per_m.abs()
        } else {
            f64::INFINITY
        };
        // Eq. (31).
        let v_tp = self
            .speed_cap()
            .min(cfg.velocity.k_r * radius.sqrt())
            .min(cfg.velocity.k_x * to_end);
        // The desired point's own speed along the path.
        let (sh, ch) = d.heading_rad.sin_cos();
        let along = match path.spec().time_law {
            scenario::TimeLaw::AlongPath => path.spec().speed_mps,
            scenario::TimeLaw::AlongX => path.spec().speed_mps / ch.abs().max(0.2),
        };
        let at_end = d.arc_length_m >= path.length_m() - 1e-6;
        let v_ff = if at_end { 0.0 } else { along.min(v_tp) };
        // Back to the desired point: the angle φ of eq. (33) as a corrective velocity.
        let e = [d.position_m[0] - p[0], d.position_m[1] - p[1]];
        let tr = &cfg.tracking;
        let dt = self
            .last_follow_s
            .map_or(0.0, |l| (t_s - l).clamp(0.0, MAX_STATE_STEP_S));
        self.last_follow_s = Some(t_s);
        let i = &mut self.error_integral_m_s;
        // Conditional integration: while eq. (31) holds the robot below the desired point's
        // speed (or the desired point has stopped at the end), the lag is planned, not a
        // disturbance; integrating it would overshoot once the limit lifts.
        if !at_end && v_ff >= along {
            *i = [i[0] + e[0] * dt, i[1] + e[1] * dt];
        }
        let mut from_integral = [tr.k_integral_per_s2 * i[0], tr.k_integral_per_s2 * i[1]];
        let n = from_integral[0].hypot(from_integral[1]);
        if n > tr.max_integral_mps {
            // Anti-windup: the integral stops where its term reaches its limit.
            let s = tr.max_integral_mps / n;
            from_integral = [from_integral[0] * s, from_integral[1] * s];
            *i = [i[0] * s, i[1] * s];
        }
        let k = tr.k_position_per_s;
        let mut corr = [k * e[0] + from_integral[0], k * e[1] + from_integral[1]];
        let norm = corr[0].hypot(corr[1]);
        if norm > tr.max_correction_mps {
            let s = tr.max_correction_mps / norm;
            corr = [corr[0] * s, corr[1] * s];
        }
        let v_world = [v_ff * ch + corr[0], v_ff * sh + corr[1]];
        // Eq. (33): the desired velocity in the body's heading frame; γ_td = γ_tp.
        let (sy, cy) = yaw.sin_cos();
        plan.gait = Gait::Trot.to_wire();
        plan.forward_mps = cy * v_world[0] + sy * v_world[1];
        plan.lateral_mps = -sy * v_world[0] + cy * v_world[1];
        plan.yaw_absolute = 1;
        plan.yaw_rad = d.heading_rad;
        // Turning planning, eq. (35): Δγ = V_d / R.
        plan.yaw_rate_rad_s = v_ff * d.curvature_per_m;
        plan.planned_speed_mps = v_tp.min(v_world[0].hypot(v_world[1]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> PlannerConfig {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/controllers/planner.ron"
        );
        PlannerConfig::load(FilePath::new(path)).unwrap()
    }

    fn patch(f: impl Fn(f64, f64) -> f64) -> TerrainPatch {
        let mut p = TerrainPatch {
            cell_m: 0.05,
            ..Default::default()
        };
        let half = PATCH_CELLS as f64 / 2.0;
        for i in 0..PATCH_CELLS {
            for j in 0..PATCH_CELLS {
                let x = (j as f64 - half + 0.5) * 0.05;
                let y = (i as f64 - half + 0.5) * 0.05;
                p.height_m[i * PATCH_CELLS + j] = f(x, y);
            }
        }
        p
    }

    /// A checkerboard of ±2 cm: σ = 2 cm.
    fn checkerboard() -> TerrainPatch {
        patch(|x, y| {
            if ((x / 0.05).round() + (y / 0.05).round()) as i64 % 2 == 0 {
                0.02
            } else {
                -0.02
            }
        })
    }

    /// A robot 2 cm behind a desired point moving along x at 0.1 m/s from t = 0.
    fn two_cm_behind(t_s: f64) -> StateEstimate {
        StateEstimate {
            position_m: [0.1 * t_s - 0.02, 0.0, 0.27],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn the_gait_steps_faster_as_the_robot_speeds_up() {
        let mut c = cfg();
        c.gait_by_speed = vec![
            GaitAtSpeed {
                speed_mps: 0.5,
                stance_s: 0.25,
                swing_s: 0.25,
                step_height_m: 0.06,
            },
            GaitAtSpeed {
                speed_mps: 1.0,
                stance_s: 0.15,
                swing_s: 0.15,
                step_height_m: 0.04,
            },
        ];
        let rest = c.gait_at(0.0);
        assert_eq!(
            (rest.stance_s, rest.swing_s, rest.step_height_m),
            (c.stance_s, c.swing_s, c.step_height_m)
        );
        let mid = c.gait_at(0.75);
        assert!((mid.stance_s - 0.2).abs() < 1e-12 && (mid.swing_s - 0.2).abs() < 1e-12);
        assert!((mid.step_height_m - 0.05).abs() < 1e-12);
        let fast = c.gait_at(3.0);
        assert_eq!(
            (fast.stance_s, fast.swing_s, fast.step_height_m),
            (0.15, 0.15, 0.04)
        );
        c.gait_by_speed[1].speed_mps = 0.4;
        assert!(c.validate().is_err(), "speeds must rise");
    }

    #[test]
    fn complexity_is_roughness_not_slope() {
        let area = [0.8, 0.8];
        assert!(terrain_complexity(&patch(|_, _| 0.3), area) < 1e-12);
        assert!(terrain_complexity(&patch(|x, y| 0.2 * x - 0.1 * y), area) < 1e-9);
        assert!((terrain_complexity(&checkerboard(), area) - 0.02).abs() < 1e-3);
    }

    #[test]
    fn the_gait_follows_the_speed_low_passed_not_each_sway() {
        let text = "Scenario(name: \"t\", duration_s: 10.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat, commands: [(at_s: 0.0, gait: Trot, forward_mps: 1.5)])";
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), text).unwrap();
        let c = cfg();
        let cutoff_hz = c
            .gait_speed_cutoff_hz
            .expect("planner.ron low-passes the gait's speed");
        let mut planner = Planner::new(c.clone(), &s);
        let mut e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        // The first plan reads the speed as it is.
        e.linear_velocity_mps = [1.5, 0.0, 0.0];
        assert_eq!(planner.plan(&s, &e, 0.0).stance_s, c.gait_at(1.5).stance_s);
        // A sway to 0.5 m/s for one 5 ms plan barely moves it.
        e.linear_velocity_mps = [0.5, 0.0, 0.0];
        let swayed = planner.plan(&s, &e, 0.005).stance_s;
        let one_step = 1.0 - (-std::f64::consts::TAU * cutoff_hz * 0.005).exp();
        assert!((swayed - c.gait_at(1.5 - one_step).stance_s).abs() < 1e-12);
        // Held at 0.5 m/s the gait gets there.
        let mut last = swayed;
        for k in 2..2000 {
            last = planner.plan(&s, &e, k as f64 * 0.005).stance_s;
        }
        assert!((last - c.gait_at(0.5).stance_s).abs() < 1e-9, "{last}");
    }

    #[test]
    fn rough_terrain_caps_the_commanded_speed() {
        let text = "Scenario(name: \"t\", duration_s: 1.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat, commands: [(at_s: 0.0, gait: Trot, forward_mps: 0.3)])";
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), text).unwrap();
        let mut planner = Planner::new(cfg(), &s);
        let e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        assert_eq!(planner.plan(&s, &e, 0.5).forward_mps, 0.3);
        planner.set_terrain(&checkerboard());
        let p = planner.plan(&s, &e, 0.5);
        let cap = cfg().velocity.k_tci / planner.terrain_complexity_m();
        assert!(
            p.forward_mps < 0.3 && (p.forward_mps - cap).abs() < 1e-9,
            "{}",
            p.forward_mps
        );
    }

    #[test]
    fn a_lag_behind_the_path_is_integrated_away_within_the_limit() {
        let text = "Scenario(name: \"t\", duration_s: 100.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat, path: Some((start_s: 0.0, speed_mps: 0.1, curve: Line(from_m: (0.0, 0.0), to_m: (100.0, 0.0)))))";
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), text).unwrap();
        let mut planner = Planner::new(cfg(), &s);
        let tr = cfg().tracking;
        // The robot stays 2 cm behind the desired point: the proportional term alone would
        // hold that lag; the integral adds to it, up to its limit.
        let mut forward = Vec::new();
        for k in 0..=4000 {
            let t = k as f64 * 0.005;
            let e = two_cm_behind(t);
            forward.push(planner.plan(&s, &e, t).forward_mps);
        }
        let p_only = 0.1 + tr.k_position_per_s * 0.02;
        assert!((forward[0] - p_only).abs() < 1e-9, "{}", forward[0]);
        assert!(forward[200] > forward[100] && forward[100] > p_only);
        let capped = p_only + tr.max_integral_mps;
        assert!((forward[4000] - capped).abs() < 1e-9, "{}", forward[4000]);
    }

    #[test]
    fn a_lag_the_velocity_plan_asks_for_is_not_integrated() {
        let text = "Scenario(name: \"t\", duration_s: 100.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat, path: Some((start_s: 0.0, speed_mps: 0.1, curve: Line(from_m: (0.0, 0.0), to_m: (100.0, 0.0)))))";
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), text).unwrap();
        let mut planner = Planner::new(cfg(), &s);
        // Rough ground: eq. (31) caps the speed below the desired point's 0.1 m/s.
        planner.set_terrain(&checkerboard());
        let cap = cfg().velocity.k_tci / planner.terrain_complexity_m();
        assert!(cap < 0.1, "{cap}");
        let tr = cfg().tracking;
        for k in 0..=4000 {
            let t = k as f64 * 0.005;
            let e = two_cm_behind(t);
            let forward = planner.plan(&s, &e, t).forward_mps;
            let p_only = cap + tr.k_position_per_s * 0.02;
            assert!((forward - p_only).abs() < 1e-9, "t {t}: {forward}");
        }
    }

    #[test]
    fn step_length_shrinks_on_a_slope() {
        let text = "Scenario(name: \"t\", duration_s: 1.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat)";
        let s: Scenario = config_io::parse(FilePath::new("t.ron"), text).unwrap();
        let mut planner = Planner::new(cfg(), &s);
        let (sn, cs) = (-0.1f64).sin_cos();
        let e = StateEstimate {
            orientation_wxyz: [cs, 0.0, sn, 0.0],
            ..Default::default()
        };
        let p = planner.plan(&s, &e, 0.0);
        assert!((p.stance_s - cfg().stance_s * (cfg().k_sp * 0.2).cos()).abs() < 1e-9);
    }
}
