//! Setting a run up: its domain, the ports the supervisor watches, the supervisor's state; and
//! taking its figures in at the end.

use super::*;

fn unique_domain() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("r{}x{:08x}", std::process::id(), nanos)
}

/// The stack's iceoryx2 ports, dropped before the domain is cleaned. The streams are watched
/// whole (the largest subscriber buffer the services allow, drained every poll).
pub(super) struct Ports {
    pub(super) status: Inbox<ProcessStatus>,
    /// Read for the log only.
    pub(super) sensors: Inbox<shm_types::SensorSample>,
    pub(super) terrain_patch: Inbox<shm_types::TerrainPatch>,
    pub(super) truth: Inbox<GroundTruth>,
    pub(super) estimate: Inbox<StateEstimate>,
    pub(super) plan: Inbox<PlanSample>,
    pub(super) command: Inbox<JointCommand>,
    pub(super) control: Outbox<Control>,
    pub(super) fault: Outbox<FaultOrder>,
    pub(super) operator: Outbox<OperatorCommand>,
    /// Lockstep runs only.
    pub(super) lockstep: Option<Outbox<LockstepRelease>>,
}

impl Ports {
    /// Each watched service's samples refused for their port (not the run's), and the pids of
    /// the rogue ports not yet said.
    pub(super) fn rogues(&self) -> Vec<(&'static str, u64, Vec<u32>)> {
        fn one<T: shm_types::Sample>(
            service: &'static str,
            inbox: &Inbox<T>,
        ) -> (&'static str, u64, Vec<u32>) {
            (service, inbox.rogue(), inbox.take_rogues())
        }
        vec![
            one("status", &self.status),
            one("sim/sensors", &self.sensors),
            one("sim/terrain_patch", &self.terrain_patch),
            one("sim/ground_truth", &self.truth),
            one("estimator/estimate", &self.estimate),
            one("planner/plan", &self.plan),
            one("vmc/command", &self.command),
        ]
    }
}

pub(super) fn execute(
    args: &RunArgs,
    launch: &Launch,
    record: RecordIo,
    operator: Vec<OperatorCommand>,
) -> Result<SummaryOut> {
    let mode: ClockMode = args.mode.unwrap_or(launch.file.mode.into());
    // The root of the run's trust: its processes are this one's descendants.
    runtime::trust::set_supervisor(std::process::id());
    let domain_name = args.domain.clone().unwrap_or_else(unique_domain);
    // Resources of earlier runs that died (a killed supervisor, a crashed test): remove before
    // starting, this domain's and every abandoned one's.
    for stale in runtime::domain::abandoned_domains() {
        let files = stale.remove_abandoned();
        tracing::info!(
            "supervisor: removed the abandoned domain {} ({files} files)",
            stale.names().domain()
        );
    }
    // Claimed before anything of the run exists: a domain another run is going on in is
    // refused with nothing touched (its owner file, its folder, its files).
    let domain = Domain::new(&domain_name)?;
    domain.claim()?;
    let out_dir = match output_folder(args, launch) {
        Ok(d) => d,
        Err(e) => {
            domain.release();
            return Err(e);
        }
    };
    domain.remove_dead_nodes();
    // Started before any child: if this process is killed, the guard ends the run's processes
    // (stopped ones included) and removes its files.
    let guard = match args.bin_dir.clone().or_else(super::own_dir) {
        Some(dir) => crate::guard::Guard::start(&dir, &domain_name)
            .map_err(|e| {
                tracing::warn!("supervisor: {e:#}; a SIGKILL of the supervisor would leave its run")
            })
            .ok(),
        None => None,
    };

    let _latency = launch.file.cpu_latency_us.and_then(|us| {
        runtime::realtime::CpuLatency::request(us)
            .map_err(|e| tracing::warn!("supervisor: CPU latency of {us} µs not held: {e}"))
            .ok()
    });
    let pace = match mode {
        ClockMode::Lockstep => {
            crate::Pace::resolve(args.pace, launch.file.pace, args.foxglove.is_some())
        }
        ClockMode::Realtime => None,
    };
    let started = Instant::now();
    let mut recorder = (record.open)(&out_dir, launch, true, args.foxglove)?;
    let mut log = EventLog::create(&out_dir, started)?;
    log.names = launch.names.clone();
    log.tap = Some(recorder.event_sink());
    crate::events::warn_of_speed_clamps(launch, &mut log);
    if let Some(addr) = recorder.live_addr() {
        tracing::info!("supervisor: live view on ws://{addr} (Foxglove: Open connection)");
        if args.foxglove_wait {
            tracing::info!("supervisor: waiting for a live client to subscribe to /tf");
            recorder.wait_for_viewer();
        }
    }
    let paced = pace.map_or(String::new(), |x| format!(", paced at {x}× real time"));
    tracing::info!(
        "supervisor: run `{}` in domain {domain_name}, {}{paced}; output in {}",
        launch.file.name,
        mode.as_str(),
        out_dir.display()
    );
    tracing::info!("supervisor: talk to it with `supervisor ctl --domain {domain_name} status`");
    let (result, sup_figures, tallies) = {
        let node = domain.node("supervisor")?;
        // The supervisor's node is the domain's first: it made the global segment.
        domain.restrict_global_segment()?;
        let names = domain.names();
        let me = ProducerId::new(ProducerKind::Supervisor, 0);
        let ports = Ports {
            status: Inbox::new(&node, &names.status(), Qos::STATUS)?.from_stack(),
            sensors: Inbox::polled(&node, &names.sensors(), Qos::SENSORS.watched())?
                .only_from(ProducerKind::Sim),
            terrain_patch: Inbox::polled(&node, &names.terrain_patch(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Sim),
            truth: Inbox::polled(&node, &names.ground_truth(), Qos::RECORDED)?
                .only_from(ProducerKind::Sim),
            estimate: Inbox::polled(&node, &names.estimate(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Estimator),
            plan: Inbox::polled(&node, &names.plan(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Planner),
            command: Inbox::polled(&node, &names.command(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Vmc),
            control: Outbox::new(&node, &names.control(), Qos::CONTROL, me)?,
            fault: Outbox::new(&node, &names.fault(), Qos::CONTROL, me)?,
            operator: Outbox::new(&node, &names.operator(), Qos::CONTROL, me)?,
            lockstep: match mode {
                ClockMode::Lockstep => {
                    Some(Outbox::new(&node, &names.lockstep(), Qos::CONTROL, me)?)
                }
                ClockMode::Realtime => None,
            },
        };
        let ctl = CtlServer::new(&node, &domain)?;
        // Every service is open: the bridge reads from the first tick.
        let bridge = match &launch.file.bridge {
            Some(b) => Some(crate::bridge::Bridge::start(
                launch,
                b,
                &domain_name,
                &out_dir,
            )?),
            None => None,
        };
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("creating the supervisor's wait set: {e:?}"))?;
        let poll = match mode {
            ClockMode::Lockstep => POLL_LOCKSTEP,
            ClockMode::Realtime => POLL,
        };
        let _tick = waitset.attach_interval(poll).map_err(|e| {
            anyhow!("attaching the {poll:?} poll to the supervisor's wait set: {e:?}")
        })?;
        let status = runtime::attach(&waitset, &ports.status)?;
        let exits = crate::children::ExitWatch::new()?;
        let exits_guard = waitset
            .attach_notification(&exits)
            .map_err(|e| anyhow!("attaching the children's exits to the wait set: {e:?}"))?;
        let waits = Waits {
            waitset: &waitset,
            status: WaitSetAttachmentId::from_guard(&status),
            exits: WaitSetAttachmentId::from_guard(&exits_guard),
        };
        let ctx = SpawnContext {
            launch,
            domain: &domain_name,
            mode,
            out_dir: &out_dir,
            exits: &exits,
        };
        let mut sup = Supervisor::new(
            launch,
            &domain,
            &node,
            mode,
            &ctx,
            &ports,
            &waits,
            ctl,
            recorder.as_mut(),
            &mut log,
        );
        sup.operator.recorded = operator;
        let dt_s = launch.scenario.sim.dt_s;
        sup.lockstep.gate = sup
            .lockstep
            .gate
            .take()
            .map(|g| g.paced(pace.map(|x| crate::lockstep::Pace::new(x, dt_s))));
        let outcome = sup.run();
        sup.abandon_checks();
        sup.stopping = true;
        sup.children.stop_all();
        // Final counters arrive with each process's Stopping status.
        let _ = sup.drain();
        if let Some(b) = bridge {
            b.stop(&out_dir);
        }
        let figures = sup.finish();
        (outcome, figures, std::mem::take(&mut sup.tallies))
    };
    let wall = started.elapsed().as_secs_f64();
    domain.remove_dead_nodes();
    if let Err(e) = domain.remove_global_segment() {
        tracing::debug!("supervisor: global segment: {e:#}");
    }
    domain.release();
    if let Some(g) = guard {
        g.dismiss();
    }
    let leftover: Vec<String> = domain
        .leftover_files()
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    let (outcome, reason) = match &result {
        Ok(Ended::Completed) => (Outcome::Completed, String::new()),
        Ok(Ended::Interrupted) => (Outcome::Interrupted, "stopped by a signal".to_owned()),
        Ok(Ended::Stopped) => (
            Outcome::Stopped,
            "stopped by `supervisor ctl stop`".to_owned(),
        ),
        Err(e) => (Outcome::Failed, format!("{e:#}")),
    };
    end_run(
        &mut log,
        "supervisor",
        recorder,
        RunFacts {
            launch,
            mode,
            domain: domain_name,
            out_dir,
            outcome,
            reason,
            wall_time_s: wall,
            leftover_files: leftover,
        },
        sup_figures,
        &tallies,
    )
}

impl<'a> Supervisor<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        launch: &'a Launch,
        domain: &'a Domain,
        node: &'a Node<ipc::Service>,
        mode: ClockMode,
        ctx: &'a SpawnContext<'a>,
        ports: &'a Ports,
        waits: &'a Waits<'a>,
        ctl: CtlServer,
        recorder: &'a mut dyn Recorder,
        log: &'a mut EventLog,
    ) -> Self {
        let specs: Vec<_> = launch
            .processes
            .iter()
            .map(|p| (p.role, p.spec.deadline.clone()))
            .collect();
        let mut faults = launch.file.faults.clone();
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let mut swaps = launch.swaps.clone();
        swaps.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Self {
            launch,
            domain,
            node,
            ctx,
            ports,
            waits,
            woke: Woke::default(),
            recorder,
            tallies: Tallies::default(),
            log,
            mode,
            children: Children::default(),
            incidents: Vec::new(),
            takeovers: 0,
            health: Health {
                deadlines: Deadlines::new(
                    mode == ClockMode::Realtime,
                    launch.scenario.sim.dt_s,
                    launch.planner_period_ticks,
                    &specs,
                ),
                policy: PolicyView::default(),
                control: Control::default(),
                last_control: Instant::now(),
                mode_changes: Vec::new(),
                watchdog_ticks: 0,
                watchdog_active: false,
                planner_period_ticks: launch.planner_period_ticks,
            },
            swaps: Swaps {
                current: None,
                next_instance: 1,
                done: Vec::new(),
                scheduled: swaps,
            },
            inject: Injector {
                scheduled: faults,
                ..Default::default()
            },
            ctl,
            status_line: StatusLine {
                on: std::io::stderr().is_terminal(),
                last: Instant::now(),
            },
            seen: Seen {
                plan_valid_for_s: f64::INFINITY,
                ..Default::default()
            },
            lockstep: LockstepState {
                gate: (mode == ClockMode::Lockstep)
                    .then(|| Gate::new(LOCKSTEP_WINDOW, LOCKSTEP_UNPACED_WINDOW)),
                ..Default::default()
            },
            clock: SimClock::default(),
            stop_requested: false,
            stopping: false,
            deadlock: Default::default(),
            fatal: None,
            checks: Vec::new(),
            operator: Default::default(),
        }
    }

    pub(super) fn finish(&mut self) -> SupervisorFigures {
        if self.status_line.on {
            eprintln!();
        }
        if let Some(sw) = self.swaps.current.take() {
            self.end_swap(
                sw,
                SwapOutcome::RolledBack,
                "the run ended during the swap".into(),
            );
        }
        // The summary names the processes as the launch file does.
        let names = &self.launch.names;
        let name = |key: &str| names.display(key).to_owned();
        let mut restarts = BTreeMap::new();
        for c in &self.children.list {
            *restarts.entry(name(&c.name)).or_insert(0) += c.restarts;
        }
        let deadlines: BTreeMap<_, _> = self
            .health
            .deadlines
            .summary()
            .into_iter()
            .map(|(k, v)| (name(&k), v))
            .collect();
        let mut incidents: Vec<Incident> = std::mem::take(&mut self.incidents)
            .into_iter()
            .map(|(i, _)| i)
            .collect();
        for i in &mut incidents {
            i.process = name(&i.process);
        }
        let mut swaps = std::mem::take(&mut self.swaps.done);
        for s in &mut swaps {
            s.process = name(&s.process);
        }
        let mut faults = self.inject.book.finish();
        for f in &mut faults {
            f.process = name(&f.process);
        }
        SupervisorFigures {
            deadline_misses: deadlines
                .iter()
                .map(|(k, v)| (k.clone(), v.total))
                .collect(),
            deadlines,
            mode_changes: std::mem::take(&mut self.health.mode_changes),
            restarts,
            standby_takeovers: self.takeovers,
            incidents,
            swaps,
            faults,
            ticks_without_valid_plan: self.seen.ticks_without_valid_plan,
            rogue_samples: self
                .ports
                .rogues()
                .into_iter()
                .filter(|(_, n, _)| *n > 0)
                .map(|(service, n, _)| (service.to_owned(), n))
                .collect(),
            commands_seen: self.seen.commands,
            deadlock: self.deadlock.found().map(<[_]>::to_vec),
        }
    }
}
