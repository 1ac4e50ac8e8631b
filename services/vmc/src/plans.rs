//! Which plan serves a tick: the newest plan of the planner instance the supervisor made active
//! (two planners publish during a hot swap), held while it is stale, replaced by a stop-and-stand
//! once it is older than its validity plus the hold.

use shm_types::{Control, Gait, PlanSample, WireEnum};

/// Planner instances remembered at once (the active one, a swap candidate, and one spare).
const MAX_INSTANCES: usize = 3;

/// The newest plan of each planner instance seen, and (lockstep) the newest tick each instance
/// has done, with a plan or a withheld marker.
#[derive(Clone, Debug, Default)]
pub struct PlanLatch {
    latest: Vec<PlanSample>,
    done: Vec<(u32, u64)>,
}

impl PlanLatch {
    /// Lockstep: planner `instance` has done `tick` (a plan, a withheld marker, or a plan the
    /// VMC refused).
    pub fn offer_done(&mut self, instance: u32, tick: u64) {
        match self.done.iter_mut().find(|(i, _)| *i == instance) {
            Some((_, t)) => *t = (*t).max(tick),
            None => {
                if self.done.len() == MAX_INSTANCES {
                    self.done.remove(0);
                }
                self.done.push((instance, tick));
            }
        }
    }

    /// Lockstep: whether the plan that serves `tick` is still to come from the instance
    /// `control` names: the newest plan of that instance is due for renewal by `tick`, and the
    /// instance has not yet done `tick`. No wait for a planner that is down.
    pub fn awaits_plan(&self, control: &Control, tick: u64) -> bool {
        if control.is_down(shm_types::ProducerKind::Planner) {
            return false;
        }
        let instance = control.planner_for(tick);
        let renewed = self
            .for_tick(control, tick)
            .is_some_and(|p| p.next_tick > tick);
        let done = self.done.iter().any(|&(i, t)| i == instance && t >= tick);
        !renewed && !done
    }

    /// Takes in a received plan (a newer one of the same instance replaces it).
    pub fn offer(&mut self, plan: PlanSample) {
        let instance = plan.header.producer.instance;
        self.offer_done(instance, plan.header.tick);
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
    fn lockstep_waits_for_the_due_plan_until_the_planner_has_done_the_tick() {
        let mut latch = PlanLatch::default();
        let mut control = Control::default();
        assert!(latch.awaits_plan(&control, 0), "no plan yet");
        let mut p = plan(0, 0, 0.1);
        p.next_tick = 5;
        latch.offer(p);
        assert!(!latch.awaits_plan(&control, 4));
        assert!(latch.awaits_plan(&control, 5), "due for renewal at 5");
        // The planner withheld its plan of tick 5: the old one is held.
        latch.offer_done(0, 5);
        assert!(!latch.awaits_plan(&control, 5));
        assert!(latch.awaits_plan(&control, 6));
        // A planner that is down is not waited for.
        control.set_down(shm_types::ProducerKind::Planner, true);
        assert!(!latch.awaits_plan(&control, 6));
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
