//! The process executor of a [`Task`]: the command line and `--check-config`, the node and its
//! ports, the side inputs the task wants, the WaitSet, readiness and heartbeats; every decision
//! is the [`Driver`]'s. A task's process is a one-line `main` ([`main`]).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use node::{Driver, DriverSetup, Output, SideInput, SideSample, Task};
use robot_model::RobotDescription;
use shm_types::{
    Awaits, Control, FaultOrder, GroundTruth, OperatorCommand, PlanSample, ProcessState,
    ProducerKind, Sample, StateEstimate, TerrainPatch,
};

use crate::ports::Qos;
use crate::{Inbox, Outbox, Process, ProcessArgs, Received};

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
    crate::check::main_with_check(
        T::KIND.process_name(),
        |path, _| Ok(T::facts(&T::load(path)?)),
        || {
            let cli = Cli::parse();
            run::<T>(&cli.common, T::load(&cli.config)?, cli.standby)
        },
    )
}

/// The `main` of a process that runs task `A`, or task `B` with `--FLAG` (the VMC, or with
/// `--leg-test` the leg test); `--check-config FILE [--FLAG]` checks the config of the one it
/// would run.
pub fn main_either<A: Task, B: Task>(
    flag: &'static str,
    about: &'static str,
) -> std::process::ExitCode {
    use clap::{CommandFactory, FromArgMatches};
    let with_flag = |args: &[String]| args.iter().any(|a| a.strip_prefix("--") == Some(flag));
    crate::check::main_with_check(
        A::KIND.process_name(),
        |path, args| match with_flag(args) {
            true => Ok(B::facts(&B::load(path)?)),
            false => Ok(A::facts(&A::load(path)?)),
        },
        || {
            let matches = Cli::command()
                .arg(
                    clap::Arg::new(flag)
                        .long(flag)
                        .action(clap::ArgAction::SetTrue)
                        .help(about),
                )
                .get_matches();
            let cli = Cli::from_arg_matches(&matches)?;
            match matches.get_flag(flag) {
                true => run::<B>(&cli.common, B::load(&cli.config)?, cli.standby),
                false => run::<A>(&cli.common, A::load(&cli.config)?, cli.standby),
            }
        },
    )
}

/// A side input's port: open while the task wants it.
enum SidePort {
    Truth(Inbox<GroundTruth>),
    Terrain(Inbox<TerrainPatch>),
    Plans(Inbox<PlanSample>),
    Peers(Inbox<StateEstimate>),
    Operator(Inbox<OperatorCommand>),
}

impl SidePort {
    fn open(
        node: &Node<ipc::Service>,
        names: &shm_types::ServiceNames,
        side: SideInput,
    ) -> Result<Self> {
        let service = side.service(names);
        let mut qos = Qos::of(names, &service);
        // A side input that wakes the loop is read in full: it keeps what comes while a
        // lockstep input waits.
        if side.wakes() {
            qos = qos.with_buffer(Qos::CONTROL.buffer);
        }
        let from = side.producer();
        // Only a waking side input needs a listener: one that is not attached would still be
        // sent a datagram by every publish.
        fn open<T: shm_types::Sample>(
            node: &Node<ipc::Service>,
            service: &str,
            qos: Qos,
            wakes: bool,
            from: shm_types::ProducerKind,
        ) -> Result<Inbox<T>> {
            let inbox = if wakes {
                Inbox::new(node, service, qos)?
            } else {
                Inbox::polled(node, service, qos)?
            };
            Ok(inbox.only_from(from))
        }
        let wakes = side.wakes();
        Ok(match side {
            SideInput::GroundTruth => SidePort::Truth(open(node, &service, qos, wakes, from)?),
            SideInput::TerrainPatch => SidePort::Terrain(open(node, &service, qos, wakes, from)?),
            SideInput::Plans => SidePort::Plans(open(node, &service, qos, wakes, from)?),
            SideInput::PeerEstimates => SidePort::Peers(open(node, &service, qos, wakes, from)?),
            SideInput::Operator => SidePort::Operator(open(node, &service, qos, wakes, from)?),
        })
    }

    fn input(&self) -> SideInput {
        match self {
            SidePort::Truth(_) => SideInput::GroundTruth,
            SidePort::Terrain(_) => SideInput::TerrainPatch,
            SidePort::Plans(_) => SideInput::Plans,
            SidePort::Peers(_) => SideInput::PeerEstimates,
            SidePort::Operator(_) => SideInput::Operator,
        }
    }

    fn listener(&self) -> Option<&iceoryx2::port::listener::Listener<ipc::Service>> {
        match self {
            SidePort::Truth(i) => i.listener(),
            SidePort::Terrain(i) => i.listener(),
            SidePort::Plans(i) => i.listener(),
            SidePort::Peers(i) => i.listener(),
            SidePort::Operator(i) => i.listener(),
        }
    }

    fn rejected(&self) -> u64 {
        match self {
            SidePort::Truth(i) => i.rejected(),
            SidePort::Terrain(i) => i.rejected(),
            SidePort::Plans(i) => i.rejected(),
            SidePort::Peers(i) => i.rejected(),
            SidePort::Operator(i) => i.rejected(),
        }
    }

    /// Hands what came to the driver, as the side input says ([`SideInput::newest_only`],
    /// [`SideInput::every_verdict`]).
    fn deliver<T: Task>(&self, driver: &mut Driver<T>) -> Result<()> {
        fn every<S: Sample, T: Task>(
            inbox: &Inbox<S>,
            driver: &mut Driver<T>,
            wrap: impl Fn(&Received<S>) -> Option<SideSample<'_>>,
        ) -> Result<()> {
            while let Some(r) = inbox.receive()? {
                if let Some(s) = wrap(&r) {
                    driver.offer_side(s);
                }
            }
            Ok(())
        }
        match self {
            SidePort::Truth(i) => every(i, driver, |r| match r {
                Received::Valid(t) => Some(SideSample::GroundTruth(t)),
                _ => None,
            }),
            SidePort::Terrain(i) => {
                if let Some(p) = i.latest()? {
                    driver.offer_side(SideSample::TerrainPatch(&p));
                }
                Ok(())
            }
            SidePort::Plans(i) => every(i, driver, |r| Some(SideSample::Plan(r))),
            SidePort::Peers(i) => every(i, driver, |r| match r {
                Received::Valid(e) => Some(SideSample::PeerEstimate(e)),
                _ => None,
            }),
            SidePort::Operator(i) => every(i, driver, |r| match r {
                Received::Valid(o) => Some(SideSample::Operator(o)),
                _ => None,
            }),
        }
    }
}

/// Runs a task until a termination signal (`standby`: as a hot standby).
pub fn run<T: Task>(args: &ProcessArgs, config: T::Config, standby: bool) -> Result<()> {
    let scenario = scenario::Scenario::load(&args.scenario)?;
    let robot = RobotDescription::load(&args.robot)?;
    let node_name = format!("{}{}", T::KIND.process_name(), args.instance);
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(args, &node_name, T::KIND)?;
    let names = domain.names();
    let (input_service, from) = names.input_of(T::KIND);
    let input_qos = Qos::of(names, &input_service).with_buffer(Qos::CONTROL.buffer);
    let inputs = Inbox::<T::Input>::new(&node, &input_service, input_qos)?.only_from(from);
    let output_service = names.output_of(T::KIND);
    let outputs =
        Outbox::<T::Output>::new(&node, &output_service, Qos::of(names, &output_service), me)?;
    let faults = Inbox::<FaultOrder>::new(&node, &names.fault(), Qos::CONTROL)?
        .only_from(ProducerKind::Supervisor);
    let controls = match Driver::<T>::controlled() {
        true => Some(
            Inbox::<Control>::new(&node, &names.control(), Qos::CONTROL)?
                .only_from(ProducerKind::Supervisor),
        ),
        false => None,
    };
    let setup = args.setup(&robot, &scenario, standby);
    let task = T::open(config, &setup)?;
    let mut driver = Driver::new(
        task,
        DriverSetup {
            me,
            standby,
            mode: args.mode,
        },
        Instant::now(),
    );
    // The side inputs that wake the loop are opened once; the others while wanted (a standby
    // reads its peers from before it reports ready: in lockstep it hands over from the
    // estimate of its first tick).
    let waking: Vec<SidePort> = SideInput::ALL
        .into_iter()
        .filter(|s| s.wakes() && driver.wants(*s))
        .map(|s| SidePort::open(&node, names, s))
        .collect::<Result<_>>()?;
    let mut others: Vec<(SideInput, Option<SidePort>)> = SideInput::ALL
        .into_iter()
        .filter(|s| !s.wakes())
        .map(|s| (s, None))
        .collect();
    let waitset = crate::waitset()?;
    let mut wakers = crate::Wakers::new(&waitset);
    wakers.attach(&inputs)?;
    for s in &waking {
        wakers.attach_listener(s.listener())?;
    }
    if let Some(c) = &controls {
        wakers.attach(c)?;
    }
    // Opened before ready, as the wakers.
    for (side, port) in &mut others {
        if driver.wants(*side) {
            *port = Some(SidePort::open(&node, names, *side)?);
        }
    }
    status.set_state(ProcessState::Ready)?;
    status.set_awaits(Awaits::output_of(from), 0);
    tracing::info!(
        "{node_name}: ready ({}{}), reading {input_service}, an output every {} ticks",
        args.mode.as_str(),
        if standby { ", hot standby" } else { "" },
        driver.task().period_ticks()
    );
    let mut cycles = 0u64;
    loop {
        // Every wait is bounded ([`crate::WAIT_SLICE`]); realtime's by the task's silence.
        let timeout = driver.wait_at_most().unwrap_or(crate::WAIT_SLICE);
        let woke = wakers
            .wait(timeout)
            .with_context(|| format!("{node_name}: waiting for its inputs"))?;
        status.idle()?;
        // An interrupt (another signal, e.g. SIGCONT after a stall) is no reason to stop.
        if woke == WaitSetRunResult::TerminationRequest {
            tracing::info!(
                "{node_name}: stopping after {cycles} cycles ({} inputs rejected, {} late)",
                inputs.rejected() + driver.task().rejected(),
                driver.task().late()
            );
            return Ok(());
        }
        if let Some(c) = &controls {
            while let Some(r) = c.receive()? {
                if let Received::Valid(c) = r {
                    driver.offer_control(c);
                }
            }
        }
        while let Some(r) = faults.receive()? {
            if let Received::Valid(o) = r {
                driver.offer_fault(o);
            }
        }
        for (side, port) in &mut others {
            match (driver.wants(*side), port.is_some()) {
                (true, false) => *port = Some(SidePort::open(&node, names, *side)?),
                (false, true) => *port = None,
                _ => {}
            }
        }
        let open = || {
            waking
                .iter()
                .chain(others.iter().filter_map(|(_, p)| p.as_ref()))
        };
        for port in open().filter(|p| !p.input().after_inputs()) {
            port.deliver(&mut driver)?;
        }
        while let Some(r) = inputs.receive()? {
            driver.offer_input(r);
        }
        for port in open().filter(|p| p.input().after_inputs()) {
            port.deliver(&mut driver)?;
        }
        status.report_every_cycle(driver.reports_every_cycle());
        let turn = driver.turn(Instant::now());
        for send in &turn.sends {
            if !send.delay.is_zero() {
                std::thread::sleep(send.delay);
            }
            match send.output {
                Output::Sample(s) => outputs.publish(s)?,
                Output::Withheld(h) => outputs.publish_withheld(h)?,
            };
        }
        if turn.sends.is_empty() {
            // Between outputs: a restarted reader gets the newest one now, not at the next one.
            outputs.update_connections()?;
        }
        if let Some(ns) = driver.task().stage_ns()
            && !turn.cycles.is_empty()
        {
            status.stage(0, ns[0]);
            status.stage(1, ns[1]);
        }
        status.set_faults_applied(driver.faults_applied());
        for c in &turn.cycles {
            status.cycle(c.tick, c.sim_time_s, c.compute_ns)?;
        }
        cycles += turn.cycles.len() as u64;
        status.set_awaits(turn.awaits.0, turn.awaits.1);
        // The terrain's refusals count; a standby's view of its peers does not (their
        // samples are the inputs' consumers' to judge).
        let terrain_rejected: u64 = others
            .iter()
            .filter(|(s, _)| *s == SideInput::TerrainPatch)
            .filter_map(|(_, p)| p.as_ref().map(SidePort::rejected))
            .sum();
        let rejected = inputs.rejected()
            + terrain_rejected
            + waking.iter().map(SidePort::rejected).sum::<u64>()
            + controls.as_ref().map_or(0, |c| c.rejected())
            + driver.task().rejected();
        status.set_input_counters(rejected, driver.task().late());
    }
}
