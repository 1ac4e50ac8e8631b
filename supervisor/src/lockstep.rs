//! Lockstep's clock gate: how far the supervisor lets the sim run ahead of it, and where it
//! holds the stack between two ticks to act (a scheduled fault, a restart, a swap, a change of
//! mode). A state machine without IPC: the marks of what each drain of the supervisor's inboxes
//! had seen go in, the tick the sim may publish up to comes out.
//!
//! Two rules make a lockstep run a function of its inputs alone:
//! - **The record is complete.** The sim may run at most `window` ticks beyond the newest tick
//!   whose samples the supervisor has all taken in, so no subscriber buffer of the supervisor
//!   overflows however long the supervisor is stalled (the sim waits for it, as for any stage).
//!   While the sim waits for no command (the VMC or the estimator is down), nothing else paces
//!   it: then it may run only `unpaced_window` ticks beyond the slowest stage that is up, within
//!   the stages' own subscriber buffers (16), so that none of them misses a sample (seen: an
//!   estimator 128 ticks behind lost samples during a VMC's restart, and two runs of
//!   kill_and_restart.ron differed).
//! - **The supervisor acts between two ticks.** To act before tick `h` it holds the sim at
//!   `h - 1` until every stage has done that tick, acts, then releases it: what it did lands at
//!   `h` for every process, whatever the machine's speed. Its decisions from the samples of
//!   tick `j` (a deadline policy) land at `j + window`, a hold the sim cannot have passed when
//!   the sample is read.

use std::collections::BTreeSet;
use std::time::Instant;

/// The newest ticks one drain had seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Marks {
    /// The newest ground truth.
    pub truth: Option<u64>,
    /// The newest tick the active estimator has done (an estimate or a withheld marker).
    pub estimate: Option<u64>,
    /// The newest tick the active VMC has done (a command or a withheld marker).
    pub command: Option<u64>,
    /// The newest tick the active planner has planned (a plan or a withheld marker).
    pub plan: Option<u64>,
    /// The newest tick a swap's candidate has planned (none yet: the drain's last complete
    /// tick stays where it was).
    pub candidate_plan: Option<u64>,
    /// Each hot standby that is up: the newest tick it has done, as its heartbeat says (none
    /// yet: the tick before its start, if it started after tick 0).
    pub standbys: Standbys,
}

/// The hot standbys' progress: nobody waits for their outputs (they publish none until named),
/// so the gate does, as for a swap's candidate: the sim runs at most the unpaced window beyond
/// the slowest, which then misses none of the inputs it must take in order to be, at a
/// takeover, what the active instance was (its buffers hold 16).
pub type Standbys = [Option<Option<u64>>; 2];

/// Which stages the sim waits for (those that are up).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Expected {
    /// The sim waits for a command every tick (the VMC and the estimator are up).
    pub commands: bool,
    /// The estimator is up (it has an output for every tick).
    pub estimates: bool,
    /// The planner is up and has estimates: its plans fall every this many ticks.
    pub plan_period: Option<u64>,
    /// A swap's candidate is up and warming up, planning every this many ticks. Nobody waits
    /// for its plans, so the gate does: the sim runs at most the unpaced window beyond it, and
    /// the candidate, however slow, misses none of the estimates it is due to plan on (its
    /// buffer holds 16).
    pub candidate_period: Option<u64>,
}

/// Lockstep at most so many ticks per second of wall time (`--pace`): the clock is released
/// no faster than that, counted from the last release the pace did not limit (so a hold, or a
/// stack slower than the pace, is never caught up in a burst). The trace does not change:
/// only when ticks are released does.
#[derive(Clone, Copy, Debug)]
pub struct Pace {
    ticks_per_s: f64,
    /// When the pace was last re-based, and the tick released then.
    base: Option<(Instant, u64)>,
}

impl Pace {
    /// `times_real_time` × real time on a clock of `dt_s` per tick.
    pub fn new(times_real_time: f64, dt_s: f64) -> Self {
        Self {
            ticks_per_s: times_real_time / dt_s,
            base: None,
        }
    }

    /// The last tick the pace lets out at `now`.
    fn cap(&self, now: Instant) -> u64 {
        match self.base {
            None => 0,
            Some((t, k)) => {
                k + (now.saturating_duration_since(t).as_secs_f64() * self.ticks_per_s) as u64
            }
        }
    }
}

/// The gate of one lockstep run.
#[derive(Debug)]
pub struct Gate {
    window: u64,
    unpaced_window: u64,
    /// Whether the sim waited for commands at the last drain.
    paced: bool,
    /// Every per-tick sample of the ticks up to this one has been taken in.
    complete_through: Option<u64>,
    /// The marks at the end of the previous drain: everything published before them has been
    /// taken in by the end of the next one.
    previous: Option<(Marks, Expected)>,
    /// Ticks before which the sim is held.
    holds: BTreeSet<u64>,
    /// The last `through_tick` published.
    released: Option<u64>,
    /// The last drain's [`Marks::standbys`].
    standbys: Standbys,
    pace: Option<Pace>,
}

impl Gate {
    /// `window`: ticks ahead of what the supervisor has taken in; `unpaced_window`: ahead of
    /// the slowest stage while the sim waits for no command.
    pub fn new(window: u64, unpaced_window: u64) -> Self {
        Self {
            window: window.max(1),
            unpaced_window: unpaced_window.clamp(1, window.max(1)),
            paced: true,
            complete_through: None,
            previous: None,
            holds: BTreeSet::new(),
            released: None,
            standbys: [None; 2],
            pace: None,
        }
    }

    /// Released no faster than `pace`.
    pub fn paced(mut self, pace: Option<Pace>) -> Self {
        self.pace = pace;
        self
    }

    pub fn window(&self) -> u64 {
        self.window
    }

    /// One drain has ended with `marks`, while the sim waited for `expected`.
    pub fn on_drain(&mut self, marks: Marks, expected: Expected) {
        self.paced = expected.commands && expected.candidate_period.is_none();
        // A standby's heartbeat says what it has done: no sample of its is still on its way.
        self.standbys = marks.standbys;
        if let Some((m, e)) = self.previous.replace((marks, expected)) {
            let through = if e.commands {
                // A command comes after every sample of its tick (the sim's, the estimate, the
                // plan it waited for).
                m.command
            } else {
                // Without commands the sim waits for nothing but the gate: once it has
                // published a tick's ground truth it has done the tick (its step reads
                // nothing more). The estimator and the planner go at their own pace; a planner
                // has done the ticks up to its next plan.
                let estimator = e.estimates.then_some(m.estimate);
                let planner = e
                    .plan_period
                    .map(|p| m.plan.map(|t| t + p.saturating_sub(1)));
                [Some(m.truth), estimator, planner]
                    .into_iter()
                    .flatten()
                    .try_fold(u64::MAX, |acc, t| t.map(|t| acc.min(t)))
            };
            let through = match e.candidate_period {
                None => through,
                Some(p) => m
                    .candidate_plan
                    .map(|c| c + p.saturating_sub(1))
                    .zip(through)
                    .map(|(c, t)| c.min(t)),
            };
            if let Some(t) = through {
                self.complete_through = Some(self.complete_through.map_or(t, |c| c.max(t)));
            }
        }
    }

    /// Every per-tick sample up to this tick has been taken in.
    pub fn complete_through(&self) -> Option<u64> {
        self.complete_through
    }

    /// Holds the sim before `tick` (it may publish up to `tick - 1`) until [`Gate::lift`].
    pub fn hold_before(&mut self, tick: u64) {
        self.holds.insert(tick);
    }

    pub fn lift(&mut self, tick: u64) {
        self.holds.remove(&tick);
    }

    /// The earliest hold.
    pub fn next_hold(&self) -> Option<u64> {
        self.holds.first().copied()
    }

    /// The hold the stack has reached, if any: the sim is held before it and every stage has
    /// done the tick before it (a hold before tick 0 is reached at once).
    pub fn reached(&self) -> Option<u64> {
        let h = self.next_hold()?;
        let done = match h.checked_sub(1) {
            None => true,
            Some(last) => self.complete_through.is_some_and(|c| c >= last),
        };
        done.then_some(h)
    }

    /// The first tick not yet released: the earliest the supervisor can still act at.
    pub fn first_unreleased(&self) -> u64 {
        self.released.map_or(0, |r| r + 1)
    }

    /// The last tick released so far (the sim may publish up to it).
    pub fn released(&self) -> Option<u64> {
        self.released
    }

    /// The last tick the sim may publish at `now`; `Some` when it differs from the last one
    /// given.
    pub fn release(&mut self, now: Instant) -> Option<u64> {
        let window = if self.paced {
            self.window
        } else {
            self.unpaced_window
        };
        let ahead = self.complete_through.map_or(window - 1, |c| c + window);
        let standby_cap = self
            .standbys
            .iter()
            .flatten()
            .map(|done| done.map_or(self.unpaced_window - 1, |d| d + self.unpaced_window))
            .min();
        let ahead = standby_cap.map_or(ahead, |cap| ahead.min(cap));
        let through = match self.next_hold() {
            Some(h) => ahead.min(h.saturating_sub(1)),
            None => ahead,
        };
        // Never taken back: what was released may already be published. A hold before tick 0
        // keeps the clock shut.
        if self.next_hold() == Some(0) && self.released.is_none() {
            return None;
        }
        // The pace: no further than the wall clock lets; where something else limits the
        // release, the pace starts again from it.
        let (through, rebase) = match &self.pace {
            Some(p) => {
                let cap = p.cap(now);
                (through.min(cap), through < cap || p.base.is_none())
            }
            None => (through, false),
        };
        let through = self.released.map_or(through, |r| r.max(through));
        if rebase && let Some(p) = &mut self.pace {
            p.base = Some((now, through));
        }
        (self.released != Some(through)).then(|| {
            self.released = Some(through);
            through
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: Expected = Expected {
        commands: true,
        estimates: true,
        plan_period: Some(5),
        candidate_period: None,
    };

    fn marks(truth: u64, estimate: u64, command: u64) -> Marks {
        Marks {
            truth: Some(truth),
            estimate: Some(estimate),
            command: Some(command),
            plan: Some(estimate / 5 * 5),
            candidate_plan: None,
            standbys: [None; 2],
        }
    }

    #[test]
    fn a_paced_gate_releases_no_faster_than_the_wall_clock() {
        use std::time::Duration;
        // 1 × real time at 1 kHz: a tick a millisecond.
        let mut g = Gate::new(128, 8).paced(Some(Pace::new(1.0, 0.001)));
        let t0 = Instant::now();
        g.on_drain(marks(0, 0, 0), ALL);
        assert_eq!(g.release(t0), Some(0), "the clock starts at tick 0");
        assert_eq!(g.release(t0 + Duration::from_micros(500)), None);
        assert_eq!(g.release(t0 + Duration::from_millis(10)), Some(10));
        // The stack keeps up: the wall clock is the limit.
        g.on_drain(marks(100, 100, 100), ALL);
        g.on_drain(marks(100, 100, 100), ALL);
        assert_eq!(g.release(t0 + Duration::from_millis(50)), Some(50));
    }

    #[test]
    fn a_paced_gate_held_for_a_while_does_not_catch_up_in_a_burst() {
        use std::time::Duration;
        let mut g = Gate::new(128, 8).paced(Some(Pace::new(1.0, 0.001)));
        let t0 = Instant::now();
        g.on_drain(marks(0, 0, 0), ALL);
        assert_eq!(g.release(t0), Some(0));
        // A hold before tick 5 (a swap waiting for its candidate) for a second.
        g.hold_before(5);
        assert_eq!(g.release(t0 + Duration::from_millis(5)), Some(4));
        assert_eq!(g.release(t0 + Duration::from_millis(1000)), None);
        g.lift(5);
        g.on_drain(marks(4, 4, 4), ALL);
        g.on_drain(marks(4, 4, 4), ALL);
        // Lifted at 1 s: 2 ms later, 2 ticks more, not the 1 000 the hold lasted.
        assert_eq!(g.release(t0 + Duration::from_millis(1002)), Some(6));
    }

    #[test]
    fn a_standby_that_lags_holds_the_sim_within_its_buffer() {
        let mut g = Gate::new(128, 8);
        // A standby that has done nothing yet (started with the stack): the first ticks only.
        let fresh = Marks {
            standbys: [Some(None), None],
            ..marks(0, 0, 0)
        };
        g.on_drain(fresh, ALL);
        assert_eq!(g.release(Instant::now()), Some(7));
        // The active chain is at 60, the standby VMC at 40, the standby estimator at 55.
        let lagging = Marks {
            standbys: [Some(Some(55)), Some(Some(40))],
            ..marks(60, 60, 60)
        };
        g.on_drain(lagging, ALL);
        g.on_drain(lagging, ALL);
        assert_eq!(g.release(Instant::now()), Some(48));
        // Without standbys up, the window of what the supervisor has taken in.
        g.on_drain(marks(60, 60, 60), ALL);
        assert_eq!(g.release(Instant::now()), Some(188));
    }

    #[test]
    fn a_swap_candidate_that_lags_holds_the_sim_within_its_buffer() {
        let mut g = Gate::new(128, 8);
        g.on_drain(marks(50, 50, 50), ALL);
        g.on_drain(marks(60, 60, 60), ALL);
        assert_eq!(g.complete_through(), Some(50));
        let warming = Expected {
            candidate_period: Some(10),
            ..ALL
        };
        // Its first plan not yet seen: nothing more is complete, the sim may go the unpaced
        // window beyond what is (enough for the candidate's first input).
        g.on_drain(marks(70, 70, 70), warming);
        g.on_drain(marks(75, 75, 75), warming);
        assert_eq!(g.complete_through(), Some(60));
        assert_eq!(g.release(Instant::now()), Some(68));
        // It planned at 60: it has done the ticks up to 69, however far the others are.
        let planned = Marks {
            candidate_plan: Some(60),
            ..marks(78, 78, 78)
        };
        g.on_drain(planned, warming);
        g.on_drain(marks(78, 78, 78), warming);
        assert_eq!(g.complete_through(), Some(69));
        assert_eq!(g.release(Instant::now()), Some(77));
    }

    #[test]
    fn the_sim_runs_at_most_a_window_ahead_of_what_was_taken_in() {
        let mut g = Gate::new(100, 8);
        assert_eq!(g.release(Instant::now()), Some(99));
        // A drain saw commands up to 40: not yet complete (its samples may still be pending).
        g.on_drain(marks(41, 40, 40), ALL);
        assert_eq!(g.release(Instant::now()), None);
        // The next drain has taken in everything published before command 40.
        g.on_drain(marks(80, 80, 79), ALL);
        assert_eq!(g.complete_through(), Some(40));
        assert_eq!(g.release(Instant::now()), Some(140));
        // A stalled supervisor (no drains) releases nothing more: the sim waits.
        assert_eq!(g.release(Instant::now()), None);
    }

    #[test]
    fn a_hold_stops_the_sim_before_its_tick_until_every_stage_has_done_the_tick_before() {
        let mut g = Gate::new(100, 8);
        g.hold_before(50);
        assert_eq!(g.release(Instant::now()), Some(49));
        assert_eq!(g.reached(), None);
        g.on_drain(marks(49, 49, 48), ALL);
        g.on_drain(marks(49, 49, 49), ALL);
        assert_eq!(
            g.reached(),
            None,
            "tick 49's command seen, not yet everything before it"
        );
        g.on_drain(marks(49, 49, 49), ALL);
        assert_eq!(g.reached(), Some(50));
        g.lift(50);
        assert_eq!(g.release(Instant::now()), Some(149));
    }

    #[test]
    fn what_was_released_is_never_taken_back() {
        let mut g = Gate::new(100, 8);
        assert_eq!(g.release(Instant::now()), Some(99));
        // A hold asked for inside the released window (a ctl request) lands after it.
        g.hold_before(g.first_unreleased());
        assert_eq!(g.next_hold(), Some(100));
        assert_eq!(g.release(Instant::now()), None);
    }

    #[test]
    fn a_hold_before_the_first_tick_keeps_the_clock_shut() {
        let mut g = Gate::new(10, 8);
        g.hold_before(0);
        assert_eq!(g.reached(), Some(0));
        assert_eq!(g.release(Instant::now()), None);
        g.lift(0);
        assert_eq!(g.release(Instant::now()), Some(9));
    }

    #[test]
    fn without_commands_the_slowest_stage_up_marks_what_is_complete() {
        let mut g = Gate::new(100, 8);
        let no_vmc = Expected {
            commands: false,
            estimates: true,
            plan_period: Some(5),
            candidate_period: None,
        };
        g.on_drain(marks(30, 25, 12), no_vmc);
        g.on_drain(marks(30, 30, 12), no_vmc);
        assert_eq!(
            g.complete_through(),
            Some(25),
            "the estimator is behind the sim"
        );
        // Unpaced, the sim runs only a few ticks beyond it (its buffer holds 16).
        assert_eq!(g.release(Instant::now()), Some(33));
        let mut m = marks(40, 40, 12);
        m.plan = Some(30);
        g.on_drain(m, no_vmc);
        g.on_drain(m, no_vmc);
        assert_eq!(
            g.complete_through(),
            Some(34),
            "the planner has done up to its next plan"
        );
        let nothing = Expected {
            commands: false,
            estimates: false,
            plan_period: None,
            candidate_period: None,
        };
        g.on_drain(marks(60, 30, 12), nothing);
        g.on_drain(marks(60, 30, 12), nothing);
        assert_eq!(g.complete_through(), Some(60));
    }
}
