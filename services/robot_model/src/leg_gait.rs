//! The leg test's gait (paper §VII-D): a foot target from the hip, a cycloid swing of S forward
//! with lift H over T_sw, then back over T_sp, and the joint trajectory that tracks it. Pure
//! kinematics: the VMC process drives it, the supervisor measures against it.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use shm_types::JOINTS_PER_LEG;

use crate::LegKinematics;

/// The gait of the leg test, in m and s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LegGait {
    /// Step length S, m (forward).
    pub step_length_m: f64,
    /// Step height H, m.
    pub step_height_m: f64,
    /// T_sw, s.
    pub swing_s: f64,
    /// T_sp, s.
    pub stance_s: f64,
    /// The gait starts at this sim time (before it the feet hold their home position), s.
    pub start_s: f64,
}

/// Where a foot should be, relative to its hip roll joint, trunk frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootTarget {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
}

/// The cycloid time law of eq. (23) over `duration_s`: (s, ṡ, s̈) at `t_s`, s from 0 to 1.
fn cycloid_law(t_s: f64, duration_s: f64) -> (f64, f64, f64, f64) {
    use std::f64::consts::TAU;
    let phi = TAU * (t_s / duration_s).clamp(0.0, 1.0);
    let (sin, cos) = phi.sin_cos();
    let s = (phi - sin) / TAU;
    let ds = (1.0 - cos) / duration_s;
    let dds = TAU * sin / (duration_s * duration_s);
    (s, ds, dds, phi)
}

/// The gait of the test: from `home` (the foot's home position from the hip), a swing of S
/// forward with lift H over T_sw, then back to `home` over T_sp, repeated from `start_s`.
pub fn gait_target(cfg: &LegGait, home: Vector3<f64>, t_s: f64) -> FootTarget {
    let rest = FootTarget {
        position: home,
        velocity: Vector3::zeros(),
        acceleration: Vector3::zeros(),
    };
    if t_s < cfg.start_s {
        return rest;
    }
    let cycle_s = cfg.swing_s + cfg.stance_s;
    let tau = (t_s - cfg.start_s) % cycle_s;
    let (sl, h) = (cfg.step_length_m, cfg.step_height_m);
    if tau < cfg.swing_s {
        let (s, ds, dds, phi) = cycloid_law(tau, cfg.swing_s);
        let w = std::f64::consts::TAU / cfg.swing_s;
        FootTarget {
            position: home + Vector3::new(sl * s, 0.0, h * (1.0 - phi.cos()) / 2.0),
            velocity: Vector3::new(sl * ds, 0.0, h * w * phi.sin() / 2.0),
            acceleration: Vector3::new(sl * dds, 0.0, h * w * w * phi.cos() / 2.0),
        }
    } else {
        let (s, ds, dds, _) = cycloid_law(tau - cfg.swing_s, cfg.stance_s);
        FootTarget {
            position: home + Vector3::new(sl * (1.0 - s), 0.0, 0.0),
            velocity: Vector3::new(-sl * ds, 0.0, 0.0),
            acceleration: Vector3::new(-sl * dds, 0.0, 0.0),
        }
    }
}

type JointVector = [f64; JOINTS_PER_LEG];

/// The joint trajectory of a foot target: (q_d, q̇_d, q̈_d).
pub fn joint_target(
    kin: &LegKinematics,
    target: &FootTarget,
) -> Option<(JointVector, JointVector, JointVector)> {
    let q_d = kin.inverse(&(kin.hip_m + target.position)).ok()?;
    let j = kin.jacobian(&q_d);
    let j_inv = j.try_inverse()?;
    let qd_d = j_inv * target.velocity;
    // J̇ q̇ by a directional difference of the Jacobian along q̇_d.
    let h = 1e-6;
    let q_ahead: JointVector = std::array::from_fn(|i| q_d[i] + h * qd_d[i]);
    let jdot_qd = (kin.jacobian(&q_ahead) - j) / h * qd_d;
    let qdd_d = j_inv * (target.acceleration - jdot_qd);
    Some((q_d, qd_d.into(), qdd_d.into()))
}
