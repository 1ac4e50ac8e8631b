//! Lockstep: what the supervisor does between two ticks. Every act that changes what the robot
//! does (a scheduled fault, a restart, a swap's switch, a change of the system mode) lands at a
//! hold ([`crate::lockstep::Gate`]), so it lands at the same tick whatever the machine's speed.

use std::time::Instant;

use anyhow::Result;
use shm_types::ProducerKind;

use super::Supervisor;
use crate::children::Life;
use crate::ctl::{self, Pending};
use crate::events::Event;
use crate::launch::Fault;
use crate::launch::SwapTarget;
use crate::lockstep::Expected;
use crate::role::Role;
use results::SwapOutcome;

pub use crate::health::PolicyView;

/// Something to do at a hold.
pub enum Action {
    Fault {
        process: String,
        fault: Fault,
        /// Into the process's hot standby.
        standby: bool,
        answer: Option<Pending>,
    },
    Swap {
        process: String,
        target: SwapTarget,
        answer: Option<Pending>,
    },
    /// An operator's command, to hold from the hold's tick.
    Drive {
        command: shm_types::OperatorCommand,
        answer: Option<Pending>,
    },
    /// A dead child's restart, its backoff over.
    Restart(usize),
    /// The swap in progress has warmed up: switch, or roll back.
    SwapCheckpoint,
    /// A deadline policy or the watchdog changed a window ago.
    PolicyView,
}

/// What must finish before a hold is lifted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Busy {
    /// A signalled child is to exit (its death is then handled at this tick).
    Exit(usize),
    /// A started child is to become ready.
    Up(usize),
    /// The swap's candidate is to plan up to the hold, then the switch is decided.
    SwapDecision { hold: u64 },
}

impl Supervisor<'_> {
    /// Lockstep: holds for the launch file's faults and swaps at their ticks.
    pub(super) fn schedule_lockstep(&mut self) {
        if self.lockstep.gate.is_none() {
            return;
        }
        let dt = self.launch.scenario.sim.dt_s;
        let tick_of = |at_s: f64| (at_s / dt - 1e-9).ceil().max(0.0) as u64;
        for f in std::mem::take(&mut self.inject.scheduled) {
            self.at_hold(
                tick_of(f.at_s),
                Action::Fault {
                    process: f.process,
                    fault: f.fault,
                    standby: f.standby,
                    answer: None,
                },
            );
        }
        for s in std::mem::take(&mut self.swaps.scheduled) {
            self.at_hold(
                tick_of(s.at_s),
                Action::Swap {
                    process: s.process,
                    target: s.target,
                    answer: None,
                },
            );
        }
    }

    /// Lockstep: does `action` at a hold before `tick`.
    pub(super) fn at_hold(&mut self, tick: u64, action: Action) {
        if let Some(g) = self.lockstep.gate.as_mut() {
            g.hold_before(tick);
            self.lockstep.actions.entry(tick).or_default().push(action);
        }
    }

    /// Lockstep: the earliest tick a hold can still be had at (a ctl request's).
    pub(super) fn next_free_hold(&self) -> u64 {
        self.lockstep
            .gate
            .as_ref()
            .map_or(0, |g| g.first_unreleased())
    }

    /// Lockstep, once per loop: takes in what the drain saw, acts at a hold the stack has
    /// reached and lifts it once everything it started is done, and releases the clock.
    pub(super) fn step_lockstep(&mut self) -> Result<()> {
        let estimates = !self.health.control.is_down(ProducerKind::Estimator);
        let expected = Expected {
            commands: self.commands_expected(),
            estimates,
            // A planner without estimates has nothing to do.
            plan_period: (estimates && !self.health.control.is_down(ProducerKind::Planner))
                .then_some(self.health.planner_period_ticks.max(1)),
            candidate_period: self
                .swaps
                .current
                .as_ref()
                .filter(|sw| self.children.list[sw.candidate].life == Life::Up)
                .map(|sw| sw.period_ticks),
        };
        self.lockstep.marks.standbys = self.standby_progress();
        let Some(gate) = self.lockstep.gate.as_mut() else {
            return Ok(());
        };
        gate.on_drain(self.lockstep.marks, expected);
        self.schedule_policy_views();
        let reached = self.lockstep.gate.as_ref().and_then(|g| g.reached());
        if let Some(hold) = reached {
            // What lands at the hold lands at its tick: that is the run's time now.
            let t = hold as f64 * self.launch.scenario.sim.dt_s;
            self.clock.time_s = self.clock.time_s.max(t);
            self.log.sim_time_s = self.clock.time_s;
            if self.lockstep.acted_at != Some(hold) {
                self.lockstep.acted_at = Some(hold);
                self.act_at(hold)?;
                // What the acts changed (a process down, the mode) goes out with this hold.
                self.update_mode()?;
            }
            self.resolve_busy(hold)?;
            if self.lockstep.busy.is_empty() {
                self.update_mode()?;
                if let Some(g) = self.lockstep.gate.as_mut() {
                    g.lift(hold);
                }
                self.lockstep.acted_at = None;
                // Another hold at the same tick is acted at in the next loop.
            }
        }
        let release = self
            .lockstep
            .gate
            .as_mut()
            .and_then(|g| g.release(Instant::now()));
        if let (Some(through), Some(out)) = (release, self.ports.lockstep.as_ref()) {
            let mut r = shm_types::LockstepRelease {
                through_tick: through,
                ..Default::default()
            };
            r.header = out.header(self.clock.tick, self.clock.time_s, Default::default());
            out.publish(r)?;
        }
        Ok(())
    }

    /// The hot standbys that are up (estimator, VMC) and the newest tick each has done, or
    /// the tick before its start while it has done none.
    fn standby_progress(&self) -> crate::lockstep::Standbys {
        let progress = |name: &str| {
            self.children
                .list
                .iter()
                .filter(|c| c.name == name && c.standby && self.is_up(c))
                .map(|c| c.heartbeat.done_tick.or(c.started_tick.checked_sub(1)))
                .min()
        };
        [progress(Role::Estimator.name()), progress(Role::Vmc.name())]
    }

    /// A hold for every change of a deadline policy or of the watchdog, a window after the
    /// tick it was judged at.
    fn schedule_policy_views(&mut self) {
        let Some(window) = self.lockstep.gate.as_ref().map(|g| g.window()) else {
            return;
        };
        let mut ticks = Vec::new();
        for s in self.health.deadlines.stages() {
            let seen = self.lockstep.flips_seen.entry(s.role()).or_default();
            ticks.extend(s.flip_ticks().skip(*seen));
            *seen = s.flip_ticks().count();
        }
        ticks.extend(
            self.lockstep.watchdog_flips[self.lockstep.watchdog_flips_seen..]
                .iter()
                .map(|(t, _)| *t),
        );
        self.lockstep.watchdog_flips_seen = self.lockstep.watchdog_flips.len();
        for t in ticks {
            let at = (t + window).max(self.next_free_hold());
            self.at_hold(at, Action::PolicyView);
        }
    }

    /// Everything due at `hold`.
    fn act_at(&mut self, hold: u64) -> Result<()> {
        let window = self.lockstep.gate.as_ref().map_or(0, |g| g.window());
        for action in self.lockstep.actions.remove(&hold).unwrap_or_default() {
            match action {
                Action::Fault {
                    process,
                    fault,
                    standby,
                    answer,
                } => {
                    let result = self.inject(&process, fault, standby);
                    if let Err(e) = &result {
                        self.log.log(
                            &process,
                            Event::FaultRefused {
                                reason: format!("{e:#}"),
                            },
                        );
                    }
                    if let Some(a) = answer {
                        match result {
                            Ok(()) => ctl::answer(a, true, "injected"),
                            Err(e) => ctl::answer(a, false, &format!("{e:#}")),
                        }
                    }
                }
                Action::Swap {
                    process,
                    target,
                    answer,
                } => {
                    if let Err(e) = self.begin_swap(&process, target, answer) {
                        self.log.log(
                            &process,
                            Event::SwapRefused {
                                reason: format!("{e:#}"),
                            },
                        );
                    }
                }
                Action::Drive { command, answer } => {
                    let result = self.publish_operator(command, hold);
                    match answer {
                        Some(a) => self.answer_drive(a, result, hold),
                        None => result?,
                    }
                }
                Action::Restart(index) => {
                    if matches!(self.children.list[index].life, Life::Backoff { .. }) {
                        self.restart(index)?;
                        self.lockstep.busy.push(Busy::Up(index));
                    }
                }
                Action::SwapCheckpoint => {
                    if self.swaps.current.is_some() {
                        self.lockstep.busy.push(Busy::SwapDecision { hold });
                    }
                }
                Action::PolicyView => {
                    let as_of = hold.saturating_sub(window);
                    let deadlines = &self.health.deadlines;
                    let watchdog = self
                        .lockstep
                        .watchdog_flips
                        .iter()
                        .rev()
                        .find(|(t, _)| *t <= as_of)
                        .is_some_and(|(_, on)| *on);
                    self.health.policy = PolicyView::of(
                        |role| {
                            deadlines
                                .stage(role)
                                .is_some_and(|s| s.engaged_as_of(as_of))
                        },
                        watchdog,
                    );
                }
            }
        }
        Ok(())
    }

    /// Drops what has finished from the hold's work.
    fn resolve_busy(&mut self, hold: u64) -> Result<()> {
        let busy = std::mem::take(&mut self.lockstep.busy);
        for b in busy {
            let done = match b {
                Busy::Exit(i) => !self.children.list[i].is_alive(),
                Busy::Up(i) => !matches!(self.children.list[i].life, Life::Starting { .. }),
                Busy::SwapDecision { hold: at } => self.swap_decision(at.min(hold))?,
            };
            if !done {
                self.lockstep.busy.push(b);
            }
        }
        Ok(())
    }

    /// The switch of the swap in progress at the hold `at`, once its candidate has planned up
    /// to it: to the candidate if it warmed up, else back to the old planner. True once decided.
    fn swap_decision(&mut self, at: u64) -> Result<bool> {
        let warmup = self.swap_rules().warmup_plans;
        let timeout = std::time::Duration::from_secs_f64(self.launch.file.ready_timeout_s);
        let Some(sw) = self.swaps.current.as_mut() else {
            return Ok(true);
        };
        let period = sw.period_ticks;
        let caught_up = sw.last_plan_tick.is_some_and(|t| t + period >= at);
        if !caught_up && sw.requested.elapsed() <= timeout {
            return Ok(false);
        }
        if caught_up && sw.valid_plans >= warmup {
            sw.switch_tick = Some(at);
            self.health.control.previous_planner = sw.from_instance;
            self.health.control.active_planner = sw.to_instance;
            self.health.control.active_from_tick = at;
            let plans = sw.valid_plans;
            self.log.log(
                Role::Planner.name(),
                Event::SwapSwitching {
                    at_tick: at,
                    warmup_plans: plans,
                },
            );
            self.health.planner_period_ticks = period;
            self.health.deadlines.planner_changed(period);
            self.publish_control()?;
        } else if let Some(sw) = self.swaps.current.take() {
            let why = format!(
                "the new planner published {} valid plans of the {warmup} of its warm-up by tick {at}",
                sw.valid_plans
            );
            self.children.request_stop(sw.candidate);
            self.end_swap(sw, SwapOutcome::RolledBack, why);
        }
        Ok(true)
    }
}
