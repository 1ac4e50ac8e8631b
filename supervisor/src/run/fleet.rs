//! The fleet: starting the launch's processes in their order, deaths (pidfd), restarts after
//! their backoff, a hot standby taking over.

use super::*;
use crate::children::{self, ExitAction, ExitFacts};
use crate::role::Role;

/// "exit code 2", "signal 9 (SIGKILL)".
pub(super) fn describe(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => {
            let name = match s {
                libc::SIGKILL => " (SIGKILL)",
                libc::SIGTERM => " (SIGTERM)",
                libc::SIGSEGV => " (SIGSEGV)",
                libc::SIGABRT => " (SIGABRT)",
                _ => "",
            };
            format!("signal {s}{name}")
        }
        _ => status.to_string(),
    }
}

impl Supervisor<'_> {
    /// Starts the launch's processes, each once the processes it waits for (`after:`) are
    /// ready, a hot standby once its active instance is; `false` when interrupted.
    pub(super) fn start_all(&mut self) -> Result<bool> {
        let mut order = self
            .launch
            .file
            .start_order()
            .map_err(|e| anyhow!("processes[{}].after: {}", e.process, e.reason))?;
        let ready_timeout = Duration::from_secs_f64(self.launch.file.ready_timeout_s);
        let processes = &self.launch.processes;
        let mut ready = vec![false; processes.len()];
        // Starting: (process, instance, child, by when it must be ready).
        let mut starting: Vec<(usize, u32, usize, Instant)> = Vec::new();
        loop {
            for p in order.startable(&ready) {
                let index = self.children.spawn(self.ctx, &processes[p], 0, false)?;
                starting.push((p, 0, index, Instant::now() + ready_timeout));
            }
            if order.all_started() && starting.is_empty() {
                return Ok(true);
            }
            if !self.wait()? {
                return Ok(false);
            }
            self.drain()?;
            if let Some(e) = self.children.reap().first() {
                bail!(
                    "process `{}` exited while starting ({}); see {}",
                    self.children.list[e.index].display,
                    e.status,
                    self.children.list[e.index]
                        .log_path(self.ctx.out_dir)
                        .display()
                );
            }
            let mut k = 0;
            while k < starting.len() {
                let (p, instance, index, deadline) = starting[k];
                let spec = &processes[p].spec;
                if self.children.list[index].life != Life::Up {
                    if Instant::now() > deadline {
                        bail!(
                            "process `{}` did not become ready within {} s (see {})",
                            self.children.list[index].display,
                            self.launch.file.ready_timeout_s,
                            self.children.list[index]
                                .log_path(self.ctx.out_dir)
                                .display()
                        );
                    }
                    k += 1;
                    continue;
                }
                starting.swap_remove(k);
                self.log.log(
                    &spec.name,
                    Event::Ready {
                        pid: self.children.list[index].pid,
                        instance,
                    },
                );
                if instance == 0 && spec.standby {
                    let standby = self.children.spawn(self.ctx, &processes[p], 1, true)?;
                    starting.push((p, 1, standby, Instant::now() + ready_timeout));
                } else {
                    ready[p] = true;
                }
            }
        }
    }

    /// Children that exited: log, clean their iceoryx2 resources, apply the restart policy.
    pub(super) fn handle_exits(&mut self) -> Result<()> {
        // A child's death wakes the wait through its pidfd; one without a pidfd (a kernel
        // before 5.3, or one the epoll set refused) is looked for at every wake-up.
        if !std::mem::take(&mut self.woke.exits) && self.children.all_watched() {
            return Ok(());
        }
        let exits = self.children.reap();
        if exits.is_empty() {
            return Ok(());
        }
        // Per exit: the detection time (from the kill the supervisor sent, if it sent one) and,
        // the robot first, a dead active VMC's standby taking over before anything else.
        let facts: Vec<ExitFacts> = exits
            .iter()
            .map(|e| {
                let c = &self.children.list[e.index];
                ExitFacts {
                    requested: e.requested,
                    active: c.instance == self.active_instance(&c.name),
                    swap_candidate: self
                        .swaps
                        .current
                        .as_ref()
                        .is_some_and(|s| s.candidate == e.index),
                    sim: c.spec.role == crate::role::Role::Sim,
                }
            })
            .collect();
        let (first, actions) = children::exit_order(&facts);
        let detections: Vec<Option<f64>> = exits
            .iter()
            .map(|e| {
                let k = self.inject.kills.iter().position(|(i, _)| *i == e.index)?;
                let sent = self.inject.kills.remove(k).1;
                Some(e.seen.saturating_duration_since(sent).as_secs_f64() * 1e3)
            })
            .collect();
        let mut takeovers = vec![None; exits.len()];
        for i in first {
            let c = &self.children.list[exits[i].index];
            let (name, instance) = (c.name.clone(), c.instance);
            takeovers[i] = self.take_over_from_the_dead(&name, instance, detections[i])?;
        }
        let removed = self.ctx_domain_cleanup();
        for (((e, detection_ms), takeover), (i, action)) in exits
            .into_iter()
            .zip(detections)
            .zip(takeovers)
            .zip(actions)
        {
            let name = self.children.list[e.index].name.clone();
            let role = self.children.list[e.index].spec.role;
            let instance = self.children.list[e.index].instance;
            let cause = describe(e.status);
            if action == ExitAction::Stopped {
                self.log.log(
                    &name,
                    Event::Stopped {
                        instance,
                        status: cause,
                    },
                );
                continue;
            }
            self.inject.book.on_exit(role, e.seen, self.clock.time_s);
            // Driven on by the standby: the fault is recovered at the takeover.
            if let Some((t, _)) = takeover {
                self.inject
                    .book
                    .on_back(role, &faults::Kind::EXITS, None, t);
            }
            self.log.log(
                &name,
                Event::ProcessExited {
                    instance,
                    status: cause.clone(),
                    detection_ms,
                    dead_nodes_removed: removed,
                },
            );
            // A swap candidate that dies is rolled back, not restarted.
            if action == ExitAction::RollBackSwap {
                if let Some(sw) = self.swaps.current.take() {
                    self.end_swap(
                        sw,
                        SwapOutcome::RolledBack,
                        format!("the new {name} exited ({cause})"),
                    );
                }
                continue;
            }
            if action == ExitAction::EndRun {
                self.fatal = Some(format!(
                    "the sim exited ({cause}): the robot's world is gone, so the run ends; see {}",
                    self.children.list[e.index]
                        .log_path(self.ctx.out_dir)
                        .display()
                ));
                return Ok(());
            }
            let decision = self
                .children
                .after_exit(e.index, e.status, self.clock.time_s);
            let restarted = matches!(decision, AfterExit::Restart(_));
            let by_standby = takeover;
            self.incidents.push((
                Incident {
                    process: name.clone(),
                    cause: cause.clone(),
                    detected_at_s: self.clock.time_s,
                    detection_ms,
                    recovery_ms: by_standby
                        .map(|(_, at)| at.saturating_duration_since(e.seen).as_secs_f64() * 1e3),
                    recovered_at_s: by_standby.map(|(t, _)| t),
                    restarted,
                    standby_took_over: by_standby.is_some(),
                },
                e.seen,
            ));
            match decision {
                AfterExit::Restart(wait) => {
                    // Lockstep: the backoff is sim time, the restart a hold.
                    if let Some(g) = &self.lockstep.gate {
                        let dt = self.launch.scenario.sim.dt_s;
                        let died = g.reached().unwrap_or_else(|| g.first_unreleased());
                        let at = died + ((wait.as_secs_f64() / dt).ceil() as u64).max(1);
                        self.at_hold(at, Action::Restart(e.index));
                    }
                    self.log.log(
                        &name,
                        Event::RestartScheduled {
                            backoff_ms: wait.as_secs_f64() * 1e3,
                        },
                    );
                }
                // A hot standby that stays down leaves the active chain as it was: the run goes
                // on without a standby (its deaths are its own, not the robot's).
                AfterExit::Stay | AfterExit::Exhausted if !facts[i].active => {
                    let shown = self.launch.names.display(&name).to_owned();
                    self.log.log(
                        &name,
                        Event::Warning {
                            message: format!(
                                "the hot standby of `{shown}` (instance {instance}) exited ({cause}) and is not restarted (its restart policy); the run goes on without a standby"
                            ),
                        },
                    );
                }
                AfterExit::Stay => {
                    let name = self.launch.names.display(&name);
                    self.fatal = Some(format!(
                        "process `{name}` exited ({cause}) and its restart policy does not restart it"
                    ));
                }
                AfterExit::Exhausted => {
                    let name = self.launch.names.display(&name);
                    self.fatal = Some(format!(
                        "process `{name}` exited ({cause}) once more than its restart policy allows"
                    ));
                }
            }
        }
        Ok(())
    }

    /// The active VMC or estimator died: its hot standby, if it is up, is the active one from
    /// now on (the `Control` naming it goes out at once); the dead one restarts as the new
    /// standby. Returns when the robot was driven again (sim time, instant), if a standby took
    /// over.
    pub(super) fn take_over_from_the_dead(
        &mut self,
        name: &str,
        dead: u32,
        detection_ms: Option<f64>,
    ) -> Result<Option<(f64, Instant)>> {
        let standby = self
            .children
            .list
            .iter()
            .position(|c| c.name == name && c.instance != dead && self.is_up(c));
        let Some(index) = standby else {
            return Ok(None);
        };
        let instance = self.children.list[index].instance;
        match self.children.list[index].spec.role {
            Role::Vmc => self.health.control.active_vmc = instance,
            Role::Estimator => self.health.control.active_estimator = instance,
            Role::Sim | Role::Planner => return Ok(None),
        }
        self.publish_control()?;
        if let Err(e) = self.children.promote(index) {
            self.log.log(
                name,
                Event::Warning {
                    message: format!("the new active instance keeps its standby priority: {e}"),
                },
            );
        }
        self.takeovers += 1;
        let t = self.clock.time_s;
        self.log.log(
            name,
            Event::StandbyTookOver {
                from_instance: dead,
                to_instance: instance,
                detection_ms,
            },
        );
        Ok(Some((t, Instant::now())))
    }

    /// The instance of `name` whose outputs the stack uses (a standby's or a swap candidate's
    /// are not).
    pub(super) fn active_instance(&self, name: &str) -> u32 {
        match Role::from_name(name) {
            Some(Role::Planner) => self.health.control.active_planner,
            Some(Role::Vmc) => self.health.control.active_vmc,
            Some(Role::Estimator) => self.health.control.active_estimator,
            Some(Role::Sim) | None => 0,
        }
    }

    pub(super) fn ctx_domain_cleanup(&self) -> usize {
        self.domain.remove_dead_nodes()
    }

    /// Realtime: restarts whose backoff is over (lockstep restarts at a hold,
    /// [`Action::Restart`]).
    pub(super) fn restart_due(&mut self) -> Result<()> {
        if self.mode == ClockMode::Lockstep {
            return Ok(());
        }
        for index in 0..self.children.list.len() {
            let Life::Backoff { at } = self.children.list[index].life else {
                continue;
            };
            if Instant::now() < at {
                continue;
            }
            self.restart(index)?;
        }
        Ok(())
    }

    /// Starts child `index` again.
    pub(super) fn restart(&mut self, index: usize) -> Result<()> {
        let name = self.children.list[index].name.clone();
        let role = self.children.list[index].spec.role;
        let instance = self.children.list[index].instance;
        // A VMC or estimator restarted while its standby is the active one is the new standby:
        // the stage's tracking goes on with the active one.
        let standby = HOT_STANDBY.contains(&role) && instance != self.active_instance(&name);
        self.children
            .respawn(index, self.ctx, standby, self.clock.time_s)?;
        self.children.list[index].started_tick = self.next_free_hold();
        if !standby && let Some(stage) = self.health.deadlines.stage_mut(role) {
            stage.restart();
        }
        if role == crate::role::Role::Planner {
            self.health
                .deadlines
                .planner_changed(self.health.planner_period_ticks);
        }
        let c = &self.children.list[index];
        self.log.log(
            &name,
            Event::Restarted {
                pid: c.pid,
                restarts: c.restarts,
            },
        );
        Ok(())
    }
}
