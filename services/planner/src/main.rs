//! `planner`: publishes the plan the VMC latches, at its own rate, on the estimator's ticks
//! ([`planner::PlannerNode`]); the loop is the runtime's ([`runtime::Task`]).

use std::path::Path;

use anyhow::Result;
use planner::{PlannerConfig, PlannerNode};
use runtime::{ConfigFacts, Due, Latest, Setup, Task};
use shm_types::{PlanSample, ProducerKind, StateEstimate, TerrainPatch};

struct Planner {
    node: PlannerNode,
    terrain: Latest<TerrainPatch>,
}

impl Task for Planner {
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
        Ok(Self {
            node: PlannerNode::new(cfg, setup.scenario),
            terrain: setup.latest(&setup.names().terrain_patch(), ProducerKind::Sim)?,
        })
    }
    fn period_ticks(&self) -> u64 {
        self.node.period_ticks()
    }
    fn poll(&mut self) -> Result<()> {
        if let Some(p) = self.terrain.take()? {
            self.node.set_terrain(&p);
        }
        Ok(())
    }
    fn step(&mut self, estimate: &StateEstimate, _: Due) -> Option<PlanSample> {
        self.node.on_estimate(estimate)
    }
}

fn main() -> std::process::ExitCode {
    runtime::task::main::<Planner>()
}
