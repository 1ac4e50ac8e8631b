//! The planner as a node of the stack: plans fall on multiples of its period, whatever tick the
//! planner started at, each computed from the estimate of its tick. No IPC: the planner process
//! and the in-process runner both drive it.

use node::Schedule;
use scenario::Scenario;
use shm_types::{Header, OperatorCommand, PlanSample, StateEstimate, TerrainPatch};

use crate::operator::Takeover;
use crate::{Planner, PlannerConfig};

/// One planner instance between its plans.
pub struct PlannerNode {
    planner: Planner,
    scenario: Scenario,
    period_ticks: u64,
    schedule: Schedule,
    operator: Takeover,
}

impl PlannerNode {
    pub fn new(cfg: PlannerConfig, scenario: &Scenario) -> Self {
        let period_ticks = cfg.period_ticks(scenario.sim.dt_s);
        Self {
            period_ticks,
            schedule: Schedule::new(period_ticks),
            planner: Planner::new(cfg, scenario),
            scenario: scenario.clone(),
            operator: Takeover::default(),
        }
    }

    /// Ticks between two plans.
    pub fn period_ticks(&self) -> u64 {
        self.period_ticks
    }

    /// Whether a plan is due at `tick`.
    pub fn due(&self, tick: u64) -> bool {
        self.schedule.due(tick)
    }

    /// Takes in the newest terrain patch.
    pub fn set_terrain(&mut self, patch: &TerrainPatch) {
        self.planner.set_terrain(patch);
    }

    /// Takes in an operator's command (for its tick on).
    pub fn offer_operator(&mut self, c: &OperatorCommand) {
        self.operator.offer(c);
    }

    /// The plan of `estimate`'s tick, if one is due then.
    pub fn on_estimate(&mut self, estimate: &StateEstimate) -> Option<PlanSample> {
        let tick = estimate.header.tick;
        if !self.due(tick) {
            return None;
        }
        let due = self.schedule.take(tick);
        let t_s = estimate.header.sim_time_s;
        let steer = self.operator.at(tick, t_s);
        let mut plan = self
            .planner
            .plan_steered(&self.scenario, estimate, t_s, steer);
        plan.header = Header {
            next_tick: due.next_tick,
            ..Header::from_estimate(estimate)
        };
        Some(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> PlannerNode {
        let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
        let scenario =
            Scenario::load(&root.join("configs/scenarios/trot_forward_0_1.ron")).unwrap();
        let cfg = PlannerConfig::load(&root.join("configs/controllers/planner.ron")).unwrap();
        PlannerNode::new(cfg, &scenario)
    }

    fn estimate(tick: u64) -> StateEstimate {
        let mut e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        e.header.tick = tick;
        e.header.sim_time_s = tick as f64 * 0.001;
        e
    }

    #[test]
    fn plans_fall_on_multiples_of_the_period_whatever_the_first_tick() {
        let mut n = node();
        let p = n.period_ticks();
        assert!(p > 1);
        // Started mid-period (a restart): plans at once, then on the period's multiples.
        let first = n.on_estimate(&estimate(p + 2)).unwrap();
        assert_eq!(first.header.next_tick, 2 * p);
        assert!(n.on_estimate(&estimate(p + 3)).is_none());
        assert!(n.on_estimate(&estimate(2 * p)).is_some());
    }
}
