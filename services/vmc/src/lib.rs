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
pub mod task;
pub mod trajectory;

pub use self::node::VmcNode;
pub use config::VmcConfig;
pub use controller::{Controller, Phase};
pub use plans::{PlanLatch, PlanUse};
pub use task::{LegTestTask, VmcTask};

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::RobotDescription;
    use shm_types::{ControlMode, Gait, PlanSample, StateEstimate, WireEnum};
    use std::path::Path;

    fn controller_config() -> VmcConfig {
        VmcConfig::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/controllers/vmc.ron"
        )))
        .unwrap()
    }

    fn controller() -> Controller {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        let robot = RobotDescription::load(Path::new(path)).unwrap();
        Controller::new(controller_config(), &robot)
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

    #[test]
    fn a_standing_lean_builds_the_roll_integral_to_its_limit_and_the_next_trot_restarts_it() {
        let mut c = controller();
        let limit = 15.0;
        // A trunk leaning 0.05 rad, feet down, legs at home.
        let (s, co) = (0.025f64).sin_cos();
        let mut e = StateEstimate {
            orientation_wxyz: [co, s, 0.0, 0.0],
            contact: [1; 4],
            ..Default::default()
        };
        e.joints.position_rad = std::array::from_fn(|k| [0.0, 0.9, -1.8][k % 3]);
        let mut plan = PlanSample {
            gait: Gait::Stand.to_wire(),
            height_m: 0.27,
            stance_s: 0.25,
            swing_s: 0.25,
            step_height_m: 0.06,
            ..Default::default()
        };
        let mut run = |c: &mut Controller, plan: &PlanSample, from_s: f64, to_s: f64| {
            let mut t = from_s;
            while t < to_s {
                e.header.sim_time_s = t;
                c.update(&e, Some(plan));
                t += 0.001;
            }
        };
        // The stand has none; the trot's grows against the lean.
        run(&mut c, &plan, 0.0, 1.2);
        assert_eq!(c.roll_integral_nm(), 0.0);
        plan.gait = Gait::Trot.to_wire();
        run(&mut c, &plan, 1.2, 1.5);
        assert_eq!(c.phase(), Phase::Trot);
        let early = c.roll_integral_nm();
        assert!(early < 0.0, "{early}");
        // Held at its bound (at rest the gain is 50 N·m/(rad·s): 15 N·m after about 6 s).
        run(&mut c, &plan, 1.5, 12.0);
        assert!(
            (c.roll_integral_nm() + limit).abs() < 1e-9,
            "{}",
            c.roll_integral_nm()
        );
        // A stop: the stand fades eq. (15) out, integral included, and holds it meanwhile; the
        // next trot (after the stand's ramp) starts from none.
        plan.gait = Gait::Stand.to_wire();
        run(&mut c, &plan, 12.0, 12.6);
        assert_eq!(c.phase(), Phase::Stand);
        assert!((c.roll_integral_nm() + limit).abs() < 1e-9);
        plan.gait = Gait::Trot.to_wire();
        run(&mut c, &plan, 12.6, 14.0);
        assert_eq!(c.phase(), Phase::Trot);
        assert!(
            c.roll_integral_nm().abs() < 0.5 * limit,
            "{}",
            c.roll_integral_nm()
        );
    }

    #[test]
    fn the_roll_integral_gain_rises_with_the_commanded_speed() {
        let r = &controller_config().roll;
        assert_eq!(r.k_i_at(0.0), r.k_i_alpha_nm_rad_s);
        let fast = &r.integral_at_speed;
        assert_eq!(r.k_i_at(fast.speed_mps), fast.k_i_alpha_nm_rad_s);
        assert_eq!(r.k_i_at(10.0), fast.k_i_alpha_nm_rad_s);
        let mid = r.k_i_at(0.5 * fast.speed_mps);
        assert!((mid - 0.5 * (r.k_i_alpha_nm_rad_s + fast.k_i_alpha_nm_rad_s)).abs() < 1e-12);
    }
}
