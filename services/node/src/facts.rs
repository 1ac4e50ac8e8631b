//! What a process's config tells the supervisor (`PROGRAM --check-config FILE` prints it as one
//! JSON line): the facts the supervisor needs of a config it never parses itself.

use serde::{Deserialize, Serialize};

/// What a process's config tells the supervisor.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfigFacts {
    /// The estimator's mode (`kalman`, `kinematic`), for the summary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator_mode: Option<String>,
    /// The planner's timing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planner: Option<PlannerFacts>,
    /// The VMC's leg test (`--leg-test`): the gait its legs track.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leg_test: Option<LegTestFacts>,
}

impl ConfigFacts {
    /// A planner's facts: its plan period and its gait cycle (stance + swing), s.
    pub fn planner(period_s: f64, gait_cycle_s: f64) -> Self {
        Self {
            planner: Some(PlannerFacts {
                period_s,
                gait_cycle_s,
                speed_limit_mps: None,
            }),
            ..Default::default()
        }
    }

    /// With the speed the planner caps every plan at, m/s: a scenario commanding more is
    /// clamped, which the supervisor says before the run and in summary.json.
    pub fn with_speed_limit_mps(mut self, limit: f64) -> Self {
        if let Some(p) = &mut self.planner {
            p.speed_limit_mps = Some(limit);
        }
        self
    }
}

impl ConfigFacts {
    /// Every fact in its physical range (a process's check is not trusted to have bounded
    /// them): Ok, or the fact and why.
    pub fn validate(&self) -> Result<(), config_io::Invalid> {
        use config_io::check::{up_to, within};
        if let Some(p) = &self.planner {
            // A plan every tick of a 100 kHz sim to one every 10 s.
            within("planner.period_s", p.period_s, 1e-5, 10.0)?;
            up_to("planner.gait_cycle_s", p.gait_cycle_s, 20.0)?;
            if let Some(v) = p.speed_limit_mps {
                up_to("planner.speed_limit_mps", v, 20.0)?;
            }
        }
        Ok(())
    }
}

/// The planner's timing: its plan period and its gait cycle (stance + swing), s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerFacts {
    pub period_s: f64,
    pub gait_cycle_s: f64,
    /// The horizontal speed every plan is capped at, m/s (none: the planner does not say).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_limit_mps: Option<f64>,
}

/// The leg test's gait and the legs under each law (paper names: RF, LF, RH, LH).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LegTestFacts {
    pub gait: robot_model::leg_gait::LegGait,
    pub vmc_leg: String,
    pub id_leg: String,
}
