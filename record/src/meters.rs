//! The meters of a run's motion, each a section of summary.json: the locomotion from the ground
//! truth over the measurement window (velocity tracking, attitude ranges, distance, cost of
//! transport (eq. 37), dynamic stability (eq. 38)), the estimate against the truth, and the
//! course (segments, path tracking, plans).

pub use results::{
    Attitude, EstimatorFigures, Locomotion, PathTracking, PlannerFigures, Segment, Velocity,
};
use scenario::{GaitCommand, Scenario};
use shm_types::{GroundTruth, heading_frame, roll_pitch_yaw};

use shm_types::GRAVITY_MPS2;
/// Below this walked distance the cost of transport is not defined, m.
const MIN_DISTANCE_M: f64 = 0.01;

/// Accumulates the figures sample by sample.
pub struct LocomotionMeter {
    from_s: f64,
    mass_kg: f64,
    cycle_s: f64,
    scenario: Scenario,
    n: u64,
    sum_v: [f64; 2],
    sum_cmd: [f64; 3],
    sum_err2: f64,
    roll: [f64; 2],
    pitch: [f64; 2],
    yaw: [f64; 2],
    yaw_prev: Option<f64>,
    yaw_unwrapped: f64,
    yaw_start: f64,
    cmd_yaw: f64,
    yaw_drift: f64,
    start_xy: Option<[f64; 2]>,
    last: Option<(f64, [f64; 2])>,
    distance: f64,
    excursion: f64,
    work: f64,
    cycle: Vec<[f64; 3]>,
    cycle_start: f64,
    stability: Vec<f64>,
    end_t: f64,
    /// The run over time for `supervisor report`, one row per [`SERIES_PERIOD_S`].
    series: Vec<SeriesRow>,
}

/// Sim time between two rows of `series.csv`, s.
pub const SERIES_PERIOD_S: f64 = 0.01;

/// One row of `series.csv`: the trunk over time (the paper's Fig. 13, 16, 18).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeriesRow {
    pub t_s: f64,
    pub position_m: [f64; 3],
    /// Heading-frame forward and lateral velocity, m/s, and the commanded forward velocity.
    pub forward_mps: f64,
    pub lateral_mps: f64,
    pub command_forward_mps: f64,
    /// Roll, pitch, yaw (unwrapped), rad.
    pub attitude_rad: [f64; 3],
    /// Mechanical work since the window opened, J (eq. 37's numerator).
    pub work_j: f64,
    /// Eq. (38) of the last completed gait cycle (NaN before the first).
    pub stability: f64,
}

impl SeriesRow {
    pub const CSV_HEADER: &str = "sim_time_s,x_m,y_m,z_m,forward_mps,lateral_mps,command_forward_mps,roll_rad,pitch_rad,yaw_rad,work_j,stability";

    pub fn csv(&self) -> String {
        let p = self.position_m;
        let a = self.attitude_rad;
        format!(
            "{:.3},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.5},{:.5},{:.5},{:.4},{:.4}",
            self.t_s,
            p[0],
            p[1],
            p[2],
            self.forward_mps,
            self.lateral_mps,
            self.command_forward_mps,
            a[0],
            a[1],
            a[2],
            self.work_j,
            self.stability
        )
    }
}

impl LocomotionMeter {
    pub fn new(scenario: &Scenario, mass_kg: f64, cycle_s: f64) -> Self {
        Self {
            from_s: scenario.measure_from(),
            mass_kg,
            cycle_s,
            scenario: scenario.clone(),
            n: 0,
            sum_v: [0.0; 2],
            sum_cmd: [0.0; 3],
            sum_err2: 0.0,
            roll: [f64::INFINITY, f64::NEG_INFINITY],
            pitch: [f64::INFINITY, f64::NEG_INFINITY],
            yaw: [f64::INFINITY, f64::NEG_INFINITY],
            yaw_prev: None,
            yaw_unwrapped: 0.0,
            yaw_start: 0.0,
            cmd_yaw: 0.0,
            yaw_drift: 0.0,
            start_xy: None,
            last: None,
            distance: 0.0,
            excursion: 0.0,
            work: 0.0,
            cycle: Vec::new(),
            cycle_start: 0.0,
            stability: Vec::new(),
            end_t: 0.0,
            series: Vec::new(),
        }
    }

    pub fn add(&mut self, s: &GroundTruth) {
        let t = s.header.sim_time_s;
        if t < self.from_s {
            return;
        }
        let dt = self.scenario.sim.dt_s;
        let [roll, pitch, yaw_wrapped] = roll_pitch_yaw(&s.trunk_orientation_wxyz);
        let yaw = match self.yaw_prev {
            None => {
                self.yaw_start = yaw_wrapped;
                self.cycle_start = t;
                yaw_wrapped
            }
            Some(prev) => {
                let d = (yaw_wrapped - prev + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                self.yaw_unwrapped + d
            }
        };
        self.yaw_prev = Some(yaw_wrapped);
        self.yaw_unwrapped = yaw;
        let cmd = self.scenario.command_at(t);
        let (cf, cl, cw) = cmd.map_or((0.0, 0.0, 0.0), |c| {
            (c.forward_mps, c.lateral_mps, c.yaw_rate_rad_s)
        });
        if self.n > 0 {
            self.cmd_yaw += cw * dt;
        }
        self.yaw_drift = self
            .yaw_drift
            .max((yaw - self.yaw_start - self.cmd_yaw).abs());
        let [forward, lateral] = heading_frame(&s.trunk_linear_velocity_mps, yaw_wrapped);
        self.n += 1;
        self.sum_v[0] += forward;
        self.sum_v[1] += lateral;
        self.sum_cmd[0] += cf;
        self.sum_cmd[1] += cl;
        self.sum_cmd[2] += cw;
        self.sum_err2 += (forward - cf).powi(2) + (lateral - cl).powi(2);
        for (range, value) in [
            (&mut self.roll, roll),
            (&mut self.pitch, pitch),
            (&mut self.yaw, yaw),
        ] {
            range[0] = range[0].min(value);
            range[1] = range[1].max(value);
        }
        let xy = [s.trunk_position_m[0], s.trunk_position_m[1]];
        let start = *self.start_xy.get_or_insert(xy);
        self.excursion = self
            .excursion
            .max(((xy[0] - start[0]).powi(2) + (xy[1] - start[1]).powi(2)).sqrt());
        if let Some((_, p)) = self.last {
            self.distance += ((xy[0] - p[0]).powi(2) + (xy[1] - p[1]).powi(2)).sqrt();
        }
        self.last = Some((t, xy));
        self.work += s
            .joints
            .torque_nm
            .iter()
            .zip(&s.joints.velocity_rad_s)
            .map(|(tau, w)| (tau * w).abs())
            .sum::<f64>()
            * dt;
        // Eq. (38) is over gait cycles: a stand has none (its attitude hardly moves, and the
        // reciprocal of its spread drowned the trot's values in the figure and the mean).
        let trotting = cmd.is_some_and(|c| c.gait == GaitCommand::Trot);
        if trotting {
            self.cycle.push([roll, pitch, yaw]);
        }
        if !trotting || t - self.cycle_start >= self.cycle_s {
            if trotting && let Some(sd) = stability(&self.cycle) {
                self.stability.push(sd);
            }
            self.cycle.clear();
            self.cycle_start = t;
        }
        self.end_t = t;
        let due = self
            .series
            .last()
            .is_none_or(|r| t - r.t_s >= SERIES_PERIOD_S - 0.5 * dt);
        if due {
            self.series.push(SeriesRow {
                t_s: t,
                position_m: s.trunk_position_m,
                forward_mps: forward,
                lateral_mps: lateral,
                command_forward_mps: cf,
                attitude_rad: [roll, pitch, yaw],
                work_j: self.work,
                stability: match self.stability.last() {
                    Some(sd) if trotting => *sd,
                    _ => f64::NAN,
                },
            });
        }
    }

    /// The scenario the figures are taken against.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The run over time (`series.csv`).
    pub fn series(&self) -> &[SeriesRow] {
        &self.series
    }

    pub fn finish(&self) -> Option<Locomotion> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        let displacement = match (self.start_xy, self.last) {
            (Some(a), Some((_, b))) => ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt(),
            _ => 0.0,
        };
        Some(Locomotion {
            window_s: [self.from_s, self.end_t],
            velocity: Velocity {
                command_mps: self.sum_cmd[0] / n,
                command_lateral_mps: self.sum_cmd[1] / n,
                mean_forward_mps: self.sum_v[0] / n,
                mean_lateral_mps: self.sum_v[1] / n,
                rmse_mps: (self.sum_err2 / n).sqrt(),
                command_yaw_rate_rad_s: self.sum_cmd[2] / n,
                mean_yaw_rate_rad_s: if self.end_t > self.from_s {
                    (self.yaw_unwrapped - self.yaw_start) / (self.end_t - self.from_s)
                } else {
                    0.0
                },
                clamped_to_mps: None,
            },
            attitude_rad: Attitude {
                roll: self.roll,
                pitch: self.pitch,
                yaw: self.yaw,
            },
            distance_m: self.distance,
            displacement_m: displacement,
            max_excursion_m: self.excursion,
            yaw_drift_rad: self.yaw_drift,
            work_j: self.work,
            cot: (self.distance >= MIN_DISTANCE_M)
                .then(|| self.work / (self.mass_kg * GRAVITY_MPS2 * self.distance)),
            dynamic_stability: (!self.stability.is_empty())
                .then(|| self.stability.iter().sum::<f64>() / self.stability.len() as f64),
        })
    }
}

/// Eq. (38) over one gait cycle's attitude samples.
fn stability(samples: &[[f64; 3]]) -> Option<f64> {
    if samples.len() < 2 {
        return None;
    }
    let n = samples.len() as f64;
    let var = |k: usize| {
        let mean = samples.iter().map(|s| s[k]).sum::<f64>() / n;
        samples.iter().map(|s| (s[k] - mean).powi(2)).sum::<f64>() / n
    };
    let total = var(0) + var(1) + var(2);
    (total > 0.0).then(|| 1.0 / total.sqrt())
}

/// Matches estimates with the ground truth of the same tick.
pub struct EstimatorMeter {
    mode: String,
    from_s: f64,
    /// Per tick of the truth: tick, trunk position and velocity (world), yaw.
    truth: std::collections::VecDeque<(u64, [f64; 3], [f64; 3], f64)>,
    n: u64,
    n_window: u64,
    sum_v2: f64,
    sum_vz2: f64,
    /// Estimates in the window that found a stance foot slipping.
    n_slipping: u64,
    last_error: f64,
    last_height_error: f64,
    max_error: f64,
    yaw: f64,
}

/// Truth entries kept for matching, ticks.
const MATCH_WINDOW: usize = 4096;

impl EstimatorMeter {
    pub fn new(mode: &str, scenario: &Scenario) -> Self {
        Self {
            mode: mode.to_owned(),
            from_s: scenario.measure_from(),
            truth: std::collections::VecDeque::with_capacity(MATCH_WINDOW),
            n: 0,
            n_window: 0,
            sum_v2: 0.0,
            sum_vz2: 0.0,
            n_slipping: 0,
            last_error: 0.0,
            last_height_error: 0.0,
            max_error: 0.0,
            yaw: 0.0,
        }
    }

    pub fn add_truth(&mut self, s: &GroundTruth) {
        if self.truth.len() == MATCH_WINDOW {
            self.truth.pop_front();
        }
        let yaw = roll_pitch_yaw(&s.trunk_orientation_wxyz)[2];
        self.truth.push_back((
            s.header.tick,
            s.trunk_position_m,
            s.trunk_linear_velocity_mps,
            yaw,
        ));
    }

    pub fn add_estimate(&mut self, e: &shm_types::StateEstimate) {
        let tick = e.header.tick;
        let Some((_, p, v, yaw)) = self.truth.iter().rev().find(|t| t.0 == tick).copied() else {
            return;
        };
        self.n += 1;
        let ep = ((e.position_m[0] - p[0]).powi(2) + (e.position_m[1] - p[1]).powi(2)).sqrt();
        self.last_error = ep;
        self.last_height_error = (e.position_m[2] - p[2]).abs();
        self.max_error = self.max_error.max(ep);
        let ey = roll_pitch_yaw(&e.orientation_wxyz)[2] - yaw;
        let ey =
            (ey + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        self.yaw = self.yaw.max(ey.abs());
        if e.header.sim_time_s >= self.from_s {
            self.n_window += 1;
            self.sum_v2 += (e.linear_velocity_mps[0] - v[0]).powi(2)
                + (e.linear_velocity_mps[1] - v[1]).powi(2);
            self.sum_vz2 += (e.linear_velocity_mps[2] - v[2]).powi(2);
            let slipping = shm_types::Leg::ALL
                .iter()
                .any(|l| e.flags & shm_types::estimate_flags::slipping(*l) != 0);
            self.n_slipping += u64::from(slipping);
        }
    }

    pub fn finish(&self, rejected_samples: u64) -> Option<EstimatorFigures> {
        // A sum's mean over the window's estimates (0 for an empty window).
        let window_mean = |sum: f64| {
            if self.n_window > 0 {
                sum / self.n_window as f64
            } else {
                0.0
            }
        };
        (self.n > 0).then(|| EstimatorFigures {
            mode: self.mode.clone(),
            compared: self.n,
            velocity_rmse_mps: window_mean(self.sum_v2).sqrt(),
            vertical_velocity_rmse_mps: window_mean(self.sum_vz2).sqrt(),
            slipping_fraction: window_mean(self.n_slipping as f64),
            position_drift_m: self.last_error,
            height_drift_m: self.last_height_error,
            max_position_error_m: self.max_error,
            yaw_drift_rad: self.yaw,
            rejected_samples,
        })
    }
}

/// Time after the path's start from which its tracking counts as steady (the robot starts
/// facing +x, the path at up to 38°: the heading is caught up first), s.
const PATH_STEADY_AFTER_S: f64 = 10.0;

/// The errors (along the path, across it) of the point `p` from the desired point `d`, m.
fn path_errors(d: &scenario::PathPoint, p: [f64; 2]) -> (f64, f64) {
    let (sh, ch) = d.heading_rad.sin_cos();
    let (ex, ey) = (p[0] - d.position_m[0], p[1] - d.position_m[1]);
    (ch * ex + sh * ey, -sh * ex + ch * ey)
}

/// Course figures: segments of a sloped course, lateral deviation, path tracking, plans.
pub struct CourseMeter {
    from_s: f64,
    segments: Vec<(String, [f64; 2], f64, u64)>,
    y0: Option<f64>,
    lateral_deviation: f64,
    path: Option<scenario::Path>,
    steady: (f64, f64, u64),
    steady_estimate: (f64, f64, u64),
    track_max: f64,
    att: [[f64; 2]; 3],
    plans: (u64, f64, f64, f64, f64),
}

fn widen(r: &mut [f64; 2], v: f64) {
    r[0] = r[0].min(v);
    r[1] = r[1].max(v);
}

impl CourseMeter {
    pub fn new(scenario: &Scenario) -> Self {
        let mut segments = Vec::new();
        if let scenario::Terrain::Slopes {
            start_x_m,
            segments: segs,
        } = &scenario.terrain
        {
            let mut x = *start_x_m;
            segments.push(("flat_before".to_owned(), [f64::NEG_INFINITY, x], 0.0, 0));
            for s in segs {
                segments.push((s.name.clone(), [x, x + s.length_m], 0.0, 0));
                x += s.length_m;
            }
            segments.push(("flat_after".to_owned(), [x, f64::INFINITY], 0.0, 0));
        }
        Self {
            from_s: scenario.measure_from(),
            segments,
            y0: None,
            lateral_deviation: 0.0,
            path: scenario.path.as_ref().map(scenario::Path::new),
            steady: (0.0, 0.0, 0),
            steady_estimate: (0.0, 0.0, 0),
            track_max: 0.0,
            att: [[f64::INFINITY, f64::NEG_INFINITY]; 3],
            plans: (0, 0.0, 0.0, 0.0, f64::INFINITY),
        }
    }

    pub fn add(&mut self, s: &GroundTruth) {
        let t = s.header.sim_time_s;
        if t < self.from_s {
            return;
        }
        let [x, y] = [s.trunk_position_m[0], s.trunk_position_m[1]];
        let [roll, pitch, yaw] = roll_pitch_yaw(&s.trunk_orientation_wxyz);
        let [forward, _] = heading_frame(&s.trunk_linear_velocity_mps, yaw);
        for seg in &mut self.segments {
            if x >= seg.1[0] && x < seg.1[1] {
                seg.2 += forward;
                seg.3 += 1;
            }
        }
        let y0 = *self.y0.get_or_insert(y);
        self.lateral_deviation = self.lateral_deviation.max((y - y0).abs());
        if let Some(path) = &self.path
            && t >= path.spec().start_s
        {
            let d = path.desired_at(t);
            let (along, across) = path_errors(&d, [x, y]);
            self.track_max = self.track_max.max(along.hypot(across));
            if t >= path.spec().start_s + PATH_STEADY_AFTER_S {
                self.steady.0 += across.abs();
                self.steady.1 += along.abs();
                self.steady.2 += 1;
                let yaw_err = (yaw - d.heading_rad + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                widen(&mut self.att[0], roll);
                widen(&mut self.att[1], pitch);
                widen(&mut self.att[2], yaw_err);
            }
        }
    }

    /// An estimate: the path errors of the estimated position.
    pub fn add_estimate(&mut self, e: &shm_types::StateEstimate) {
        let t = e.header.sim_time_s;
        let Some(path) = &self.path else {
            return;
        };
        if t < self.from_s || t < path.spec().start_s + PATH_STEADY_AFTER_S {
            return;
        }
        let d = path.desired_at(t);
        let (along, across) = path_errors(&d, [e.position_m[0], e.position_m[1]]);
        self.steady_estimate.0 += across.abs();
        self.steady_estimate.1 += along.abs();
        self.steady_estimate.2 += 1;
    }

    pub fn add_plan(&mut self, p: &shm_types::PlanSample) {
        if p.header.sim_time_s < self.from_s {
            return;
        }
        let pl = &mut self.plans;
        pl.0 += 1;
        pl.1 += p.s_tci_m;
        pl.2 = pl.2.max(p.s_tci_m);
        pl.3 += p.planned_speed_mps;
        pl.4 = pl.4.min(p.planned_speed_mps);
    }

    pub fn segments(&self) -> Option<Vec<Segment>> {
        (!self.segments.is_empty()).then(|| {
            self.segments
                .iter()
                .map(|(name, x, sum, n)| Segment {
                    name: name.clone(),
                    x_m: x.map(|b| b.is_finite().then_some(b)),
                    mean_forward_mps: if *n > 0 { sum / *n as f64 } else { 0.0 },
                    samples: *n,
                })
                .collect()
        })
    }

    pub fn lateral_deviation_m(&self) -> f64 {
        self.lateral_deviation
    }

    pub fn path_tracking(&self) -> Option<PathTracking> {
        self.path.as_ref()?;
        let n = self.steady.2.max(1) as f64;
        let ne = self.steady_estimate.2.max(1) as f64;
        Some(PathTracking {
            lateral_steady_m: self.steady.0 / n,
            forward_steady_m: self.steady.1 / n,
            max_m: self.track_max,
            lateral_steady_estimate_m: self.steady_estimate.0 / ne,
            forward_steady_estimate_m: self.steady_estimate.1 / ne,
            roll_error_rad: self.att[0],
            pitch_error_rad: self.att[1],
            yaw_error_rad: self.att[2],
        })
    }

    pub fn planner(&self) -> Option<PlannerFigures> {
        let p = &self.plans;
        (p.0 > 0).then(|| PlannerFigures {
            plans_seen: p.0,
            s_tci_mean_m: p.1 / p.0 as f64,
            s_tci_max_m: p.2,
            planned_speed_mean_mps: p.3 / p.0 as f64,
            planned_speed_min_mps: p.4,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stability_is_the_reciprocal_of_the_attitude_spread() {
        // Roll alternating ±0.01: σ = 0.01 → S_d = 100.
        let samples: Vec<[f64; 3]> = (0..100)
            .map(|i| [if i % 2 == 0 { 0.01 } else { -0.01 }, 0.0, 0.0])
            .collect();
        assert!((stability(&samples).unwrap() - 100.0).abs() < 1e-9);
        assert_eq!(stability(&[[0.0; 3]; 10]), None);
    }

    #[test]
    fn a_stand_adds_no_gait_cycle_to_the_stability() {
        // The demo: trot from 2 s to 12 s, then stand to 16 s. The trunk rolls ±0.01 rad
        // while trotting (S_d = 100 per cycle) and ±1e-5 standing (10⁵, were it counted).
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/scenarios/demo.ron");
        let scenario = Scenario::load(std::path::Path::new(path)).expect("demo.ron");
        let mut meter = LocomotionMeter::new(&scenario, 12.0, 0.5);
        let dt = scenario.sim.dt_s;
        let mut truth = GroundTruth::default();
        for k in 0..=(16.0 / dt) as u64 {
            let t = k as f64 * dt;
            let amplitude: f64 = if t < 12.0 { 0.01 } else { 1e-5 };
            let roll = if k % 2 == 0 { amplitude } else { -amplitude };
            truth.header.tick = k;
            truth.header.sim_time_s = t;
            truth.trunk_orientation_wxyz = [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0];
            meter.add(&truth);
        }
        let mean = meter
            .finish()
            .and_then(|l| l.dynamic_stability)
            .expect("stability");
        assert!((mean - 100.0).abs() < 1.0, "{mean}");
        let standing = meter.series().iter().filter(|r| r.t_s > 12.5);
        assert!(standing.clone().count() > 0);
        assert!(standing.into_iter().all(|r| r.stability.is_nan()));
    }
}
