//! `vmc`: on every state estimate, joint torques from the bottom controller, with the latched
//! plan of the planner. With `--leg-test`, the paper's one-leg comparison instead (§VII-D,
//! `vmc::leg_test`): a leg under VMC beside a leg under inverse dynamics, the trunk held fixed.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Parser;
use robot_model::RobotDescription;
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::task::Side;
use runtime::{ClockMode, Due, Inbox, Outbox, Process, ProcessArgs, Received, Setup, Task};
use scenario::Scenario;
use shm_types::{
    Control, JointCommand, PlanSample, ProcessState, ProducerKind, Provenance, StateEstimate,
    WireEnum,
};
use vmc::{VmcConfig, VmcNode};

#[derive(Parser, Debug)]
#[command(about = "The bottom controller: joint torques from the state estimate and the plan.")]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Controller settings (RON): `vmc.ron`, or with `--leg-test` `leg_vmc_vs_id.ron`.
    #[arg(long)]
    config: std::path::PathBuf,
    /// The VMC-against-inverse-dynamics leg test (the scenario holds the trunk fixed).
    #[arg(long)]
    leg_test: bool,
    /// Start as a hot standby: compute every tick, publish only once a `Control` names this
    /// instance the active VMC.
    #[arg(long)]
    standby: bool,
}

fn main() -> ExitCode {
    runtime::check::main_with_check("vmc", check, || {
        let cli = Cli::parse();
        if cli.leg_test {
            run_leg_test(cli)
        } else {
            runtime::task::run::<Vmc>(&cli.common, Vmc::load(&cli.config)?, cli.standby)
        }
    })
}

/// `vmc --check-config FILE [--leg-test]`: a VMC config, or the leg test's (whose gait and
/// legs the supervisor measures the tracking against).
fn check(config: &std::path::Path, args: &[String]) -> Result<runtime::ConfigFacts> {
    if !args.iter().any(|a| a == "--leg-test") {
        VmcConfig::load(config)?;
        return Ok(runtime::ConfigFacts::default());
    }
    let cfg = vmc::leg_test::LegTestConfig::load(config)?;
    Ok(runtime::ConfigFacts {
        leg_test: Some(runtime::check::LegTestFacts {
            gait: cfg.gait,
            vmc_leg: cfg.vmc_leg.name().to_owned(),
            id_leg: cfg.id_leg.name().to_owned(),
        }),
        ..Default::default()
    })
}

/// The bottom controller as the runtime's task: on every estimate, the command of the plan the
/// supervisor's control names for that tick; in lockstep, once the plan due at it is in.
struct Vmc {
    node: VmcNode,
    plans: Side<PlanSample>,
    lockstep: bool,
}

impl Task for Vmc {
    type Config = VmcConfig;
    type Input = StateEstimate;
    type Output = JointCommand;
    const KIND: ProducerKind = ProducerKind::Vmc;
    const ACTIVE_OF: Option<fn(&Control) -> u32> = Some(|c| c.active_vmc);

    fn load(path: &std::path::Path) -> Result<VmcConfig> {
        Ok(VmcConfig::load(path)?)
    }
    fn facts(_: &VmcConfig) -> runtime::ConfigFacts {
        runtime::ConfigFacts::default()
    }
    fn open(cfg: VmcConfig, setup: &Setup) -> Result<Self> {
        let robot = RobotDescription::load(&setup.args.robot)?;
        Ok(Self {
            node: VmcNode::new(cfg, &robot),
            plans: setup.side(&setup.names().plan(), ProducerKind::Planner)?,
            lockstep: setup.args.mode == ClockMode::Lockstep,
        })
    }
    fn poll(&mut self) -> Result<()> {
        while let Some(r) = self.plans.receive()? {
            match r {
                Received::Valid(p) => self.node.offer_plan(p),
                Received::Withheld(h) | Received::Rejected(Some(h)) if self.lockstep => {
                    self.node.offer_plan_done(h.producer.instance, h.tick);
                }
                _ => {}
            }
        }
        Ok(())
    }
    /// Lockstep: the plan due at this tick must be the one used, for determinism; it comes for
    /// as long as its planner is up.
    fn ready(&mut self, tick: u64, control: &Control) -> bool {
        !self.node.awaits_plan(control, tick)
    }
    fn step(&mut self, estimate: &StateEstimate, due: Due) -> Option<JointCommand> {
        Some(self.node.step(estimate, &due.control))
    }
    fn late(&self) -> u64 {
        self.node.stale_plans()
    }
}

/// Result of waiting for the WaitSet (the leg test's loop).
enum Wake {
    Events,
    Timeout,
    Terminate,
}

fn wait(waitset: &WaitSet<ipc::Service>, timeout: Duration) -> Result<Wake> {
    let mut fired = false;
    let on_event = |_| {
        fired = true;
        CallbackProgression::Continue
    };
    let result = waitset
        .wait_and_process_once_with_timeout(on_event, timeout)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(match result {
        // Interrupt: another signal (e.g. SIGCONT after a stall); a termination is reported as
        // TerminationRequest.
        WaitSetRunResult::TerminationRequest => Wake::Terminate,
        _ if fired => Wake::Events,
        _ => Wake::Timeout,
    })
}

/// The leg test's loop: on every estimate, the VMC leg's and the ID leg's torques (each law
/// timed as its own stage of the cycle), the other legs held at home.
fn run_leg_test(cli: Cli) -> Result<()> {
    use robot_model::Kinematics;
    use shm_types::{ControlMode, JOINTS_PER_LEG, Leg, NUM_JOINTS};
    use vmc::leg_test::{self, LegDynamics, LegTestConfig};

    let cfg = LegTestConfig::load(&cli.config)?;
    let args = cli.common;
    let robot = RobotDescription::load(&args.robot)?;
    let scenario = Scenario::load(&args.scenario)?;
    if !scenario.initial.trunk_held {
        anyhow::bail!(
            "{}: the leg test needs `initial: (trunk_held: true)` (the trunk on a test stand)",
            args.scenario.display()
        );
    }
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(&args, "vmc", ProducerKind::Vmc)?;
    let names = domain.names();
    let estimates = Inbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL)?
        .only_from(ProducerKind::Estimator);
    let commands = Outbox::<JointCommand>::new(&node, &names.command(), Qos::CONTROL, me)?;
    let waitset = runtime::waitset()?;
    let _guard = runtime::attach(&waitset, &estimates)?;
    status.set_state(ProcessState::Ready)?;

    let kin = Kinematics::new(&robot);
    let gravity = nalgebra::Vector3::new(0.0, 0.0, -shm_types::GRAVITY_MPS2);
    let (vmc_leg, id_leg) = (cfg.vmc_leg, cfg.id_leg);
    let id_dynamics = LegDynamics::new(&robot, id_leg);
    let home_q = robot.home.q_rad;
    let home_foot = |leg: Leg| kin.leg(leg).foot_from_hip(&home_q);
    let leg_slice = |x: &[f64; NUM_JOINTS], leg: Leg| -> [f64; JOINTS_PER_LEG] {
        std::array::from_fn(|j| x[shm_types::joint_index(leg, j)])
    };
    loop {
        if let Wake::Terminate = wait(&waitset, runtime::WAIT_SLICE)? {
            return Ok(());
        }
        estimates.clear_events();
        let Some(estimate) = estimates.latest()? else {
            continue;
        };
        let started = Instant::now();
        let t = estimate.header.sim_time_s;
        let (q, qd) = (
            &estimate.joints.position_rad,
            &estimate.joints.velocity_rad_s,
        );
        let mut torque_nm = [0.0; NUM_JOINTS];
        for leg in Leg::ALL {
            let tau = leg_test::hold_torques(
                &cfg.file.hold,
                &home_q,
                &leg_slice(q, leg),
                &leg_slice(qd, leg),
            );
            for j in 0..JOINTS_PER_LEG {
                torque_nm[shm_types::joint_index(leg, j)] = tau[j];
            }
        }
        let vmc_started = Instant::now();
        let target = leg_test::gait_target(&cfg.gait, home_foot(vmc_leg), t);
        let tau_vmc = leg_test::vmc_torques(
            &cfg.vmc,
            kin.leg(vmc_leg),
            &target,
            &leg_slice(q, vmc_leg),
            &leg_slice(qd, vmc_leg),
        );
        let vmc_ns = vmc_started.elapsed().as_nanos() as u64;
        let id_started = Instant::now();
        let target = leg_test::gait_target(&cfg.gait, home_foot(id_leg), t);
        // A target without a joint solution: the leg holds home (counted as a late input).
        let tau_id = leg_test::id_torques(
            &cfg.file.id,
            kin.leg(id_leg),
            &id_dynamics,
            &target,
            &leg_slice(q, id_leg),
            &leg_slice(qd, id_leg),
            gravity,
        );
        let id_ns = id_started.elapsed().as_nanos() as u64;
        let limit = robot.joints.torque_limit_nm;
        for j in 0..JOINTS_PER_LEG {
            torque_nm[shm_types::joint_index(vmc_leg, j)] = tau_vmc[j].clamp(-limit, limit);
            if let Some(tau) = tau_id {
                torque_nm[shm_types::joint_index(id_leg, j)] = tau[j].clamp(-limit, limit);
            }
        }
        let inputs = Provenance {
            sensor_tick: estimate.header.inputs.sensor_tick,
            sensor_stamp_ns: estimate.header.inputs.sensor_stamp_ns,
            estimate_tick: estimate.header.tick,
            estimate_stamp_ns: estimate.header.stamp_ns,
            ..Default::default()
        };
        let mut command = JointCommand {
            header: commands.header(estimate.header.tick, t, inputs),
            mode: ControlMode::Vmc.to_wire(),
            _pad: 0,
            torque_nm,
        };
        let compute_ns = started.elapsed().as_nanos() as u64;
        command.header.set_compute_ns(compute_ns);
        commands.publish(command)?;
        status.stage(0, vmc_ns);
        status.stage(1, id_ns);
        status.set_input_counters(estimates.rejected(), 0);
        status.cycle(estimate.header.tick, t, compute_ns)?;
    }
}
