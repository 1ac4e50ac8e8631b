//! Which plan serves a tick: the newest plan of the planner instance the supervisor made active
//! (two planners publish during a hot swap), held while it is stale, replaced by a stop-and-stand
//! once it is older than its validity plus the hold.

use shm_types::{Control, Gait, Header, PlanSample, WireEnum};

/// Planner instances remembered at once (the active one, a swap candidate, and one spare).
const MAX_INSTANCES: usize = 3;

/// The newest plan of each planner instance seen, and (lockstep) each instance's frontier: the
/// tick of its next output, as its newest plan or withheld marker said ([`Header::next`]).
#[derive(Clone, Debug, Default)]
pub struct PlanLatch {
    latest: Vec<PlanSample>,
    frontier: Vec<(u32, u64)>,
}

impl PlanLatch {
    /// Lockstep: planner `header.producer.instance` has done `header.tick` (a plan, a withheld
    /// marker, or a plan the VMC refused) and publishes nothing more before `header.next()`.
    pub fn offer_done(&mut self, header: &Header) {
        let (instance, next) = (header.producer.instance, header.next());
        match self.frontier.iter_mut().find(|(i, _)| *i == instance) {
            Some((_, f)) => *f = (*f).max(next),
            None => {
                if self.frontier.len() == MAX_INSTANCES {
                    self.frontier.remove(0);
                }
                self.frontier.push((instance, next));
            }
        }
    }

    /// Lockstep: whether an output of the instance `control` names for `tick` is still to come
    /// at or before `tick`: its frontier is not past `tick` (or it has published nothing yet).
    /// A withheld plan moves the frontier on like a plan: the last plan is held. No wait for a
    /// planner that is down.
    pub fn awaits_plan(&self, control: &Control, tick: u64) -> bool {
        if control.is_down(shm_types::ProducerKind::Planner) {
            return false;
        }
        let instance = control.planner_for(tick);
        !self
            .frontier
            .iter()
            .any(|&(i, f)| i == instance && f > tick)
    }

    /// Takes in a received plan (a newer one of the same instance replaces it).
    pub fn offer(&mut self, plan: PlanSample) {
        let instance = plan.header.producer.instance;
        self.offer_done(&plan.header);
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
        p.header.next_tick = tick + 5;
        p
    }

    fn withheld(instance: u32, tick: u64, next_tick: u64) -> Header {
        Header {
            tick,
            next_tick,
            producer: ProducerId::new(ProducerKind::Planner, instance),
            ..Default::default()
        }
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
    fn lockstep_waits_for_the_due_plan_until_the_planner_has_done_the_tick() {
        let mut latch = PlanLatch::default();
        let mut control = Control::default();
        assert!(latch.awaits_plan(&control, 0), "no plan yet");
        latch.offer(plan(0, 0, 0.1));
        assert!(!latch.awaits_plan(&control, 4));
        assert!(latch.awaits_plan(&control, 5), "due for renewal at 5");
        // The planner withheld its plan of tick 5 (its next is due at 10): the old one is held
        // until then.
        latch.offer_done(&withheld(0, 5, 10));
        for tick in 5..10 {
            assert!(!latch.awaits_plan(&control, tick), "tick {tick}");
        }
        assert!(latch.awaits_plan(&control, 10));
        // A planner that is down is not waited for.
        control.set_down(shm_types::ProducerKind::Planner, true);
        assert!(!latch.awaits_plan(&control, 10));
    }

    #[test]
    fn a_withheld_input_makes_the_next_input_due() {
        // The estimate of tick 5 was withheld: the planner's marker says its next output comes
        // with the next estimate (tick 6), where the VMC waits again.
        let mut latch = PlanLatch::default();
        let control = Control::default();
        latch.offer(plan(0, 0, 0.1));
        latch.offer_done(&withheld(0, 5, 6));
        assert!(!latch.awaits_plan(&control, 5));
        assert!(latch.awaits_plan(&control, 6));
        // A marker without a next tick (0) reads as the next tick.
        latch.offer_done(&withheld(0, 6, 0));
        assert!(latch.awaits_plan(&control, 7));
    }

    #[test]
    fn a_dropped_window_of_plans_never_leaves_the_vmc_waiting_between_due_ticks() {
        // Drop(ticks: 10) from tick 25 660 at a period of 5: the plans of 25 660 and 25 665 are
        // withheld markers, each naming the next due tick; the plan of 25 670 comes.
        let mut latch = PlanLatch::default();
        let control = Control::default();
        latch.offer(plan(0, 25_655, 0.3));
        for marker in [25_660, 25_665] {
            assert!(latch.awaits_plan(&control, marker));
            latch.offer_done(&withheld(0, marker, marker + 5));
            for tick in marker..marker + 5 {
                assert!(!latch.awaits_plan(&control, tick), "tick {tick}");
            }
        }
        assert!(latch.awaits_plan(&control, 25_670));
        latch.offer(plan(0, 25_670, 0.3));
        assert!(!latch.awaits_plan(&control, 25_674));
        assert_eq!(
            latch.for_tick(&control, 25_672).unwrap().header.tick,
            25_670
        );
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
