//! Lockstep's deadlock detector. No wait of a lockstep run has a timeout, so a stack whose
//! processes all wait on one another would wait forever. Each process's heartbeat says what it
//! is blocked on (a stream and the tick of the sample it needs, `ProcessStatus::awaits`); the
//! supervisor knows how far each stream has come (the samples it has taken in, the clock gate it
//! published). A deadlock is when nothing has moved for [`CONFIRM`], every live process has
//! said since then that it waits, and none of the samples awaited is on its way. A run that
//! moves, however slowly, is never one; nor is a stall (a stopped process says nothing, so the
//! detector cannot conclude) or the supervisor's own work at a hold (the caller does not look
//! then). A state machine without IPC: reports and instants in, the chain out.

use std::time::Duration;

use shm_types::Awaits;

/// How long nothing may move, with every live process waiting, before it is a deadlock. Five
/// heartbeats (every 100 ms) of each process within it; with the supervisor's poll and the run's
/// teardown, the run ends failed within 1 s of the stack's last move.
pub const CONFIRM: Duration = Duration::from_millis(500);

/// What a live process's newest heartbeat said it waits for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Waiter {
    /// The process (the supervisor's name, e.g. `planner`, `vmc1`).
    pub process: String,
    pub awaits: Awaits,
    /// The tick of the sample awaited.
    pub tick: u64,
    /// CLOCK_MONOTONIC of that heartbeat, ns.
    pub reported_ns: u64,
}

pub use results::DeadlockLink as Link;

/// The detector of one lockstep run.
#[derive(Debug, Default)]
pub struct Detector {
    /// The progress marks of the last look, and since when (ns) they have not moved.
    still: Option<(Vec<u64>, u64)>,
    /// The deadlock found, once, and how long nothing had moved then, ns.
    found: Option<(Vec<Link>, u64)>,
}

impl Detector {
    /// The stack moved, or the supervisor is busy (acting at a hold, a child starting): no
    /// deadlock can be concluded from before `now_ns`.
    pub fn moved(&mut self) {
        self.still = None;
    }

    /// One look at `now_ns`. `progress`: marks that change whenever anything moves (each
    /// stream's newest tick, the clock gate's release); `waiters`: every live process's newest
    /// report; `frontier(a, k)`: the first tick of stream `a` not yet published by the producer
    /// a wait for its tick `k` waits on (satisfied once it is past k); `producer_name(a, k)`
    /// that producer. The chain, once, when it is a deadlock.
    pub fn look(
        &mut self,
        now_ns: u64,
        progress: &[u64],
        waiters: &[Waiter],
        frontier: impl Fn(Awaits, u64) -> Option<u64>,
        producer_name: impl Fn(Awaits, u64) -> String,
    ) -> Option<Vec<Link>> {
        let since = match &self.still {
            Some((marks, since)) if marks.as_slice() == progress => *since,
            _ => {
                self.still = Some((progress.to_vec(), now_ns));
                return None;
            }
        };
        if self.found.is_some() || waiters.is_empty() {
            return None;
        }
        if now_ns.saturating_sub(since) < CONFIRM.as_nanos() as u64 {
            return None;
        }
        let mut chain = Vec::with_capacity(waiters.len());
        for w in waiters {
            // A report from before the stack stopped may be out of date; a process that has not
            // reported since (stopped, busy) may yet move.
            if w.awaits == Awaits::Nothing || w.reported_ns < since {
                return None;
            }
            let at = frontier(w.awaits, w.tick);
            if at.is_some_and(|f| f > w.tick) {
                // What it waits for is on its way.
                return None;
            }
            chain.push(Link {
                process: w.process.clone(),
                service: w.awaits.service().to_owned(),
                tick: w.tick,
                from: producer_name(w.awaits, w.tick),
                stream_at: at,
            });
        }
        self.found = Some((chain.clone(), now_ns - since));
        Some(chain)
    }

    /// The deadlock found, if any.
    pub fn found(&self) -> Option<&[Link]> {
        self.found.as_ref().map(|(chain, _)| chain.as_slice())
    }

    /// How long nothing had moved when the deadlock was found, ms.
    pub fn still_ms(&self) -> Option<f64> {
        self.found.as_ref().map(|(_, ns)| *ns as f64 / 1e6)
    }
}

/// The chain in one line: `vmc waits for planner/plan tick 25 661 (from planner, at 25 660) ← …`.
pub fn describe(chain: &[Link]) -> String {
    chain
        .iter()
        .map(|l| {
            let at = l
                .stream_at
                .map_or("nothing yet".to_owned(), |t| format!("at {t}"));
            format!(
                "{} waits for {} tick {} (from {}, {at})",
                l.process, l.service, l.tick, l.from
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn waiter(process: &str, awaits: Awaits, tick: u64, reported_ms: u64) -> Waiter {
        Waiter {
            process: process.into(),
            awaits,
            tick,
            reported_ns: reported_ms * MS,
        }
    }

    /// The chain of the dropped-plan hang: the VMC waits for a plan of 25 661 that the planner
    /// (next due at 25 665) will never publish, everyone else waits behind it.
    fn hung(reported_ms: u64) -> Vec<Waiter> {
        vec![
            waiter("sim", Awaits::Command, 25_661, reported_ms),
            waiter("estimator", Awaits::Sensors, 25_662, reported_ms),
            waiter("planner", Awaits::Estimate, 25_662, reported_ms),
            waiter("vmc", Awaits::Plan, 25_661, reported_ms),
        ]
    }

    fn frontier(a: Awaits, _: u64) -> Option<u64> {
        match a {
            Awaits::Command => Some(25_661),
            Awaits::Sensors | Awaits::Estimate => Some(25_662),
            Awaits::Plan => Some(25_661),
            _ => None,
        }
    }

    fn name(a: Awaits, _: u64) -> String {
        a.producer().map_or("?", |k| k.process_name()).to_owned()
    }

    #[test]
    fn a_chain_that_waits_on_itself_with_nothing_in_flight_is_a_deadlock_after_the_confirm_time() {
        let mut d = Detector::default();
        let marks = [25_661, 25_660];
        assert!(d.look(0, &marks, &hung(0), frontier, name).is_none());
        assert!(
            d.look(400 * MS, &marks, &hung(350), frontier, name)
                .is_none()
        );
        let chain = d
            .look(600 * MS, &marks, &hung(550), frontier, name)
            .expect("a deadlock");
        assert_eq!(chain.len(), 4);
        assert_eq!(chain[3].process, "vmc");
        assert_eq!(chain[3].service, "planner/plan");
        assert_eq!(chain[3].from, "planner");
        let text = describe(&chain);
        assert!(
            text.contains("vmc waits for planner/plan tick 25661"),
            "{text}"
        );
        // Said once.
        assert!(
            d.look(700 * MS, &marks, &hung(650), frontier, name)
                .is_none()
        );
    }

    #[test]
    fn a_stack_that_moves_however_slowly_is_no_deadlock() {
        let mut d = Detector::default();
        for step in 0..20u64 {
            // One tick every 300 ms.
            let marks = [step];
            assert!(
                d.look(step * 300 * MS, &marks, &hung(step * 300), frontier, name)
                    .is_none()
            );
        }
    }

    #[test]
    fn a_stalled_process_that_says_nothing_is_no_deadlock() {
        let mut d = Detector::default();
        let marks = [1];
        // The planner was stopped before the stack stood still: its last word is older.
        let stalled = |t: u64| {
            let mut w = hung(t);
            w[2].reported_ns = 50 * MS;
            w
        };
        assert!(
            d.look(100 * MS, &marks, &stalled(100), frontier, name)
                .is_none()
        );
        for t in [300, 600, 900, 1500] {
            assert!(
                d.look(t * MS, &marks, &stalled(t), frontier, name)
                    .is_none()
            );
        }
    }

    #[test]
    fn a_wait_whose_sample_is_on_its_way_is_no_deadlock() {
        let mut d = Detector::default();
        let marks = [1];
        // The planner (stopped, say) has the estimate of 25 662 pending: the stream is past it.
        let mut waiters = hung(0);
        waiters[2].tick = 25_661;
        assert!(d.look(0, &marks, &waiters, frontier, name).is_none());
        let later: Vec<_> = waiters
            .iter()
            .map(|w| Waiter {
                reported_ns: 900 * MS,
                ..w.clone()
            })
            .collect();
        assert!(d.look(1000 * MS, &marks, &later, frontier, name).is_none());
    }

    #[test]
    fn a_process_that_is_not_waiting_is_no_deadlock() {
        let mut d = Detector::default();
        let marks = [1];
        let mut waiters = hung(0);
        waiters[0].awaits = Awaits::Nothing;
        assert!(d.look(0, &marks, &waiters, frontier, name).is_none());
        let mut later = hung(900);
        later[0].awaits = Awaits::Nothing;
        assert!(d.look(1000 * MS, &marks, &later, frontier, name).is_none());
    }

    #[test]
    fn the_supervisor_busy_at_a_hold_starts_the_confirm_time_again() {
        let mut d = Detector::default();
        let marks = [1];
        assert!(d.look(0, &marks, &hung(0), frontier, name).is_none());
        d.moved();
        assert!(
            d.look(600 * MS, &marks, &hung(550), frontier, name)
                .is_none()
        );
        assert!(
            d.look(1200 * MS, &marks, &hung(1150), frontier, name)
                .is_some()
        );
    }
}
