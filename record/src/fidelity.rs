//! What the ground truth shows of the simulator itself: the joints' constraint error, the gap
//! between each foot as the simulator's calf body has it and where the trunk pose and the joint
//! angles put it through the kinematics of eq. (1) (`sim.joint_error_mm` of summary.json). A leg
//! with a joint at its range limit is counted apart (`sim.joint_error_at_limit_mm`): driven into
//! its stop, the solver's limit fights the joint (the hits' recoveries: up to 1.8 mm).

use nalgebra::{UnitQuaternion, Vector3};
use robot_model::Kinematics;
use shm_types::{GroundTruth, JOINTS_PER_LEG, Leg};

use crate::summary::Observer;

/// The resolution of the recorded gaps, mm (a tenth of a micrometre).
const RESOLUTION_MM: f64 = 1e-4;

/// A joint this close to an end of its range is at its limit, rad: rapier holds a joint pressed
/// into its limit within 0.1 mrad of it (measured: the A1's hip roll at −0.80300 for −0.803).
const AT_LIMIT_RAD: f64 = 1e-3;

/// The joints' constraint error over the run.
pub struct JointErrorMeter {
    kinematics: Kinematics,
    /// Each joint of a leg's range, rad.
    ranges_rad: [(f64, f64); JOINTS_PER_LEG],
    /// Gaps of the legs with every joint inside its range, in units of [`RESOLUTION_MM`].
    gaps: hdrhistogram::Histogram<u64>,
    max_mm: f64,
    /// The largest gap of a leg with a joint at its limit, and how many leg-ticks had one.
    at_limit_max_mm: Option<f64>,
    at_limit_leg_ticks: u64,
}

impl JointErrorMeter {
    pub fn new(robot: &robot_model::RobotDescription) -> Self {
        Self {
            kinematics: Kinematics::new(robot),
            ranges_rad: std::array::from_fn(|j| robot.joints.range(j)),
            // Up to 1 m at 3 significant figures.
            gaps: hdrhistogram::Histogram::new_with_bounds(1, 10_000_000, 3)
                .expect("constant, valid histogram bounds"),
            max_mm: 0.0,
            at_limit_max_mm: None,
            at_limit_leg_ticks: 0,
        }
    }

    /// Whether a joint of `leg` is at an end of its range in `t`.
    fn has_joint_at_limit(&self, t: &GroundTruth, leg: Leg) -> bool {
        let k = leg.index() * JOINTS_PER_LEG;
        self.ranges_rad.iter().enumerate().any(|(j, (lo, hi))| {
            let q = t.joints.position_rad[k + j];
            q <= lo + AT_LIMIT_RAD || q >= hi - AT_LIMIT_RAD
        })
    }

    /// The gap of each foot in `t`, mm.
    pub fn gaps_mm(&self, t: &GroundTruth) -> [f64; 4] {
        let [w, x, y, z] = t.trunk_orientation_wxyz;
        let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let trunk = Vector3::from(t.trunk_position_m);
        Leg::ALL.map(|leg| {
            let k = leg.index() * JOINTS_PER_LEG;
            let q = [
                t.joints.position_rad[k],
                t.joints.position_rad[k + 1],
                t.joints.position_rad[k + 2],
            ];
            let foot = trunk + r * self.kinematics.leg(leg).foot(&q);
            (foot - Vector3::from(t.foot_position_m[leg.index()])).norm() * 1e3
        })
    }

    /// The figures of `sim` in summary.json (the spread is None without a ground truth sample).
    pub fn finish(&self) -> results::SimFigures {
        results::SimFigures {
            joint_error_mm: (!self.gaps.is_empty()).then(|| results::Spread {
                p50: self.gaps.value_at_quantile(0.5) as f64 * RESOLUTION_MM,
                p95: self.gaps.value_at_quantile(0.95) as f64 * RESOLUTION_MM,
                max: self.max_mm,
            }),
            joint_error_at_limit_mm: self.at_limit_max_mm,
            leg_ticks_at_joint_limit: self.at_limit_leg_ticks,
        }
    }
}

impl Observer for JointErrorMeter {
    fn add_truth(&mut self, t: &GroundTruth) {
        for (leg, gap) in Leg::ALL.into_iter().zip(self.gaps_mm(t)) {
            if !gap.is_finite() {
                continue;
            }
            if self.has_joint_at_limit(t, leg) {
                self.at_limit_leg_ticks += 1;
                self.at_limit_max_mm = Some(self.at_limit_max_mm.unwrap_or(0.0).max(gap));
                continue;
            }
            self.max_mm = self.max_mm.max(gap);
            let units = (gap / RESOLUTION_MM).round().clamp(1.0, 10_000_000.0) as u64;
            self.gaps.saturating_record(units);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feet_where_the_kinematics_put_them_have_no_gap_and_a_moved_foot_has_its_distance() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/robots/a1.ron");
        let robot = robot_model::RobotDescription::load(std::path::Path::new(path)).unwrap();
        let mut m = JointErrorMeter::new(&robot);
        let mut t = GroundTruth {
            trunk_position_m: [1.0, 2.0, 0.3],
            trunk_orientation_wxyz: [0.9, 0.1, -0.2, 0.3],
            ..Default::default()
        };
        let n = (0.81f64 + 0.01 + 0.04 + 0.09).sqrt();
        t.trunk_orientation_wxyz = [0.9 / n, 0.1 / n, -0.2 / n, 0.3 / n];
        for (i, q) in t.joints.position_rad.iter_mut().enumerate() {
            *q = [0.1, 0.8, -1.6][i % 3];
        }
        let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            t.trunk_orientation_wxyz[0],
            t.trunk_orientation_wxyz[1],
            t.trunk_orientation_wxyz[2],
            t.trunk_orientation_wxyz[3],
        ));
        for leg in Leg::ALL {
            let q = [0.1, 0.8, -1.6];
            let p = Vector3::from(t.trunk_position_m) + r * m.kinematics.leg(leg).foot(&q);
            t.foot_position_m[leg.index()] = [p.x, p.y, p.z];
        }
        // One foot 2 mm off.
        t.foot_position_m[2][2] += 0.002;
        let gaps = m.gaps_mm(&t);
        assert!(
            gaps[0] < 1e-9 && gaps[1] < 1e-9 && gaps[3] < 1e-9,
            "{gaps:?}"
        );
        assert!((gaps[2] - 2.0).abs() < 1e-9, "{gaps:?}");
        m.add_truth(&t);
        let f = m.finish();
        let s = f.joint_error_mm.unwrap();
        assert!((s.max - 2.0).abs() < 1e-9 && s.p50 < 1e-3, "{s:?}");
        assert_eq!(
            (f.joint_error_at_limit_mm, f.leg_ticks_at_joint_limit),
            (None, 0)
        );
        // The same 2 mm with the leg's hip roll at its range's lower end: counted apart.
        t.joints.position_rad[2 * JOINTS_PER_LEG] = robot.joints.range(0).0;
        t.foot_position_m[2][2] += 0.001;
        m.add_truth(&t);
        let f = m.finish();
        assert_eq!(f.leg_ticks_at_joint_limit, 1);
        let at_limit_max = f.joint_error_at_limit_mm;
        assert!(at_limit_max.is_some_and(|g| g > 2.0), "{at_limit_max:?}");
        assert!((f.joint_error_mm.unwrap().max - 2.0).abs() < 1e-9);
    }
}
