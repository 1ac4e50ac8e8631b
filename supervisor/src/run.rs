//! `supervisor run`: the life of one run — start the stack in order, watch it (deadlines,
//! crashes, restarts, swaps, ctl requests, scheduled faults), stop it, write the summary.

use results::{
    Incident, McapFigures, ModeChange, Outcome, ProcessCounters, ReplayFigures, Summary,
    SupervisorFigures, SwapOutcome, SwapRecord,
};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{ClockMode, Domain, Inbox, Outbox};
use serde_json::json;
use shm_types::{
    Control, FaultKind, FaultOrder, GroundTruth, JointCommand, LockstepRelease, PlanSample,
    ProcessState, ProcessStatus, ProducerId, ProducerKind, Provenance, StateEstimate, SystemMode,
    WireEnum,
};

use crate::RunArgs;
use crate::children::{AfterExit, Children, Life, SpawnContext};
use crate::ctl::{self, CtlServer, Pending, Request};
use crate::deadlines::Deadlines;
use crate::events::{Event, EventLog};
use crate::faults::{self, FaultBook};
use crate::figures::{CourseMeter, EstimatorMeter, LocomotionMeter};
use crate::latency::LatencyMeter;
use crate::launch::{Fault, HOT_STANDBY, Launch, ResolvedProcess, ResolvedSwap};
use crate::leg_test::LegTestMeter;
use crate::lockstep::{Gate, Marks};
use crate::mcap_log::{self, Logged, McapLog};
use crate::record::{self, TRUTH_FILE, TruthCsv, TruthMeter};
use crate::recording::RecordingErrors;
use crate::replay::{self, ReplayRecorder};
use crate::{latency, leg_test};

mod holds;

use holds::{Action, Busy, PolicyView};

/// Longest wait of the supervisor's loop; a child's exit or a sample wakes it sooner.
const POLL: Duration = Duration::from_millis(5);
/// The same in lockstep, where the sim waits for the supervisor to take its samples in: at
/// 1 ms a window of `LOCKSTEP_WINDOW` ticks keeps the sim going up to 128 × real time.
const POLL_LOCKSTEP: Duration = Duration::from_millis(1);
/// Lockstep: how many ticks the sim may run beyond the samples the supervisor has taken in
/// (within every watched service's subscriber buffer of 256), and how many ticks after the
/// samples that call for it a deadline policy engages.
const LOCKSTEP_WINDOW: u64 = 128;
/// Lockstep, while the sim waits for no command: how far it may run beyond the slowest stage
/// that is up, within the stages' own subscriber buffers (`Qos::CONTROL.buffer`, 16).
const LOCKSTEP_UNPACED_WINDOW: u64 = 8;
/// Realtime: after the sim's last tick, how long the last command may take to come in.
const LAST_COMMAND_WAIT: Duration = Duration::from_millis(200);
/// How often the control sample is repeated (a restarted process reads the last one).
const CONTROL_REPEAT: Duration = Duration::from_millis(500);
/// How often the live status line is redrawn.
const STATUS_LINE_PERIOD: Duration = Duration::from_millis(500);
/// A running process whose heartbeat (every 100 ms) has not come for this long is unresponsive.
const HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(500);
/// How long a rogue publisher stays (its samples go with its port).
const ROGUE_KEEP: Duration = Duration::from_secs(1);

/// Exit codes: 0 the run completed, 1 it failed while running, 2 bad input (nothing started).
pub fn main(args: RunArgs) -> ExitCode {
    let bin_dir = match args.bin_dir.clone().or_else(own_dir) {
        Some(d) => d,
        None => {
            eprintln!("supervisor: cannot find the folder of the process binaries; pass --bin-dir");
            return ExitCode::from(2);
        }
    };
    let launch = match Launch::load(&args.launch, &bin_dir) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("supervisor: refused: {e:#}");
            return ExitCode::from(2);
        }
    };
    exit_with(execute(&args, &launch))
}

/// A run's result as `supervisor run`'s exit code, with the summary's path on stdout.
pub fn exit_with(result: Result<SummaryOut>) -> ExitCode {
    match result {
        Ok(summary) => {
            println!("{}", summary.out_dir.join("summary.json").display());
            if summary.outcome == Outcome::Completed {
                ExitCode::SUCCESS
            } else {
                eprintln!(
                    "supervisor: run {}: {}",
                    summary.outcome.as_str(),
                    summary.reason
                );
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("supervisor: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// The folder of the running binary (the project's binaries are built side by side).
pub fn own_dir() -> Option<PathBuf> {
    std::env::current_exe().ok()?.parent().map(Path::to_owned)
}

fn unique_domain() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("r{}x{:08x}", std::process::id(), nanos)
}

/// A process's counters, summed over its restarts.
#[derive(Clone, Debug, Default)]
pub struct ProcessTally {
    pub counters: ProcessCounters,
    /// The counters of earlier lives (a restarted process counts from zero again).
    carried: Counters,
    current: Counters,
    pid: u64,
}

#[derive(Clone, Copy, Debug, Default)]
struct Counters {
    cycles: u64,
    rejected: u64,
    late: u64,
    faults: u64,
    overruns: u64,
    compute_ns: u64,
}

impl Counters {
    fn of(s: &ProcessStatus) -> Self {
        Self {
            cycles: s.cycles,
            rejected: s.rejected_samples,
            late: s.late_samples,
            faults: s.faults_applied,
            overruns: s.overruns,
            compute_ns: s.total_compute_ns,
        }
    }

    fn plus(self, o: Self) -> Self {
        Self {
            cycles: self.cycles + o.cycles,
            rejected: self.rejected + o.rejected,
            late: self.late + o.late,
            faults: self.faults + o.faults,
            overruns: self.overruns + o.overruns,
            compute_ns: self.compute_ns + o.compute_ns,
        }
    }
}

impl ProcessTally {
    fn update(&mut self, s: &ProcessStatus) {
        if self.pid != 0 && self.pid != s.pid {
            self.carried = self.carried.plus(self.current);
        }
        self.pid = s.pid;
        self.current = Counters::of(s);
        let t = self.carried.plus(self.current);
        let c = &mut self.counters;
        c.cycles = t.cycles;
        c.rejected_samples = t.rejected;
        c.late_samples = t.late;
        c.faults_applied = t.faults;
        c.overruns = t.overruns;
        c.max_compute_us = c.max_compute_us.max(s.max_compute_ns as f64 / 1e3);
        c.mean_compute_us = if t.cycles > 0 {
            t.compute_ns as f64 / t.cycles as f64 / 1e3
        } else {
            0.0
        };
    }
}

/// The stack's iceoryx2 ports, dropped before the domain is cleaned. The streams are watched
/// whole (the largest subscriber buffer the services allow, drained every poll).
struct Ports {
    status: Inbox<ProcessStatus>,
    /// Read for the log only.
    sensors: Inbox<shm_types::SensorSample>,
    terrain_patch: Inbox<shm_types::TerrainPatch>,
    truth: Inbox<GroundTruth>,
    estimate: Inbox<StateEstimate>,
    plan: Inbox<PlanSample>,
    command: Inbox<JointCommand>,
    control: Outbox<Control>,
    fault: Outbox<FaultOrder>,
    /// Lockstep runs only.
    lockstep: Option<Outbox<LockstepRelease>>,
}

enum Ended {
    Completed,
    Interrupted,
    Stopped,
}

/// The run's folder: `--out`, or `runs/<launch name>-<unix time>`; created with its `logs/`.
pub fn output_folder(args: &RunArgs, launch: &Launch) -> Result<PathBuf> {
    let out_dir = match &args.out {
        Some(d) => d.clone(),
        None => {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            PathBuf::from("runs").join(format!("{}-{secs}", launch.file.name))
        }
    };
    std::fs::create_dir_all(out_dir.join("logs"))
        .with_context(|| format!("creating {}", out_dir.display()))?;
    Ok(out_dir)
}

/// The measurements and the recording of a run: every sample of the stack goes through them.
/// None of them can fail the run: a file whose write fails is abandoned and reported
/// ([`RecordingErrors`]); the figures and the fall verdict come from the samples, not from a
/// writer.
pub struct Meters {
    /// The fall verdict, heights, locomotion: from the ground truth.
    truth: TruthMeter,
    truth_csv: TruthCsv,
    estimator: EstimatorMeter,
    course: CourseMeter,
    latency: LatencyMeter,
    tallies: BTreeMap<String, ProcessTally>,
    /// The VMC-against-ID leg test, when the VMC runs it.
    leg_test: Option<LegTestMeter>,
    /// Every sample of the run (`run.mcap`).
    mcap: McapLog,
    /// The 3-D replay (`replay.html`).
    replay: ReplayRecorder,
    pub errors: RecordingErrors,
}

impl Meters {
    /// `threaded_log`: the MCAP log on a writer thread of its own (see [`McapLog::create`]).
    /// Fails only when the run folder's files cannot be created (nothing has started).
    pub fn new(out_dir: &Path, launch: &Launch, threaded_log: bool) -> Result<Self> {
        Ok(Self {
            truth: TruthMeter::new(
                launch.robot.home.trunk_height_m,
                launch.scenario.settle_s,
                LocomotionMeter::new(
                    &launch.scenario,
                    launch.robot.total_mass_kg(),
                    launch.gait_cycle_s,
                ),
            ),
            truth_csv: TruthCsv::create(out_dir)?,
            estimator: EstimatorMeter::new(&launch.estimator_mode, &launch.scenario),
            course: CourseMeter::new(&launch.scenario),
            latency: LatencyMeter::new(),
            mcap: McapLog::create(out_dir, threaded_log)?,
            replay: ReplayRecorder::new(&launch.file.name, &launch.robot, &launch.scenario),
            leg_test: launch
                .leg_test
                .as_ref()
                .and_then(|facts| LegTestMeter::new(facts, &launch.robot)),
            tallies: BTreeMap::new(),
            errors: RecordingErrors::default(),
        })
    }

    /// Logs `sample` in run.mcap.
    pub fn log(&mut self, sample: Logged) {
        let mcap = &mut self.mcap;
        self.errors.write(mcap_log::FILE, || mcap.log(sample));
    }

    pub fn sensors(&mut self, s: shm_types::SensorSample) {
        self.log(Logged::Sensors(s));
    }

    pub fn terrain_patch(&mut self, p: shm_types::TerrainPatch) {
        self.log(Logged::TerrainPatch(Box::new(p)));
    }

    pub fn truth(&mut self, t: &GroundTruth) {
        self.log(Logged::Truth(*t));
        if self.truth.add(t) {
            let csv = &mut self.truth_csv;
            self.errors.write(TRUTH_FILE, || csv.add(t));
        }
        self.latency.add_truth(t);
        if let Some(m) = self.leg_test.as_mut() {
            m.add_truth(t);
        }
        self.replay.add(t);
        self.estimator.add_truth(t);
        self.course.add(t);
    }

    pub fn estimate(&mut self, e: &StateEstimate) {
        self.log(Logged::Estimate(*e));
        self.estimator.add_estimate(e);
        self.course.add_estimate(e);
        self.latency.add_estimate(e);
    }

    /// A plan; `active`: of the planner instance the VMC uses for it.
    pub fn plan(&mut self, p: &PlanSample, active: bool) {
        self.log(Logged::Plan(*p));
        self.latency.add_plan(p);
        if active {
            self.course.add_plan(p);
        }
    }

    pub fn command(&mut self, c: &JointCommand) {
        self.log(Logged::Command(*c));
        self.latency.add_command(c);
    }

    /// A process's status; returns its counters (summed over its restarts).
    pub fn status(&mut self, s: &ProcessStatus) -> Option<&ProcessTally> {
        self.log(Logged::Status(*s));
        let kind = ProducerKind::from_wire(s.header.producer.kind)?;
        let instance = s.header.producer.instance;
        let key = if instance == 0 {
            kind.process_name().to_owned()
        } else {
            format!("{}{instance}", kind.process_name())
        };
        if kind == ProducerKind::Vmc
            && let Some(m) = self.leg_test.as_mut()
        {
            m.add_status(s);
        }
        let f = self.tallies.entry(key).or_default();
        f.update(s);
        Some(f)
    }
}

fn execute(args: &RunArgs, launch: &Launch) -> Result<SummaryOut> {
    let mode: ClockMode = args.mode.unwrap_or(launch.file.mode.into());
    let out_dir = output_folder(args, launch)?;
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
    let domain = Domain::new(&domain_name)?;
    domain.claim()?;
    domain.remove_dead_nodes();

    let _latency = launch.file.cpu_latency_us.and_then(|us| {
        runtime::realtime::CpuLatency::request(us)
            .map_err(|e| tracing::warn!("supervisor: CPU latency of {us} µs not held: {e}"))
            .ok()
    });
    let started = Instant::now();
    let mut meters = Meters::new(&out_dir, launch, true)?;
    let mut log = EventLog::create(&out_dir, started)?;
    tracing::info!(
        "supervisor: run `{}` in domain {domain_name}, {}; output in {}",
        launch.file.name,
        mode.as_str(),
        out_dir.display()
    );
    let (result, sup_figures) = {
        let node = domain.node("supervisor")?;
        let names = domain.names();
        let me = ProducerId::new(ProducerKind::Supervisor, 0);
        let ports = Ports {
            status: Inbox::new(&node, &names.status(), Qos::STATUS)?,
            sensors: Inbox::new(&node, &names.sensors(), Qos::SENSORS.watched())?
                .only_from(ProducerKind::Sim),
            terrain_patch: Inbox::new(&node, &names.terrain_patch(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Sim),
            truth: Inbox::new(&node, &names.ground_truth(), Qos::RECORDED)?
                .only_from(ProducerKind::Sim),
            estimate: Inbox::new(&node, &names.estimate(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Estimator),
            plan: Inbox::new(&node, &names.plan(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Planner),
            command: Inbox::new(&node, &names.command(), Qos::CONTROL.watched())?
                .only_from(ProducerKind::Vmc),
            control: Outbox::new(&node, &names.control(), Qos::CONTROL, me)?,
            fault: Outbox::new(&node, &names.fault(), Qos::CONTROL, me)?,
            lockstep: match mode {
                ClockMode::Lockstep => {
                    Some(Outbox::new(&node, &names.lockstep(), Qos::CONTROL, me)?)
                }
                ClockMode::Realtime => None,
            },
        };
        let ctl = CtlServer::new(&node, &domain)?;
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("{e:?}"))?;
        let poll = match mode {
            ClockMode::Lockstep => POLL_LOCKSTEP,
            ClockMode::Realtime => POLL,
        };
        let _tick = waitset
            .attach_interval(poll)
            .map_err(|e| anyhow!("{e:?}"))?;
        let _status = runtime::attach(&waitset, &ports.status)?;
        let ctx = SpawnContext {
            launch,
            domain: &domain_name,
            mode,
            out_dir: &out_dir,
        };
        let mut sup = Supervisor::new(
            launch,
            &domain,
            &node,
            mode,
            &ctx,
            &ports,
            &waitset,
            ctl,
            &mut meters,
            &mut log,
        );
        let outcome = sup.run();
        sup.stopping = true;
        sup.children.stop_all();
        // Final counters arrive with each process's Stopping status.
        let _ = sup.drain();
        let figures = sup.finish();
        (outcome, figures)
    };
    let wall = started.elapsed().as_secs_f64();
    domain.remove_dead_nodes();
    if let Err(e) = domain.remove_global_segment() {
        tracing::debug!("supervisor: global segment: {e:#}");
    }
    domain.release();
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
    log.log(
        "supervisor",
        Event::RunEnded {
            outcome,
            reason: reason.clone(),
        },
    );
    log.flush();
    write_summary(
        meters,
        RunFacts {
            launch,
            mode,
            domain: domain_name,
            out_dir,
            outcome,
            reason,
            wall_time_s: wall,
            leftover_files: leftover,
            events_write_errors: log.write_errors,
        },
        sup_figures,
    )
}

/// What a run's summary says about the run itself.
pub struct RunFacts<'a> {
    pub launch: &'a Launch,
    pub mode: ClockMode,
    pub domain: String,
    pub out_dir: PathBuf,
    pub outcome: Outcome,
    pub reason: String,
    pub wall_time_s: f64,
    pub leftover_files: Vec<String>,
    /// Writes of events.jsonl that failed.
    pub events_write_errors: u64,
}

/// Finishes the meters and writes `summary.json` and the files beside it.
pub fn write_summary(
    meters: Meters,
    run: RunFacts,
    sup_figures: SupervisorFigures,
) -> Result<SummaryOut> {
    let RunFacts {
        launch,
        mode,
        domain: domain_name,
        out_dir,
        outcome,
        reason,
        wall_time_s: wall,
        leftover_files: leftover,
        events_write_errors,
    } = run;
    let Meters {
        truth,
        truth_csv,
        estimator,
        course,
        latency,
        tallies,
        leg_test,
        mcap,
        replay,
        mut errors,
    } = meters;
    errors.write(TRUTH_FILE, || truth_csv.finish());
    errors.write(record::SERIES_FILE, || truth.write_series(&out_dir));
    let rec = truth.finish();
    let (mcap_messages, mcap_lost, mcap_error) = mcap.finish();
    if let Some(e) = mcap_error {
        errors.failed(mcap_log::FILE, format!("{e:#}"));
    }
    let mut replay_frames = 0;
    errors.write(replay::FILE, || {
        replay.write(&out_dir).map(|n| replay_frames = n)
    });
    errors.write(latency::HISTOGRAM_FILE, || latency.write(&out_dir));
    if let Some(m) = &leg_test {
        errors.write(leg_test::SERIES_FILE, || m.write_series(&out_dir));
    }
    if events_write_errors > 0 {
        errors.failed(
            results::files::EVENTS,
            format!("{events_write_errors} writes failed"),
        );
    }
    let estimator_rejected = tallies
        .get("estimator")
        .map_or(0, |f| f.counters.rejected_samples);
    let estimator = estimator.finish(estimator_rejected);
    let ticks = rec.truth_samples.saturating_sub(1);
    let sim_time_s = ticks as f64 * launch.scenario.sim.dt_s;
    let summary = Summary {
        scenario: launch.scenario.name.clone(),
        launch: launch.path.display().to_string(),
        mode: mode.as_str().to_owned(),
        domain: domain_name.clone(),
        outcome,
        reason,
        sim_time_s,
        wall_time_s: wall,
        ticks,
        real_time_factor: if wall > 0.0 { sim_time_s / wall } else { 0.0 },
        fell: rec.fell,
        fell_at_s: rec.fell_at_s,
        trunk_height_m: rec.trunk_height_m,
        stand_height_m: launch.robot.home.trunk_height_m,
        processes: launch
            .processes
            .iter()
            .map(|p| p.spec.name.clone())
            .collect(),
        rejected_samples: tallies.values().map(|f| f.counters.rejected_samples).sum(),
        late_commands: rec.late_commands,
        watchdog_ticks: rec.watchdog_ticks,
        truth_samples_lost: rec.truth_samples_lost,
        locomotion: rec.locomotion,
        estimator,
        segments: course.segments(),
        lateral_deviation_m: course.lateral_deviation_m(),
        path_tracking: course.path_tracking(),
        planner: course.planner(),
        leg_test: leg_test.as_ref().map(LegTestMeter::finish),
        latency_us: latency.finish(),
        compute_us: latency.compute(),
        supervisor: sup_figures,
        process_counters: tallies
            .iter()
            .map(|(k, v)| (k.clone(), v.counters.clone()))
            .collect(),
        mcap: McapFigures {
            file: mcap_log::FILE.to_owned(),
            messages: mcap_messages
                .into_iter()
                .map(|(k, v)| (k.to_owned(), v))
                .collect(),
            lost: mcap_lost
                .into_iter()
                .map(|(k, v)| (k.to_owned(), v))
                .collect(),
        },
        replay: ReplayFigures {
            file: replay::FILE.to_owned(),
            frames: replay_frames,
        },
        recording: errors.figures(),
        leftover_files: leftover,
    };
    // Where the summary itself cannot be written, stderr has had every error.
    let path = out_dir.join(results::files::SUMMARY);
    if let Err(e) = std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n") {
        eprintln!(
            "supervisor: writing {} failed: {e}; the run {}, fell: {}",
            path.display(),
            summary.outcome.as_str(),
            summary.fell
        );
    }
    Ok(SummaryOut {
        out_dir,
        outcome: summary.outcome,
        reason: summary.reason,
    })
}

pub struct SummaryOut {
    pub out_dir: PathBuf,
    pub outcome: Outcome,
    pub reason: String,
}

/// A hot swap in progress.
struct Swap {
    candidate: usize,
    old: Option<usize>,
    from_instance: u32,
    to_instance: u32,
    config: PathBuf,
    requested: Instant,
    requested_at_s: f64,
    /// Valid plans the candidate has published.
    valid_plans: u64,
    /// Set once the control sample announced the switch.
    switch_tick: Option<u64>,
    answer: Option<Pending>,
    /// The newest tick the candidate planned (lockstep waits for it to catch up before the
    /// switch).
    last_plan_tick: Option<u64>,
}

/// The watching part of a run.
struct Supervisor<'a> {
    launch: &'a Launch,
    domain: &'a Domain,
    node: &'a Node<ipc::Service>,
    faults: FaultBook,
    /// Stalled children: (index, when to continue, fault record).
    stalled: Vec<(usize, Instant, usize)>,
    last_estimate: Option<StateEstimate>,
    last_plan: Option<PlanSample>,
    /// Rejections of the supervisor's own inboxes already attributed (estimate, plan, command).
    rejected_seen: [u64; 3],
    /// Each estimator instance's rejected count at its last status.
    estimator_rejected: BTreeMap<u32, u64>,
    /// Rogue publishers, kept a while so their samples are read before the port goes.
    rogues: Vec<(Instant, Box<dyn std::any::Any>)>,
    /// Commands beyond the drives' torque limit (the sim refuses them too).
    commands_over_limit: u64,
    /// Set while the children are being stopped: outputs missing then are no misses.
    stopping: bool,
    ctx: &'a SpawnContext<'a>,
    ports: &'a Ports,
    waitset: &'a WaitSet<ipc::Service>,
    ctl: CtlServer,
    meters: &'a mut Meters,
    log: &'a mut EventLog,
    children: Children,
    deadlines: Deadlines,
    control: Control,
    last_control: Instant,
    swap: Option<Swap>,
    next_instance: u32,
    swaps_done: Vec<SwapRecord>,
    /// With the instant each was detected.
    incidents: Vec<(Incident, Instant)>,
    mode_changes: Vec<ModeChange>,
    scheduled_faults: Vec<crate::launch::ScheduledFault>,
    scheduled_swaps: Vec<ResolvedSwap>,
    /// Kills the supervisor sent: (child index, when), for the detection time.
    kills: Vec<(usize, Instant)>,
    /// Hot-standby takeovers so far.
    takeovers: u64,
    sim_finished: bool,
    /// When the sim said it finished, and the tick of the newest command seen: the run ends
    /// once the last tick's command is in too (or a lockstep wait after the sim finished).
    finished_at: Option<Instant>,
    last_command_tick: Option<u64>,
    stop_requested: bool,
    /// Sim time of the newest truth, s, and its tick.
    sim_time_s: f64,
    sim_tick: u64,
    watchdog_ticks: u64,
    watchdog_active: bool,
    had_plan: bool,
    ticks_without_valid_plan: u64,
    commands_seen: u64,
    plan_valid_for_s: f64,
    last_status_line: Instant,
    status_line: bool,
    /// A reason to end the run as failed.
    fatal: Option<String>,
    mode: ClockMode,
    /// Lockstep: the clock gate, and what the last drain had seen.
    gate: Option<Gate>,
    marks: Marks,
    /// Lockstep: what the supervisor does at each hold, by the tick it lands at.
    actions: BTreeMap<u64, Vec<Action>>,
    /// Lockstep: the hold being acted at, and what must finish before it is lifted.
    acted_at: Option<u64>,
    busy: Vec<Busy>,
    /// The deadline policies and the sim's watchdog as the mode sees them (lockstep: as of a
    /// window before the last hold).
    policy: PolicyView,
    /// Every change of the sim's watchdog (tick, on), for lockstep's view of it.
    watchdog_flips: Vec<(u64, bool)>,
    /// Policy changes already given a hold (per source: estimator, planner, VMC, watchdog).
    flips_seen: [usize; 4],
}

impl<'a> Supervisor<'a> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        launch: &'a Launch,
        domain: &'a Domain,
        node: &'a Node<ipc::Service>,
        mode: ClockMode,
        ctx: &'a SpawnContext<'a>,
        ports: &'a Ports,
        waitset: &'a WaitSet<ipc::Service>,
        ctl: CtlServer,
        meters: &'a mut Meters,
        log: &'a mut EventLog,
    ) -> Self {
        let specs: Vec<_> = launch
            .processes
            .iter()
            .map(|p| (p.spec.name.clone(), p.spec.deadline.clone()))
            .collect();
        let mut faults = launch.file.faults.clone();
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let mut swaps = launch.swaps.clone();
        swaps.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Self {
            launch,
            domain,
            node,
            faults: FaultBook::default(),
            stalled: Vec::new(),
            last_estimate: None,
            last_plan: None,
            rejected_seen: [0; 3],
            estimator_rejected: BTreeMap::new(),
            rogues: Vec::new(),
            commands_over_limit: 0,
            stopping: false,
            ctx,
            ports,
            waitset,
            ctl,
            meters,
            log,
            children: Children::default(),
            deadlines: Deadlines::new(
                mode == ClockMode::Realtime,
                launch.scenario.sim.dt_s,
                launch.planner_period_ticks,
                &specs,
            ),
            control: Control::default(),
            last_control: Instant::now(),
            swap: None,
            next_instance: 1,
            swaps_done: Vec::new(),
            incidents: Vec::new(),
            mode_changes: Vec::new(),
            scheduled_faults: faults,
            scheduled_swaps: swaps,
            kills: Vec::new(),
            takeovers: 0,
            sim_finished: false,
            finished_at: None,
            last_command_tick: None,
            stop_requested: false,
            sim_time_s: 0.0,
            sim_tick: 0,
            watchdog_ticks: 0,
            watchdog_active: false,
            had_plan: false,
            ticks_without_valid_plan: 0,
            commands_seen: 0,
            plan_valid_for_s: f64::INFINITY,
            last_status_line: Instant::now(),
            status_line: std::io::stderr().is_terminal(),
            fatal: None,
            mode,
            gate: (mode == ClockMode::Lockstep)
                .then(|| Gate::new(LOCKSTEP_WINDOW, LOCKSTEP_UNPACED_WINDOW)),
            marks: Marks::default(),
            actions: BTreeMap::new(),
            acted_at: None,
            busy: Vec::new(),
            policy: PolicyView::default(),
            watchdog_flips: Vec::new(),
            flips_seen: [0; 4],
        }
    }

    fn finish(&mut self) -> SupervisorFigures {
        if self.status_line {
            eprintln!();
        }
        if let Some(sw) = self.swap.take() {
            self.end_swap(
                sw,
                SwapOutcome::RolledBack,
                "the run ended during the swap".into(),
            );
        }
        let mut restarts = BTreeMap::new();
        for c in &self.children.list {
            *restarts.entry(c.name.clone()).or_insert(0) += c.restarts;
        }
        let deadlines = self.deadlines.summary();
        SupervisorFigures {
            deadline_misses: deadlines
                .iter()
                .map(|(k, v)| (k.clone(), v.total))
                .collect(),
            deadlines,
            mode_changes: std::mem::take(&mut self.mode_changes),
            restarts,
            standby_takeovers: self.takeovers,
            incidents: std::mem::take(&mut self.incidents)
                .into_iter()
                .map(|(i, _)| i)
                .collect(),
            swaps: std::mem::take(&mut self.swaps_done),
            faults: self.faults.finish(),
            ticks_without_valid_plan: self.ticks_without_valid_plan,
            commands_seen: self.commands_seen,
        }
    }

    /// Waits one poll period (or until a child exits or a status arrives); false on a
    /// termination request to the supervisor.
    fn wait(&self) -> Result<bool> {
        let guards: Vec<_> = self
            .children
            .pidfds()
            .filter_map(|fd| self.waitset.attach_notification(fd).ok())
            .collect();
        let r = self
            .waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| anyhow!("{e:?}"))?;
        drop(guards);
        Ok(!matches!(r, WaitSetRunResult::TerminationRequest))
    }

    fn run(&mut self) -> Result<Ended> {
        // A launch without a planner: nobody waits for plans.
        self.control
            .set_down(ProducerKind::Planner, !self.has_planner());
        self.publish_control()?;
        self.schedule_lockstep();
        let ready_timeout = Duration::from_secs_f64(self.launch.file.ready_timeout_s);
        let instances = self
            .launch
            .processes
            .iter()
            .flat_map(|p| (0..=u32::from(p.spec.standby)).map(move |i| (p, i)));
        for (p, instance) in instances {
            let index = self.children.spawn(self.ctx, p, instance, instance > 0)?;
            let deadline = Instant::now() + ready_timeout;
            while self.children.list[index].life != Life::Up {
                if !self.wait()? {
                    return Ok(Ended::Interrupted);
                }
                self.drain()?;
                if let Some(e) = self.children.reap().first() {
                    bail!(
                        "process `{}` exited while starting ({}); see {}",
                        p.spec.name,
                        e.status,
                        self.children.list[e.index]
                            .log_path(self.ctx.out_dir)
                            .display()
                    );
                }
                if Instant::now() > deadline {
                    bail!(
                        "process `{}` did not become ready within {} s (see {})",
                        p.spec.name,
                        self.launch.file.ready_timeout_s,
                        self.children.list[index]
                            .log_path(self.ctx.out_dir)
                            .display()
                    );
                }
            }
            tracing::info!("supervisor: {} ready", p.spec.name);
            self.log.log(
                &p.spec.name,
                Event::Ready {
                    pid: self.children.list[index].pid,
                    instance,
                },
            );
        }
        let wall_limit = Duration::from_secs_f64(
            self.launch
                .file
                .wall_timeout_s
                .unwrap_or(60.0 + 20.0 * self.launch.scenario.duration_s),
        );
        let started = Instant::now();
        let last_tick = self.launch.scenario.ticks();
        loop {
            if !self.wait()? {
                return Ok(Ended::Interrupted);
            }
            self.drain()?;
            self.handle_exits()?;
            if let Some(reason) = self.fatal.take() {
                bail!(reason);
            }
            self.watch_faults();
            self.restart_due()?;
            self.update_mode()?;
            self.scheduled()?;
            self.serve_ctl()?;
            self.step_swap()?;
            self.step_lockstep()?;
            self.children.enforce_grace();
            self.draw_status_line();
            if self.stop_requested {
                return Ok(Ended::Stopped);
            }
            // The sim finishes right after publishing the last tick's sensors: the command the
            // controllers compute from them is still on its way. In lockstep it comes for as
            // long as the VMC is up; in real time it may be late.
            let last_command_in = self.last_command_tick.is_some_and(|k| k >= last_tick)
                || match self.mode {
                    ClockMode::Lockstep => !self.commands_expected(),
                    ClockMode::Realtime => self
                        .finished_at
                        .is_some_and(|at| at.elapsed() >= LAST_COMMAND_WAIT),
                };
            // The end is the sim's clock's: its last tick's ground truth is in.
            let done = self.sim_finished
                && last_command_in
                && self.marks.truth.is_some_and(|k| k >= last_tick);
            if done {
                return Ok(Ended::Completed);
            }
            if started.elapsed() > wall_limit {
                bail!(
                    "the scenario did not finish within the wall-clock limit of {} s",
                    wall_limit.as_secs_f64()
                );
            }
        }
    }

    /// Takes in everything pending.
    fn drain(&mut self) -> Result<()> {
        self.ports.status.clear_events();
        while let Some(r) = self.ports.status.receive()? {
            if let runtime::Received::Valid(s) = r {
                self.on_status(&s)?;
            }
        }
        self.ports.sensors.clear_events();
        while let Some(r) = self.ports.sensors.receive()? {
            if let runtime::Received::Valid(s) = r {
                self.meters.sensors(s);
            }
        }
        self.ports.terrain_patch.clear_events();
        while let Some(r) = self.ports.terrain_patch.receive()? {
            if let runtime::Received::Valid(p) = r {
                self.meters.terrain_patch(p);
            }
        }
        while let Some(r) = self.ports.truth.receive()? {
            if let runtime::Received::Valid(t) = r {
                self.meters.truth(&t);
                self.sim_time_s = t.header.sim_time_s;
                self.sim_tick = t.header.tick;
                self.marks.truth = Some(t.header.tick);
                self.log.sim_time_s = self.sim_time_s;
                let watchdog = t.watchdog_ticks > self.watchdog_ticks;
                if watchdog != self.watchdog_active {
                    self.watchdog_flips.push((t.header.tick, watchdog));
                }
                self.watchdog_active = watchdog;
                self.watchdog_ticks = t.watchdog_ticks;
            }
        }
        while let Some(r) = self.ports.estimate.receive()? {
            if r.producer().map(|p| p.instance) == Some(self.control.active_estimator) {
                self.marks.estimate = self.marks.estimate.max(r.done_tick());
            }
            if let runtime::Received::Valid(e) = r {
                self.meters.estimate(&e);
                self.last_estimate = Some(e);
                if !self.stopping {
                    self.deadlines.on_estimate(&e, self.log);
                }
            }
        }
        while let Some(r) = self.ports.plan.receive()? {
            if let Some(p) = r.producer()
                && p.instance == self.control.active_planner
            {
                self.marks.plan = self.marks.plan.max(r.done_tick());
            }
            if let runtime::Received::Valid(p) = r {
                self.on_plan(&p)?;
            }
        }
        let limit = self.launch.robot.joints.torque_limit_nm;
        while let Some(r) = self.ports.command.receive()? {
            self.marks.command = self.marks.command.max(r.done_tick());
            if let runtime::Received::Valid(c) = r {
                self.meters.command(&c);
                if c.torque_nm.iter().any(|t| t.abs() > limit) {
                    self.commands_over_limit += 1;
                    continue;
                }
                self.on_command(&c);
            }
        }
        for (file, message) in self.meters.errors.take_unreported() {
            self.log
                .log("supervisor", Event::RecordingError { file, message });
        }
        Ok(())
    }

    fn on_status(&mut self, s: &ProcessStatus) -> Result<()> {
        let Some(f) = self.meters.status(s) else {
            return Ok(());
        };
        let (rejected, applied) = (f.counters.rejected_samples, f.counters.faults_applied);
        let Some(kind) = ProducerKind::from_wire(s.header.producer.kind) else {
            return Ok(());
        };
        let state = ProcessState::from_wire(s.state);
        if kind == ProducerKind::Sim && state == Some(ProcessState::Finished) {
            self.sim_finished = true;
            self.finished_at.get_or_insert_with(Instant::now);
        }
        let instance = s.header.producer.instance;
        // A standby's (or a swap candidate's) counters are not the active process's.
        let active = instance == self.active_instance(kind.process_name());
        if active {
            self.faults.on_applied(kind.process_name(), applied);
        }
        if kind == ProducerKind::Estimator {
            // Samples of the sim's streams the active estimator refused: a rogue on the
            // sensors (a standby refuses the same ones).
            let seen = self.estimator_rejected.entry(instance).or_default();
            let delta = rejected.saturating_sub(*seen);
            *seen = rejected;
            if active {
                self.faults.on_rejected("sim", delta, self.sim_time_s);
            }
        }
        let Some(index) = self.children.by_pid(s.pid) else {
            return Ok(());
        };
        let c = &mut self.children.list[index];
        c.last_heard = Instant::now();
        if c.unresponsive {
            c.unresponsive = false;
            let name = c.name.clone();
            self.log.log(&name, Event::Responsive { pid: s.pid as u32 });
        }
        let c = &mut self.children.list[index];
        if matches!(c.life, Life::Starting { .. })
            && matches!(state, Some(ProcessState::Ready | ProcessState::Running))
        {
            c.life = Life::Up;
        }
        if state == Some(ProcessState::Running) && !c.running {
            c.running = true;
            let name = c.name.clone();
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
                inc.recovered_at_s = Some(self.sim_time_s);
                self.log.log(&name, Event::Recovered { recovery_ms: ms });
            }
            if restarted {
                self.faults
                    .on_back(&name, &["kill", "terminate"], None, self.sim_time_s);
            }
        }
        Ok(())
    }

    fn on_plan(&mut self, p: &PlanSample) -> Result<()> {
        self.last_plan = Some(*p);
        let instance = p.header.producer.instance;
        let active = instance == self.control.planner_for(p.header.tick);
        self.meters.plan(p, active);
        if let Some(sw) = self.swap.as_mut()
            && instance == sw.to_instance
        {
            sw.valid_plans += 1;
            sw.last_plan_tick = sw.last_plan_tick.max(Some(p.header.tick));
        }
        if active {
            self.plan_valid_for_s = p.valid_for_s;
            if !self.stopping {
                self.deadlines.on_plan(p, self.log);
            }
        }
        Ok(())
    }

    fn on_command(&mut self, c: &JointCommand) {
        self.commands_seen += 1;
        self.last_command_tick = self.last_command_tick.max(Some(c.header.tick));
        if !self.stopping {
            self.deadlines.on_command(c, self.log);
        }
        let i = &c.header.inputs;
        if i.plan_stamp_ns != 0 {
            self.had_plan = true;
        }
        let dt = self.launch.scenario.sim.dt_s;
        let age_s = c.header.tick.saturating_sub(i.plan_tick) as f64 * dt;
        if self.had_plan && (i.plan_stamp_ns == 0 || age_s > self.plan_valid_for_s + 1e-9) {
            self.ticks_without_valid_plan += 1;
        }
        if let Some(sw) = self.swap.as_mut()
            && sw.switch_tick.is_some()
            && i.plan_instance == sw.to_instance
            && i.plan_stamp_ns != 0
        {
            sw.switch_tick = Some(
                sw.switch_tick
                    .map_or(c.header.tick, |t| t.min(c.header.tick)),
            );
            if let Some(sw) = self.swap.take() {
                self.retire_old(sw, c.header.tick);
            }
        }
    }

    /// Children that exited: log, clean their iceoryx2 resources, apply the restart policy.
    fn handle_exits(&mut self) -> Result<()> {
        let exits = self.children.reap();
        if exits.is_empty() {
            return Ok(());
        }
        // Per exit: the detection time (from the kill the supervisor sent, if it sent one) and,
        // the robot first, a dead active VMC's standby taking over before anything else.
        let mut detections = Vec::with_capacity(exits.len());
        let mut takeovers = Vec::with_capacity(exits.len());
        for e in &exits {
            let detection_ms = self.kills.iter().position(|(i, _)| *i == e.index).map(|k| {
                let sent = self.kills.remove(k).1;
                e.seen.saturating_duration_since(sent).as_secs_f64() * 1e3
            });
            let c = &self.children.list[e.index];
            let (name, instance) = (c.name.clone(), c.instance);
            let takeover = if !e.requested && instance == self.active_instance(&name) {
                self.take_over_from_the_dead(&name, instance, detection_ms)?
            } else {
                None
            };
            detections.push(detection_ms);
            takeovers.push(takeover);
        }
        let removed = self.ctx_domain_cleanup();
        for ((e, detection_ms), takeover) in exits.into_iter().zip(detections).zip(takeovers) {
            let name = self.children.list[e.index].name.clone();
            let instance = self.children.list[e.index].instance;
            let cause = describe(e.status);
            if e.requested {
                self.log.log(
                    &name,
                    Event::Stopped {
                        instance,
                        status: cause,
                    },
                );
                continue;
            }
            self.faults.on_exit(&name, e.seen, self.sim_time_s);
            // Driven on by the standby: the fault is recovered at the takeover.
            if let Some((t, _)) = takeover {
                self.faults.on_back(&name, &["kill", "terminate"], None, t);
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
            if self.swap.as_ref().is_some_and(|s| s.candidate == e.index) {
                if let Some(sw) = self.swap.take() {
                    self.end_swap(
                        sw,
                        SwapOutcome::RolledBack,
                        format!("the new {name} exited ({cause})"),
                    );
                }
                continue;
            }
            if name == "sim" {
                self.fatal = Some(format!(
                    "the sim exited ({cause}): the robot's world is gone, so the run ends; see {}",
                    self.children.list[e.index]
                        .log_path(self.ctx.out_dir)
                        .display()
                ));
                return Ok(());
            }
            let decision = self.children.after_exit(e.index, e.status, self.sim_time_s);
            let restarted = matches!(decision, AfterExit::Restart(_));
            let by_standby = takeover;
            self.incidents.push((
                Incident {
                    process: name.clone(),
                    cause: cause.clone(),
                    detected_at_s: self.sim_time_s,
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
                    if let Some(g) = &self.gate {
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
                AfterExit::Stay => {
                    self.fatal = Some(format!(
                        "process `{name}` exited ({cause}) and its restart policy does not restart it"
                    ));
                }
                AfterExit::Exhausted => {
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
    fn take_over_from_the_dead(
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
        match name {
            "vmc" => self.control.active_vmc = instance,
            "estimator" => self.control.active_estimator = instance,
            _ => return Ok(None),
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
        let t = self.sim_time_s;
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
    fn active_instance(&self, name: &str) -> u32 {
        match name {
            "planner" => self.control.active_planner,
            "vmc" => self.control.active_vmc,
            "estimator" => self.control.active_estimator,
            _ => 0,
        }
    }

    fn ctx_domain_cleanup(&self) -> usize {
        self.domain.remove_dead_nodes()
    }

    /// Realtime: restarts whose backoff is over (lockstep restarts at a hold,
    /// [`Action::Restart`]).
    fn restart_due(&mut self) -> Result<()> {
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
    fn restart(&mut self, index: usize) -> Result<()> {
        let name = self.children.list[index].name.clone();
        let instance = self.children.list[index].instance;
        // A VMC or estimator restarted while its standby is the active one is the new standby:
        // the stage's tracking goes on with the active one.
        let standby =
            HOT_STANDBY.contains(&name.as_str()) && instance != self.active_instance(&name);
        self.children
            .respawn(index, self.ctx, standby, self.sim_time_s)?;
        if !standby && let Some(stage) = self.deadlines.stage_mut(&name) {
            stage.restart();
        }
        if name == "planner" {
            self.deadlines.planner_changed();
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

    /// Whether the current process called `name` is up (not dead, not restarting, and in real
    /// time not unresponsive: in lockstep a live process that is slow or stalled is waited
    /// for, and only its death counts).
    fn is_running(&self, name: &str) -> bool {
        self.in_use(name)
            .is_some_and(|i| self.is_up(&self.children.list[i]))
    }

    fn is_up(&self, c: &crate::children::Child) -> bool {
        c.life == Life::Up && (self.mode == ClockMode::Lockstep || !c.unresponsive)
    }

    fn has_planner(&self) -> bool {
        self.launch
            .processes
            .iter()
            .any(|p| p.spec.name == "planner")
    }

    /// Lockstep: whether the sim waits for a command every tick (the VMC and the estimate it
    /// needs are up).
    fn commands_expected(&self) -> bool {
        !self.control.is_down(ProducerKind::Vmc) && !self.control.is_down(ProducerKind::Estimator)
    }

    /// The child the run uses for `name`: for the planner the active instance (not a swap's
    /// candidate).
    fn in_use(&self, name: &str) -> Option<usize> {
        match name {
            "planner" | "vmc" | "estimator" => {
                self.children.instance(name, self.active_instance(name))
            }
            _ => self.children.current(name),
        }
    }

    /// Detection and recovery of the injected faults; heartbeats; stalls to end.
    fn watch_faults(&mut self) {
        let t = self.sim_time_s;
        for process in self.deadlines.on_clock(self.sim_tick, self.log) {
            self.faults.on_silent(process, t);
        }
        let notes = self.deadlines.take_notes();
        self.faults.on_misses(&notes, t);
        let rejected = [
            self.ports.estimate.rejected(),
            self.ports.plan.rejected(),
            self.ports.command.rejected() + self.commands_over_limit,
        ];
        for (i, process) in ["estimator", "planner", "vmc"].into_iter().enumerate() {
            let delta = rejected[i].saturating_sub(self.rejected_seen[i]);
            self.faults.on_rejected(process, delta, t);
            let on_time = self.deadlines.stage(process).and_then(|s| s.last_on_time);
            self.faults
                .on_back(process, &["delay", "drop", "stall"], on_time, t);
        }
        self.rejected_seen = rejected;
        for process in ["estimator", "planner", "vmc", "sim"] {
            self.faults
                .on_back(process, &["corrupt", "rogue"], Some(self.sim_tick), t);
        }
        let now = Instant::now();
        self.rogues.retain(|(until, _)| now < *until);
        let mut i = 0;
        while i < self.stalled.len() {
            let (index, until, record) = self.stalled[i];
            if now < until {
                i += 1;
                continue;
            }
            self.stalled.remove(i);
            self.children.signal(index, libc::SIGCONT);
            if let Some(r) = self.faults.records.get_mut(record) {
                r.to_tick = self.sim_tick;
            }
            let name = self.children.list[index].name.clone();
            self.log.log(
                &name,
                Event::FaultEnded {
                    fault: "stall".into(),
                },
            );
        }
        for c in &mut self.children.list {
            if c.life == Life::Up
                && c.running
                && !c.unresponsive
                && c.last_heard.elapsed() > HEARTBEAT_TIMEOUT
            {
                c.unresponsive = true;
                let name = c.name.clone();
                self.log.log(
                    &name,
                    Event::Unresponsive {
                        silent_ms: c.last_heard.elapsed().as_secs_f64() * 1e3,
                    },
                );
                self.faults.on_silent(&name, t);
            }
        }
    }

    /// The system mode from the deadlines' policies and the processes that are down, and which
    /// stages are down; published on a change (in lockstep a policy changes the mode only at a
    /// hold, [`PolicyView`]).
    fn update_mode(&mut self) -> Result<()> {
        if self.mode == ClockMode::Realtime {
            let engaged =
                |s: &Option<crate::deadlines::Stage>| s.as_ref().is_some_and(|s| s.engaged);
            self.policy = PolicyView {
                estimator: engaged(&self.deadlines.estimator),
                planner: engaged(&self.deadlines.planner),
                vmc: engaged(&self.deadlines.vmc),
                watchdog: self.watchdog_active,
            };
        }
        let p = self.policy;
        let (estimator, vmc, planner) = (
            self.is_running("estimator"),
            self.is_running("vmc"),
            !self.has_planner() || self.is_running("planner"),
        );
        let mode = if p.estimator || !estimator {
            SystemMode::SafeStand
        } else if p.vmc || !vmc || p.watchdog {
            SystemMode::Watchdog
        } else if p.planner || !planner {
            SystemMode::HoldPlan
        } else {
            SystemMode::Nominal
        };
        let mut next = self.control;
        next.mode = mode.to_wire();
        next.set_down(ProducerKind::Estimator, !estimator);
        next.set_down(ProducerKind::Vmc, !vmc);
        next.set_down(ProducerKind::Planner, !planner);
        let old = SystemMode::from_wire(self.control.mode).unwrap_or_default();
        if mode != old {
            self.mode_changes.push(ModeChange {
                at_s: self.sim_time_s,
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
        if next != self.control {
            self.control = next;
            self.publish_control()?;
        } else if self.last_control.elapsed() >= CONTROL_REPEAT {
            self.repeat_control()?;
        }
        Ok(())
    }

    /// Publishes a changed control: it applies from the hold the stack is at (lockstep), at
    /// once otherwise.
    fn publish_control(&mut self) -> Result<()> {
        self.control.from_tick = self.gate.as_ref().and_then(Gate::reached).unwrap_or(0);
        self.repeat_control()
    }

    /// Publishes the control as it is (a restarted process reads the last one).
    fn repeat_control(&mut self) -> Result<()> {
        self.last_control = Instant::now();
        let mut c = self.control;
        c.header = self
            .ports
            .control
            .header(self.sim_tick, self.sim_time_s, Provenance::default());
        self.ports.control.publish(c)?;
        c.header.stamp_ns = shm_types::monotonic_ns();
        self.meters.log(Logged::Control(c));
        Ok(())
    }

    /// Realtime: scheduled faults and swaps whose sim time has come (lockstep gives them holds,
    /// [`Supervisor::schedule_lockstep`]).
    fn scheduled(&mut self) -> Result<()> {
        if self.mode == ClockMode::Lockstep {
            return Ok(());
        }
        while self
            .scheduled_faults
            .first()
            .is_some_and(|f| f.at_s <= self.sim_time_s)
        {
            let f = self.scheduled_faults.remove(0);
            if let Err(e) = self.inject(&f.process, f.fault) {
                self.log.log(
                    &f.process,
                    Event::FaultRefused {
                        reason: format!("{e:#}"),
                    },
                );
            }
        }
        while self
            .scheduled_swaps
            .first()
            .is_some_and(|s| s.at_s <= self.sim_time_s)
        {
            let s = self.scheduled_swaps.remove(0);
            if let Err(e) = self.begin_swap(&s.process, s.config.clone(), s.program.clone(), None) {
                self.log.log(
                    &s.process,
                    Event::SwapRefused {
                        reason: format!("{e:#}"),
                    },
                );
            }
        }
        Ok(())
    }

    /// Injects `fault` into the current process `process`.
    fn inject(&mut self, process: &str, fault: Fault) -> Result<()> {
        let index = self
            .in_use(process)
            .with_context(|| format!("no running process `{process}`"))?;
        let instance = self.children.list[index].instance;
        let pid = self.children.list[index].pid;
        // Faults on outputs start a few ticks ahead, so the order is there before its tick; in
        // lockstep at the hold's tick (the stack waits between two ticks).
        let hold = self.gate.as_ref().and_then(Gate::reached);
        let from_tick = hold.unwrap_or(self.sim_tick + 2 * self.launch.planner_period_ticks.max(5));
        let role = self.children.list[index].spec.role;
        let order = |kind: FaultKind, ticks: u64, delay_us: u64| FaultOrder {
            target: ProducerId::new(role.kind(), instance),
            kind: kind.to_wire(),
            from_tick,
            ticks,
            delay_us,
            ..Default::default()
        };
        let now_tick = hold.unwrap_or(self.sim_tick);
        let (o, window) = match fault {
            Fault::Kill { sigterm } => {
                let sig = if sigterm {
                    libc::SIGTERM
                } else {
                    libc::SIGKILL
                };
                if !self.children.signal(index, sig) {
                    bail!("`{process}` is not running");
                }
                self.kills.push((index, Instant::now()));
                if hold.is_some() {
                    self.busy.push(Busy::Exit(index));
                }
                (None, (now_tick, now_tick))
            }
            Fault::Stall { duration_ms } => {
                if !self.children.signal(index, libc::SIGSTOP) {
                    bail!("`{process}` is not running");
                }
                let until = Instant::now() + Duration::from_secs_f64(duration_ms / 1000.0);
                self.stalled.push((index, until, self.faults.records.len()));
                (None, (now_tick, u64::MAX))
            }
            Fault::Rogue { samples } => {
                self.rogue(process, samples)?;
                (None, (now_tick, now_tick))
            }
            Fault::Delay { delay_ms, ticks } => (
                Some(order(FaultKind::Delay, ticks, (delay_ms * 1e3) as u64)),
                (from_tick, from_tick + ticks),
            ),
            Fault::Drop { ticks } => (
                Some(order(FaultKind::Drop, ticks, 0)),
                (from_tick, from_tick + ticks),
            ),
            Fault::Corrupt { ticks, value } => {
                let mut o = order(FaultKind::Corrupt, ticks, 0);
                o.corruption = shm_types::Corruption::from(value).to_wire();
                (Some(o), (from_tick, from_tick + ticks))
            }
        };
        if let Some(mut o) = o {
            o.header =
                self.ports
                    .fault
                    .header(self.sim_tick, self.sim_time_s, Provenance::default());
            self.ports.fault.publish(o)?;
            o.header.stamp_ns = shm_types::monotonic_ns();
            self.meters.log(Logged::Fault(o));
        }
        let applied = self
            .meters
            .tallies
            .get(process)
            .map_or(0, |f| f.counters.faults_applied);
        let mut record =
            faults::Entry::new(fault.name(), process, self.sim_time_s, window, applied);
        if window.1 > window.0 && window.1 != u64::MAX {
            record.start_s = window.0 as f64 * self.launch.scenario.sim.dt_s;
        }
        self.faults.add(record);
        self.log.log(
            process,
            Event::FaultInjected {
                fault: format!("{fault:?}"),
                pid,
                from_tick: window.0,
            },
        );
        Ok(())
    }

    fn keep_rogue<T: 'static>(&mut self, port: T) {
        self.rogues
            .push((Instant::now() + ROGUE_KEEP, Box::new(port)));
    }

    /// A rogue publisher on `process`'s output service: plausible samples from a producer that
    /// is not `process`, which every consumer must refuse.
    fn rogue(&mut self, process: &str, samples: u32) -> Result<()> {
        let names = self.domain.names();
        let me = ProducerId::new(ProducerKind::Unknown, 666);
        let node = self.node;
        match process {
            "estimator" => {
                let out = Outbox::<StateEstimate>::new(node, &names.estimate(), Qos::CONTROL, me)?;
                let mut e = self.last_estimate.unwrap_or_default();
                e.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
                e.position_m[0] += 1.0;
                for _ in 0..samples {
                    out.publish(e)?;
                }
                self.keep_rogue(out);
            }
            "planner" => {
                let out = Outbox::<PlanSample>::new(node, &names.plan(), Qos::CONTROL, me)?;
                let mut p = self.last_plan.unwrap_or_default();
                p.forward_mps = 1.0;
                for _ in 0..samples {
                    out.publish(p)?;
                }
                self.keep_rogue(out);
            }
            "vmc" => {
                let out = Outbox::<JointCommand>::new(node, &names.command(), Qos::CONTROL, me)?;
                let mut c = JointCommand::default();
                c.header.tick = self.sim_tick + 1;
                for _ in 0..samples {
                    out.publish(c)?;
                }
                self.keep_rogue(out);
            }
            _ => {
                let out = Outbox::<shm_types::SensorSample>::new(
                    node,
                    &names.sensors(),
                    Qos::SENSORS,
                    me,
                )?;
                let mut s = shm_types::SensorSample::default();
                s.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
                for _ in 0..samples {
                    out.publish(s)?;
                }
                self.keep_rogue(out);
            }
        }
        Ok(())
    }

    fn serve_ctl(&mut self) -> Result<()> {
        while let Some((request, pending)) = self.ctl.next()? {
            match request {
                Request::Status => {
                    let text = self.status_json().to_string();
                    ctl::answer(pending, true, &text);
                }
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
                    let base = self.launch.path.parent().unwrap_or(Path::new("."));
                    let checked = crate::launch::resolve_swap(
                        &process,
                        Path::new(&config),
                        program.as_deref(),
                        base,
                        &self.launch.bin_dir,
                    );
                    match checked {
                        Ok((config, program)) if self.gate.is_some() => {
                            let at = self.next_free_hold();
                            self.at_hold(
                                at,
                                Action::Swap {
                                    process,
                                    config,
                                    program,
                                    answer: Some(pending),
                                },
                            );
                        }
                        Ok((config, program)) => {
                            if let Err(e) =
                                self.begin_swap(&process, config, program, Some(pending))
                            {
                                tracing::warn!("supervisor: swap refused: {e:#}");
                            }
                        }
                        Err(e) => ctl::answer(pending, false, &format!("refused: {e:#}")),
                    }
                }
                Request::Inject { process, fault_ron } => {
                    let parsed: Result<Fault, _> = ron::from_str(&fault_ron);
                    match parsed {
                        Ok(fault) if self.gate.is_some() => {
                            let at = self.next_free_hold();
                            self.at_hold(
                                at,
                                Action::Fault {
                                    process,
                                    fault,
                                    answer: Some(pending),
                                },
                            );
                        }
                        Ok(f) => match self.inject(&process, f) {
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

    fn status_json(&self) -> serde_json::Value {
        let processes: Vec<_> = self
            .children
            .list
            .iter()
            .filter(|c| c.is_alive() || matches!(c.life, Life::Backoff { .. }))
            .map(|c| {
                json!({
                    "name": c.name, "instance": c.instance, "pid": c.pid,
                    "life": format!("{:?}", c.life).split([' ', '{']).next().unwrap_or("").to_owned(),
                    "running": c.running, "restarts": c.restarts,
                })
            })
            .collect();
        json!({
            "sim_time_s": self.sim_time_s,
            "tick": self.sim_tick,
            "wall_s": self.log.wall_s(),
            "mode": SystemMode::from_wire(self.control.mode).unwrap_or_default().name(),
            "active_planner": self.control.active_planner,
            "swap_in_progress": self.swap.is_some(),
            "lockstep_complete_through": self.gate.as_ref().and_then(Gate::complete_through),
            "deadline_misses": self.deadlines.summary().iter().map(|(k, v)| (k.clone(), v.total)).collect::<BTreeMap<_, _>>(),
            "processes": processes,
        })
    }

    /// Starts a hot swap of `process` to `config`; `answer` is answered when it ends.
    fn begin_swap(
        &mut self,
        process: &str,
        config: PathBuf,
        program: Option<PathBuf>,
        answer: Option<Pending>,
    ) -> Result<()> {
        let refuse = |answer: Option<Pending>, why: String| {
            if let Some(a) = answer {
                ctl::answer(a, false, &why);
            }
            anyhow!(why)
        };
        if self.swap.is_some() {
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
        let to_instance = self.next_instance;
        self.next_instance += 1;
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
        self.swap = Some(Swap {
            candidate,
            old: Some(old),
            from_instance,
            to_instance,
            config,
            requested: Instant::now(),
            requested_at_s: self.sim_time_s,
            valid_plans: 0,
            switch_tick: None,
            answer,
            last_plan_tick: None,
        });
        if let Some(hold) = self.gate.as_ref().and_then(Gate::reached) {
            // Lockstep: the stack waits for the candidate to be ready, and switches at the first
            // plan boundary after its warm-up (every valid plan counted by then).
            self.busy.push(Busy::Up(candidate));
            let period = self.launch.planner_period_ticks.max(1);
            let at = (hold + self.warmup_plans() * period).div_ceil(period) * period;
            self.at_hold(at, Action::SwapCheckpoint);
        }
        Ok(())
    }

    /// Advances the swap in progress: warm-up, the switch at a tick boundary, rollback on
    /// timeout.
    fn step_swap(&mut self) -> Result<()> {
        let warmup_plans = self.warmup_plans();
        let Some(sw) = self.swap.as_mut() else {
            return Ok(());
        };
        let timeout = Duration::from_secs_f64(self.launch.file.ready_timeout_s);
        let period = self.launch.planner_period_ticks;
        let candidate_up = self.children.list[sw.candidate].life == Life::Up;
        let realtime = self.mode == ClockMode::Realtime;
        if sw.switch_tick.is_none() {
            // Lockstep switches at a hold ([`Action::SwapCheckpoint`]).
            if realtime && candidate_up && sw.valid_plans >= warmup_plans {
                // The switch falls on a plan boundary a period ahead of the newest tick seen.
                let at = (self.sim_tick / period + 2) * period;
                sw.switch_tick = Some(at);
                self.control.previous_planner = sw.from_instance;
                self.control.active_planner = sw.to_instance;
                self.control.active_from_tick = at;
                self.log.log(
                    "planner",
                    Event::SwapSwitching {
                        at_tick: at,
                        warmup_plans: sw.valid_plans,
                    },
                );
                self.deadlines.planner_changed();
                self.publish_control()?;
            } else if sw.requested.elapsed() > timeout && (realtime || !candidate_up) {
                let why = if candidate_up {
                    format!(
                        "the new planner published {} valid plans of the {warmup_plans} of its warm-up within {} s",
                        sw.valid_plans,
                        timeout.as_secs_f64()
                    )
                } else {
                    format!(
                        "the new planner did not become ready within {} s",
                        timeout.as_secs_f64()
                    )
                };
                if let Some(sw) = self.swap.take() {
                    self.children.request_stop(sw.candidate);
                    self.end_swap(sw, SwapOutcome::RolledBack, why);
                }
            }
        }
        Ok(())
    }

    /// Valid plans a swap's candidate must publish before the switch.
    fn warmup_plans(&self) -> u64 {
        let period = self.launch.planner_period_ticks;
        ((self.launch.file.swap_warmup_s / (period as f64 * self.launch.scenario.sim.dt_s)).ceil()
            as u64)
            .max(1)
    }

    /// The VMC used the new planner's plan: stop the old one.
    fn retire_old(&mut self, sw: Swap, first_tick: u64) {
        if let Some(old) = sw.old {
            self.children.request_stop(old);
        }
        let mut sw = sw;
        sw.switch_tick = Some(first_tick);
        self.end_swap(sw, SwapOutcome::Completed, String::new());
    }

    fn end_swap(&mut self, sw: Swap, outcome: SwapOutcome, reason: String) {
        let ms = sw.requested.elapsed().as_secs_f64() * 1e3;
        let completed = outcome == SwapOutcome::Completed;
        self.log.log(
            "planner",
            Event::SwapEnded {
                outcome,
                to_instance: sw.to_instance,
                first_tick: sw.switch_tick,
                ms,
                reason: reason.clone(),
            },
        );
        if !completed && self.control.active_planner == sw.to_instance {
            self.control.active_planner = sw.from_instance;
            self.control.active_from_tick = 0;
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
        self.swaps_done.push(SwapRecord {
            process: "planner".into(),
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

    /// `sim 12.3 s | RTF 2.1 | 1000 Hz | misses 0 | mode nominal | restarts 0` on a terminal.
    fn draw_status_line(&mut self) {
        if !self.status_line || self.last_status_line.elapsed() < STATUS_LINE_PERIOD {
            return;
        }
        let wall = self.log.wall_s();
        let misses: u64 = self.deadlines.summary().values().map(|m| m.total).sum();
        let restarts: u32 = self.children.list.iter().map(|c| c.restarts).sum();
        let rate = self.sim_tick as f64 / wall.max(1e-9);
        eprint!(
            "\r\x1b[2Ksim {:7.2} s | RTF {:5.2} | {:6.0} Hz | misses {} | mode {} | restarts {}",
            self.sim_time_s,
            self.sim_time_s / wall.max(1e-9),
            rate,
            misses,
            SystemMode::from_wire(self.control.mode)
                .unwrap_or_default()
                .name(),
            restarts
        );
        self.last_status_line = Instant::now();
    }
}

/// "exit code 2", "signal 9 (SIGKILL)".
fn describe(status: std::process::ExitStatus) -> String {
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
