//! Leg kinematics, the paper's eq. (1)–(3) for this robot's geometry.
//!
//! A leg is: the hip roll joint at `hip` in the trunk frame, rotating about body x (q1); a lateral
//! offset `d = ±l1` (positive for left legs) to the hip pitch joint, rotating about y (q2); the
//! thigh of length l2 down to the knee, rotating about y (q3); the calf of length l3 down to the
//! foot centre. Positive pitch swings the foot backwards. With `Ry(θ)(0, 0, −l) = (−l sθ, 0, −l cθ)`:
//!
//! ```text
//! x  = −l2 s2 − l3 s23
//! z' = −l2 c2 − l3 c23                    (foot height in the hip roll frame)
//! y  = c1 d − s1 z'
//! z  = s1 d + c1 z'                        (relative to the hip roll joint, trunk frame)
//! ```

use nalgebra::{Matrix3, Vector3};
use shm_types::{JOINTS_PER_LEG, Leg, NUM_LEGS};

use crate::RobotDescription;

/// Why a foot position has no joint solution.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("foot is closer to the hip roll axis than the thigh offset")]
    InsideOffset,
    #[error("foot is out of the leg's reach")]
    OutOfReach,
}

/// Kinematics of one leg.
#[derive(Clone, Debug, PartialEq)]
pub struct LegKinematics {
    /// Hip roll joint in the trunk frame, m.
    pub hip_m: Vector3<f64>,
    /// Signed lateral offset hip roll → hip pitch joint, m (+ for left legs).
    pub offset_m: f64,
    /// Thigh length l2, m.
    pub thigh_m: f64,
    /// Calf length l3, m.
    pub calf_m: f64,
}

impl LegKinematics {
    pub fn new(robot: &RobotDescription, leg: Leg) -> Self {
        Self {
            hip_m: Vector3::from(robot.hip_position_m(leg)),
            offset_m: robot.legs.thigh_offset_m * leg.side_sign(),
            thigh_m: robot.legs.thigh_length_m,
            calf_m: robot.legs.calf_length_m,
        }
    }

    /// Foot centre relative to the hip roll joint, trunk frame, eq. (1).
    pub fn foot_from_hip(&self, q: &[f64; JOINTS_PER_LEG]) -> Vector3<f64> {
        let (s1, c1) = q[0].sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        let (l2, l3, d) = (self.thigh_m, self.calf_m, self.offset_m);
        let x = -l2 * s2 - l3 * s23;
        let zp = -l2 * c2 - l3 * c23;
        Vector3::new(x, c1 * d - s1 * zp, s1 * d + c1 * zp)
    }

    /// Foot centre in the trunk frame, eq. (1).
    pub fn foot(&self, q: &[f64; JOINTS_PER_LEG]) -> Vector3<f64> {
        self.hip_m + self.foot_from_hip(q)
    }

    /// Jacobian ∂foot/∂q in the trunk frame, eq. (3): foot velocity = J q̇, and joint torques
    /// τ = Jᵀ F for a force F at the foot.
    pub fn jacobian(&self, q: &[f64; JOINTS_PER_LEG]) -> Matrix3<f64> {
        let (s1, c1) = q[0].sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        let (l2, l3, d) = (self.thigh_m, self.calf_m, self.offset_m);
        let zp = -l2 * c2 - l3 * c23;
        // Partial derivatives of x and z' with respect to q2, q3.
        let dx2 = -l2 * c2 - l3 * c23;
        let dx3 = -l3 * c23;
        let dz2 = l2 * s2 + l3 * s23;
        let dz3 = l3 * s23;
        Matrix3::new(
            0.0,
            dx2,
            dx3,
            -s1 * d - c1 * zp,
            -s1 * dz2,
            -s1 * dz3,
            c1 * d - s1 * zp,
            c1 * dz2,
            c1 * dz3,
        )
    }

    /// Joint angles that put the foot centre at `foot_m` (trunk frame), eq. (2); the knee-bent
    /// (q3 < 0) branch, foot below the hip.
    pub fn inverse(&self, foot_m: &Vector3<f64>) -> Result<[f64; JOINTS_PER_LEG], IkError> {
        let p = foot_m - self.hip_m;
        let (l2, l3, d) = (self.thigh_m, self.calf_m, self.offset_m);
        let r_yz2 = p.y * p.y + p.z * p.z;
        let zp2 = r_yz2 - d * d;
        if zp2 <= 0.0 {
            return Err(IkError::InsideOffset);
        }
        let zp = -zp2.sqrt();
        // (y, z) is (d, z') rotated by q1 about x.
        let q1 = wrap_pi(p.z.atan2(p.y) - zp.atan2(d));
        let r2 = p.x * p.x + zp * zp;
        let c3 = (r2 - l2 * l2 - l3 * l3) / (2.0 * l2 * l3);
        if !(-1.0..=1.0).contains(&c3) {
            return Err(IkError::OutOfReach);
        }
        let q3 = -c3.acos();
        // −x = a s2 + b c2 and −z' = a c2 − b s2 with a = l2 + l3 c3, b = l3 s3.
        let (a, b) = (l2 + l3 * c3, l3 * q3.sin());
        let q2 = wrap_pi((-p.x).atan2(-zp) - b.atan2(a));
        Ok([q1, q2, q3])
    }
}

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// Kinematics of the four legs, in contract leg order.
#[derive(Clone, Debug, PartialEq)]
pub struct Kinematics {
    pub legs: [LegKinematics; NUM_LEGS],
}

impl Kinematics {
    pub fn new(robot: &RobotDescription) -> Self {
        Self {
            legs: Leg::ALL.map(|leg| LegKinematics::new(robot, leg)),
        }
    }

    pub fn leg(&self, leg: Leg) -> &LegKinematics {
        &self.legs[leg.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn robot() -> RobotDescription {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        RobotDescription::load(std::path::Path::new(path)).unwrap()
    }

    fn random_q(rng: &mut ChaCha8Rng, r: &RobotDescription) -> [f64; 3] {
        std::array::from_fn(|j| {
            let (lo, hi) = r.joints.range(j);
            rng.random_range(lo..hi)
        })
    }

    #[test]
    fn home_posture_puts_the_foot_under_the_hip_at_stand_height() {
        let r = robot();
        for leg in Leg::ALL {
            let k = LegKinematics::new(&r, leg);
            let p = k.foot(&r.home.q_rad);
            assert!((p.x - k.hip_m.x).abs() < 1e-9, "{leg:?} {p}");
            let height = -p.z + r.legs.foot_radius_m;
            assert!((height - r.home.trunk_height_m).abs() < 0.005, "{height}");
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let r = robot();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let h = 1e-6;
        for leg in Leg::ALL {
            let k = LegKinematics::new(&r, leg);
            for _ in 0..200 {
                let q = random_q(&mut rng, &r);
                let j = k.jacobian(&q);
                for c in 0..3 {
                    let (mut qp, mut qm) = (q, q);
                    qp[c] += h;
                    qm[c] -= h;
                    let col = (k.foot(&qp) - k.foot(&qm)) / (2.0 * h);
                    assert!((col - j.column(c)).norm() < 1e-7, "{leg:?} q={q:?} col {c}");
                }
            }
        }
    }

    #[test]
    fn inverse_recovers_the_joint_angles() {
        let r = robot();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut checked = 0;
        for leg in Leg::ALL {
            let k = LegKinematics::new(&r, leg);
            while checked < 2000 {
                let q = random_q(&mut rng, &r);
                // Away from singularities: knee not straight, foot below the hip pitch axis
                // (the leg's working branch) and off the hip roll axis.
                let p = k.foot_from_hip(&q);
                let below = -(r.legs.thigh_length_m * q[1].cos()
                    + r.legs.calf_length_m * (q[1] + q[2]).cos());
                if q[2] > -0.2 || below > -0.05 || (p.y * p.y + p.z * p.z).sqrt() < 0.1 {
                    continue;
                }
                let back = k.inverse(&k.foot(&q)).unwrap();
                for j in 0..3 {
                    assert!((back[j] - q[j]).abs() < 1e-9, "{leg:?} {q:?} → {back:?}");
                }
                checked += 1;
            }
            checked = 0;
        }
    }

    #[test]
    fn unreachable_feet_are_refused() {
        let r = robot();
        let k = LegKinematics::new(&r, Leg::LF);
        let far = k.hip_m + Vector3::new(0.0, 0.0, -1.0);
        assert_eq!(k.inverse(&far), Err(IkError::OutOfReach));
        let inside = k.hip_m + Vector3::new(0.1, 0.0, 0.0);
        assert_eq!(k.inverse(&inside), Err(IkError::InsideOffset));
    }
}
