//! When a task's outputs are due.

use shm_types::Control;

/// When an output is due and when the next one will be, and the supervisor's control in force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Due {
    pub tick: u64,
    /// The tick of the next output (lockstep consumers wait for it there).
    pub next_tick: u64,
    /// The control in force at `tick` (a task with [`crate::Task::ACTIVE_OF`]; else the
    /// default).
    pub control: Control,
}

/// The due ticks of a task of a period of `period_ticks`: multiples of it, whatever tick the
/// task started at.
#[derive(Clone, Copy, Debug)]
pub struct Schedule {
    period_ticks: u64,
    next_tick: u64,
}

impl Schedule {
    pub fn new(period_ticks: u64) -> Self {
        Self {
            period_ticks: period_ticks.max(1),
            next_tick: 0,
        }
    }

    /// Whether an output is due at `tick`.
    pub fn due(&self, tick: u64) -> bool {
        tick >= self.next_tick
    }

    /// Whether ticks `a` and `b` share one period (so one output serves both).
    pub fn same_period(&self, a: u64, b: u64) -> bool {
        a / self.period_ticks == b / self.period_ticks
    }

    /// Takes the output of `tick`: the next is due at the next multiple of the period.
    pub fn take(&mut self, tick: u64) -> Due {
        self.next_tick = (tick / self.period_ticks + 1) * self.period_ticks;
        Due {
            tick,
            next_tick: self.next_tick,
            control: Control::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_fall_on_multiples_of_the_period_whatever_the_first_tick() {
        let mut s = Schedule::new(5);
        // Started mid-period (a restart, a swap's candidate): due at once, then on multiples.
        assert!(s.due(7));
        let due = s.take(7);
        assert_eq!((due.tick, due.next_tick), (7, 10));
        assert!(!s.due(8) && !s.due(9));
        assert!(s.due(10));
        assert_eq!(s.take(10).next_tick, 15);
    }

    #[test]
    fn a_skipped_tick_in_the_period_of_a_newer_one_loses_no_output() {
        let s = Schedule::new(10);
        assert!(s.same_period(21, 29));
        assert!(!s.same_period(29, 30));
        assert!(!Schedule::new(1).same_period(4, 5));
    }

    #[test]
    fn a_period_of_zero_ticks_is_every_tick() {
        let mut s = Schedule::new(0);
        assert_eq!(s.take(3).next_tick, 4);
        assert!(s.due(4));
    }
}
