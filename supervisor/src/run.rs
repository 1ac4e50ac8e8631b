//! `supervisor run`: the life of one run — start the stack in order, watch it (deadlines,
//! crashes, restarts, swaps, ctl requests, scheduled faults), stop it, write the summary.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use results::{Incident, ModeChange, Outcome, SupervisorFigures, SwapOutcome, SwapRecord};
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunResult};
use runtime::ports::Qos;
use runtime::{ClockMode, Domain, Inbox, Outbox};
use serde_json::json;
use shm_types::{
    Control, FaultKind, FaultOrder, GroundTruth, JointCommand, LockstepRelease, OperatorCommand,
    PlanSample, ProcessState, ProcessStatus, ProducerId, ProducerKind, Provenance, StateEstimate,
    SystemMode, WireEnum,
};

use crate::RunArgs;
use crate::children::{AfterExit, Children, Life, SpawnContext};
use crate::ctl::{self, CtlServer, Pending, Request};
use crate::deadlines::Deadlines;
use crate::events::{Event, EventLog};
use crate::faults::{self, FaultBook};
use crate::launch::{Fault, HOT_STANDBY, Launch, ResolvedProcess, ResolvedSwap, SwapTarget};
use crate::lockstep::{Gate, Marks};
pub use crate::recorder::{
    OpenRecorder, ProcessTally, ReadOperator, RecordIo, Recorder, RunFacts, SummaryOut, Tallies,
    end_run, output_folder,
};
use crate::role::Role;

mod fleet;
mod health;
mod holds;
mod inject;
mod intake;
mod operator;
mod serve;
mod setup;
mod swap;
mod waits;

use crate::health::PolicyView;
use holds::{Action, Busy};
use inject::Injector;
use serve::StatusLine;
use setup::{Ports, execute};
use swap::Swaps;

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
/// How long a rogue publisher stays (its samples go with its port).
const ROGUE_KEEP: Duration = Duration::from_secs(1);

/// Exit codes: 0 the run completed, 1 it failed while running, 2 bad input (nothing started).
pub fn main(args: RunArgs, record: RecordIo) -> ExitCode {
    let launch = match load_launch(&args) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let mode = args.mode.unwrap_or(launch.file.mode.into());
    if mode == ClockMode::Realtime && args.pace.is_some() {
        eprintln!(
            "supervisor: refused: --pace: a realtime run goes at real time; pacing is lockstep's"
        );
        return ExitCode::from(EXIT_REFUSED);
    }
    let operator = match operator_records(&args, &launch, mode, record.operator_commands) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("supervisor: refused: --operator-from: {e:#}");
            return ExitCode::from(EXIT_REFUSED);
        }
    };
    if args.check {
        println!("{}: accepted", args.launch.display());
        return ExitCode::SUCCESS;
    }
    exit_with(execute(&args, &launch, record, operator))
}

/// `--operator-from`'s commands, read and checked before anything starts.
fn operator_records(
    args: &RunArgs,
    launch: &Launch,
    mode: ClockMode,
    read: ReadOperator,
) -> Result<Vec<shm_types::OperatorCommand>> {
    let Some(run) = &args.operator_from else {
        return Ok(Vec::new());
    };
    if mode == ClockMode::Realtime {
        bail!("a realtime run's commands land when they come; replaying them is lockstep's");
    }
    if launch.file.operator.is_none() {
        bail!(
            "{} takes no operator commands (its `operator` field is None)",
            launch.path.display()
        );
    }
    let commands = read(run)?;
    for (k, c) in commands.iter().enumerate() {
        if !(shm_types::Sample::is_finite(c) && shm_types::Sample::is_consistent(c)) {
            bail!("{}: its operator command {k} is not valid", run.display());
        }
    }
    Ok(commands)
}

/// The run's launch file, loaded and checked with the process binaries of `--bin-dir` (default:
/// the running binary's folder), and its `--domain`; a refusal is printed and is exit code 2.
pub fn load_launch(args: &RunArgs) -> std::result::Result<Launch, ExitCode> {
    // A domain the run cannot use is refused before anything (its folder, its files) exists.
    if let Some(d) = &args.domain {
        match Domain::new(d) {
            Err(e) => {
                eprintln!("supervisor: refused: --domain: {e:#}");
                return Err(ExitCode::from(EXIT_REFUSED));
            }
            Ok(domain) if !args.check => {
                if let Err(e) = domain.ensure_free() {
                    eprintln!("supervisor: refused: --domain: {e:#}");
                    return Err(ExitCode::from(EXIT_REFUSED));
                }
            }
            Ok(_) => {}
        }
    }
    let Some(bin_dir) = args.bin_dir.clone().or_else(own_dir) else {
        eprintln!("supervisor: cannot find the folder of the process binaries; pass --bin-dir");
        return Err(ExitCode::from(EXIT_REFUSED));
    };
    Launch::load(&args.launch, &bin_dir).map_err(|e| {
        eprintln!(
            "supervisor: refused: {e:#}{}",
            nearby_launch_files(&args.launch)
        );
        ExitCode::from(EXIT_REFUSED)
    })
}

/// For a launch file that does not exist: the launch files beside where it was looked for (or
/// in `configs/launch/`), to pick from.
fn nearby_launch_files(launch: &Path) -> String {
    if launch.exists() {
        return String::new();
    }
    let dir = launch
        .parent()
        .filter(|d| d.is_dir() && !d.as_os_str().is_empty())
        .unwrap_or(Path::new("configs/launch"));
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".ron"))
        .collect();
    if names.is_empty() {
        return String::new();
    }
    names.sort();
    format!("\nlaunch files in {}: {}", dir.display(), names.join(", "))
}

/// `supervisor run`'s exit codes: the scenario ran to its end with the robot up.
pub const EXIT_UPRIGHT: u8 = 0;
/// The run failed (a process could not be kept up, the wall-clock limit, …).
pub const EXIT_FAILED: u8 = 1;
/// Refused before anything started (bad input: the error names the file and the field).
pub const EXIT_REFUSED: u8 = 2;
/// The scenario ran to its end but the robot fell.
pub const EXIT_FELL: u8 = 3;
/// Stopped before its end: `supervisor ctl stop` or a signal (Ctrl-C).
pub const EXIT_STOPPED: u8 = 4;

/// A run's verdict as `supervisor run`'s exit code ([`EXIT_UPRIGHT`] and the others), with the
/// run's lines on stdout (its summary.json's path last).
pub fn exit_with(result: Result<SummaryOut>) -> ExitCode {
    match result {
        Ok(summary) => {
            // The run in a few lines, its summary.json's path last (scripts take the last line).
            print!("{}", summary.text);
            if !summary.text.ends_with('\n') {
                println!();
            }
            match (summary.outcome, summary.fell_at_s) {
                (Outcome::Completed, None) => ExitCode::from(EXIT_UPRIGHT),
                (Outcome::Completed, Some(t)) => {
                    eprintln!("supervisor: run completed, but the robot fell at {t:.2} s");
                    ExitCode::from(EXIT_FELL)
                }
                (outcome, _) => {
                    eprintln!("supervisor: run {}: {}", outcome.as_str(), summary.reason);
                    ExitCode::from(match outcome {
                        Outcome::Stopped | Outcome::Interrupted => EXIT_STOPPED,
                        _ => EXIT_FAILED,
                    })
                }
            }
        }
        Err(e) => {
            eprintln!("supervisor: {e:#}");
            ExitCode::from(EXIT_FAILED)
        }
    }
}

/// The folder of the running binary (the project's binaries are built side by side).
pub fn own_dir() -> Option<PathBuf> {
    std::env::current_exe().ok()?.parent().map(Path::to_owned)
}

enum Ended {
    Completed,
    Interrupted,
    Stopped,
}

/// The watching part of a run.
struct Supervisor<'a> {
    launch: &'a Launch,
    domain: &'a Domain,
    node: &'a Node<ipc::Service>,
    ctx: &'a SpawnContext<'a>,
    ports: &'a Ports,
    waits: &'a Waits<'a>,
    /// What the last wait was woken by.
    woke: Woke,
    recorder: &'a mut dyn Recorder,
    /// Each process's counters, summed over its restarts.
    tallies: Tallies,
    log: &'a mut EventLog,
    mode: ClockMode,
    /// The fleet: the children, their deaths and the standbys' takeovers.
    children: Children,
    /// With the instant each was detected.
    incidents: Vec<(Incident, Instant)>,
    /// Hot-standby takeovers so far.
    takeovers: u64,
    health: Health,
    swaps: Swaps,
    inject: Injector,
    ctl: CtlServer,
    status_line: StatusLine,
    /// What the streams have shown.
    seen: Seen,
    lockstep: LockstepState,
    clock: SimClock,
    stop_requested: bool,
    /// Set while the children are being stopped: outputs missing then are no misses.
    stopping: bool,
    /// Lockstep: the deadlock detector.
    deadlock: crate::deadlock::Detector,
    /// A reason to end the run as failed.
    fatal: Option<String>,
    /// Swap candidates whose `--check-config` runs off the loop (a hanging one must not blind
    /// the supervisor), with the ctl request waiting for each.
    checks: Vec<serve::SwapCheck>,
    operator: operator::Operator,
}

/// The supervisor's WaitSet and what is attached to it: its poll, the processes' statuses, and
/// the children's exits (one epoll set of their pidfds).
pub(super) struct Waits<'a> {
    waitset: &'a WaitSet<ipc::Service>,
    status: WaitSetAttachmentId<ipc::Service>,
    exits: WaitSetAttachmentId<ipc::Service>,
}

/// What woke the last wait: only then are the statuses' wake-ups consumed and the children
/// reaped (each costs system calls: two a listener, one a child).
#[derive(Clone, Copy, Debug, Default)]
struct Woke {
    status: bool,
    exits: bool,
}

/// Health: the deadlines, what the policies say, and the system mode sent to the stack.
struct Health {
    deadlines: Deadlines,
    /// The deadline policies and the sim's watchdog as the mode sees them (lockstep: as of a
    /// window before the last hold).
    policy: PolicyView,
    control: Control,
    last_control: Instant,
    mode_changes: Vec<ModeChange>,
    watchdog_ticks: u64,
    watchdog_active: bool,
    /// The active planner's plan period, ticks: the launch's planner's, then a swap's
    /// candidate's from the switch on.
    planner_period_ticks: u64,
}

/// The sim's clock as the supervisor has seen it: the newest truth's time, s, and tick; whether
/// the sim has finished, and when it said so (the run ends once the last tick's command is in
/// too).
#[derive(Default)]
struct SimClock {
    time_s: f64,
    tick: u64,
    finished: bool,
    finished_at: Option<Instant>,
}

/// What the streams have shown the supervisor.
#[derive(Default)]
struct Seen {
    last_estimate: Option<StateEstimate>,
    last_plan: Option<PlanSample>,
    had_plan: bool,
    /// Commands whose plan was missing or older than its validity, after the first plan.
    ticks_without_valid_plan: u64,
    commands: u64,
    plan_valid_for_s: f64,
    last_command_tick: Option<u64>,
    /// Commands beyond the drives' torque limit (the sim refuses them too).
    commands_over_limit: u64,
    /// Rejections of the supervisor's own inboxes already attributed (estimate, plan, command).
    rejected: [u64; 3],
    /// Each estimator instance's rejected count at its last status.
    estimator_rejected: BTreeMap<u32, u64>,
    /// How far each stream has come: the first tick its producer has not answered.
    frontier: Frontiers,
    /// The scenario's pushes said in events.jsonl so far (by index).
    pushes_said: Vec<bool>,
}

/// The first tick each stream's producer has not answered yet (a sample, a withheld marker or a
/// refused sample with a trusted header), as the samples' [`shm_types::Header::next`] say.
#[derive(Default, Debug, Clone, PartialEq, Eq)]
struct Frontiers {
    sensors: Option<u64>,
    truth: Option<u64>,
    /// Any estimator instance's (the VMC and the planner take every instance's).
    estimate: Option<u64>,
    /// Per planner instance (the VMC waits for the one `Control` names).
    plans: BTreeMap<u32, u64>,
    command: Option<u64>,
}

/// Lockstep's state: the clock gate, what the last drain had seen, what is done at each hold.
#[derive(Default)]
struct LockstepState {
    gate: Option<Gate>,
    marks: Marks,
    /// What the supervisor does at each hold, by the tick it lands at.
    actions: BTreeMap<u64, Vec<Action>>,
    /// The hold being acted at, and what must finish before it is lifted.
    acted_at: Option<u64>,
    busy: Vec<Busy>,
    /// Every change of the sim's watchdog (tick, on), for lockstep's view of it.
    watchdog_flips: Vec<(u64, bool)>,
    /// Policy changes already given a hold, per stage.
    flips_seen: BTreeMap<Role, usize>,
    /// Changes of the sim's watchdog already given a hold.
    watchdog_flips_seen: usize,
}

impl<'a> Supervisor<'a> {
    /// Waits one poll period (or until a child exits or a status arrives); false on a
    /// termination request to the supervisor.
    fn wait(&mut self) -> Result<bool> {
        let mut woke = Woke::default();
        let w = self.waits;
        let r = w
            .waitset
            .wait_and_process_once(|id| {
                woke.status |= id == w.status;
                woke.exits |= id == w.exits;
                CallbackProgression::Continue
            })
            .map_err(|e| anyhow!("the supervisor's wait set: {e:?}"))?;
        self.woke = woke;
        Ok(!matches!(r, WaitSetRunResult::TerminationRequest))
    }

    fn run(&mut self) -> Result<Ended> {
        // A launch without a planner: nobody waits for plans.
        self.health
            .control
            .set_down(ProducerKind::Planner, !self.has_planner());
        self.publish_control()?;
        self.schedule_lockstep();
        self.schedule_operator();
        if !self.start_all()? {
            return Ok(Ended::Interrupted);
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
            self.take_teleop();
            self.step_swap()?;
            self.step_lockstep()?;
            if let Some(chain) = self.look_for_deadlock() {
                bail!("deadlock: {}", crate::deadlock::describe(&chain));
            }
            self.children.enforce_grace();
            self.draw_status_line();
            if self.stop_requested {
                return Ok(Ended::Stopped);
            }
            // The sim finishes right after publishing the last tick's sensors: the command the
            // controllers compute from them is still on its way. In lockstep it comes for as
            // long as the VMC is up; in real time it may be late.
            // An answer for the last tick that is no command (a withheld marker: the chain had
            // nothing valid to act on) ends it as well: the run ends by its scenario's clock.
            let last_command_in = self.seen.last_command_tick.is_some_and(|k| k >= last_tick)
                || self.seen.frontier.command.is_some_and(|n| n > last_tick)
                || match self.mode {
                    ClockMode::Lockstep => !self.commands_expected(),
                    ClockMode::Realtime => self
                        .clock
                        .finished_at
                        .is_some_and(|at| at.elapsed() >= LAST_COMMAND_WAIT),
                };
            // The end is the sim's clock's: its last tick's ground truth is in.
            let done = self.clock.finished
                && last_command_in
                && self.lockstep.marks.truth.is_some_and(|k| k >= last_tick);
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

    /// Whether the current process called `name` is up (not dead, not restarting, and in real
    /// time not unresponsive: in lockstep a live process that is slow or stalled is waited
    /// for, and only its death counts).
    fn is_running(&self, name: &str) -> bool {
        self.in_use(name)
            .is_some_and(|i| self.is_up(&self.children.list[i]))
    }

    fn is_up(&self, c: &crate::children::Child) -> bool {
        c.life == Life::Up && (self.mode == ClockMode::Lockstep || !c.heartbeat.unresponsive())
    }

    fn has_planner(&self) -> bool {
        self.launch
            .processes
            .iter()
            .any(|p| p.role == Role::Planner)
    }

    /// Lockstep: whether the sim waits for a command every tick (the VMC and the estimate it
    /// needs are up).
    fn commands_expected(&self) -> bool {
        !self.health.control.is_down(ProducerKind::Vmc)
            && !self.health.control.is_down(ProducerKind::Estimator)
    }

    /// The child the run uses for `name`: for the planner the active instance (not a swap's
    /// candidate).
    fn in_use(&self, name: &str) -> Option<usize> {
        match Role::from_name(name) {
            Some(Role::Planner | Role::Vmc | Role::Estimator) => {
                self.children.instance(name, self.active_instance(name))
            }
            Some(Role::Sim) | None => self.children.current(name),
        }
    }
}
