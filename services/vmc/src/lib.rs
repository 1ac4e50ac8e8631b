//! The bottom controller, without IPC. For now its safe modes: the joint-space PD stand holding
//! the home posture (which stays as the fallback), and damping only; the whole-body virtual model
//! control of the paper's §III and §VI joins here.

use std::path::Path;

use config_io::{ConfigError, Invalid, Validate, check};
use robot_model::RobotDescription;
use serde::Deserialize;
use shm_types::{ControlMode, NUM_JOINTS, PlanSample, StateEstimate, roll_pitch_yaw};

/// Joint PD gains.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PdGains {
    pub kp_nm_rad: f64,
    pub kd_nms_rad: f64,
}

/// Damping gain.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DampingGains {
    pub kd_nms_rad: f64,
}

/// `configs/controllers/vmc.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VmcConfig {
    pub stand: PdGains,
    /// Time over which the stand target moves from the start posture to home, s.
    pub stand_ramp_s: f64,
    pub damping: DampingGains,
    /// Beyond this |roll| or |pitch| the controller goes to damping, rad.
    pub tilt_limit_rad: f64,
}

impl VmcConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        config_io::load(path)
    }
}

impl Validate for VmcConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check::positive("stand.kp_nm_rad", self.stand.kp_nm_rad)?;
        check::non_negative("stand.kd_nms_rad", self.stand.kd_nms_rad)?;
        check::non_negative("stand_ramp_s", self.stand_ramp_s)?;
        check::non_negative("damping.kd_nms_rad", self.damping.kd_nms_rad)?;
        check::positive("tilt_limit_rad", self.tilt_limit_rad)
    }
}

/// The controller's state between cycles.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: VmcConfig,
    home: [f64; NUM_JOINTS],
    torque_limit_nm: f64,
    /// Posture and time of the first estimate: the stand ramp starts there.
    start: Option<([f64; NUM_JOINTS], f64)>,
    /// Latched once the trunk tilted beyond the limit.
    gave_up: bool,
}

impl Controller {
    pub fn new(cfg: VmcConfig, robot: &RobotDescription) -> Self {
        Self {
            home: std::array::from_fn(|k| robot.home.q_rad[k % 3]),
            torque_limit_nm: robot.joints.torque_limit_nm,
            cfg,
            start: None,
            gave_up: false,
        }
    }

    /// Joint torques for one estimate; `plan` is the latched plan (unused by the stand).
    pub fn update(
        &mut self,
        estimate: &StateEstimate,
        _plan: Option<&PlanSample>,
    ) -> (ControlMode, [f64; NUM_JOINTS]) {
        let q = estimate.joints.position_rad;
        let qd = estimate.joints.velocity_rad_s;
        let t = estimate.header.sim_time_s;
        let [roll, pitch, _] = roll_pitch_yaw(&estimate.orientation_wxyz);
        if roll.abs() > self.cfg.tilt_limit_rad || pitch.abs() > self.cfg.tilt_limit_rad {
            self.gave_up = true;
        }
        if self.gave_up {
            return (ControlMode::Damping, self.damping(&qd));
        }
        let (q0, t0) = *self.start.get_or_insert((q, t));
        let s = if self.cfg.stand_ramp_s > 0.0 {
            ((t - t0) / self.cfg.stand_ramp_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let g = &self.cfg.stand;
        let tau = std::array::from_fn(|k| {
            let target = q0[k] + s * (self.home[k] - q0[k]);
            self.saturate(g.kp_nm_rad * (target - q[k]) - g.kd_nms_rad * qd[k])
        });
        (ControlMode::PdStand, tau)
    }

    /// Damping only: τ = −kd q̇.
    pub fn damping(&self, qd: &[f64; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|k| self.saturate(-self.cfg.damping.kd_nms_rad * qd[k]))
    }

    fn saturate(&self, tau: f64) -> f64 {
        if tau.is_finite() {
            tau.clamp(-self.torque_limit_nm, self.torque_limit_nm)
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn controller() -> Controller {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        let robot = RobotDescription::load(Path::new(path)).unwrap();
        let cfg = VmcConfig::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/controllers/vmc.ron"
        )))
        .unwrap();
        Controller::new(cfg, &robot)
    }

    #[test]
    fn stand_pulls_towards_home_and_saturates() {
        let mut c = controller();
        let mut e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        e.header.sim_time_s = 0.0;
        let (_, tau0) = c.update(&e, None);
        assert!(
            tau0.iter().all(|t| t.abs() < 1e-12),
            "ramp starts at the start posture"
        );
        e.header.sim_time_s = 10.0;
        let (mode, tau) = c.update(&e, None);
        assert_eq!(mode, ControlMode::PdStand);
        // Knee home is −1.8 rad: from 0 the knee torque is negative and at the limit.
        assert_eq!(tau[2], -33.5);
        assert!(tau[1] > 0.0);
    }

    #[test]
    fn a_tilted_trunk_gets_damping_only() {
        let mut c = controller();
        let (s, co) = (0.45f64).sin_cos();
        let mut e = StateEstimate {
            orientation_wxyz: [co, s, 0.0, 0.0],
            ..Default::default()
        };
        e.joints.velocity_rad_s[0] = 2.0;
        let (mode, tau) = c.update(&e, None);
        assert_eq!(mode, ControlMode::Damping);
        assert_eq!(tau[0], -2.0);
    }
}
