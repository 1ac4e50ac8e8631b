//! `supervisor run`: the life of one run.

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{ClockMode, Domain, Inbox};
use serde::Serialize;
use shm_types::{GroundTruth, ProcessState, ProcessStatus, ProducerKind, WireEnum};

use crate::RunArgs;
use crate::figures::{
    CourseMeter, EstimatorFigures, EstimatorMeter, Locomotion, LocomotionMeter, PathTracking,
    PlannerFigures, Segment,
};
use crate::latency::{LatencyMeter, Percentiles};
use crate::launch::{Launch, ResolvedProcess};
use crate::record::{RecordFigures, Recorder};

/// How often the supervisor drains its inboxes and checks its children.
const POLL: Duration = Duration::from_millis(5);
/// How long a process gets to exit after SIGTERM before SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(3);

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
    match execute(&args, &launch) {
        Ok(summary) => {
            println!("{}", summary.out_dir.join("summary.json").display());
            if summary.outcome == "completed" {
                ExitCode::SUCCESS
            } else {
                eprintln!("supervisor: run {}: {}", summary.outcome, summary.reason);
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("supervisor: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn own_dir() -> Option<PathBuf> {
    std::env::current_exe().ok()?.parent().map(Path::to_owned)
}

fn unique_domain() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("r{}x{:08x}", std::process::id(), nanos)
}

/// A started process.
struct Running {
    name: String,
    child: Child,
}

fn kind_of(name: &str) -> ProducerKind {
    match name {
        "sim" => ProducerKind::Sim,
        "estimator" => ProducerKind::Estimator,
        "planner" => ProducerKind::Planner,
        _ => ProducerKind::Vmc,
    }
}

/// Counters last reported by a process.
#[derive(Clone, Debug, Default, Serialize)]
struct ProcessFigures {
    cycles: u64,
    rejected_samples: u64,
    late_samples: u64,
    mean_compute_us: f64,
    max_compute_us: f64,
}

/// `summary.json`.
#[derive(Debug, Serialize)]
struct Summary {
    scenario: String,
    launch: String,
    mode: &'static str,
    domain: String,
    outcome: &'static str,
    reason: String,
    sim_time_s: f64,
    wall_time_s: f64,
    ticks: u64,
    real_time_factor: f64,
    fell: bool,
    fell_at_s: Option<f64>,
    trunk_height_m: Option<crate::record::Stats>,
    stand_height_m: f64,
    processes: Vec<String>,
    rejected_samples: u64,
    late_commands: u64,
    watchdog_ticks: u64,
    truth_samples_lost: u64,
    /// Velocity, attitude, distance, CoT (eq. 37), dynamic stability (eq. 38) over the
    /// scenario's measurement window; flattened into the summary.
    #[serde(flatten)]
    locomotion: Option<Locomotion>,
    /// The state estimate against the ground truth.
    estimator: Option<EstimatorFigures>,
    /// Mean forward velocity per stretch of a sloped course.
    #[serde(skip_serializing_if = "Option::is_none")]
    segments: Option<Vec<Segment>>,
    /// Largest lateral distance from where the measurement window began, m.
    lateral_deviation_m: f64,
    /// Tracking of the scenario's path.
    #[serde(skip_serializing_if = "Option::is_none")]
    path_tracking: Option<PathTracking>,
    /// What the planner planned (S_TCI, planned speed).
    planner: Option<PlannerFigures>,
    /// Per-hop latency from the samples' stamps, µs (sampled streams).
    latency_us: BTreeMap<String, Percentiles>,
    process_figures: BTreeMap<String, ProcessFigures>,
    leftover_files: Vec<String>,
}

/// The stack's iceoryx2 ports, dropped before the domain is cleaned.
struct Ports {
    status: Inbox<ProcessStatus>,
    truth: Inbox<GroundTruth>,
    /// Sampled (a small buffer, drained every poll): enough for the estimator's error figures.
    estimate: Inbox<shm_types::StateEstimate>,
    /// Sampled likewise: what the planner planned.
    plan: Inbox<shm_types::PlanSample>,
    /// Sampled likewise: the commands' provenance for the latency figures.
    command: Inbox<shm_types::JointCommand>,
}

fn execute(args: &RunArgs, launch: &Launch) -> Result<SummaryOut> {
    let mode: ClockMode = args.mode.unwrap_or(launch.file.mode.into());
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

    let mut recorder = Recorder::new(
        &out_dir,
        launch.robot.home.trunk_height_m,
        launch.scenario.settle_s,
        LocomotionMeter::new(
            &launch.scenario,
            launch.robot.total_mass_kg(),
            launch.gait_cycle_s,
        ),
    )?;
    let mut estimator_meter = EstimatorMeter::new(&launch.estimator_mode, &launch.scenario);
    let mut course = CourseMeter::new(&launch.scenario);
    let mut latency = LatencyMeter::new();
    let mut children: Vec<Running> = Vec::new();
    let mut figures: BTreeMap<String, ProcessFigures> = BTreeMap::new();
    let started = Instant::now();
    let result = {
        let node = domain.node("supervisor")?;
        let ports = Ports {
            status: Inbox::new(&node, &domain.names().status(), Qos::RECORDED)?,
            truth: Inbox::new(&node, &domain.names().ground_truth(), Qos::RECORDED)?,
            estimate: Inbox::new(&node, &domain.names().estimate(), Qos::CONTROL)?,
            plan: Inbox::new(&node, &domain.names().plan(), Qos::CONTROL)?,
            command: Inbox::new(&node, &domain.names().command(), Qos::CONTROL)?,
        };
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("{e:?}"))?;
        let _tick = waitset
            .attach_interval(POLL)
            .map_err(|e| anyhow!("{e:?}"))?;
        let mut watch = Watch {
            waitset: &waitset,
            ports: &ports,
            recorder: &mut recorder,
            estimator: &mut estimator_meter,
            course: &mut course,
            latency: &mut latency,
            figures: &mut figures,
            sim_finished: false,
            ready: Vec::new(),
        };
        let outcome = start_and_run(
            launch,
            &domain_name,
            mode,
            &out_dir,
            &mut children,
            &mut watch,
        );
        stop_all(&mut children);
        // Final counters arrive with each process's Stopping status.
        let _ = watch.drain();
        outcome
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
    let rec = recorder.finish()?;
    let (outcome, reason) = match &result {
        Ok(Ended::Completed) => ("completed", String::new()),
        Ok(Ended::Interrupted) => ("interrupted", "stopped by a signal".to_owned()),
        Err(e) => ("failed", format!("{e:#}")),
    };
    let estimator_rejected = figures.get("estimator").map_or(0, |f| f.rejected_samples);
    let estimator = estimator_meter.finish(estimator_rejected);
    let summary = summarize(
        launch,
        mode,
        &domain_name,
        outcome,
        reason,
        wall,
        rec,
        estimator,
        &course,
        &latency,
        figures,
        leftover,
    );
    let path = out_dir.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(SummaryOut {
        out_dir,
        outcome: summary.outcome,
        reason: summary.reason,
    })
}

struct SummaryOut {
    out_dir: PathBuf,
    outcome: &'static str,
    reason: String,
}

#[allow(clippy::too_many_arguments)]
fn summarize(
    launch: &Launch,
    mode: ClockMode,
    domain: &str,
    outcome: &'static str,
    reason: String,
    wall_time_s: f64,
    rec: RecordFigures,
    estimator: Option<EstimatorFigures>,
    course: &CourseMeter,
    latency: &LatencyMeter,
    figures: BTreeMap<String, ProcessFigures>,
    leftover_files: Vec<String>,
) -> Summary {
    let ticks = rec.truth_samples.saturating_sub(1);
    let sim_time_s = ticks as f64 * launch.scenario.sim.dt_s;
    Summary {
        scenario: launch.scenario.name.clone(),
        launch: launch.path.display().to_string(),
        mode: mode.as_str(),
        domain: domain.to_owned(),
        outcome,
        reason,
        sim_time_s,
        wall_time_s,
        ticks,
        real_time_factor: if wall_time_s > 0.0 {
            sim_time_s / wall_time_s
        } else {
            0.0
        },
        fell: rec.fell,
        fell_at_s: rec.fell_at_s,
        trunk_height_m: rec.trunk_height_m,
        stand_height_m: launch.robot.home.trunk_height_m,
        processes: launch
            .processes
            .iter()
            .map(|p| p.spec.name.clone())
            .collect(),
        rejected_samples: figures.values().map(|f| f.rejected_samples).sum(),
        late_commands: rec.late_commands,
        watchdog_ticks: rec.watchdog_ticks,
        truth_samples_lost: rec.truth_samples_lost,
        locomotion: rec.locomotion,
        estimator,
        segments: course.segments(),
        lateral_deviation_m: course.lateral_deviation_m(),
        path_tracking: course.path_tracking(),
        planner: course.planner(),
        latency_us: latency.finish(),
        process_figures: figures,
        leftover_files,
    }
}

enum Ended {
    Completed,
    Interrupted,
}

/// What the supervisor watches while the stack runs.
struct Watch<'a> {
    waitset: &'a WaitSet<ipc::Service>,
    ports: &'a Ports,
    recorder: &'a mut Recorder,
    estimator: &'a mut EstimatorMeter,
    course: &'a mut CourseMeter,
    latency: &'a mut LatencyMeter,
    figures: &'a mut BTreeMap<String, ProcessFigures>,
    sim_finished: bool,
    ready: Vec<ProducerKind>,
}

impl Watch<'_> {
    /// Waits one poll period; false on a termination request to the supervisor.
    fn wait(&self) -> Result<bool> {
        let r = self
            .waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| anyhow!("{e:?}"))?;
        Ok(!matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ))
    }

    /// Takes in everything pending.
    fn drain(&mut self) -> Result<()> {
        self.ports.status.clear_events();
        while let Some(r) = self.ports.status.receive()? {
            let runtime::Received::Valid(s) = r else {
                continue;
            };
            let Some(kind) = ProducerKind::from_wire(s.header.producer.kind) else {
                continue;
            };
            let state = ProcessState::from_wire(s.state);
            if !self.ready.contains(&kind) {
                self.ready.push(kind);
            }
            if kind == ProducerKind::Sim && state == Some(ProcessState::Finished) {
                self.sim_finished = true;
            }
            let f = self
                .figures
                .entry(kind.process_name().to_owned())
                .or_default();
            f.cycles = s.cycles;
            f.rejected_samples = s.rejected_samples;
            f.late_samples = s.late_samples;
            f.max_compute_us = s.max_compute_ns as f64 / 1e3;
            f.mean_compute_us = if s.cycles > 0 {
                s.total_compute_ns as f64 / s.cycles as f64 / 1e3
            } else {
                0.0
            };
        }
        while let Some(r) = self.ports.truth.receive()? {
            if let runtime::Received::Valid(t) = r {
                self.recorder.add(&t)?;
                self.estimator.add_truth(&t);
                self.course.add(&t);
            }
        }
        while let Some(r) = self.ports.estimate.receive()? {
            if let runtime::Received::Valid(e) = r {
                self.estimator.add_estimate(&e);
                self.latency.add_estimate(&e);
            }
        }
        while let Some(r) = self.ports.command.receive()? {
            if let runtime::Received::Valid(c) = r {
                self.latency.add_command(&c);
            }
        }
        while let Some(r) = self.ports.plan.receive()? {
            if let runtime::Received::Valid(p) = r {
                self.course.add_plan(&p);
            }
        }
        Ok(())
    }
}

fn start_and_run(
    launch: &Launch,
    domain: &str,
    mode: ClockMode,
    out_dir: &Path,
    children: &mut Vec<Running>,
    watch: &mut Watch,
) -> Result<Ended> {
    let ready_timeout = Duration::from_secs_f64(launch.file.ready_timeout_s);
    for p in &launch.processes {
        let child = spawn(p, launch, domain, mode, out_dir)?;
        let kind = kind_of(&p.spec.name);
        children.push(Running {
            name: p.spec.name.clone(),
            child,
        });
        let deadline = Instant::now() + ready_timeout;
        while !watch.ready.contains(&kind) {
            if !watch.wait()? {
                return Ok(Ended::Interrupted);
            }
            watch.drain()?;
            check_children(children, out_dir)?;
            if Instant::now() > deadline {
                bail!(
                    "process `{}` did not become ready within {} s (see {})",
                    p.spec.name,
                    launch.file.ready_timeout_s,
                    out_dir
                        .join("logs")
                        .join(format!("{}.log", p.spec.name))
                        .display()
                );
            }
        }
        tracing::info!("supervisor: {} ready", p.spec.name);
    }
    let wall_limit = Duration::from_secs_f64(
        launch
            .file
            .wall_timeout_s
            .unwrap_or(60.0 + 20.0 * launch.scenario.duration_s),
    );
    let started = Instant::now();
    let last_tick = launch.scenario.ticks();
    loop {
        if !watch.wait()? {
            return Ok(Ended::Interrupted);
        }
        watch.drain()?;
        let done = watch.sim_finished
            && watch
                .recorder
                .last()
                .is_some_and(|t| t.header.tick >= last_tick);
        if done {
            return Ok(Ended::Completed);
        }
        check_children(children, out_dir)?;
        if started.elapsed() > wall_limit {
            bail!(
                "the scenario did not finish within the wall-clock limit of {} s",
                wall_limit.as_secs_f64()
            );
        }
    }
}

fn spawn(
    p: &ResolvedProcess,
    launch: &Launch,
    domain: &str,
    mode: ClockMode,
    out_dir: &Path,
) -> Result<Child> {
    let log_path = out_dir.join("logs").join(format!("{}.log", p.spec.name));
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("creating {}", log_path.display()))?;
    let mut cmd = Command::new(&p.program);
    cmd.arg("--domain")
        .arg(domain)
        .arg("--robot")
        .arg(&launch.robot_path)
        .arg("--scenario")
        .arg(&launch.scenario_path)
        .arg("--mode")
        .arg(mode.as_str());
    if let Some(c) = &p.config {
        cmd.arg("--config").arg(c);
    }
    if let Some(prio) = p.spec.rt.priority {
        cmd.arg("--rt-priority").arg(prio.to_string());
    }
    if let Some(cpu) = p.spec.rt.cpu {
        cmd.arg("--cpu").arg(cpu.to_string());
    }
    if p.spec.rt.lock_memory {
        cmd.arg("--lock-memory");
    }
    cmd.args(&p.spec.args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    // SAFETY: prctl is async-signal-safe; it runs in the child between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // The child gets SIGTERM when the supervisor dies, however it dies.
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.spawn()
        .with_context(|| format!("starting `{}` ({})", p.spec.name, p.program.display()))
}

/// Fails when a child has exited.
fn check_children(children: &mut [Running], out_dir: &Path) -> Result<()> {
    for c in children.iter_mut() {
        if let Some(status) = c.child.try_wait()? {
            bail!(
                "process `{}` exited unexpectedly ({status}); see {}",
                c.name,
                out_dir
                    .join("logs")
                    .join(format!("{}.log", c.name))
                    .display()
            );
        }
    }
    Ok(())
}

/// Stops the children in reverse start order: SIGTERM, then SIGKILL after a grace period.
fn stop_all(children: &mut Vec<Running>) {
    while let Some(mut c) = children.pop() {
        if matches!(c.child.try_wait(), Ok(Some(_))) {
            continue;
        }
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe { libc::kill(c.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + STOP_GRACE;
        loop {
            match c.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(2));
                }
                _ => {
                    tracing::warn!("supervisor: {} ignored SIGTERM; killing it", c.name);
                    let _ = c.child.kill();
                    let _ = c.child.wait();
                    break;
                }
            }
        }
    }
}
