//! Which instance of a stage publishes: the hand-over between an active process and its hot
//! standby, as the supervisor's [`Control`] decides it. A standby computes every tick on the
//! same inputs and publishes only the ticks it is named active for; in lockstep it keeps the
//! output of its newest tick, which goes out if the supervisor names it active for that tick
//! after all (its peer died while the sim waited for that tick). No IPC: samples in, decisions
//! out.

use shm_types::{Control, ControlLatch, Header, Sample};

/// What one tick of a stage produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Output<T> {
    Sample(T),
    /// Lockstep: nothing usable for this tick (its input was refused or withheld).
    Withheld(Header),
}

impl<T: Sample> Output<T> {
    pub fn header(&self) -> &Header {
        match self {
            Output::Sample(s) => s.header(),
            Output::Withheld(h) => h,
        }
    }

    pub fn tick(&self) -> u64 {
        self.header().tick
    }
}

/// The publishing decision of one instance of a stage with a hot standby.
#[derive(Debug)]
pub struct Standby<T> {
    instance: u32,
    /// Started as the standby (`--standby`): silent until the supervisor names it.
    started_standby: bool,
    lockstep: bool,
    /// The instance a control names active for this stage (`active_vmc`, `active_estimator`).
    active_of: fn(&Control) -> u32,
    latch: ControlLatch,
    retained: Option<Output<T>>,
}

impl<T: Sample> Standby<T> {
    pub fn new(
        instance: u32,
        started_standby: bool,
        lockstep: bool,
        active_of: fn(&Control) -> u32,
    ) -> Self {
        Self {
            instance,
            started_standby,
            lockstep,
            active_of,
            latch: ControlLatch::default(),
            retained: None,
        }
    }

    /// Takes in a control from the supervisor.
    pub fn offer(&mut self, c: Control) {
        self.latch.offer(c);
    }

    /// The control in force at `tick`.
    pub fn control_at(&mut self, tick: u64) -> Control {
        self.latch.for_tick(tick)
    }

    /// Whether this instance publishes the output of `tick`. Until the supervisor has spoken,
    /// the primary does and a standby does not.
    pub fn active_at(&mut self, tick: u64) -> bool {
        if self.latch.heard() {
            (self.active_of)(&self.latch.for_tick(tick)) == self.instance
        } else {
            !self.started_standby
        }
    }

    /// Whether a control has come.
    pub fn heard(&self) -> bool {
        self.latch.heard()
    }

    /// Whether the newest control names this instance (in force or about to be).
    pub fn named(&self) -> bool {
        if self.latch.heard() {
            (self.active_of)(&self.latch.newest()) == self.instance
        } else {
            !self.started_standby
        }
    }

    /// The output of a tick: `Some` to publish it now; a standby's is kept in lockstep (the
    /// newest only) and dropped in real time.
    pub fn route(&mut self, out: Output<T>) -> Option<Output<T>> {
        let tick = out.tick();
        if self.active_at(tick) {
            // A kept output of an earlier tick is superseded: its consumers have moved on.
            self.retained.take_if(|r| r.tick() <= tick);
            Some(out)
        } else {
            if self.lockstep {
                self.retained = Some(out);
            }
            None
        }
    }

    /// The kept output, once this instance is active for its tick.
    pub fn take_retained(&mut self) -> Option<Output<T>> {
        let tick = self.retained.as_ref()?.tick();
        if self.active_at(tick) {
            self.retained.take()
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::JointCommand;

    fn out(tick: u64) -> Output<JointCommand> {
        let mut c = JointCommand::default();
        c.header.tick = tick;
        Output::Sample(c)
    }

    fn control(active_vmc: u32, from_tick: u64) -> Control {
        Control {
            active_vmc,
            from_tick,
            ..Default::default()
        }
    }

    fn standby(lockstep: bool) -> Standby<JointCommand> {
        Standby::new(1, true, lockstep, |c| c.active_vmc)
    }

    #[test]
    fn before_the_supervisor_speaks_the_primary_publishes_and_the_standby_does_not() {
        let mut primary = Standby::new(0, false, true, |c: &Control| c.active_vmc);
        assert!(primary.route(out(0)).is_some());
        let mut s = standby(true);
        assert!(s.route(out(0)).is_none());
        assert!(!s.named());
    }

    #[test]
    fn a_lockstep_standby_named_for_a_tick_it_computed_publishes_that_tick() {
        let mut s = standby(true);
        s.offer(control(0, 0));
        assert!(s.route(out(41)).is_none());
        assert!(s.route(out(42)).is_none());
        assert!(s.take_retained().is_none());
        // The active one died while the sim waited for tick 42: from 42 on, this one.
        s.offer(control(1, 42));
        assert!(s.named());
        let late = s.take_retained().expect("tick 42's output");
        assert_eq!(late.tick(), 42);
        assert!(s.take_retained().is_none(), "published once");
        assert!(s.route(out(43)).is_some());
    }

    #[test]
    fn a_standby_named_from_a_later_tick_keeps_its_output_until_then() {
        let mut s = standby(true);
        s.offer(control(0, 0));
        assert!(s.route(out(10)).is_none());
        s.offer(control(1, 12));
        assert!(s.named(), "named, not yet in force");
        assert!(s.take_retained().is_none(), "tick 10 is still the other's");
        assert!(s.route(out(11)).is_none());
        assert!(s.route(out(12)).is_some());
        assert!(
            s.take_retained().is_none(),
            "tick 11 is older than the 12 published"
        );
    }

    #[test]
    fn a_realtime_standby_keeps_nothing() {
        let mut s = standby(false);
        s.offer(control(0, 0));
        assert!(s.route(out(5)).is_none());
        s.offer(control(1, 0));
        assert!(s.take_retained().is_none());
        assert!(s.route(out(6)).is_some());
    }

    #[test]
    fn a_withheld_tick_is_routed_like_an_output() {
        let mut s = standby(true);
        s.offer(control(0, 0));
        let h = Header {
            tick: 7,
            ..Default::default()
        };
        assert!(s.route(Output::Withheld(h)).is_none());
        s.offer(control(1, 7));
        assert_eq!(s.take_retained(), Some(Output::Withheld(h)));
    }
}
