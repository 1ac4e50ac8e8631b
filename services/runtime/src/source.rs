//! The process executor of a [`Source`] (the sim, or a robot's hardware driver): its ports,
//! the samples of each tick sent in order, and the clock — in lockstep it waits for the
//! supervisor's clock gate and for the tick's command (for as long as the VMC and the estimator
//! are up), in real time it keeps an absolute wall-clock schedule (an overrun slips it) and
//! applies the newest command.

use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use shm_types::{
    Awaits, Control, ControlLatch, JointCommand, LockstepRelease, ProcessState, ProducerKind,
};

use node::commands::{CommandPicker, TickCommand, Torques};
use node::{Command, Source};

use crate::ports::Qos;
use crate::{ClockMode, Inbox, Outbox, Process, ProcessArgs, Received, StatusReporter, Wakers};

/// The command line of a source.
#[derive(Parser, Debug)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
}

/// The `main` of a source's process (see [`crate::process_main`]).
pub fn main<S: Source>() -> std::process::ExitCode {
    crate::process_main(ProducerKind::Sim.process_name(), || {
        run::<S>(&Cli::parse().common)
    })
}

/// Lockstep's clock gate from the supervisor.
struct LockstepPorts {
    release: Inbox<LockstepRelease>,
}

struct Lockstep<'a> {
    ports: &'a LockstepPorts,
    through_tick: Option<u64>,
}

impl Lockstep<'_> {
    fn take_in(&mut self) -> Result<()> {
        if let Some(r) = self.ports.release.latest()? {
            self.through_tick = Some(r.through_tick);
        }
        Ok(())
    }
}

/// The supervisor's controls: which stages are down and which VMC instance is active, from
/// which tick.
struct Controls<'a> {
    inbox: &'a Inbox<Control>,
    latch: ControlLatch,
}

impl Controls<'_> {
    fn take_in(&mut self) -> Result<()> {
        while let Some(c) = self.inbox.receive()? {
            if let Received::Valid(c) = c {
                self.latch.offer(c);
            }
        }
        Ok(())
    }

    /// Lockstep: whether a command is coming for `tick`: the VMC and the estimate it needs are
    /// up.
    fn expects_command(&mut self, tick: u64) -> bool {
        let c = self.latch.for_tick(tick);
        !c.is_down(ProducerKind::Vmc) && !c.is_down(ProducerKind::Estimator)
    }
}

/// The commands' inbox and the choice of each tick's command.
struct CommandGate<'a> {
    inbox: &'a Inbox<JointCommand>,
    picker: CommandPicker,
}

impl CommandGate<'_> {
    fn rejected(&self) -> u64 {
        self.inbox.rejected() + self.picker.over_limit() + self.picker.not_active()
    }

    /// Tick `k`'s command from the VMC instance `controls` names active for it.
    fn for_tick(&mut self, k: u64, controls: &mut Controls) -> Result<TickCommand> {
        controls.take_in()?;
        let active = controls.latch.for_tick(k).active_vmc;
        let mut received = Vec::new();
        while let Some(r) = self.inbox.receive()? {
            received.push(r);
        }
        Ok(self.picker.for_tick(k, active, received))
    }
}

/// Runs a source until a termination signal.
pub fn run<S: Source>(args: &ProcessArgs) -> Result<()> {
    let scenario = scenario::Scenario::load(&args.scenario)?;
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(args, ProducerKind::Sim.process_name(), ProducerKind::Sim)?;
    let names = domain.names();
    let robot = robot_model::RobotDescription::load(&args.robot)?;
    let mut source = S::open(&args.setup(&robot, &scenario, false))?;
    let truth = Outbox::new(&node, &names.ground_truth(), Qos::RECORDED, me)?;
    let patch = Outbox::new(&node, &names.terrain_patch(), Qos::CONTROL, me)?;
    let sensors = Outbox::new(&node, &names.sensors(), Qos::SENSORS, me)?;
    let commands = Inbox::new(&node, &names.command(), Qos::of(names, &names.command()))?
        .only_from(ProducerKind::Vmc);
    let mut gate = CommandGate {
        inbox: &commands,
        picker: CommandPicker::new(source.torque_limits_nm()),
    };
    let lockstep_ports = match args.mode {
        ClockMode::Lockstep => Some(LockstepPorts {
            release: Inbox::new(&node, &names.lockstep(), Qos::CONTROL)?
                .only_from(ProducerKind::Supervisor),
        }),
        ClockMode::Realtime => None,
    };
    let control_inbox =
        Inbox::new(&node, &names.control(), Qos::CONTROL)?.only_from(ProducerKind::Supervisor);
    let mut controls = Controls {
        inbox: &control_inbox,
        latch: ControlLatch::default(),
    };
    // Realtime steps on the clock and reads what has come: only lockstep waits for samples.
    let waitset = crate::waitset()?;
    let mut wakers = crate::Wakers::new(&waitset);
    if let Some(l) = &lockstep_ports {
        wakers.attach(&commands)?;
        wakers.attach(&l.release)?;
        wakers.attach(&control_inbox)?;
    }
    let mut lockstep = lockstep_ports.as_ref().map(|ports| Lockstep {
        ports,
        through_tick: None,
    });
    status.set_state(ProcessState::Ready)?;

    let period_ns = (scenario.sim.dt_s * 1e9) as u64;
    // Realtime: the wall-clock instant the next step is due. A step that overran a whole period
    // slips the clock instead of catching up in a burst of back-to-back steps (which, at the
    // sim's priority, would starve the stack of the CPU while the robot runs blind).
    let mut due_ns = shm_types::monotonic_ns() + period_ns;
    let mut slips: u64 = 0;
    let mut late: u64 = 0;
    loop {
        let k = source.tick();
        let t = source.time_s();
        if let Some(l) = lockstep.as_mut()
            && let Wait::Terminate = released(&wakers, l, k, &mut status)?
        {
            return Ok(());
        }
        let samples = source.samples()?;
        truth.publish(samples.truth)?;
        if let Some(p) = samples.patch {
            patch.publish(*p)?;
        }
        sensors.publish(samples.sensors)?;
        if k >= source.last_tick() {
            status.set_state(ProcessState::Finished)?;
            tracing::info!("sim: scenario done at tick {k}; waiting to be stopped");
            wait_for_termination(&node);
            return Ok(());
        }
        let fresh = match lockstep.as_mut() {
            Some(l) => {
                match command_lockstep(&wakers, &mut gate, l, &mut controls, k, &mut status)? {
                    Wait::Terminate => return Ok(()),
                    Wait::Done(c) => c,
                }
            }
            None => {
                sleep_until_ns(due_ns);
                due_ns += period_ns;
                let now = shm_types::monotonic_ns();
                if now > due_ns {
                    slips += 1;
                    tracing::debug!(
                        "sim: tick {k} overran by {} µs; clock slipped",
                        (now - due_ns) / 1000
                    );
                    due_ns = now + period_ns;
                }
                if terminating(&node) {
                    return Ok(());
                }
                gate.for_tick(k, &mut controls)?.command
            }
        };
        if fresh.is_none() {
            late += 1;
        }
        // Realtime: a command that came after its tick still shows a live controller: it is
        // applied (held, counted late) and keeps the watchdog off. Lockstep has no lag (the sim
        // waits), so an older command there is only stale.
        let late_command = match (fresh, &lockstep) {
            (None, None) => gate.picker.take_late(k, source.hold_ticks()),
            _ => None,
        };
        let cycle_ns = source.step(Command {
            fresh,
            late: late_command,
            step_at_ns: shm_types::monotonic_ns(),
        });
        status.set_input_counters(gate.rejected(), late);
        status.set_overruns(slips);
        status.cycle(k, t, cycle_ns)?;
    }
}

/// How a lockstep wait ended.
enum Wait<T> {
    Done(T),
    Terminate,
}

/// One bounded wait of the WaitSet; `Terminate` on SIGTERM/SIGINT (another signal, e.g. SIGCONT
/// after a stall, is not a reason to stop). A process waiting here is alive: it reports so.
fn wait_once(wakers: &Wakers, status: &mut StatusReporter) -> Result<Wait<()>> {
    let woke = wakers
        .wait(crate::WAIT_SLICE)
        .context("waiting in lockstep")?;
    status.idle()?;
    Ok(match woke {
        WaitSetRunResult::TerminationRequest => Wait::Terminate,
        _ => Wait::Done(()),
    })
}

/// Lockstep: waits until the supervisor releases tick `k` (it holds the clock to take every
/// sample in, or to act between two ticks). No timeout: a stalled supervisor stalls the run.
fn released(
    wakers: &Wakers,
    l: &mut Lockstep,
    k: u64,
    status: &mut StatusReporter,
) -> Result<Wait<()>> {
    status.set_awaits(Awaits::Release, k);
    loop {
        l.take_in()?;
        if l.through_tick.is_some_and(|t| t >= k) {
            status.set_awaits(Awaits::Nothing, 0);
            return Ok(Wait::Done(()));
        }
        if let Wait::Terminate = wait_once(wakers, status)? {
            return Ok(Wait::Terminate);
        }
    }
}

/// Lockstep: waits until the VMC has done tick `k`, for as long as it and the estimator are up
/// (the supervisor says when one is down: its pidfd, not a clock). No timeout: a stall of any
/// process stalls the run and changes nothing in it.
fn command_lockstep(
    wakers: &Wakers,
    commands: &mut CommandGate,
    l: &mut Lockstep,
    controls: &mut Controls,
    k: u64,
    status: &mut StatusReporter,
) -> Result<Wait<Option<(Torques, u64)>>> {
    status.set_awaits(Awaits::Command, k);
    loop {
        let tick = commands.for_tick(k, controls)?;
        if tick.command.is_some() || tick.done {
            status.set_awaits(Awaits::Nothing, 0);
            return Ok(Wait::Done(tick.command));
        }
        l.take_in()?;
        if !controls.expects_command(k) {
            status.set_awaits(Awaits::Nothing, 0);
            return Ok(Wait::Done(None));
        }
        if let Wait::Terminate = wait_once(wakers, status)? {
            return Ok(Wait::Terminate);
        }
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so periods do not drift).
fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: valid timespec pointer; a null remainder is allowed with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}

/// Holds the finished scenario until SIGTERM/SIGINT.
fn wait_for_termination(node: &Node<ipc::Service>) {
    while !matches!(
        node.wait(Duration::from_millis(50)),
        Err(NodeWaitFailure::TerminationRequest)
    ) {}
}

/// Whether SIGTERM/SIGINT asked the process to end (another signal, e.g. SIGCONT after a
/// stall, is not a reason to stop).
fn terminating(node: &Node<ipc::Service>) -> bool {
    matches!(
        node.wait(Duration::ZERO),
        Err(NodeWaitFailure::TerminationRequest)
    )
}
