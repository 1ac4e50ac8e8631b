//! Health as state machines without processes: a process's heartbeat (a live process that falls
//! silent is unresponsive, which is not dead: its death is its pidfd's), and the system mode
//! from the deadline policies and what is down, most severe first.

use std::time::{Duration, Instant};

use shm_types::SystemMode;

use crate::role::Role;

/// A running process whose heartbeat (every 100 ms) has not come for this long is unresponsive.
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(500);

/// One process's heartbeat.
#[derive(Clone, Copy, Debug)]
pub struct Heartbeat {
    last_heard: Instant,
    unresponsive: bool,
    /// What its newest status said it waits for: the stream, the tick, the status's stamp
    /// (CLOCK_MONOTONIC, ns). Lockstep's deadlock detector reads it.
    pub awaits: Option<(shm_types::Awaits, u64, u64)>,
    /// The newest tick its status says it has done (a cycle), if any.
    pub done_tick: Option<u64>,
}

impl Heartbeat {
    /// Heard at `now` (a start counts as heard).
    pub fn new(now: Instant) -> Self {
        Self {
            last_heard: now,
            unresponsive: false,
            awaits: None,
            done_tick: None,
        }
    }

    /// A status arrived at `now`; `true` when the process was unresponsive until then.
    pub fn heard(&mut self, now: Instant) -> bool {
        self.last_heard = now;
        std::mem::replace(&mut self.unresponsive, false)
    }

    /// At `now`: `Some(silence)` once, when it has become unresponsive.
    pub fn check(&mut self, now: Instant) -> Option<Duration> {
        let silent = now.saturating_duration_since(self.last_heard);
        if self.unresponsive || silent <= HEARTBEAT_TIMEOUT {
            return None;
        }
        self.unresponsive = true;
        Some(silent)
    }

    pub fn unresponsive(&self) -> bool {
        self.unresponsive
    }
}

/// What the deadline policies and the sim's watchdog say, as the system mode sees them. In
/// real time: as they are; in lockstep: as they were a window before the last hold (every
/// sample up to then has been judged, whatever the machine's speed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PolicyView {
    pub estimator: bool,
    pub planner: bool,
    pub vmc: bool,
    pub watchdog: bool,
}

impl PolicyView {
    /// The view of the stages whose policy `engaged` says is on, and of the watchdog.
    pub fn of(engaged: impl Fn(Role) -> bool, watchdog: bool) -> Self {
        Self {
            estimator: engaged(Role::Estimator),
            planner: engaged(Role::Planner),
            vmc: engaged(Role::Vmc),
            watchdog,
        }
    }
}

/// Which stages are up (a launch without a planner counts its planner as up).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Up {
    pub estimator: bool,
    pub planner: bool,
    pub vmc: bool,
}

/// The system mode, the most severe that applies: no estimate (its policy, or the estimator
/// down) → the safe stand; no command (the VMC's policy or down, or the sim's watchdog) →
/// the watchdog; no plan → hold the plan; else nominal.
pub fn system_mode(policy: PolicyView, up: Up) -> SystemMode {
    if policy.estimator || !up.estimator {
        SystemMode::SafeStand
    } else if policy.vmc || !up.vmc || policy.watchdog {
        SystemMode::Watchdog
    } else if policy.planner || !up.planner {
        SystemMode::HoldPlan
    } else {
        SystemMode::Nominal
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL_UP: Up = Up {
        estimator: true,
        planner: true,
        vmc: true,
    };

    #[test]
    fn a_silent_process_is_unresponsive_once_and_responsive_when_heard_again() {
        let t0 = Instant::now();
        let mut h = Heartbeat::new(t0);
        assert_eq!(
            h.check(t0 + Duration::from_millis(400)),
            None,
            "within the timeout"
        );
        let silence = h.check(t0 + Duration::from_millis(600));
        assert_eq!(silence, Some(Duration::from_millis(600)));
        assert!(h.unresponsive());
        assert_eq!(
            h.check(t0 + Duration::from_millis(900)),
            None,
            "reported once"
        );
        assert!(h.heard(t0 + Duration::from_secs(1)), "back");
        assert!(!h.heard(t0 + Duration::from_millis(1100)));
        assert_eq!(h.check(t0 + Duration::from_millis(1500)), None);
    }

    #[test]
    fn the_most_severe_mode_wins() {
        let none = PolicyView::default();
        assert_eq!(system_mode(none, ALL_UP), SystemMode::Nominal);
        let planner_late = PolicyView {
            planner: true,
            ..none
        };
        assert_eq!(system_mode(planner_late, ALL_UP), SystemMode::HoldPlan);
        // A late planner and a dead VMC: the watchdog, not the held plan.
        let vmc_down = Up {
            vmc: false,
            ..ALL_UP
        };
        assert_eq!(system_mode(planner_late, vmc_down), SystemMode::Watchdog);
        let watchdog = PolicyView {
            watchdog: true,
            ..none
        };
        assert_eq!(system_mode(watchdog, ALL_UP), SystemMode::Watchdog);
        // No estimate outranks everything.
        let estimator_down = Up {
            estimator: false,
            ..vmc_down
        };
        assert_eq!(system_mode(watchdog, estimator_down), SystemMode::SafeStand);
        let estimator_late = PolicyView {
            estimator: true,
            ..none
        };
        assert_eq!(system_mode(estimator_late, ALL_UP), SystemMode::SafeStand);
    }

    #[test]
    fn a_stalled_process_is_not_a_dead_one() {
        // Silence makes a process unresponsive; only its exit (the pidfd) makes it down. The
        // mode follows what is down: an unresponsive VMC that still counts as up is nominal.
        let t0 = Instant::now();
        let mut vmc = Heartbeat::new(t0);
        assert!(vmc.check(t0 + Duration::from_secs(1)).is_some());
        assert_eq!(
            system_mode(PolicyView::default(), ALL_UP),
            SystemMode::Nominal
        );
        let dead = Up {
            vmc: false,
            ..ALL_UP
        };
        assert_eq!(
            system_mode(PolicyView::default(), dead),
            SystemMode::Watchdog
        );
    }
}
