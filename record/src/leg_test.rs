//! summary.json `leg_test`: the paper's comparison of VMC with inverse dynamics (§VII-D,
//! Fig. 19) from the ground truth — for the VMC leg and the ID leg, the foot position and joint
//! angle tracking errors against the gait of `vmc::leg_test`, and each law's compute time per
//! cycle as the VMC process timed it (`ProcessStatus::stage_*_compute_ns`).

pub use results::{LegFigures, LegTestFigures};
use robot_model::leg_gait::{LegGait, gait_target, joint_target};
use robot_model::{Kinematics, RobotDescription};
use runtime::check::LegTestFacts;
use shm_types::{GroundTruth, JOINTS_PER_LEG, Leg, ProcessStatus, joint_index};

#[derive(Clone, Copy, Debug, Default)]
struct Tracking {
    samples: u64,
    foot_sq_m2: f64,
    foot_max_m: f64,
    joint_sq_rad2: [f64; JOINTS_PER_LEG],
    joint_max_rad: [f64; JOINTS_PER_LEG],
}

pub struct LegTestMeter {
    gait: LegGait,
    /// The legs under VMC and under ID.
    legs: [Leg; 2],
    kin: Kinematics,
    home_q: [f64; JOINTS_PER_LEG],
    tracking: [Tracking; 2],
    window_s: [f64; 2],
    /// Per law (VMC, ID): total and worst compute, ns, and the cycles they cover.
    stage_total_ns: [u64; 2],
    stage_max_ns: [u64; 2],
    cycles: u64,
    /// Every [`crate::meters::SERIES_PERIOD_S`]: time, then per law the foot target and foot
    /// (x, z from the hip, m) and the joint target and joints (rad) — Fig. 19.
    series: Vec<[f64; 1 + 2 * 10]>,
}

/// The leg test over time (`leg_series.csv`).
pub const SERIES_FILE: &str = "leg_series.csv";

impl LegTestMeter {
    /// `None` when a leg's name is not a leg's (the VMC's own check refuses that first).
    pub fn new(facts: &LegTestFacts, robot: &RobotDescription) -> Option<Self> {
        let leg = |name: &str| Leg::ALL.into_iter().find(|l| l.name() == name);
        Some(Self {
            gait: facts.gait,
            legs: [leg(&facts.vmc_leg)?, leg(&facts.id_leg)?],
            kin: Kinematics::new(robot),
            home_q: robot.home.q_rad,
            tracking: [Tracking::default(); 2],
            window_s: [f64::NAN; 2],
            stage_total_ns: [0; 2],
            stage_max_ns: [0; 2],
            cycles: 0,
            series: Vec::new(),
        })
    }

    pub fn add_truth(&mut self, t: &GroundTruth) {
        let time = t.header.sim_time_s;
        if time < self.gait.start_s {
            return;
        }
        if self.window_s[0].is_nan() {
            self.window_s[0] = time;
        }
        self.window_s[1] = time;
        let due = self
            .series
            .last()
            .is_none_or(|r| time - r[0] >= crate::meters::SERIES_PERIOD_S - 1e-9);
        let mut row = [f64::NAN; 21];
        row[0] = time;
        for (i, leg) in self.legs.into_iter().enumerate() {
            let kin = self.kin.leg(leg);
            let q: [f64; JOINTS_PER_LEG] =
                std::array::from_fn(|j| t.joints.position_rad[joint_index(leg, j)]);
            let target = gait_target(&self.gait, kin.foot_from_hip(&self.home_q), time);
            let Some((q_d, _, _)) = joint_target(kin, &target) else {
                continue;
            };
            let tr = &mut self.tracking[i];
            let foot = kin.foot_from_hip(&q);
            let foot_error = (target.position - foot).norm();
            let cols = &mut row[1 + 10 * i..11 + 10 * i];
            cols[..4].copy_from_slice(&[target.position.x, target.position.z, foot.x, foot.z]);
            cols[4..7].copy_from_slice(&q_d);
            cols[7..].copy_from_slice(&q);
            tr.samples += 1;
            tr.foot_sq_m2 += foot_error * foot_error;
            tr.foot_max_m = tr.foot_max_m.max(foot_error);
            for j in 0..JOINTS_PER_LEG {
                let e = (q_d[j] - q[j]).abs();
                tr.joint_sq_rad2[j] += e * e;
                tr.joint_max_rad[j] = tr.joint_max_rad[j].max(e);
            }
        }
        if due {
            self.series.push(row);
        }
    }

    /// Writes `leg_series.csv` into `dir`.
    pub fn write_series(&self, dir: &std::path::Path) -> anyhow::Result<()> {
        use anyhow::Context;
        use std::io::Write;
        let path = dir.join(SERIES_FILE);
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        let mut header = vec!["sim_time_s".to_owned()];
        for law in ["vmc", "id"] {
            for c in [
                "target_x_m",
                "target_z_m",
                "foot_x_m",
                "foot_z_m",
                "target_q0_rad",
                "target_q1_rad",
                "target_q2_rad",
                "q0_rad",
                "q1_rad",
                "q2_rad",
            ] {
                header.push(format!("{law}_{c}"));
            }
        }
        writeln!(out, "{}", header.join(","))?;
        for row in &self.series {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.6}")).collect();
            writeln!(out, "{}", cells.join(","))?;
        }
        out.flush()
            .with_context(|| format!("writing {}", path.display()))
    }

    /// The VMC process's status: its per-law compute counters.
    pub fn add_status(&mut self, s: &ProcessStatus) {
        self.stage_total_ns = s.stage_total_compute_ns;
        self.stage_max_ns = s.stage_max_compute_ns;
        self.cycles = s.cycles;
    }

    fn leg(&self, i: usize, leg: Leg) -> LegFigures {
        let tr = &self.tracking[i];
        let n = tr.samples.max(1) as f64;
        LegFigures {
            leg: leg.name().to_owned(),
            foot_rmse_m: (tr.foot_sq_m2 / n).sqrt(),
            foot_max_error_m: tr.foot_max_m,
            joint_rmse_rad: tr.joint_sq_rad2.map(|s| (s / n).sqrt()),
            joint_max_error_rad: tr.joint_max_rad,
            mean_compute_us: self.stage_total_ns[i] as f64 / self.cycles.max(1) as f64 / 1e3,
            max_compute_us: self.stage_max_ns[i] as f64 / 1e3,
        }
    }

    pub fn finish(&self) -> LegTestFigures {
        let f = &self.gait;
        let vmc = self.leg(0, self.legs[0]);
        let id = self.leg(1, self.legs[1]);
        LegTestFigures {
            step_length_m: f.step_length_m,
            step_height_m: f.step_height_m,
            swing_s: f.swing_s,
            stance_s: f.stance_s,
            window_s: self.window_s,
            compute_ratio_id_to_vmc: id.mean_compute_us / vmc.mean_compute_us,
            vmc,
            id,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_leg_exactly_on_its_target_has_no_error() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");
        let robot = RobotDescription::load(&Path::new(root).join("robots/a1.ron")).unwrap();
        let facts = LegTestFacts {
            gait: LegGait {
                step_length_m: 0.1,
                step_height_m: 0.1,
                swing_s: 1.0,
                stance_s: 1.0,
                start_s: 1.0,
            },
            vmc_leg: "LF".into(),
            id_leg: "RF".into(),
        };
        let mut meter = LegTestMeter::new(&facts, &robot).unwrap();
        let kin = Kinematics::new(&robot);
        let mut truth = GroundTruth::default();
        for k in 0..200 {
            let t = facts.gait.start_s + 0.01 * k as f64;
            truth.header.sim_time_s = t;
            for leg in [Leg::LF, Leg::RF] {
                let l = kin.leg(leg);
                let target = gait_target(&facts.gait, l.foot_from_hip(&robot.home.q_rad), t);
                let (q, _, _) = joint_target(l, &target).unwrap();
                for (j, qj) in q.iter().enumerate() {
                    truth.joints.position_rad[joint_index(leg, j)] = *qj;
                }
            }
            meter.add_truth(&truth);
        }
        let f = meter.finish();
        assert!(f.vmc.foot_rmse_m < 1e-9 && f.id.foot_rmse_m < 1e-9, "{f:?}");
        assert!(f.vmc.joint_rmse_rad.iter().all(|e| *e < 1e-9), "{f:?}");
        assert_eq!((f.vmc.leg.as_str(), f.id.leg.as_str()), ("LF", "RF"));
    }
}
