//! The bottom controller, without IPC: the paper's whole-body virtual model control (§III, §VI)
//! and the safe modes (joint PD stand, damping).
//!
//! | eq. | where |
//! | --- | --- |
//! | (8)–(9) swing VMC | [`controller`] `swing_leg` |
//! | (10)–(11), (20)–(21) stance VMC | [`controller`] `stance_force`, `stance_torques` |
//! | (12)–(13) equal distribution | [`controller`] `share` (2 in trot, 4 in stand) |
//! | (14)–(15) roll | [`controller`] `stance_torques` |
//! | (16) pitch | [`controller`] `stance_force` |
//! | (17)–(19) yaw | [`controller`] `stance_force` |
//! | (22) Raibert foothold, (23) cycloid, (27) late touchdown | [`trajectory`] |
//! | (24)–(25) gravity compensation | [`config::Gravity`], [`controller`] |
//! | state machine §III-B-1 | [`gait`] |

pub mod config;
pub mod controller;
pub mod gait;
pub mod leg_test;
pub mod node;
pub mod plans;
pub mod trajectory;

pub use config::VmcConfig;
pub use controller::{Controller, Phase};
pub use node::VmcNode;
pub use plans::{PlanLatch, PlanUse};

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::RobotDescription;
    use shm_types::{ControlMode, StateEstimate};
    use std::path::Path;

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
    fn safe_stand_pulls_towards_home_and_saturates() {
        let mut c = controller();
        c.enter_safe_stand();
        let mut e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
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
