//! The ctl server's requests (status, stop, swap, inject), and the live status line.

use super::*;

/// The live status line on a terminal.
pub(super) struct StatusLine {
    pub(super) on: bool,
    pub(super) last: Instant,
}

/// A swap candidate's config being checked off the loop.
pub(super) struct SwapCheck {
    process: String,
    pending: ctl::Pending,
    result: std::sync::mpsc::Receiver<Result<crate::launch::SwapTarget>>,
}

impl Supervisor<'_> {
    /// The swaps whose candidate's check has answered: begun (or set at a hold), or refused.
    fn finish_checks(&mut self) {
        let mut i = 0;
        while i < self.checks.len() {
            let checked = match self.checks[i].result.try_recv() {
                Ok(r) => r,
                Err(std::sync::mpsc::TryRecvError::Empty) => {
                    i += 1;
                    continue;
                }
                Err(std::sync::mpsc::TryRecvError::Disconnected) => Err(anyhow!(
                    "the check of the candidate's config ended without an answer"
                )),
            };
            let SwapCheck {
                process, pending, ..
            } = self.checks.swap_remove(i);
            match checked {
                Ok(target) if self.lockstep.gate.is_some() => {
                    let at = self.next_free_hold();
                    self.at_hold(
                        at,
                        Action::Swap {
                            process,
                            target,
                            answer: Some(pending),
                        },
                    );
                }
                Ok(target) => {
                    if let Err(e) = self.begin_swap(&process, target, Some(pending)) {
                        tracing::warn!("supervisor: swap refused: {e:#}");
                    }
                }
                Err(e) => {
                    // The candidate's own check (or the launch's rules) refused it.
                    let reason = format!("{e:#}");
                    self.log.log(
                        &process,
                        Event::SwapRefused {
                            reason: reason.clone(),
                        },
                    );
                    ctl::answer(pending, false, &format!("refused: {reason}"));
                }
            }
        }
    }

    /// The run ends: the swaps still being checked are answered (their ctl would wait until
    /// its timeout otherwise).
    pub(super) fn abandon_checks(&mut self) {
        for c in self.checks.drain(..) {
            ctl::answer(
                c.pending,
                false,
                &format!(
                    "refused: the run ended before the check of the new {} answered",
                    c.process
                ),
            );
        }
    }

    pub(super) fn serve_ctl(&mut self) -> Result<()> {
        self.finish_checks();
        while let Some((request, pending)) = self.ctl.next()? {
            match request {
                Request::Status => {
                    let text = self.status_json().to_string();
                    ctl::answer(pending, true, &text);
                }
                Request::Drive(command) => self.drive(command, pending),
                Request::Stop => {
                    self.log.log("supervisor", Event::StopRequested);
                    self.stop_requested = true;
                    ctl::answer(pending, true, "stopping");
                }
                Request::Swap {
                    process,
                    config,
                    program,
                } => {
                    // The launch file's name, or the role's.
                    let process = self.launch.names.key(&process).to_owned();
                    let base = self
                        .launch
                        .path
                        .parent()
                        .unwrap_or(Path::new("."))
                        .to_owned();
                    let bin_dir = self.launch.bin_dir.clone();
                    let dt_s = self.launch.scenario.sim.dt_s;
                    let (tx, rx) = std::sync::mpsc::channel();
                    let who = process.clone();
                    // The candidate's check runs its program (up to its 10 s bound): on a
                    // thread, so the loop goes on watching the stack meanwhile.
                    let spawned =
                        std::thread::Builder::new()
                            .name("swap-check".into())
                            .spawn(move || {
                                let _ = tx.send(crate::launch::resolve_swap(
                                    &who,
                                    Path::new(&config),
                                    program.as_deref(),
                                    &base,
                                    &bin_dir,
                                    dt_s,
                                ));
                            });
                    match spawned {
                        Ok(_) => self.checks.push(SwapCheck {
                            process,
                            pending,
                            result: rx,
                        }),
                        Err(e) => ctl::answer(pending, false, &format!("refused: {e}")),
                    }
                }
                Request::Inject { process, fault_ron } => {
                    let process = self.launch.names.key(&process).to_owned();
                    let parsed = ron::from_str::<Fault>(&fault_ron)
                        .map_err(|e| e.to_string())
                        .and_then(|f| {
                            f.validate("fault")
                                .map(|()| f)
                                .map_err(|i| format!("field `{}`: {}", i.field, i.reason))
                        });
                    match parsed {
                        Ok(fault) if self.lockstep.gate.is_some() => {
                            let at = self.next_free_hold();
                            self.at_hold(
                                at,
                                Action::Fault {
                                    process,
                                    fault,
                                    standby: false,
                                    answer: Some(pending),
                                },
                            );
                        }
                        Ok(f) => match self.inject(&process, f, false) {
                            Ok(()) => ctl::answer(pending, true, "injected"),
                            Err(e) => ctl::answer(pending, false, &format!("{e:#}")),
                        },
                        Err(e) => {
                            ctl::answer(pending, false, &format!("bad fault `{fault_ron}`: {e}"))
                        }
                    }
                }
            }
        }
        Ok(())
    }

    pub(super) fn status_json(&self) -> serde_json::Value {
        let processes: Vec<_> = self
            .children
            .list
            .iter()
            .filter(|c| c.is_alive() || matches!(c.life, Life::Backoff { .. }))
            .map(|c| {
                json!({
                    "name": self.launch.names.display(&c.name), "role": c.name,
                    "instance": c.instance, "pid": c.pid,
                    "life": format!("{:?}", c.life).split([' ', '{']).next().unwrap_or("").to_owned(),
                    "running": c.running, "restarts": c.restarts,
                })
            })
            .collect();
        json!({
            "domain": self.domain.names().domain(),
            "launch": self.launch.path.display().to_string(),
            "clock": self.mode.as_str(),
            "sim_time_s": self.clock.time_s,
            "tick": self.clock.tick,
            "wall_s": self.log.wall_s(),
            "mode": SystemMode::from_wire(self.health.control.mode).unwrap_or_default().name(),
            "active_planner": self.health.control.active_planner,
            "swap_in_progress": self.swaps.current.is_some(),
            "lockstep_complete_through": self.lockstep.gate.as_ref().and_then(Gate::complete_through),
            "deadline_misses": self.health.deadlines.summary().iter().map(|(k, v)| (k.clone(), v.total)).collect::<BTreeMap<_, _>>(),
            "processes": processes,
        })
    }

    /// `sim 12.30 / 22.00 s | 0.31 m/s (plan 0.30) | RTF 2.1 | 1000 Hz | misses 0 | mode
    /// nominal | restarts 0` on a terminal (log lines clear it first: `runtime::init_logging`).
    pub(super) fn draw_status_line(&mut self) {
        if !self.status_line.on || self.status_line.last.elapsed() < STATUS_LINE_PERIOD {
            return;
        }
        let wall = self.log.wall_s();
        let misses: u64 = self
            .health
            .deadlines
            .summary()
            .values()
            .map(|m| m.total)
            .sum();
        let restarts: u32 = self.children.list.iter().map(|c| c.restarts).sum();
        let rate = self.clock.tick as f64 / wall.max(1e-9);
        // The trunk's speed over the ground (the estimate's) against the active plan's.
        let speed = self.seen.last_estimate.map_or(0.0, |e| {
            e.linear_velocity_mps[0].hypot(e.linear_velocity_mps[1])
        });
        let planned = self
            .seen
            .last_plan
            .map_or(0.0, |p| p.forward_mps.hypot(p.lateral_mps));
        eprint!(
            "\r\x1b[2Ksim {:7.2} / {:.2} s | {speed:4.2} m/s (plan {planned:4.2}) | RTF {:5.2} | {:6.0} Hz | misses {} | mode {} | restarts {}",
            self.clock.time_s,
            self.launch.scenario.duration_s,
            self.clock.time_s / wall.max(1e-9),
            rate,
            misses,
            SystemMode::from_wire(self.health.control.mode)
                .unwrap_or_default()
                .name(),
            restarts
        );
        self.status_line.last = Instant::now();
    }
}
