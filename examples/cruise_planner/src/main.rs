//! A planner from outside the project: trot at a constant speed and turn rate. Its config
//! is its own (`CruiseConfig`); the loop is the node's `Driver`, the ports and heartbeats the
//! process executor's (`runtime`).

use config_io::{Invalid, Validate, check};
use node::{ConfigFacts, Due, Setup, Task};
use shm_types::{Gait, Header, PlanSample, ProducerKind, StateEstimate, WireEnum};

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CruiseConfig {
    forward_mps: f64,
    yaw_rate_rad_s: f64,
    rate_hz: f64,
    height_m: f64,
    step_height_m: f64,
    stance_s: f64,
    swing_s: f64,
}

impl Validate for CruiseConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if !(0.0..=1.0).contains(&self.forward_mps) {
            return Err(Invalid::new("forward_mps", "must be in [0, 1] m/s"));
        }
        check::within("yaw_rate_rad_s", self.yaw_rate_rad_s, -2.0, 2.0)?;
        check::within("rate_hz", self.rate_hz, 0.1, 1000.0)?;
        check::up_to("height_m", self.height_m, 2.0)?;
        check::within("step_height_m", self.step_height_m, 0.0, 2.0)?;
        check::up_to("stance_s", self.stance_s, 10.0)?;
        check::up_to("swing_s", self.swing_s, 10.0)
    }
}

struct Cruise(CruiseConfig, u64);

impl Task for Cruise {
    type Config = CruiseConfig;
    type Input = StateEstimate;
    type Output = PlanSample;
    const KIND: ProducerKind = ProducerKind::Planner;

    fn load(path: &std::path::Path) -> anyhow::Result<CruiseConfig> {
        Ok(config_io::load(path)?)
    }
    fn facts(c: &CruiseConfig) -> ConfigFacts {
        ConfigFacts::planner(1.0 / c.rate_hz, c.stance_s + c.swing_s)
    }
    fn open(c: CruiseConfig, setup: &Setup) -> anyhow::Result<Self> {
        let period_ticks = setup.ticks(1.0 / c.rate_hz);
        Ok(Cruise(c, period_ticks))
    }
    fn period_ticks(&self) -> u64 {
        self.1
    }
    fn step(&mut self, e: &StateEstimate, _: Due) -> Option<PlanSample> {
        let c = &self.0;
        Some(PlanSample {
            header: Header::from_estimate(e),
            gait: Gait::Trot.to_wire(),
            forward_mps: c.forward_mps,
            yaw_rate_rad_s: c.yaw_rate_rad_s,
            height_m: c.height_m,
            step_height_m: c.step_height_m,
            stance_s: c.stance_s,
            swing_s: c.swing_s,
            valid_for_s: 2.0 / c.rate_hz,
            planned_speed_mps: c.forward_mps,
            ..Default::default()
        })
    }
}

fn main() -> std::process::ExitCode {
    runtime::task::main::<Cruise>()
}
