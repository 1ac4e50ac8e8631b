//! What the ground truth shows of the simulator itself: the joints' constraint error, the gap
//! between each foot as the simulator's calf body has it and where the trunk pose and the joint
//! angles put it through the kinematics of eq. (1) (`sim.joint_error_mm` of summary.json).

use nalgebra::{UnitQuaternion, Vector3};
use robot_model::Kinematics;
use shm_types::{GroundTruth, JOINTS_PER_LEG, Leg};

use crate::summary::Observer;

/// The resolution of the recorded gaps, mm (a tenth of a micrometre).
const RESOLUTION_MM: f64 = 1e-4;

/// The joints' constraint error over the run.
pub struct JointErrorMeter {
    kinematics: Kinematics,
    /// Gaps in units of [`RESOLUTION_MM`].
    gaps: hdrhistogram::Histogram<u64>,
    max_mm: f64,
}

impl JointErrorMeter {
    pub fn new(robot: &robot_model::RobotDescription) -> Self {
        Self {
            kinematics: Kinematics::new(robot),
            // Up to 1 m at 3 significant figures.
            gaps: hdrhistogram::Histogram::new_with_bounds(1, 10_000_000, 3)
                .expect("constant, valid histogram bounds"),
            max_mm: 0.0,
        }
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

    /// The figures: None without a ground truth sample.
    pub fn finish(&self) -> Option<results::Spread> {
        (!self.gaps.is_empty()).then(|| results::Spread {
            p50: self.gaps.value_at_quantile(0.5) as f64 * RESOLUTION_MM,
            p95: self.gaps.value_at_quantile(0.95) as f64 * RESOLUTION_MM,
            max: self.max_mm,
        })
    }
}

impl Observer for JointErrorMeter {
    fn add_truth(&mut self, t: &GroundTruth) {
        for gap in self.gaps_mm(t) {
            if gap.is_finite() {
                self.max_mm = self.max_mm.max(gap);
                let units = (gap / RESOLUTION_MM).round().clamp(1.0, 10_000_000.0) as u64;
                self.gaps.saturating_record(units);
            }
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
        let s = m.finish().unwrap();
        assert!((s.max - 2.0).abs() < 1e-9 && s.p50 < 1e-3, "{s:?}");
    }
}
