//! Lockstep: the deadlock detector's view of the run ([`crate::deadlock`]): what every live
//! process said it waits for, how far each stream has come, and whether the supervisor itself
//! is busy between two ticks.

use super::*;
use crate::deadlock::{Link, Waiter};
use shm_types::Awaits;

impl Supervisor<'_> {
    /// Lockstep, once per loop after the clock gate: the deadlock's chain, logged, once found.
    pub(super) fn look_for_deadlock(&mut self) -> Option<Vec<Link>> {
        let gate = self.lockstep.gate.as_ref()?;
        let released = gate.released();
        let starting = self
            .children
            .list
            .iter()
            .any(|c| matches!(c.life, Life::Starting { .. }));
        if self.lockstep.acted_at.is_some() || starting || self.clock.finished {
            // The supervisor's own work at a hold (a restart, a swap, an exit), bounded by its
            // timeouts, or the run's end.
            self.deadlock.moved();
            return None;
        }
        let f = &self.seen.frontier;
        let mut progress = vec![
            f.sensors.unwrap_or(0),
            f.truth.unwrap_or(0),
            f.estimate.unwrap_or(0),
            f.command.unwrap_or(0),
            released.map_or(0, |r| r + 1),
        ];
        progress.extend(f.plans.values());
        let names = &self.launch.names;
        let waiters: Vec<Waiter> = self
            .children
            .list
            .iter()
            .filter(|c| c.life == Life::Up && c.is_alive())
            .map(|c| {
                let (awaits, tick, reported_ns) = c.heartbeat.awaits.unwrap_or_default();
                let key = match c.instance {
                    0 => c.name.clone(),
                    i => format!("{}{i}", c.name),
                };
                Waiter {
                    process: names.display(&key).to_owned(),
                    awaits,
                    tick,
                    reported_ns,
                }
            })
            .collect();
        let control = &self.health.control;
        let frontier = |a: Awaits, tick: u64| match a {
            Awaits::Nothing => None,
            Awaits::Sensors => f.sensors,
            Awaits::GroundTruth => f.truth,
            Awaits::Estimate => f.estimate,
            Awaits::Plan => f.plans.get(&control.planner_for(tick)).copied(),
            Awaits::Command => f.command,
            Awaits::Release => released.map(|r| r + 1),
            // The supervisor hands its newest control to every process it sees ready.
            Awaits::Control => Some(u64::MAX),
        };
        let producer = |a: Awaits, tick: u64| match a {
            Awaits::Plan => match control.planner_for(tick) {
                0 => names.display(Role::Planner.name()).to_owned(),
                i => format!("{}{i}", names.display(Role::Planner.name())),
            },
            a => a
                .producer()
                .map_or("nobody", |k| names.display(k.process_name()))
                .to_owned(),
        };
        let chain = self.deadlock.look(
            shm_types::monotonic_ns(),
            &progress,
            &waiters,
            frontier,
            producer,
        )?;
        self.log.log(
            "supervisor",
            Event::Deadlock {
                chain: chain.clone(),
                still_ms: self.deadlock.still_ms().unwrap_or_default(),
            },
        );
        Some(chain)
    }
}
