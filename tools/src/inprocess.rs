//! `supervisor run --in-process LAUNCH`: the stack's own libraries in one process, in lockstep,
//! for sweeps and long studies. Each tick does what the processes do, in the order lockstep
//! gives them — the sim's ground truth, terrain patch and sensors; the estimator's estimate; the
//! planner's plan when one is due; the VMC's command; the sim's step — through the same library
//! nodes the processes drive (`EstimatorNode`, `PlannerNode`, `VmcNode`, `sim::Drives`), so its
//! truth.csv is the multi-process run's, byte for byte (tests/tests/lockstep.rs). It writes the
//! same run folder through the same meters.
//!
//! What only processes can do is refused: faults, swaps, hot standbys, a program of the
//! launch file's own (`command:`), the leg test, real time.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use estimator::{EstimatorConfig, EstimatorNode};
use planner::{PlannerConfig, PlannerNode};
use shm_types::{
    Control, ControlMode, GroundTruth, Header, JointCommand, PlanSample, ProcessState,
    ProcessStatus, ProducerId, ProducerKind, Provenance, SensorSample, StateEstimate, TerrainPatch,
    WireEnum, monotonic_ns,
};
use sim::{Drives, Simulation};
use vmc::{VmcConfig, VmcNode};

use results::{Outcome, SupervisorFigures};
use supervisor::RunArgs;
use supervisor::events::{Event, EventLog};
use supervisor::launch::Launch;
use supervisor::run::{Meters, RunFacts, SummaryOut, end_run, output_folder};

/// `tools in-process LAUNCH` (`supervisor run --in-process LAUNCH`). Exit codes as
/// `supervisor run`'s: 0 the run completed, 1 it failed, 2 bad input (nothing started).
pub fn main(args: RunArgs) -> std::process::ExitCode {
    use std::process::ExitCode;
    let launch = match supervisor::run::load_launch(&args) {
        Ok(l) => l,
        Err(code) => return code,
    };
    if let Some(why) = refusal(&launch, args.mode.unwrap_or(launch.file.mode.into())) {
        eprintln!("supervisor: refused: {}: {why}", launch.path.display());
        return ExitCode::from(2);
    }
    supervisor::run::exit_with(execute(&args, &launch))
}

/// Why `launch` cannot run in one process, naming the launch file's field.
pub fn refusal(launch: &Launch, mode: runtime::ClockMode) -> Option<String> {
    if mode != runtime::ClockMode::Lockstep {
        return Some("mode: the in-process runner runs lockstep only".into());
    }
    if !launch.file.faults.is_empty() {
        return Some("faults: faults need the processes (signals, shared memory)".into());
    }
    if !launch.swaps.is_empty() {
        return Some("swaps: a hot swap needs the processes".into());
    }
    if launch.leg_test.is_some() {
        return Some("processes: the leg test runs as processes only".into());
    }
    for (i, p) in launch.processes.iter().enumerate() {
        if p.spec.standby {
            return Some(format!(
                "processes[{i}].standby: a hot standby needs processes"
            ));
        }
        if p.spec.command.is_some() {
            return Some(format!(
                "processes[{i}].command: the in-process runner runs the project's own libraries, not `{}`",
                p.spec.command.as_deref().unwrap_or_default()
            ));
        }
        if !p.spec.args.is_empty() {
            return Some(format!(
                "processes[{i}].args: extra arguments are for processes"
            ));
        }
    }
    None
}

fn config_of<'a>(launch: &'a Launch, name: &str) -> Option<&'a std::path::Path> {
    launch
        .processes
        .iter()
        .find(|p| p.spec.name == name)
        .and_then(|p| p.config.as_deref())
}

/// Stamps a sample as the process `kind` would publish it.
fn stamped<T: shm_types::Sample>(mut sample: T, kind: ProducerKind, compute_ns: u64) -> T {
    let h = sample.header_mut();
    h.producer = ProducerId::new(kind, 0);
    h.stamp_ns = monotonic_ns();
    h.set_compute_ns(compute_ns);
    sample
}

/// A sample for the run's meters.
#[allow(clippy::large_enum_variant)] // by value into a batch: no allocation per sample
enum Sample {
    Truth(GroundTruth),
    Patch(Box<TerrainPatch>),
    Sensors(SensorSample),
    Estimate(StateEstimate),
    Plan(PlanSample),
    Command(JointCommand),
    Status(ProcessStatus),
}

/// Samples handed to the recording thread at once.
const BATCH: usize = 512;

/// The meters on a thread of their own (the loop's other core): the loop hands them its
/// samples in batches, in order, as the supervisor's inboxes would.
struct Recording {
    batch: Vec<Sample>,
    tx: crossbeam::channel::Sender<Vec<Sample>>,
    thread: std::thread::JoinHandle<Result<Meters>>,
}

impl Recording {
    fn start(mut meters: Meters) -> Result<Self> {
        let (tx, rx) = crossbeam::channel::unbounded::<Vec<Sample>>();
        let thread = std::thread::Builder::new().name("record".into()).spawn(
            move || -> Result<Meters> {
                for batch in rx {
                    for s in batch {
                        match s {
                            Sample::Truth(t) => meters.truth(&t),
                            Sample::Patch(p) => meters.terrain_patch(*p),
                            Sample::Sensors(x) => meters.sensors(x),
                            Sample::Estimate(e) => meters.estimate(&e),
                            Sample::Plan(p) => meters.plan(&p, true),
                            Sample::Command(c) => meters.command(&c),
                            Sample::Status(x) => {
                                meters.status(&x);
                            }
                        }
                    }
                }
                Ok(meters)
            },
        )?;
        Ok(Self {
            batch: Vec::with_capacity(BATCH),
            tx,
            thread,
        })
    }

    fn add(&mut self, s: Sample) {
        self.batch.push(s);
        if self.batch.len() >= BATCH {
            let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH));
            // A send fails only once the thread has ended on an error, which `finish` returns.
            let _ = self.tx.send(batch);
        }
    }

    fn finish(self) -> Result<Meters> {
        let _ = self.tx.send(self.batch);
        drop(self.tx);
        match self.thread.join() {
            Ok(r) => r,
            Err(_) => bail!("the recording thread panicked"),
        }
    }
}

/// One stage's cycles and compute time, reported at the end as its process would.
#[derive(Default)]
struct Stage {
    cycles: u64,
    total_ns: u64,
    max_ns: u64,
}

impl Stage {
    fn add(&mut self, ns: u64) {
        self.cycles += 1;
        self.total_ns += ns;
        self.max_ns = self.max_ns.max(ns);
    }

    fn status(&self, kind: ProducerKind, rejected: u64, late: u64) -> ProcessStatus {
        let mut s = ProcessStatus {
            state: ProcessState::Stopping.to_wire(),
            pid: u64::from(std::process::id()),
            cycles: self.cycles,
            rejected_samples: rejected,
            late_samples: late,
            max_compute_ns: self.max_ns,
            total_compute_ns: self.total_ns,
            ..Default::default()
        };
        s.header = Header::new(0, 0.0, ProducerId::new(kind, 0), Provenance::default());
        s
    }
}

pub fn execute(args: &RunArgs, launch: &Launch) -> Result<SummaryOut> {
    let mode = args.mode.unwrap_or(launch.file.mode.into());
    if let Some(why) = refusal(launch, mode) {
        bail!("{}: {why}", launch.path.display());
    }
    let out_dir = output_folder(args, launch)?;
    let started = Instant::now();
    // The recording thread writes the MCAP log itself: with a writer thread beside it, the
    // run had three busy threads on a machine of two CPUs.
    let fresh = Meters::new(&out_dir, launch, false, args.foxglove)?;
    let tap = fresh.event_tap();
    let mut meters = Recording::start(fresh)?;
    let mut log = EventLog::create(&out_dir, started)?;
    log.tap = Some(tap);
    supervisor::events::warn_of_speed_clamps(launch, &mut log);
    let (robot, scenario) = (&launch.robot, &launch.scenario);
    let load_err = |what: &str| format!("{}: the {what}'s config", launch.path.display());
    let est_path = config_of(launch, "estimator")
        .with_context(|| format!("{}: no estimator config", launch.path.display()))?;
    let est_cfg = EstimatorConfig::load(est_path).with_context(|| load_err("estimator"))?;
    let mut estimator = EstimatorNode::new(est_cfg, robot, scenario)
        .map_err(|e| anyhow::anyhow!("{}: {e}", est_path.display()))?;
    let mut planner = match config_of(launch, "planner") {
        Some(p) => Some(PlannerNode::new(
            PlannerConfig::load(p).with_context(|| load_err("planner"))?,
            scenario,
        )),
        None => None,
    };
    let vmc_path = config_of(launch, "vmc")
        .with_context(|| format!("{}: no vmc config", launch.path.display()))?;
    let mut vmc = VmcNode::new(
        VmcConfig::load(vmc_path).with_context(|| load_err("vmc"))?,
        robot,
    );
    // The control a multi-process run's supervisor publishes before anything starts.
    let mut control = Control::default();
    control.set_down(ProducerKind::Planner, planner.is_none());
    let truth_mode = estimator.mode() == estimator::EstimatorMode::Truth;

    let mut sim = Simulation::new(robot, scenario);
    let dt = scenario.sim.dt_s;
    let mut drives = Drives::new((scenario.sim.watchdog_s / dt).ceil() as u64);
    let patch_period = scenario.sim.patch_period_ticks();
    let limit = robot.joints.torque_limits_nm();
    let (mut sim_stage, mut est_stage, mut plan_stage, mut vmc_stage) = (
        Stage::default(),
        Stage::default(),
        Stage::default(),
        Stage::default(),
    );
    let (mut applied, mut last_cycle_ns) = ((0u64, 0u64), 0u64);
    let (mut late, mut refused, mut commands) = (0u64, 0u64, 0u64);
    log.log(
        "in-process",
        Event::Ready {
            pid: std::process::id(),
            instance: 0,
        },
    );
    loop {
        let k = sim.tick();
        let t = sim.time_s();
        let sim_started = Instant::now();
        let mut truth = sim.ground_truth();
        truth.header = Header::new(k, t, ProducerId::default(), Provenance::default());
        (truth.applied_command_stamp_ns, truth.applied_at_ns) = applied;
        let truth = stamped(truth, ProducerKind::Sim, last_cycle_ns);
        meters.add(Sample::Truth(truth));
        if k.is_multiple_of(patch_period) {
            let mut patch = sim.terrain_patch();
            patch.header = Header::new(k, t, ProducerId::default(), Provenance::default());
            let patch = stamped(patch, ProducerKind::Sim, 0);
            if let Some(p) = planner.as_mut() {
                p.set_terrain(&patch);
            }
            meters.add(Sample::Patch(Box::new(patch)));
        }
        let mut sensors = sim.sensors(&truth);
        sensors.header = Header::new(k, t, ProducerId::default(), Provenance::default());
        let sensors = stamped(sensors, ProducerKind::Sim, 0);
        meters.add(Sample::Sensors(sensors));
        let publish_ns = sim_started.elapsed().as_nanos() as u64;
        log.sim_time_s = t;

        if truth_mode {
            estimator.offer_truth(truth);
        }
        let est_started = Instant::now();
        let estimate = estimator
            .on_sensor(&sensors, estimator::HandOver::Never)
            .map(|e| {
                let ns = est_started.elapsed().as_nanos() as u64;
                est_stage.add(ns);
                stamped(e, ProducerKind::Estimator, ns)
            });
        let mut fresh = None;
        if let Some(e) = &estimate {
            meters.add(Sample::Estimate(*e));
            if let Some(p) = planner.as_mut() {
                let plan_started = Instant::now();
                if let Some(plan) = p.on_estimate(e) {
                    let ns = plan_started.elapsed().as_nanos() as u64;
                    plan_stage.add(ns);
                    let plan = stamped(plan, ProducerKind::Planner, ns);
                    meters.add(Sample::Plan(plan));
                    vmc.offer_plan(plan);
                }
            }
            let vmc_started = Instant::now();
            let command = vmc.step(e, &control);
            let ns = vmc_started.elapsed().as_nanos() as u64;
            vmc_stage.add(ns);
            let command = stamped(command, ProducerKind::Vmc, ns);
            meters.add(Sample::Command(command));
            commands += 1;
            // The sim's own checks of a command (`runtime::commands::CommandPicker`).
            let valid = shm_types::Sample::is_finite(&command)
                && command.within(&limit)
                && ControlMode::from_wire(command.mode).is_some();
            if valid {
                fresh = Some((command.torque_nm, command.header.stamp_ns));
            } else {
                refused += 1;
            }
        }
        // The stack computes the last tick's command too (the sim ends before applying it).
        if k >= scenario.ticks() {
            break;
        }
        applied = (fresh.map_or(0, |(_, stamp)| stamp), monotonic_ns());
        if fresh.is_none() {
            late += 1;
            sim.count_late_command();
        }
        let (input, held) = drives.input(fresh.map(|(t, _)| t), None);
        let step_started = Instant::now();
        sim.step(input, held);
        last_cycle_ns = publish_ns + step_started.elapsed().as_nanos() as u64;
        sim_stage.add(last_cycle_ns);
    }
    for s in [
        sim_stage.status(ProducerKind::Sim, refused, late),
        est_stage.status(ProducerKind::Estimator, estimator.out_of_range(), 0),
        vmc_stage.status(ProducerKind::Vmc, 0, vmc.stale_plans()),
    ] {
        meters.add(Sample::Status(s));
    }
    if planner.is_some() {
        meters.add(Sample::Status(plan_stage.status(
            ProducerKind::Planner,
            0,
            0,
        )));
    }
    let mut meters = meters.finish()?;
    // Until everything is recorded: the run is over when its record is.
    let wall = started.elapsed().as_secs_f64();
    for (file, message) in meters.errors.take_unreported() {
        log.log("in-process", Event::RecordingError { file, message });
    }
    end_run(
        &mut log,
        "in-process",
        meters,
        RunFacts {
            launch,
            mode,
            domain: "in-process".into(),
            out_dir,
            outcome: Outcome::Completed,
            reason: String::new(),
            wall_time_s: wall,
            leftover_files: Vec::new(),
        },
        SupervisorFigures::uneventful(commands),
    )
}
