//! `supervisor run --in-process LAUNCH`: a launch file's stack in one process ([`crate::Stack`]
//! on the project's own tasks and the rapier sim), for sweeps and long studies. It writes the
//! same run folder through the same meters as the supervisor, its truth.csv byte for byte the
//! processes' (tests/tests/lockstep.rs).
//!
//! What only processes can do is refused: faults, swaps, hot standbys, a program of the
//! launch file's own (`command:`), the leg test, real time.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use estimator::{EstimatorConfig, EstimatorTask};
use planner::{PlannerConfig, PlannerTask};
use sim::Simulation;
use sim::hardware::SimSource;
use vmc::{VmcConfig, VmcTask};

use record::Meters;
use results::{Outcome, SupervisorFigures};
use supervisor::RunArgs;
use supervisor::events::{Event, EventLog};
use supervisor::launch::Launch;
use supervisor::recorder::{Recorder, Tallies};
use supervisor::run::{RunFacts, SummaryOut, end_run, output_folder};

use crate::Sample;

/// `supervisor run --in-process LAUNCH`. Exit codes as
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
    if args.operator_from.is_some() {
        eprintln!(
            "supervisor: refused: --operator-from: operator commands go through the supervisor; run the launch file as processes"
        );
        return ExitCode::from(2);
    }
    supervisor::run::exit_with(execute(&args, &launch))
}

/// Why `launch` cannot run in one process, naming the launch file's field.
pub fn refusal(launch: &Launch, mode: node::ClockMode) -> Option<String> {
    if mode != node::ClockMode::Lockstep {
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

/// Samples handed to the recording thread at once.
const BATCH: usize = 512;

/// The meters on a thread of their own (the loop's other core): the loop hands them its
/// samples in batches, in order, as the supervisor's inboxes would.
struct Recording {
    batch: Vec<Sample>,
    tx: crossbeam::channel::Sender<Vec<Sample>>,
    thread: std::thread::JoinHandle<Result<(Meters, Tallies)>>,
}

impl Recording {
    fn start(mut meters: Meters) -> Result<Self> {
        let (tx, rx) = crossbeam::channel::unbounded::<Vec<Sample>>();
        let thread = std::thread::Builder::new().name("record".into()).spawn(
            move || -> Result<(Meters, Tallies)> {
                let mut tallies = Tallies::default();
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
                                tallies.update(&x);
                            }
                        }
                    }
                }
                Ok((meters, tallies))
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

    fn finish(self) -> Result<(Meters, Tallies)> {
        let _ = self.tx.send(self.batch);
        drop(self.tx);
        match self.thread.join() {
            Ok(r) => r,
            Err(_) => bail!("the recording thread panicked"),
        }
    }
}

/// The stack of the project's own tasks on the rapier sim.
type OwnStack = crate::Stack<SimSource<Simulation>, EstimatorTask, PlannerTask, VmcTask>;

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
    let tap = fresh.event_sink();
    let mut meters = Recording::start(fresh)?;
    let mut log = EventLog::create(&out_dir, started)?;
    log.tap = Some(tap);
    supervisor::events::warn_of_speed_clamps(launch, &mut log);
    let load_err = |what: &str| format!("{}: the {what}'s config", launch.path.display());
    let est_path = config_of(launch, "estimator")
        .with_context(|| format!("{}: no estimator config", launch.path.display()))?;
    let est_cfg = EstimatorConfig::load(est_path).with_context(|| load_err("estimator"))?;
    let planner = match config_of(launch, "planner") {
        Some(p) => Some(PlannerConfig::load(p).with_context(|| load_err("planner"))?),
        None => None,
    };
    let vmc_path = config_of(launch, "vmc")
        .with_context(|| format!("{}: no vmc config", launch.path.display()))?;
    let vmc_cfg = VmcConfig::load(vmc_path).with_context(|| load_err("vmc"))?;
    let setup = launch.setup(mode, 0);
    let mut stack = OwnStack::open(&setup, est_cfg, planner, vmc_cfg)
        .with_context(|| format!("{}", launch.path.display()))?;
    log.log(
        "in-process",
        Event::Ready {
            pid: std::process::id(),
            instance: 0,
        },
    );
    let counts = stack.run(|s| {
        if let Sample::Truth(t) = &s {
            log.sim_time_s = t.header.sim_time_s;
        }
        meters.add(s);
    })?;
    let (mut meters, tallies) = meters.finish()?;
    // Until everything is recorded: the run is over when its record is.
    let wall = started.elapsed().as_secs_f64();
    for (file, message) in meters.take_errors() {
        log.log("in-process", Event::RecordingError { file, message });
    }
    end_run(
        &mut log,
        "in-process",
        Box::new(meters),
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
        SupervisorFigures::uneventful(counts.commands),
        &tallies,
    )
}
