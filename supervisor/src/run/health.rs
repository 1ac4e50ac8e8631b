//! Health: heartbeats (a live process that falls silent), the system mode from the deadline
//! policies and what is down, and the `Control` sample that tells the stack.

use super::*;
use crate::health::{Up, system_mode};
use crate::role::Role;

impl Supervisor<'_> {
    /// Detection and recovery of the injected faults; heartbeats; stalls to end.
    pub(super) fn watch_faults(&mut self) {
        let t = self.clock.time_s;
        for role in self.health.deadlines.on_clock(self.clock.tick, self.log) {
            self.inject.book.on_silent(role, t);
        }
        let notes = self.health.deadlines.take_notes();
        self.inject.book.on_misses(&notes, t);
        let rejected = [
            self.ports.estimate.rejected(),
            self.ports.plan.rejected(),
            self.ports.command.rejected() + self.seen.commands_over_limit,
        ];
        for (i, role) in [Role::Estimator, Role::Planner, Role::Vmc]
            .into_iter()
            .enumerate()
        {
            let delta = rejected[i].saturating_sub(self.seen.rejected[i]);
            self.inject.book.on_rejected(role, delta, t);
            let on_time = self
                .health
                .deadlines
                .stage(role)
                .and_then(|s| s.last_on_time);
            self.inject
                .book
                .on_back(role, &faults::Kind::LATENESS, on_time, t);
        }
        self.seen.rejected = rejected;
        for role in Role::ALL {
            self.inject
                .book
                .on_back(role, &faults::Kind::BAD_SAMPLES, Some(self.clock.tick), t);
        }
        let now = Instant::now();
        self.inject.rogues.retain(|(until, _, _)| now < *until);
        let mut i = 0;
        while i < self.inject.stalled.len() {
            let (index, until, record) = self.inject.stalled[i];
            if now < until {
                i += 1;
                continue;
            }
            self.inject.stalled.remove(i);
            self.children.signal(index, libc::SIGCONT);
            if let Some(r) = self.inject.book.records.get_mut(record) {
                r.to_tick = self.clock.tick;
            }
            let name = self.children.list[index].name.clone();
            self.log.log(
                &name,
                Event::FaultEnded {
                    fault: faults::Kind::Stall.name().into(),
                },
            );
        }
        for c in &mut self.children.list {
            if c.life == Life::Up
                && c.running
                && let Some(silence) = c.heartbeat.check(now)
            {
                self.log.log(
                    &c.name,
                    Event::Unresponsive {
                        silent_ms: silence.as_secs_f64() * 1e3,
                    },
                );
                self.inject.book.on_silent(c.spec.role, t);
            }
        }
    }

    /// The system mode from the deadlines' policies and the processes that are down, and which
    /// stages are down; published on a change (in lockstep a policy changes the mode only at a
    /// hold, [`PolicyView`]).
    pub(super) fn update_mode(&mut self) -> Result<()> {
        if self.mode == ClockMode::Realtime {
            let deadlines = &self.health.deadlines;
            self.health.policy =
                PolicyView::of(|role| deadlines.engaged(role), self.health.watchdog_active);
        }
        let up = Up {
            estimator: self.is_running(Role::Estimator.name()),
            vmc: self.is_running(Role::Vmc.name()),
            planner: !self.has_planner() || self.is_running(Role::Planner.name()),
        };
        let mode = system_mode(self.health.policy, up);
        let mut next = self.health.control;
        next.mode = mode.to_wire();
        next.set_down(ProducerKind::Estimator, !up.estimator);
        next.set_down(ProducerKind::Vmc, !up.vmc);
        next.set_down(ProducerKind::Planner, !up.planner);
        let old = SystemMode::from_wire(self.health.control.mode).unwrap_or_default();
        if mode != old {
            self.health.mode_changes.push(ModeChange {
                at_s: self.clock.time_s,
                from: old.name().to_owned(),
                to: mode.name().to_owned(),
            });
            self.log.log(
                "supervisor",
                Event::ModeChange {
                    from: old.name().into(),
                    to: mode.name().into(),
                },
            );
        }
        if next != self.health.control {
            self.health.control = next;
            self.publish_control()?;
        } else if self.health.last_control.elapsed() >= CONTROL_REPEAT {
            self.repeat_control()?;
        }
        Ok(())
    }

    /// Publishes a changed control: it applies from the hold the stack is at (lockstep), at
    /// once otherwise.
    pub(super) fn publish_control(&mut self) -> Result<()> {
        self.health.control.from_tick = self
            .lockstep
            .gate
            .as_ref()
            .and_then(Gate::reached)
            .unwrap_or(0);
        self.repeat_control()
    }

    /// Publishes the control as it is (a restarted process reads the last one).
    pub(super) fn repeat_control(&mut self) -> Result<()> {
        self.health.last_control = Instant::now();
        let mut c = self.health.control;
        c.header =
            self.ports
                .control
                .header(self.clock.tick, self.clock.time_s, Provenance::default());
        // The log gets the stamp the sample went out with.
        c.header.stamp_ns = self.ports.control.publish(c)?;
        self.recorder.control(c);
        Ok(())
    }
}
