//! The swap coordinator: a candidate planner warms up beside the old one, the VMC switches at
//! a plan boundary, the old one is stopped; or the candidate is rolled back.

use super::*;
use crate::swap;

/// The swaps of a run.
pub(super) struct Swaps {
    /// The swap in progress.
    pub(super) current: Option<Swap>,
    /// The next planner instance's number.
    pub(super) next_instance: u32,
    pub(super) done: Vec<SwapRecord>,
    /// The launch file's swaps still to come, by time.
    pub(super) scheduled: Vec<ResolvedSwap>,
}

/// A hot swap in progress.
pub(super) struct Swap {
    pub(super) candidate: usize,
    pub(super) old: Option<usize>,
    pub(super) from_instance: u32,
    pub(super) to_instance: u32,
    pub(super) config: PathBuf,
    pub(super) requested: Instant,
    pub(super) requested_at_s: f64,
    /// Valid plans the candidate has published.
    pub(super) valid_plans: u64,
    /// Set once the control sample announced the switch.
    pub(super) switch_tick: Option<u64>,
    pub(super) answer: Option<Pending>,
    /// The newest tick the candidate planned (lockstep waits for it to catch up before the
    /// switch).
    pub(super) last_plan_tick: Option<u64>,
    /// The candidate's plan period, and the old planner's (a rollback after the switch goes
    /// back to it), ticks.
    pub(super) period_ticks: u64,
    pub(super) from_period_ticks: u64,
}

impl Swap {
    pub(super) fn progress(&self) -> swap::Progress {
        swap::Progress {
            valid_plans: self.valid_plans,
            switch_tick: self.switch_tick,
            to_instance: self.to_instance,
        }
    }
}

impl Supervisor<'_> {
    /// Starts a hot swap of `process` to `config`; `answer` is answered when it ends.
    pub(super) fn begin_swap(
        &mut self,
        process: &str,
        target: SwapTarget,
        answer: Option<Pending>,
    ) -> Result<()> {
        let SwapTarget {
            config,
            program,
            period_ticks,
        } = target;
        let refuse = |answer: Option<Pending>, why: String| {
            if let Some(a) = answer {
                ctl::answer(a, false, &why);
            }
            anyhow!(why)
        };
        if self.swaps.current.is_some() {
            return Err(refuse(
                answer,
                "refused: a swap is already in progress".into(),
            ));
        }
        let Some(old) = self.in_use(process) else {
            return Err(refuse(answer, format!("refused: no running `{process}`")));
        };
        let base: &ResolvedProcess = &self.children.list[old].spec;
        let spec = ResolvedProcess {
            program: program.unwrap_or_else(|| base.program.clone()),
            config: Some(config.clone()),
            spec: base.spec.clone(),
            role: base.role,
        };
        let from_instance = self.children.list[old].instance;
        let to_instance = self.swaps.next_instance;
        self.swaps.next_instance += 1;
        let candidate = match self.children.spawn(self.ctx, &spec, to_instance, false) {
            Ok(i) => i,
            Err(e) => return Err(refuse(answer, format!("failed: {e:#}"))),
        };
        self.log.log(
            process,
            Event::SwapStarted {
                config: config.display().to_string(),
                program: spec.program.display().to_string(),
                from_instance,
                to_instance,
                pid: self.children.list[candidate].pid,
            },
        );
        self.lockstep.marks.candidate_plan = None;
        self.swaps.current = Some(Swap {
            candidate,
            old: Some(old),
            from_instance,
            to_instance,
            config,
            requested: Instant::now(),
            requested_at_s: self.clock.time_s,
            valid_plans: 0,
            switch_tick: None,
            answer,
            last_plan_tick: None,
            period_ticks: period_ticks.unwrap_or(self.health.planner_period_ticks),
            from_period_ticks: self.health.planner_period_ticks,
        });
        if let Some(hold) = self.lockstep.gate.as_ref().and_then(Gate::reached) {
            // Lockstep: the stack waits for the candidate to be ready, and switches at the first
            // plan boundary after its warm-up (every valid plan counted by then).
            self.lockstep.busy.push(Busy::Up(candidate));
            let at = swap::switch_tick_at_hold(hold, &self.swap_rules());
            self.at_hold(at, Action::SwapCheckpoint);
        }
        Ok(())
    }

    /// Advances the swap in progress: warm-up, the switch at a tick boundary, rollback on
    /// timeout ([`swap::step`]).
    pub(super) fn step_swap(&mut self) -> Result<()> {
        let rules = self.swap_rules();
        let Some(sw) = self.swaps.current.as_mut() else {
            return Ok(());
        };
        let candidate_up = self.children.list[sw.candidate].life == Life::Up;
        let realtime = self.mode == ClockMode::Realtime;
        match swap::step(
            &sw.progress(),
            &rules,
            realtime,
            candidate_up,
            sw.requested.elapsed(),
            self.clock.tick,
        ) {
            swap::Next::Wait => {}
            swap::Next::Switch { at_tick } => {
                sw.switch_tick = Some(at_tick);
                self.health.control.previous_planner = sw.from_instance;
                self.health.control.active_planner = sw.to_instance;
                self.health.control.active_from_tick = at_tick;
                self.health.planner_period_ticks = sw.period_ticks;
                self.log.log(
                    Role::Planner.name(),
                    Event::SwapSwitching {
                        at_tick,
                        warmup_plans: sw.valid_plans,
                    },
                );
                self.health
                    .deadlines
                    .planner_changed(self.health.planner_period_ticks);
                self.publish_control()?;
            }
            swap::Next::RollBack { reason } => {
                if let Some(sw) = self.swaps.current.take() {
                    self.children.request_stop(sw.candidate);
                    self.end_swap(sw, SwapOutcome::RolledBack, reason);
                }
            }
        }
        Ok(())
    }

    /// The launch's swap rules, at the candidate's plan period.
    pub(super) fn swap_rules(&self) -> swap::Rules {
        let period_ticks = self
            .swaps
            .current
            .as_ref()
            .map_or(self.health.planner_period_ticks, |s| s.period_ticks);
        swap::Rules::new(
            self.launch.file.swap_warmup_s,
            Duration::from_secs_f64(self.launch.file.ready_timeout_s),
            period_ticks,
            self.launch.scenario.sim.dt_s,
        )
    }

    /// The VMC used the new planner's plan: stop the old one.
    pub(super) fn retire_old(&mut self, sw: Swap, first_tick: u64) {
        if let Some(old) = sw.old {
            self.children.request_stop(old);
        }
        let mut sw = sw;
        sw.switch_tick = Some(first_tick);
        self.end_swap(sw, SwapOutcome::Completed, String::new());
    }

    pub(super) fn end_swap(&mut self, sw: Swap, outcome: SwapOutcome, reason: String) {
        let ms = sw.requested.elapsed().as_secs_f64() * 1e3;
        let completed = outcome == SwapOutcome::Completed;
        self.log.log(
            Role::Planner.name(),
            Event::SwapEnded {
                outcome,
                to_instance: sw.to_instance,
                first_tick: sw.switch_tick,
                ms,
                reason: reason.clone(),
            },
        );
        if !completed && self.health.control.active_planner == sw.to_instance {
            self.health.control.active_planner = sw.from_instance;
            self.health.control.active_from_tick = 0;
            self.health.planner_period_ticks = sw.from_period_ticks;
            self.health.deadlines.planner_changed(sw.from_period_ticks);
            let _ = self.publish_control();
        }
        let text = if completed {
            format!(
                "swapped: planner instance {} serves from tick {} ({ms:.0} ms)",
                sw.to_instance,
                sw.switch_tick.unwrap_or(0)
            )
        } else {
            format!("rolled back: {reason}")
        };
        if let Some(a) = sw.answer {
            ctl::answer(a, completed, &text);
        }
        self.swaps.done.push(SwapRecord {
            process: Role::Planner.name().into(),
            config: sw.config.display().to_string(),
            requested_at_s: sw.requested_at_s,
            from_instance: sw.from_instance,
            to_instance: sw.to_instance,
            outcome,
            reason,
            switch_tick: if completed { sw.switch_tick } else { None },
            switch_ms: completed.then_some(ms),
        });
    }
}
