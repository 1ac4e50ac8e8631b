//! The swap coordinator's decisions, without processes: a candidate planner warms up (a number
//! of valid plans), the VMC switches at a plan boundary, the swap commits when the VMC has used
//! the candidate's plan, and rolls back when the candidate is not ready or not warm in time (or
//! dies: the fleet's part). In lockstep the switch is a hold's ([`switch_tick_at_hold`]).

use std::time::Duration;

/// What the coordinator knows of a swap in progress.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Valid plans the candidate has published.
    pub valid_plans: u64,
    /// The tick the switch was announced for.
    pub switch_tick: Option<u64>,
    /// The candidate's instance.
    pub to_instance: u32,
}

/// A swap's rules, from the launch file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rules {
    /// Valid plans before the switch.
    pub warmup_plans: u64,
    /// How long the candidate has to be ready and warm.
    pub timeout: Duration,
    pub period_ticks: u64,
}

impl Rules {
    /// `warmup_s` of plans at the planner's period.
    pub fn new(warmup_s: f64, timeout: Duration, period_ticks: u64, tick_s: f64) -> Self {
        let period_ticks = period_ticks.max(1);
        Self {
            warmup_plans: ((warmup_s / (period_ticks as f64 * tick_s)).ceil() as u64).max(1),
            timeout,
            period_ticks,
        }
    }
}

/// The next step of a swap that has not switched yet.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    Wait,
    /// Announce the switch: the candidate's plans serve from this tick.
    Switch {
        at_tick: u64,
    },
    RollBack {
        reason: String,
    },
}

/// In real time: switch once the candidate is up and warm, on a plan boundary a period ahead of
/// the newest tick (`sim_tick`); roll back after the timeout. In lockstep the switch is a hold's,
/// and only a candidate that never came up is rolled back here.
pub fn step(
    p: &Progress,
    rules: &Rules,
    realtime: bool,
    candidate_up: bool,
    waited: Duration,
    sim_tick: u64,
) -> Next {
    if p.switch_tick.is_some() {
        return Next::Wait;
    }
    if realtime && candidate_up && p.valid_plans >= rules.warmup_plans {
        let period = rules.period_ticks;
        return Next::Switch {
            at_tick: (sim_tick / period + 2) * period,
        };
    }
    if waited > rules.timeout && (realtime || !candidate_up) {
        let s = rules.timeout.as_secs_f64();
        let reason = if candidate_up {
            format!(
                "the new planner published {} valid plans of the {} of its warm-up within {s} s",
                p.valid_plans, rules.warmup_plans
            )
        } else {
            format!("the new planner did not become ready within {s} s")
        };
        return Next::RollBack { reason };
    }
    Next::Wait
}

/// Lockstep: the switch's tick for a swap started at the hold at `hold`: the first plan
/// boundary after the warm-up (every valid plan counted by then).
pub fn switch_tick_at_hold(hold: u64, rules: &Rules) -> u64 {
    let period = rules.period_ticks;
    (hold + rules.warmup_plans * period).div_ceil(period) * period
}

/// A command the VMC computed at `tick` from the plan of `plan_instance`: the swap commits, with
/// `tick` the first the candidate served, once the switch was announced and the plan is the
/// candidate's.
pub fn commits(p: &Progress, tick: u64, plan_instance: u32, has_plan: bool) -> Option<u64> {
    p.switch_tick?;
    (has_plan && plan_instance == p.to_instance).then_some(tick)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules() -> Rules {
        // 0.2 s of warm-up at 5 ticks of 1 ms: 40 plans; 10 s to get there.
        Rules::new(0.2, Duration::from_secs(10), 5, 0.001)
    }

    fn warming(valid_plans: u64) -> Progress {
        Progress {
            valid_plans,
            switch_tick: None,
            to_instance: 1,
        }
    }

    #[test]
    fn the_switch_waits_for_the_warm_up_and_falls_on_a_plan_boundary() {
        let r = rules();
        assert_eq!(r.warmup_plans, 40);
        let s = Duration::from_secs(1);
        assert_eq!(step(&warming(39), &r, true, true, s, 10_002), Next::Wait);
        assert_eq!(
            step(&warming(40), &r, true, true, s, 10_002),
            Next::Switch { at_tick: 10_010 }
        );
        assert_eq!(
            step(&warming(40), &r, true, false, s, 10_002),
            Next::Wait,
            "not before it is up"
        );
    }

    #[test]
    fn a_candidate_not_warm_in_time_is_rolled_back() {
        let r = rules();
        let late = Duration::from_secs(11);
        match step(&warming(12), &r, true, true, late, 20_000) {
            Next::RollBack { reason } => assert!(reason.contains("12 valid plans of the 40")),
            other => panic!("{other:?}"),
        }
        match step(&warming(0), &r, false, false, late, 20_000) {
            Next::RollBack { reason } => assert!(reason.contains("did not become ready")),
            other => panic!("{other:?}"),
        }
        // Lockstep waits for a live candidate (the switch is a hold's): no wall-clock timeout.
        assert_eq!(
            step(&warming(12), &r, false, true, late, 20_000),
            Next::Wait
        );
    }

    #[test]
    fn the_swap_commits_on_the_first_command_from_the_candidates_plan() {
        let mut p = warming(40);
        assert_eq!(commits(&p, 10_010, 1, true), None, "not announced yet");
        p.switch_tick = Some(10_010);
        assert_eq!(commits(&p, 10_009, 0, true), None, "the old planner's plan");
        assert_eq!(commits(&p, 10_011, 1, false), None, "no plan");
        assert_eq!(commits(&p, 10_011, 1, true), Some(10_011));
    }

    #[test]
    fn lockstep_switches_at_the_first_boundary_after_the_warm_up() {
        assert_eq!(switch_tick_at_hold(10_000, &rules()), 10_200);
        assert_eq!(switch_tick_at_hold(10_003, &rules()), 10_205);
    }
}
