//! The planner as a stage of the stack ([`node::Task`]): on the estimates of its due ticks, a
//! plan ([`PlannerNode`]), with the newest terrain patch and the operator's commands. No
//! transport.

use std::path::Path;

use anyhow::Result;
use node::{ConfigFacts, Due, Setup, SideInput, SideSample, Task};
use shm_types::{PlanSample, ProducerKind, StateEstimate};

use crate::{PlannerConfig, PlannerNode};

/// The planner stage.
pub struct PlannerTask(PlannerNode);

impl Task for PlannerTask {
    type Config = PlannerConfig;
    type Input = StateEstimate;
    type Output = PlanSample;
    const KIND: ProducerKind = ProducerKind::Planner;

    fn load(path: &Path) -> Result<PlannerConfig> {
        Ok(PlannerConfig::load(path)?)
    }
    /// The plan period the deadlines judge, and the gait cycle of eq. (38)'s stability figure.
    fn facts(p: &PlannerConfig) -> ConfigFacts {
        ConfigFacts::planner(1.0 / p.rate_hz, p.stance_s + p.swing_s)
            .with_speed_limit_mps(p.velocity.v_max_mps)
    }
    fn open(cfg: PlannerConfig, setup: &Setup) -> Result<Self> {
        Ok(Self(PlannerNode::new(cfg, setup.scenario)))
    }
    fn wants(&self, side: SideInput, _: bool) -> bool {
        matches!(side, SideInput::TerrainPatch | SideInput::Operator)
    }
    fn offer(&mut self, side: SideSample<'_>) {
        match side {
            SideSample::TerrainPatch(p) => self.0.set_terrain(p),
            SideSample::Operator(c) => self.0.offer_operator(c),
            _ => {}
        }
    }
    fn period_ticks(&self) -> u64 {
        self.0.period_ticks()
    }
    fn step(&mut self, estimate: &StateEstimate, _: Due) -> Option<PlanSample> {
        self.0.on_estimate(estimate)
    }
}
