//! `sim_process`: the robot's hardware. Publishes ground truth, the terrain patch and the sensors
//! of tick k, takes the joint command of tick k, steps, and does it again — in lockstep (waits
//! for the command) or in real time (a fixed wall-clock period, late commands held). A hardware
//! watchdog applies joint damping when commands stop coming.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use robot_model::RobotDescription;
use runtime::iceoryx2::node::NodeWaitFailure;
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{ClockMode, Inbox, Outbox, Process, ProcessArgs, Received, StatusReporter};
use scenario::Scenario;
use shm_types::{
    Control, ControlLatch, GroundTruth, JointCommand, LockstepRelease, ProcessState, ProducerKind,
    Provenance, SensorSample, TerrainPatch,
};
use sim::Simulation;
use sim::commands::{CommandPicker, TickCommand};

#[derive(Parser, Debug)]
#[command(about = "The simulated quadruped (rapier3d), torque-driven, with sensors.")]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
}

fn main() -> ExitCode {
    runtime::process_main("sim", || run(Cli::parse()))
}

struct Ports {
    sensors: Outbox<SensorSample>,
    truth: Outbox<GroundTruth>,
    patch: Outbox<TerrainPatch>,
    commands: Inbox<JointCommand>,
    status: StatusReporter,
}

/// Lockstep's inputs from the supervisor: the clock gate and the control (which stages are
/// down).
struct LockstepPorts {
    release: Inbox<LockstepRelease>,
    controls: Inbox<Control>,
}

struct Lockstep<'a> {
    ports: &'a LockstepPorts,
    through_tick: Option<u64>,
    control: ControlLatch,
}

impl Lockstep<'_> {
    fn take_in(&mut self) -> Result<()> {
        let p = self.ports;
        p.release.clear_events();
        p.controls.clear_events();
        if let Some(r) = p.release.latest()? {
            self.through_tick = Some(r.through_tick);
        }
        while let Some(c) = p.controls.receive()? {
            if let Received::Valid(c) = c {
                self.control.offer(c);
            }
        }
        Ok(())
    }

    /// Whether a command is coming for `tick`: the VMC and the estimate it needs are up.
    fn expects_command(&mut self, tick: u64) -> bool {
        let c = self.control.for_tick(tick);
        !c.is_down(ProducerKind::Vmc) && !c.is_down(ProducerKind::Estimator)
    }
}

fn run(cli: Cli) -> Result<()> {
    let args = cli.common;
    let robot = RobotDescription::load(&args.robot)?;
    let scenario = Scenario::load(&args.scenario)?;
    let Process {
        status,
        me,
        node,
        domain,
    } = Process::start(&args, "sim", ProducerKind::Sim)?;
    let names = domain.names();
    let mut ports = Ports {
        truth: Outbox::new(&node, &names.ground_truth(), Qos::RECORDED, me)?,
        patch: Outbox::new(&node, &names.terrain_patch(), Qos::CONTROL, me)?,
        sensors: Outbox::new(&node, &names.sensors(), Qos::SENSORS, me)?,
        commands: Inbox::new(&node, &names.command(), Qos::CONTROL)?.only_from(ProducerKind::Vmc),
        status,
    };
    let lockstep_ports = match args.mode {
        ClockMode::Lockstep => Some(LockstepPorts {
            release: Inbox::new(&node, &names.lockstep(), Qos::CONTROL)?
                .only_from(ProducerKind::Supervisor),
            controls: Inbox::new(&node, &names.control(), Qos::CONTROL)?
                .only_from(ProducerKind::Supervisor),
        }),
        ClockMode::Realtime => None,
    };
    let waitset = runtime::waitset()?;
    let _guard = runtime::attach(&waitset, &ports.commands)?;
    let _lockstep_guards = match &lockstep_ports {
        Some(l) => Some((
            runtime::attach(&waitset, &l.release)?,
            runtime::attach(&waitset, &l.controls)?,
        )),
        None => None,
    };
    let mut lockstep = lockstep_ports.as_ref().map(|ports| Lockstep {
        ports,
        through_tick: None,
        control: ControlLatch::default(),
    });

    let mut gate = CommandGate {
        inbox: &ports.commands,
        picker: CommandPicker::new(robot.joints.torque_limit_nm),
    };
    let mut sim = Simulation::new(&robot, &scenario);
    ports.status.set_state(ProcessState::Ready)?;
    tracing::info!(
        "sim: {} on {:?}, {} ticks of {} s, {} substeps, {}",
        scenario.name,
        scenario.terrain,
        scenario.ticks(),
        scenario.sim.dt_s,
        scenario.sim.substeps,
        args.mode.as_str()
    );

    let dt = scenario.sim.dt_s;
    let watchdog_ticks = (scenario.sim.watchdog_s / dt).ceil() as u64;
    let patch_period = scenario.sim.patch_period_ticks();
    let period_ns = (dt * 1e9) as u64;
    // Realtime: the wall-clock instant the next step is due. A step that overran a whole period
    // slips the clock instead of catching up in a burst of back-to-back steps (which, at the
    // sim's priority, would starve the stack of the CPU while the robot runs blind).
    let mut due_ns = shm_types::monotonic_ns() + period_ns;
    let mut slips: u64 = 0;
    let mut drives = sim::Drives::new(watchdog_ticks);
    let mut late: u64 = 0;
    // The command applied in the last step (its stamp, the step's start) and that cycle's
    // compute time, for the next ground truth.
    let mut applied: (u64, u64) = (0, 0);
    let mut last_cycle_ns: u64 = 0;

    loop {
        let k = sim.tick();
        let t = sim.time_s();
        if let Some(l) = lockstep.as_mut()
            && let Wait::Terminate = released(&waitset, l, k, &mut ports.status)?
        {
            return Ok(());
        }
        let started = Instant::now();
        let mut truth = sim.ground_truth();
        truth.header = ports.truth.header(k, t, Provenance::default());
        truth.header.set_compute_ns(last_cycle_ns);
        (truth.applied_command_stamp_ns, truth.applied_at_ns) = applied;
        ports.truth.publish(truth)?;
        if k.is_multiple_of(patch_period) {
            let mut patch = sim.terrain_patch();
            patch.header = ports.patch.header(k, t, Provenance::default());
            ports.patch.publish(patch)?;
        }
        let mut sensors = sim.sensors(&truth);
        sensors.header = ports.sensors.header(k, t, Provenance::default());
        ports.sensors.publish(sensors)?;
        let compute_ns = started.elapsed().as_nanos() as u64;

        if k >= scenario.ticks() {
            ports.status.set_state(ProcessState::Finished)?;
            tracing::info!("sim: scenario done at tick {k}; waiting to be stopped");
            wait_for_termination(&node);
            return Ok(());
        }

        let fresh = match lockstep.as_mut() {
            Some(l) => match command_lockstep(&waitset, &mut gate, l, k, &mut ports.status)? {
                Wait::Terminate => return Ok(()),
                Wait::Done(c) => c,
            },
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
                gate.for_tick(k)?.command
            }
        };
        let step_at = shm_types::monotonic_ns();
        applied = (fresh.map_or(0, |(_, stamp)| stamp), step_at);
        if fresh.is_none() {
            late += 1;
            sim.count_late_command();
        }
        // Realtime: a command that came after its tick still shows a live controller: it is
        // applied (held, counted late) and keeps the watchdog off. Lockstep has no lag (the sim
        // waits), so an older command there is only stale.
        let late_command = match (fresh, &lockstep) {
            (None, None) => gate.take_late(k, watchdog_ticks),
            _ => None,
        };
        let (input, held) = drives.input(fresh.map(|(t, _)| t), late_command);
        let step_started = Instant::now();
        sim.step(input, held);
        let step_ns = step_started.elapsed().as_nanos() as u64;
        ports.status.set_input_counters(gate.rejected(), late);
        ports.status.set_overruns(slips);
        last_cycle_ns = compute_ns + step_ns;
        ports.status.cycle(k, t, last_cycle_ns)?;
    }
}

type Torques = sim::Torques;

/// How a lockstep wait ended.
enum Wait<T> {
    Done(T),
    Terminate,
}

/// The commands' inbox and the choice of each tick's command ([`sim::commands`]).
struct CommandGate<'a> {
    inbox: &'a Inbox<JointCommand>,
    picker: CommandPicker,
}

impl CommandGate<'_> {
    fn rejected(&self) -> u64 {
        self.inbox.rejected() + self.picker.over_limit()
    }

    fn take_late(&mut self, k: u64, max_age: u64) -> Option<Torques> {
        self.picker.take_late(k, max_age)
    }

    /// The valid command for tick `k` among those pending, and whether the VMC has done it.
    fn for_tick(&mut self, k: u64) -> Result<TickCommand> {
        self.inbox.clear_events();
        let mut received = Vec::new();
        while let Some(r) = self.inbox.receive()? {
            received.push(r);
        }
        Ok(self.picker.for_tick(k, received))
    }
}

/// One bounded wait of the WaitSet; `Terminate` on SIGTERM/SIGINT (another signal, e.g. SIGCONT
/// after a stall, is not a reason to stop). A process waiting here is alive: it reports so.
fn wait_once(waitset: &WaitSet<ipc::Service>, status: &mut StatusReporter) -> Result<Wait<()>> {
    let woke = waitset
        .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, runtime::WAIT_SLICE)
        .map_err(|e| anyhow::anyhow!("{e:?}"))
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
    waitset: &WaitSet<ipc::Service>,
    l: &mut Lockstep,
    k: u64,
    status: &mut StatusReporter,
) -> Result<Wait<()>> {
    loop {
        l.take_in()?;
        if l.through_tick.is_some_and(|t| t >= k) {
            return Ok(Wait::Done(()));
        }
        if let Wait::Terminate = wait_once(waitset, status)? {
            return Ok(Wait::Terminate);
        }
    }
}

/// Lockstep: waits until the VMC has done tick `k`, for as long as it and the estimator are up
/// (the supervisor says when one is down: its pidfd, not a clock). No timeout: a stall of any
/// process stalls the run and changes nothing in it.
fn command_lockstep(
    waitset: &WaitSet<ipc::Service>,
    commands: &mut CommandGate,
    l: &mut Lockstep,
    k: u64,
    status: &mut StatusReporter,
) -> Result<Wait<Option<(Torques, u64)>>> {
    loop {
        let tick = commands.for_tick(k)?;
        if tick.command.is_some() || tick.done {
            return Ok(Wait::Done(tick.command));
        }
        l.take_in()?;
        if !l.expects_command(k) {
            return Ok(Wait::Done(None));
        }
        if let Wait::Terminate = wait_once(waitset, status)? {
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
