//! Trunk state estimation, without IPC. For now the `Truth` mode (the simulator's ground truth
//! passed through, for debugging and comparison) and contact detection from the foot force
//! sensors; the Kalman filter of the estimation issue joins here.

use std::path::Path;

use config_io::{ConfigError, Invalid, Validate, check};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;
use shm_types::{GroundTruth, NUM_LEGS, SensorSample, StateEstimate, estimate_flags};

/// Where the estimate comes from.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum EstimatorMode {
    /// The simulator's ground truth, passed through.
    Truth,
}

/// `configs/controllers/estimator.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    pub mode: EstimatorMode,
    /// Contact is detected when a foot's force rises above this, N.
    pub contact_on_n: f64,
    /// Contact is released when a foot's force falls below this, N.
    pub contact_off_n: f64,
}

impl EstimatorConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        config_io::load(path)
    }
}

impl Validate for EstimatorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check::non_negative("contact_off_n", self.contact_off_n)?;
        check::positive("contact_on_n", self.contact_on_n)?;
        if self.contact_on_n < self.contact_off_n {
            return Err(Invalid::new(
                "contact_on_n",
                "must be ≥ contact_off_n (hysteresis)",
            ));
        }
        Ok(())
    }
}

/// Contact state per leg from the foot force sensors, with hysteresis.
#[derive(Clone, Debug, Default)]
pub struct ContactDetector {
    contact: [bool; NUM_LEGS],
}

impl ContactDetector {
    /// Updates with the forces of one sample; returns the contact state.
    pub fn update(&mut self, cfg: &EstimatorConfig, force_n: &[f64; NUM_LEGS]) -> [bool; NUM_LEGS] {
        for (c, f) in self.contact.iter_mut().zip(force_n) {
            if *f >= cfg.contact_on_n {
                *c = true;
            } else if *f < cfg.contact_off_n {
                *c = false;
            }
        }
        self.contact
    }
}

/// The estimate of `Truth` mode: trunk state from the ground truth, joints and forces from the
/// sensors, contacts from `contact`. The caller fills in the header.
pub fn from_truth(
    sensor: &SensorSample,
    truth: &GroundTruth,
    contact: [bool; NUM_LEGS],
) -> StateEstimate {
    let [w, x, y, z] = truth.trunk_orientation_wxyz;
    let rot = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let p = Vector3::from(truth.trunk_position_m);
    let w_body = rot.inverse() * Vector3::from(truth.trunk_angular_velocity_rad_s);
    let foot_body = truth
        .foot_position_m
        .map(|f| (rot.inverse() * (Vector3::from(f) - p)).into());
    StateEstimate {
        position_m: truth.trunk_position_m,
        orientation_wxyz: truth.trunk_orientation_wxyz,
        linear_velocity_mps: truth.trunk_linear_velocity_mps,
        angular_velocity_rad_s: w_body.into(),
        foot_position_body_m: foot_body,
        foot_position_world_m: truth.foot_position_m,
        joints: sensor.joints,
        foot_force_n: sensor.foot_force_n,
        contact: contact.map(u8::from),
        flags: estimate_flags::FROM_TRUTH,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> EstimatorConfig {
        EstimatorConfig {
            mode: EstimatorMode::Truth,
            contact_on_n: 15.0,
            contact_off_n: 5.0,
        }
    }

    #[test]
    fn contact_has_hysteresis() {
        let mut d = ContactDetector::default();
        assert_eq!(
            d.update(&cfg(), &[20.0, 10.0, 0.0, 0.0])[..2],
            [true, false]
        );
        // 10 N is between the thresholds: the first leg stays in contact.
        assert!(d.update(&cfg(), &[10.0, 10.0, 0.0, 0.0])[0]);
        assert!(!d.update(&cfg(), &[4.0, 10.0, 0.0, 0.0])[0]);
    }

    #[test]
    fn truth_feet_are_expressed_in_the_body_frame() {
        let mut truth = GroundTruth::default();
        // Yawed by 90°: world +y is body +x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        truth.trunk_orientation_wxyz = [h, 0.0, 0.0, h];
        truth.trunk_position_m = [1.0, 2.0, 0.3];
        truth.foot_position_m[0] = [1.0, 2.5, 0.0];
        let e = from_truth(&SensorSample::default(), &truth, [true; 4]);
        let f = e.foot_position_body_m[0];
        assert!((f[0] - 0.5).abs() < 1e-12 && f[1].abs() < 1e-12 && (f[2] + 0.3).abs() < 1e-12);
    }
}
