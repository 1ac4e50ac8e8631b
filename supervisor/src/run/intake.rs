//! Taking the streams in: every sample the stack publishes goes to the recorder, the deadlines
//! and the lockstep marks; statuses to the fleet's view of each process.

use super::*;

impl Supervisor<'_> {
    /// Takes in everything pending.
    pub(super) fn drain(&mut self) -> Result<()> {
        if std::mem::take(&mut self.woke.status) {
            self.ports.status.clear_events();
        }
        while let Some(r) = self.ports.status.receive()? {
            if let runtime::Received::Valid(s) = r {
                self.on_status(&s)?;
            }
        }
        let f = &mut self.seen.frontier;
        while let Some(r) = self.ports.sensors.receive()? {
            f.sensors = f.sensors.max(r.next_tick());
            if let runtime::Received::Valid(s) = r {
                self.recorder.sensors(s);
            }
        }
        while let Some(r) = self.ports.terrain_patch.receive()? {
            if let runtime::Received::Valid(p) = r {
                self.recorder.terrain_patch(p);
            }
        }
        while let Some(r) = self.ports.truth.receive()? {
            self.seen.frontier.truth = self.seen.frontier.truth.max(r.next_tick());
            if let runtime::Received::Valid(t) = r {
                self.recorder.truth(&t);
                self.clock.time_s = t.header.sim_time_s;
                self.clock.tick = t.header.tick;
                self.lockstep.marks.truth = Some(t.header.tick);
                self.log.sim_time_s = self.clock.time_s;
                self.say_pushes(t.header.sim_time_s);
                let watchdog = t.watchdog_ticks > self.health.watchdog_ticks;
                if watchdog != self.health.watchdog_active {
                    self.lockstep.watchdog_flips.push((t.header.tick, watchdog));
                }
                self.health.watchdog_active = watchdog;
                self.health.watchdog_ticks = t.watchdog_ticks;
            }
        }
        while let Some(r) = self.ports.estimate.receive()? {
            self.seen.frontier.estimate = self.seen.frontier.estimate.max(r.next_tick());
            if r.producer().map(|p| p.instance) == Some(self.health.control.active_estimator) {
                self.lockstep.marks.estimate = self.lockstep.marks.estimate.max(r.done_tick());
            }
            if let runtime::Received::Valid(e) = r {
                self.recorder.estimate(&e);
                self.seen.last_estimate = Some(e);
                if !self.stopping {
                    self.health.deadlines.on_estimate(&e, self.log);
                }
            }
        }
        while let Some(r) = self.ports.plan.receive()? {
            if let (Some(p), Some(next)) = (r.producer(), r.next_tick()) {
                let f = self.seen.frontier.plans.entry(p.instance).or_default();
                *f = (*f).max(next);
            }
            if let Some(p) = r.producer()
                && p.instance == self.health.control.active_planner
            {
                self.lockstep.marks.plan = self.lockstep.marks.plan.max(r.done_tick());
            }
            if let Some(p) = r.producer()
                && self
                    .swaps
                    .current
                    .as_ref()
                    .is_some_and(|sw| sw.to_instance == p.instance)
            {
                let m = &mut self.lockstep.marks.candidate_plan;
                *m = (*m).max(r.done_tick());
            }
            if let runtime::Received::Valid(p) = r {
                self.on_plan(&p)?;
            }
        }
        let limit = self.launch.robot.joints.torque_limits_nm();
        while let Some(r) = self.ports.command.receive()? {
            self.seen.frontier.command = self.seen.frontier.command.max(r.next_tick());
            self.lockstep.marks.command = self.lockstep.marks.command.max(r.done_tick());
            if let runtime::Received::Valid(c) = r {
                self.recorder.command(&c);
                if !c.within(&limit) {
                    self.seen.commands_over_limit += 1;
                    continue;
                }
                self.on_command(&c);
            }
        }
        // A port that is not the run's: its samples were refused; said once per port.
        let own = std::process::id();
        for (service, _, pids) in self.ports.rogues() {
            for pid in pids {
                self.log.log(
                    "supervisor",
                    Event::RogueSample {
                        service: service.to_owned(),
                        pid,
                        injected: pid == own,
                    },
                );
            }
        }
        for (file, message) in self.recorder.take_errors() {
            self.log
                .log("supervisor", Event::RecordingError { file, message });
        }
        for message in self.recorder.take_warnings() {
            self.log.log("supervisor", Event::Warning { message });
        }
        Ok(())
    }

    /// Each of the scenario's pushes, once, at the first ground truth of its time (events.jsonl,
    /// `/events`: the report's figures mark them).
    fn say_pushes(&mut self, sim_time_s: f64) {
        let pushes = &self.launch.scenario.disturbances;
        self.seen.pushes_said.resize(pushes.len(), false);
        for (p, said) in pushes.iter().zip(self.seen.pushes_said.iter_mut()) {
            // From the tick the sim applies it (`scenario::Push::acts_at`).
            if !*said && sim_time_s >= p.at_s {
                *said = true;
                self.log.log(
                    Role::Sim.name(),
                    Event::Push {
                        at_s: p.at_s,
                        duration_s: p.duration_s,
                        force_n: p.force_n,
                        point_m: p.point_m,
                    },
                );
            }
        }
    }

    pub(super) fn on_status(&mut self, s: &ProcessStatus) -> Result<()> {
        self.recorder.status(s);
        let Some(f) = self.tallies.update(s) else {
            return Ok(());
        };
        let (rejected, applied) = (f.counters.rejected_samples, f.counters.faults_applied);
        let Some(kind) = ProducerKind::from_wire(s.header.producer.kind) else {
            return Ok(());
        };
        let state = ProcessState::from_wire(s.state);
        if kind == ProducerKind::Sim && state == Some(ProcessState::Finished) {
            self.clock.finished = true;
            self.clock.finished_at.get_or_insert_with(Instant::now);
        }
        let instance = s.header.producer.instance;
        // A standby's (or a swap candidate's) counters are not the active process's.
        let active = instance == self.active_instance(kind.process_name());
        if active && let Some(role) = Role::of_kind(kind) {
            self.inject.book.on_applied(role, applied);
        }
        if kind == ProducerKind::Estimator {
            // Samples of the sim's streams the active estimator refused: a rogue on the
            // sensors (a standby refuses the same ones).
            let seen = self.seen.estimator_rejected.entry(instance).or_default();
            let delta = rejected.saturating_sub(*seen);
            *seen = rejected;
            if active {
                self.inject
                    .book
                    .on_rejected(Role::Sim, delta, self.clock.time_s);
            }
        }
        let Some(index) = self.children.by_producer(kind, instance, s.header.stamp_ns) else {
            return Ok(());
        };
        let c = &mut self.children.list[index];
        c.heartbeat.awaits =
            shm_types::Awaits::from_wire(s.awaits).map(|a| (a, s.awaits_tick, s.header.stamp_ns));
        if s.cycles > 0 {
            c.heartbeat.done_tick = c.heartbeat.done_tick.max(Some(s.header.tick));
        }
        if c.heartbeat.heard(Instant::now()) {
            let name = c.name.clone();
            self.log.log(&name, Event::Responsive { pid: s.pid as u32 });
        }
        let c = &mut self.children.list[index];
        if matches!(c.life, Life::Starting { .. })
            && matches!(state, Some(ProcessState::Ready | ProcessState::Running))
        {
            c.life = Life::Up;
            // Its control inbox gets the newest control now (the service's history), not at
            // the next change or repeat: in lockstep it waits for it before its first step.
            self.ports.control.update_connections()?;
        }
        if state == Some(ProcessState::Running) && !c.running {
            c.running = true;
            let (name, role) = (c.name.clone(), c.spec.role);
            let restarted = c.restarts > 0;
            if restarted
                && let Some(inc) = self
                    .incidents
                    .iter_mut()
                    .rev()
                    .find(|(i, _)| i.process == name && i.recovery_ms.is_none() && i.restarted)
            {
                let ms = Some(inc.1.elapsed().as_secs_f64() * 1e3);
                let inc = &mut inc.0;
                inc.recovery_ms = ms;
                inc.recovered_at_s = Some(self.clock.time_s);
                self.log.log(&name, Event::Recovered { recovery_ms: ms });
            }
            if restarted {
                self.inject
                    .book
                    .on_back(role, &faults::Kind::EXITS, None, self.clock.time_s);
            }
        }
        Ok(())
    }

    pub(super) fn on_plan(&mut self, p: &PlanSample) -> Result<()> {
        self.seen.last_plan = Some(*p);
        let instance = p.header.producer.instance;
        let active = instance == self.health.control.planner_for(p.header.tick);
        self.recorder.plan(p, active);
        if let Some(sw) = self.swaps.current.as_mut()
            && instance == sw.to_instance
        {
            sw.valid_plans += 1;
            sw.last_plan_tick = sw.last_plan_tick.max(Some(p.header.tick));
        }
        if active {
            self.seen.plan_valid_for_s = p.valid_for_s;
            if !self.stopping {
                self.health.deadlines.on_plan(p, self.log);
            }
        }
        Ok(())
    }

    pub(super) fn on_command(&mut self, c: &JointCommand) {
        self.seen.commands += 1;
        self.seen.last_command_tick = self.seen.last_command_tick.max(Some(c.header.tick));
        if !self.stopping {
            self.health.deadlines.on_command(c, self.log);
        }
        let i = &c.header.inputs;
        if i.plan_stamp_ns != 0 {
            self.seen.had_plan = true;
        }
        let dt = self.launch.scenario.sim.dt_s;
        let age_s = c.header.tick.saturating_sub(i.plan_tick) as f64 * dt;
        if self.seen.had_plan && (i.plan_stamp_ns == 0 || age_s > self.seen.plan_valid_for_s + 1e-9)
        {
            self.seen.ticks_without_valid_plan += 1;
        }
        if let Some(first) = self.swaps.current.as_ref().and_then(|sw| {
            crate::swap::commits(
                &sw.progress(),
                c.header.tick,
                i.plan_instance,
                i.plan_stamp_ns != 0,
            )
        }) && let Some(sw) = self.swaps.current.take()
        {
            self.retire_old(sw, first);
        }
    }
}
