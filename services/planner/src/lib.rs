//! The upper controller, without IPC. For now a constant-command planner: the plan is the
//! scenario's command timeline entry in force, with the gait timing of the config. The paper's
//! trajectory tracking and anti-disturbance control (§IV–§V) join here.

use std::path::Path;

use config_io::{ConfigError, Invalid, Validate, check};
use scenario::{GaitCommand, Scenario};
use serde::Deserialize;
use shm_types::{Gait, PlanSample, WireEnum};

/// `configs/controllers/planner.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Planning rate, Hz.
    pub rate_hz: f64,
    /// How long a plan stays valid after its sim time, s.
    pub valid_for_s: f64,
    pub height_m: f64,
    pub step_height_m: f64,
    pub stance_s: f64,
    pub swing_s: f64,
}

impl PlannerConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        config_io::load(path)
    }

    /// Ticks between two plans at the simulation period `dt_s`.
    pub fn period_ticks(&self, dt_s: f64) -> u64 {
        ((1.0 / (self.rate_hz * dt_s)).round() as u64).max(1)
    }
}

impl Validate for PlannerConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check::positive("rate_hz", self.rate_hz)?;
        check::positive("valid_for_s", self.valid_for_s)?;
        check::positive("height_m", self.height_m)?;
        check::non_negative("step_height_m", self.step_height_m)?;
        check::positive("stance_s", self.stance_s)?;
        check::positive("swing_s", self.swing_s)
    }
}

/// The constant-command plan at sim time `t_s` (header left for the caller).
pub fn constant_command(cfg: &PlannerConfig, scenario: &Scenario, t_s: f64) -> PlanSample {
    let cmd = scenario.command_at(t_s);
    let gait = match cmd.map(|c| c.gait) {
        Some(GaitCommand::Trot) => Gait::Trot,
        _ => Gait::Stand,
    };
    PlanSample {
        gait: gait.to_wire(),
        forward_mps: cmd.map_or(0.0, |c| c.forward_mps),
        lateral_mps: cmd.map_or(0.0, |c| c.lateral_mps),
        yaw_rate_rad_s: cmd.map_or(0.0, |c| c.yaw_rate_rad_s),
        height_m: cfg.height_m,
        step_height_m: cfg.step_height_m,
        stance_s: cfg.stance_s,
        swing_s: cfg.swing_s,
        valid_for_s: cfg.valid_for_s,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_follows_the_rate() {
        let cfg = PlannerConfig {
            rate_hz: 200.0,
            valid_for_s: 0.05,
            height_m: 0.27,
            step_height_m: 0.06,
            stance_s: 0.25,
            swing_s: 0.25,
        };
        assert_eq!(cfg.period_ticks(0.001), 5);
        let text = "Scenario(name: \"t\", duration_s: 1.0, seed: 1, sim: (dt_s: 0.001, substeps: 4), terrain: Flat, commands: [(at_s: 0.5, gait: Trot, forward_mps: 0.3)])";
        let s: Scenario = config_io::parse(Path::new("t.ron"), text).unwrap();
        assert_eq!(constant_command(&cfg, &s, 0.1).gait, Gait::Stand.to_wire());
        let p = constant_command(&cfg, &s, 0.7);
        assert_eq!((p.gait, p.forward_mps), (Gait::Trot.to_wire(), 0.3));
    }
}
