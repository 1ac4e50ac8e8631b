//! The loop of a processing node, written once: a [`Task`] says what wakes it, how often it is
//! due, and what it makes of one input; [`main`] does the rest (the command line and
//! `--check-config`, the node and its ports, the WaitSet, readiness and heartbeats, lockstep's
//! withheld markers, timing, provenance stamps, fault orders and counters).
//!
//! A planner written outside the project is a `Task` and a one-line `main`
//! (`examples/cruise_planner/`).

use std::cell::{Cell, RefCell};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use shm_types::{
    Awaits, Control, Corrupt, Header, ProcessState, ProducerKind, Sample, ServiceNames,
};

use crate::ports::Qos;
use crate::{
    ClockMode, ConfigFacts, Faults, Inbox, Outbox, Output, Process, ProcessArgs, Received, Standby,
};

/// A processing node of the stack: woken by each sample of its input, it answers the due ones
/// with one output each.
pub trait Task: Sized {
    /// Its config file's contents, loaded and checked.
    type Config;
    /// The sample that wakes it.
    type Input: Sample;
    /// What it publishes; a fault order corrupts it as its type defines.
    type Output: Sample + Corrupt;
    /// What it is on the bus (its role).
    const KIND: ProducerKind;
    /// A stage that can run a hot standby: the instance a `Control` names active for it. The
    /// runtime then reads the supervisor's controls, hands the one in force to `ready` and
    /// `step`, and publishes only the ticks this instance is active for (`--standby`,
    /// [`Standby`]).
    const ACTIVE_OF: Option<fn(&Control) -> u32> = None;

    /// Loads and checks `path` (errors name the file, line, column and field).
    fn load(path: &Path) -> Result<Self::Config>;
    /// What the supervisor learns of the config (`--check-config`).
    fn facts(config: &Self::Config) -> ConfigFacts;
    /// The task, its side inputs opened through `setup`.
    fn open(config: Self::Config, setup: &Setup) -> Result<Self>;

    /// Its input's service and the kind of producer it takes it from: by default its role's in
    /// the contract's graph ([`ServiceNames::input_of`]).
    fn input(names: &ServiceNames) -> (String, ProducerKind) {
        names.input_of(Self::KIND)
    }
    /// Its output's service; by default its role's ([`ServiceNames::output_of`]).
    fn output(names: &ServiceNames) -> String {
        names.output_of(Self::KIND)
    }
    /// Ticks between two outputs: an input is due an output at a multiple of it (or at once
    /// after a start mid-period).
    fn period_ticks(&self) -> u64 {
        1
    }
    /// Reads the side inputs before a wake-up's inputs ([`Latest`], [`Side`]).
    fn poll(&mut self) -> Result<()> {
        Ok(())
    }
    /// A task with a standby, every wake-up: `named` says whether the newest control names this
    /// instance active (a standby estimator reads the active one's estimates until it is).
    fn standby(&mut self, _setup: &Setup, _named: bool) -> Result<()> {
        Ok(())
    }
    /// Realtime: whether to take this valid input at all (the newest one taken is stepped).
    fn accepts(&mut self, _input: &Self::Input) -> bool {
        true
    }
    /// Realtime: after this long without a valid input, [`Task::on_silence`] is asked.
    fn silence(&self) -> Option<std::time::Duration> {
        None
    }
    /// Realtime: an output that bridges a silence of the input (the estimator predicts).
    fn on_silence(&mut self) -> Option<Self::Output> {
        None
    }
    /// Inputs it refused itself so far, beside those the ports refused (the heartbeat's
    /// `rejected_samples`).
    fn rejected(&self) -> u64 {
        0
    }
    /// Lockstep: what the output of `tick` still needs besides its input (the VMC: the plan
    /// due at that tick), `None` once it is in. The runtime waits, reading the side inputs,
    /// and says what for in its heartbeat ([`shm_types::ProcessStatus::awaits`]).
    fn awaits(&mut self, _tick: u64, _control: &Control) -> Option<Awaits> {
        None
    }
    /// The output for `input`, due at `due.tick`; its header's tick, time and inputs are the
    /// task's, the rest is stamped at publish. `None`: nothing usable for this tick (lockstep:
    /// a withheld marker goes out).
    fn step(&mut self, input: &Self::Input, due: Due) -> Option<Self::Output>;
    /// The compute time of up to two stages of the last step timed apart (the leg test's two
    /// laws), ns: the heartbeat's `stage_*_compute_ns`.
    fn stage_ns(&self) -> Option<[u64; 2]> {
        None
    }
    /// Inputs it found too old to use so far (the heartbeat's `late_samples`).
    fn late(&self) -> u64 {
        0
    }
}

/// When an output is due and when the next one will be, and the supervisor's control in force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Due {
    pub tick: u64,
    /// The tick of the next output (lockstep consumers wait for it there).
    pub next_tick: u64,
    /// The control in force at `tick` (a task with [`Task::ACTIVE_OF`]; else the default).
    pub control: Control,
}

/// The due ticks of a task of a period of `period_ticks`: multiples of it, whatever tick the
/// task started at.
#[derive(Clone, Copy, Debug)]
pub struct Schedule {
    period_ticks: u64,
    next_tick: u64,
}

impl Schedule {
    pub fn new(period_ticks: u64) -> Self {
        Self {
            period_ticks: period_ticks.max(1),
            next_tick: 0,
        }
    }

    /// Whether an output is due at `tick`.
    pub fn due(&self, tick: u64) -> bool {
        tick >= self.next_tick
    }

    /// Whether ticks `a` and `b` share one period (so one output serves both).
    pub fn same_period(&self, a: u64, b: u64) -> bool {
        a / self.period_ticks == b / self.period_ticks
    }

    /// Takes the output of `tick`: the next is due at the next multiple of the period.
    pub fn take(&mut self, tick: u64) -> Due {
        self.next_tick = (tick / self.period_ticks + 1) * self.period_ticks;
        Due {
            tick,
            next_tick: self.next_tick,
            control: Control::default(),
        }
    }
}

/// What a task is opened with: the run's arguments and scenario, its node, and its side inputs.
pub struct Setup<'a> {
    pub args: &'a ProcessArgs,
    /// Started as a hot standby (`--standby`).
    pub standby: bool,
    pub scenario: &'a scenario::Scenario,
    node: &'a Node<ipc::Service>,
    names: &'a ServiceNames,
    rejected: Rc<Cell<u64>>,
    /// The side inputs that wake the loop.
    woken_by: RefCell<Vec<Rc<dyn Attach>>>,
}

/// An inbox whose listener the runtime attaches to its WaitSet.
trait Attach {
    fn listener(&self) -> &Listener<ipc::Service>;
    fn rejected(&self) -> u64;
}

impl<T: Sample> Attach for Inbox<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        Inbox::listener(self)
    }
    fn rejected(&self) -> u64 {
        Inbox::rejected(self)
    }
}

/// A side input whose every sample wakes the loop and is handed over in order (the VMC's
/// plans: it waits for the one due).
pub struct Side<T: Sample>(Rc<Inbox<T>>);

impl<T: Sample> Side<T> {
    /// The next sample pending, checked.
    pub fn receive(&self) -> Result<Option<Received<T>>> {
        self.0.clear_events();
        self.0.receive()
    }
}

impl Setup<'_> {
    pub fn names(&self) -> &ServiceNames {
        self.names
    }

    /// Ticks in `period_s` of this run's simulation (at least one).
    pub fn ticks(&self, period_s: f64) -> u64 {
        ((period_s / self.scenario.sim.dt_s).round() as u64).max(1)
    }

    /// A side input that wakes the loop: every sample of `service` from `from`, in order.
    pub fn side<T: Sample>(&self, service: &str, from: ProducerKind) -> Result<Side<T>> {
        let qos = Qos::of(self.names, service).with_buffer(Qos::CONTROL.buffer);
        let inbox = Rc::new(Inbox::new(self.node, service, qos)?.only_from(from));
        self.woken_by.borrow_mut().push(inbox.clone());
        Ok(Side(inbox))
    }

    /// An inbox the task reads when it likes, not attached to the loop (a standby's view of
    /// its peers, opened only while it is one).
    pub fn inbox<T: Sample>(&self, service: &str, from: ProducerKind) -> Result<Inbox<T>> {
        Ok(Inbox::new(self.node, service, Qos::of(self.names, service))?.only_from(from))
    }

    /// A latest-value side input: the newest valid sample of `service` from `from`.
    pub fn latest<T: Sample>(&self, service: &str, from: ProducerKind) -> Result<Latest<T>> {
        Ok(Latest {
            inbox: Inbox::new(self.node, service, Qos::of(self.names, service))?.only_from(from),
            rejected: Rc::clone(&self.rejected),
            counted: 0,
        })
    }
}

/// A side input read for its newest value; its rejected samples count in the heartbeat.
pub struct Latest<T: Sample> {
    inbox: Inbox<T>,
    rejected: Rc<Cell<u64>>,
    counted: u64,
}

impl<T: Sample> Latest<T> {
    /// The newest valid sample since the last call, if any.
    pub fn take(&mut self) -> Result<Option<T>> {
        self.inbox.clear_events();
        let newest = self.inbox.latest()?;
        let now = self.inbox.rejected();
        self.rejected.set(self.rejected.get() + now - self.counted);
        self.counted = now;
        Ok(newest)
    }
}

/// The command line of a task's process.
#[derive(Parser, Debug)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// The task's config (RON, or whatever its `load` reads).
    #[arg(long)]
    config: PathBuf,
    /// Start as a hot standby (a task with a standby): compute every tick, publish only once a
    /// `Control` names this instance active.
    #[arg(long)]
    standby: bool,
}

/// The `main` of a task's process: `PROGRAM --check-config FILE` prints its facts, any other
/// command line runs it (see [`crate::process_main`]).
pub fn main<T: Task>() -> std::process::ExitCode {
    let process = T::KIND.process_name();
    crate::check::main_with_check(
        process,
        |path, _| Ok(T::facts(&T::load(path)?)),
        || {
            let cli = Cli::parse();
            run::<T>(&cli.common, T::load(&cli.config)?, cli.standby)
        },
    )
}

/// Runs a task until a termination signal (`standby`: as a hot standby).
pub fn run<T: Task>(args: &ProcessArgs, config: T::Config, standby: bool) -> Result<()> {
    let lockstep = args.mode == ClockMode::Lockstep;
    let scenario = scenario::Scenario::load(&args.scenario)?;
    let node_name = format!("{}{}", T::KIND.process_name(), args.instance);
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(args, &node_name, T::KIND)?;
    let names = domain.names();
    let (input_service, from) = T::input(names);
    let input_qos = Qos::of(names, &input_service).with_buffer(Qos::CONTROL.buffer);
    let inputs = Inbox::<T::Input>::new(&node, &input_service, input_qos)?.only_from(from);
    let output_service = T::output(names);
    let outputs =
        Outbox::<T::Output>::new(&node, &output_service, Qos::of(names, &output_service), me)?;
    let mut faults = Faults::new(&node, names, me, args.mode)?;
    let controls = match T::ACTIVE_OF {
        Some(_) => Some(
            Inbox::<Control>::new(&node, &names.control(), Qos::CONTROL)?
                .only_from(ProducerKind::Supervisor),
        ),
        None => None,
    };
    // Without a standby the task is its stage's one instance, active for every tick.
    let mut gate = match T::ACTIVE_OF {
        Some(active_of) => Standby::new(args.instance, standby, lockstep, active_of),
        None => Standby::new(0, false, lockstep, |_| 0),
    };
    let side_rejected = Rc::new(Cell::new(0));
    let setup = Setup {
        args,
        standby,
        scenario: &scenario,
        node: &node,
        names,
        rejected: Rc::clone(&side_rejected),
        woken_by: RefCell::new(Vec::new()),
    };
    let mut task = T::open(config, &setup)?;
    let sides = setup.woken_by.take();
    let mut schedule = Schedule::new(task.period_ticks());
    let waitset = crate::waitset()?;
    let mut guards = vec![crate::attach(&waitset, &inputs)?];
    for s in &sides {
        guards.push(crate::process::attach_listener(&waitset, s.listener())?);
    }
    if let Some(c) = &controls {
        guards.push(crate::attach(&waitset, c)?);
    }
    status.set_state(ProcessState::Ready)?;
    // False on a termination request; an interrupt (another signal, e.g. SIGCONT after a
    // stall) is no reason to stop.
    let wait = |status: &mut crate::StatusReporter, timeout| -> Result<bool> {
        let woke = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| anyhow::anyhow!("waiting for the task's inputs: {e:?}"))?;
        status.idle()?;
        Ok(woke != WaitSetRunResult::TerminationRequest)
    };
    let take_in = |task: &mut T, gate: &mut Standby<T::Output>| -> Result<()> {
        if let Some(c) = &controls {
            c.clear_events();
            while let Some(r) = c.receive()? {
                if let Received::Valid(c) = r {
                    gate.offer(c);
                }
            }
            task.standby(&setup, gate.named())?;
        }
        task.poll()
    };
    let mut last_valid_at = Instant::now();
    // Lockstep: the input tick the loop waits for next (the heartbeat says so).
    let input_awaited = Awaits::output_of(from);
    let mut next_input_tick = 0;
    let mut inputs_pending = false;

    loop {
        let timeout = match task.silence() {
            Some(after) if !lockstep => after,
            _ => crate::WAIT_SLICE,
        };
        status.set_awaits(input_awaited, next_input_tick);
        // Inputs that came while the last one waited for its side inputs are pending already.
        let timeout = if inputs_pending {
            std::time::Duration::ZERO
        } else {
            timeout
        };
        inputs_pending = false;
        if !wait(&mut status, timeout)? {
            return Ok(());
        }
        inputs.clear_events();
        take_in(&mut task, &mut gate)?;
        status.report_every_cycle(lockstep && !gate.named());
        if let Some(out) = gate.take_retained() {
            faults.publish_output(&outputs, out)?;
        }
        // Lockstep: every input in order (a due tick gets an output or a withheld marker);
        // realtime: the newest valid one.
        let mut published = false;
        let mut pending = Vec::new();
        let mut outs = Vec::new();
        while let Some(r) = inputs.receive()? {
            match r {
                Received::Rejected(None) => {}
                _ if lockstep => pending.push(r),
                Received::Valid(i) if task.accepts(&i) => {
                    // A newer input supersedes the one not yet stepped: its tick gets no
                    // output if it was due in an earlier period than the newer one's.
                    if let Some(Received::Valid(older)) = pending.first() {
                        let skipped = older.header().tick;
                        if schedule.due(skipped) && !schedule.same_period(skipped, i.header().tick)
                        {
                            faults.skipped(skipped)?;
                        }
                    }
                    pending = vec![r];
                }
                _ => {}
            }
        }
        let mut silent = None;
        if pending.is_empty() && !lockstep {
            // Nothing valid for a while: bridge the gap (a wake-up by refused inputs alone is
            // no gap).
            if task
                .silence()
                .is_some_and(|after| last_valid_at.elapsed() >= after)
            {
                silent = task.on_silence();
            }
        } else if !lockstep {
            last_valid_at = Instant::now();
        }
        for r in pending {
            if let Some(t) = r.done_tick() {
                next_input_tick = next_input_tick.max(t + 1);
            }
            let out = match r {
                Received::Valid(input) if schedule.due(input.header().tick) => {
                    let tick = input.header().tick;
                    // A stage with a standby steps under the control in force at the tick: a
                    // restarted one has none until the supervisor's reaches it (once it is seen
                    // ready), and the default's instances are not the run's.
                    while let Some(awaited) = lockstep
                        .then(|| match controls.is_some() && !gate.heard() {
                            true => Some(Awaits::Control),
                            false => task.awaits(tick, &gate.control_at(tick)),
                        })
                        .flatten()
                    {
                        status.set_awaits(awaited, tick);
                        if !wait(&mut status, crate::WAIT_SLICE)? {
                            return Ok(());
                        }
                        // The inputs' wake-ups are for the outer loop (they stay in the
                        // buffer): left pending, they would make every wait here return at
                        // once, and a standby spinning at its real-time priority starved the
                        // planner it waited for (a lockstep campaign stopped at 2.9 s).
                        inputs.clear_events();
                        inputs_pending = true;
                        take_in(&mut task, &mut gate)?;
                    }
                    status.set_awaits(Awaits::Nothing, 0);
                    let started = Instant::now();
                    let due = Due {
                        control: gate.control_at(tick),
                        ..schedule.take(tick)
                    };
                    let stepped = task.step(&input, due);
                    if let Some(ns) = task.stage_ns() {
                        status.stage(0, ns[0]);
                        status.stage(1, ns[1]);
                    }
                    match stepped {
                        Some(mut out) => {
                            let h = *out.header();
                            let header = out.header_mut();
                            *header = outputs.header(h.tick, h.sim_time_s, h.inputs);
                            header.next_tick = due.next_tick;
                            header.set_compute_ns(started.elapsed().as_nanos() as u64);
                            Output::Sample(out)
                        }
                        // Nothing usable from this input: the next is due at the schedule's
                        // next tick, as after an output.
                        None if lockstep => Output::Withheld(withheld_header(
                            &outputs,
                            input.header(),
                            due.next_tick,
                        )),
                        None => continue,
                    }
                }
                // Lockstep, a due tick without a usable input: the consumers waiting for this
                // tick learn that nothing comes. The schedule is not taken: the next input is
                // due at once, so a planner plans on the first valid estimate after a withheld
                // one, whatever its period.
                Received::Withheld(h) | Received::Rejected(Some(h)) if schedule.due(h.tick) => {
                    Output::Withheld(withheld_header(&outputs, &h, h.tick + 1))
                }
                _ => continue,
            };
            outs.push(out);
        }
        if let Some(mut out) = silent {
            let h = *out.header();
            *out.header_mut() = outputs.header(h.tick, h.sim_time_s, h.inputs);
            outs.push(Output::Sample(out));
        }
        for out in outs {
            let h = *out.header();
            if let Some(out) = gate.route(out) {
                faults.publish_output(&outputs, out)?;
                published = true;
            }
            status.set_faults_applied(faults.applied());
            status.cycle(h.tick, h.sim_time_s, u64::from(h.compute_ns))?;
        }
        if !published {
            // Between outputs: a restarted reader gets the newest one now, not at the next one.
            outputs.update_connections()?;
        }
        let rejected = inputs.rejected()
            + side_rejected.get()
            + sides.iter().map(|s| s.rejected()).sum::<u64>()
            + controls.as_ref().map_or(0, |c| c.rejected())
            + task.rejected();
        status.set_input_counters(rejected, task.late());
    }
}

/// The header of a withheld marker for `input`'s tick, whose producer's next output comes at
/// `next_tick`.
fn withheld_header<T: Sample>(outputs: &Outbox<T>, input: &Header, next_tick: u64) -> Header {
    Header {
        next_tick,
        ..outputs.header(input.tick, input.sim_time_s, input.inputs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_fall_on_multiples_of_the_period_whatever_the_first_tick() {
        let mut s = Schedule::new(5);
        // Started mid-period (a restart, a swap's candidate): due at once, then on multiples.
        assert!(s.due(7));
        let due = s.take(7);
        assert_eq!((due.tick, due.next_tick), (7, 10));
        assert!(!s.due(8) && !s.due(9));
        assert!(s.due(10));
        assert_eq!(s.take(10).next_tick, 15);
    }

    #[test]
    fn a_skipped_tick_in_the_period_of_a_newer_one_loses_no_output() {
        let s = Schedule::new(10);
        assert!(s.same_period(21, 29));
        assert!(!s.same_period(29, 30));
        assert!(!Schedule::new(1).same_period(4, 5));
    }

    #[test]
    fn a_period_of_zero_ticks_is_every_tick() {
        let mut s = Schedule::new(0);
        assert_eq!(s.take(3).next_tick, 4);
        assert!(s.due(4));
    }
}
