//! Which plan serves a tick: the newest plan of the planner instance the supervisor made active
//! (two planners publish during a hot swap), held while it is stale, replaced by a stop-and-stand
//! once it is older than its validity plus the hold.

use shm_types::{Control, Gait, PlanSample, WireEnum};

/// Planner instances remembered at once (the active one, a swap candidate, and one spare).
const MAX_INSTANCES: usize = 3;

/// The newest plan of each planner instance seen.
#[derive(Clone, Debug, Default)]
pub struct PlanLatch {
    latest: Vec<PlanSample>,
}

impl PlanLatch {
    /// Takes in a received plan (a newer one of the same instance replaces it).
    pub fn offer(&mut self, plan: PlanSample) {
        let instance = plan.header.producer.instance;
        if let Some(p) = self
            .latest
            .iter_mut()
            .find(|p| p.header.producer.instance == instance)
        {
            if plan.header.tick >= p.header.tick {
                *p = plan;
            }
            return;
        }
        if self.latest.len() == MAX_INSTANCES {
            self.latest.remove(0);
        }
        self.latest.push(plan);
    }

    /// The newest plan of the instance `control` names for `tick`.
    pub fn for_tick(&self, control: &Control, tick: u64) -> Option<PlanSample> {
        let instance = control.planner_for(tick);
        self.latest
            .iter()
            .find(|p| p.header.producer.instance == instance)
            .copied()
    }
}

/// How a plan was used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanUse {
    Fresh,
    /// Older than its validity, still held.
    Held,
    /// Held too long: replaced by a stop-and-stand.
    Expired,
}

/// The plan to execute at sim time `t_s`: `plan` while valid, held `hold_s` beyond its validity,
/// then the same plan with the gait set to stand and every velocity zero.
pub fn usable(plan: &PlanSample, t_s: f64, hold_s: f64) -> (PlanSample, PlanUse) {
    let age = t_s - plan.header.sim_time_s;
    if age <= plan.valid_for_s {
        return (*plan, PlanUse::Fresh);
    }
    if age <= plan.valid_for_s + hold_s {
        return (*plan, PlanUse::Held);
    }
    let stop = PlanSample {
        gait: Gait::Stand.to_wire(),
        forward_mps: 0.0,
        lateral_mps: 0.0,
        yaw_rate_rad_s: 0.0,
        yaw_absolute: 0,
        ..*plan
    };
    (stop, PlanUse::Expired)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{ProducerId, ProducerKind};

    fn plan(instance: u32, tick: u64, forward: f64) -> PlanSample {
        let mut p = PlanSample {
            forward_mps: forward,
            valid_for_s: 0.05,
            ..Default::default()
        };
        p.header.tick = tick;
        p.header.sim_time_s = tick as f64 * 0.001;
        p.header.producer = ProducerId::new(ProducerKind::Planner, instance);
        p
    }

    #[test]
    fn the_active_instance_serves_each_side_of_the_switch() {
        let mut latch = PlanLatch::default();
        latch.offer(plan(0, 100, 0.1));
        latch.offer(plan(1, 100, 0.3));
        let control = Control {
            active_planner: 1,
            previous_planner: 0,
            active_from_tick: 105,
            ..Default::default()
        };
        assert_eq!(latch.for_tick(&control, 104).unwrap().forward_mps, 0.1);
        assert_eq!(latch.for_tick(&control, 105).unwrap().forward_mps, 0.3);
        // An older sample of the same instance never replaces a newer one.
        latch.offer(plan(1, 90, 9.0));
        assert_eq!(latch.for_tick(&control, 105).unwrap().forward_mps, 0.3);
    }

    #[test]
    fn a_stale_plan_is_held_then_becomes_a_stop() {
        let p = plan(0, 1000, 0.3);
        assert_eq!(usable(&p, 1.04, 0.2).1, PlanUse::Fresh);
        assert_eq!(usable(&p, 1.2, 0.2).1, PlanUse::Held);
        let (stop, used) = usable(&p, 1.3, 0.2);
        assert_eq!(used, PlanUse::Expired);
        assert_eq!(stop.forward_mps, 0.0);
        assert_eq!(stop.gait, Gait::Stand.to_wire());
    }
}
