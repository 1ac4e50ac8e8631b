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
use runtime::{ClockMode, Faults, Inbox, Outbox, Process, ProcessArgs, Received};
use scenario::Scenario;
use shm_types::{
    Control, Corruption, JointCommand, PlanSample, ProcessState, ProducerKind, Provenance,
    StateEstimate, SystemMode, WireEnum,
};
use vmc::{Controller, PlanLatch, PlanUse, VmcConfig};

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
    runtime::process_main("vmc", || {
        let cli = Cli::parse();
        if cli.leg_test {
            run_leg_test(cli)
        } else {
            run(cli)
        }
    })
}

/// Result of waiting for the WaitSet.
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

fn run(cli: Cli) -> Result<()> {
    let cfg = VmcConfig::load(&cli.config)?;
    let standby = cli.standby;
    let args = cli.common;
    let robot = RobotDescription::load(&args.robot)?;
    let scenario = Scenario::load(&args.scenario)?;
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(&args, "vmc", ProducerKind::Vmc)?;
    let names = domain.names();
    let estimates = Inbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL)?
        .only_from(ProducerKind::Estimator);
    let plans = Inbox::<PlanSample>::new(&node, &names.plan(), Qos::CONTROL)?
        .only_from(ProducerKind::Planner);
    let controls = Inbox::<Control>::new(&node, &names.control(), Qos::CONTROL)?
        .only_from(ProducerKind::Supervisor);
    let commands = Outbox::<JointCommand>::new(&node, &names.command(), Qos::CONTROL, me)?;
    let mut faults = Faults::new(&node, names, me)?;
    let waitset = runtime::waitset()?;
    let _g1 = runtime::attach(&waitset, &estimates)?;
    let _g2 = runtime::attach(&waitset, &plans)?;
    status.set_state(ProcessState::Ready)?;

    let lockstep_wait = Duration::from_secs_f64(scenario.sim.lockstep_wait_ms / 1000.0);
    let stale_hold_s = cfg.stale_plan_hold_s;
    let mut controller = Controller::new(cfg, &robot);
    let mut latch = PlanLatch::default();
    // Until the supervisor says otherwise: planner instance 0, nominal.
    let mut control = Control::default();
    let mut heard_control = false;
    let mut stale_plans: u64 = 0;
    let mut late_plans = 0;
    let take_plans = |latch: &mut PlanLatch| -> Result<()> {
        plans.clear_events();
        while let Some(r) = plans.receive()? {
            if let Received::Valid(p) = r {
                latch.offer(p);
            }
        }
        Ok(())
    };
    loop {
        if let Wake::Terminate = wait(&waitset, runtime::WAIT_SLICE)? {
            return Ok(());
        }
        status.idle()?;
        estimates.clear_events();
        take_plans(&mut latch)?;
        if let Some(c) = controls.latest()? {
            control = c;
            heard_control = true;
        }
        let Some(estimate) = estimates.latest()? else {
            continue;
        };
        let tick = estimate.header.tick;
        // Lockstep: the plan due at this tick must be the one used, for determinism.
        if args.mode == ClockMode::Lockstep {
            let deadline = Instant::now() + lockstep_wait;
            while latch
                .for_tick(&control, tick)
                .is_none_or(|p| p.next_tick <= tick)
            {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    late_plans += 1;
                    break;
                }
                match wait(&waitset, left.min(runtime::WAIT_SLICE))? {
                    Wake::Terminate => return Ok(()),
                    Wake::Timeout | Wake::Events => {}
                }
                take_plans(&mut latch)?;
                if let Some(c) = controls.latest()? {
                    control = c;
                }
            }
        }
        let started = Instant::now();
        // The supervisor's safe stand (the estimate has been late) overrides the plan.
        match SystemMode::from_wire(control.mode) {
            Some(SystemMode::SafeStand) => controller.enter_safe_stand(),
            _ => controller.leave_safe_stand(),
        }
        let plan = latch.for_tick(&control, tick);
        let used = plan.map(|p| {
            let (used, how) = vmc::plans::usable(&p, estimate.header.sim_time_s, stale_hold_s);
            if how != PlanUse::Fresh {
                stale_plans += 1;
            }
            used
        });
        let (mode, torque_nm) = controller.update(&estimate, used.as_ref());
        let inputs = Provenance {
            sensor_tick: estimate.header.inputs.sensor_tick,
            sensor_stamp_ns: estimate.header.inputs.sensor_stamp_ns,
            estimate_tick: tick,
            estimate_stamp_ns: estimate.header.stamp_ns,
            plan_tick: plan.map_or(0, |p| p.header.tick),
            plan_stamp_ns: plan.map_or(0, |p| p.header.stamp_ns),
            plan_instance: plan.map_or(0, |p| p.header.producer.instance),
            _pad: 0,
        };
        let mut command = JointCommand {
            header: commands.header(tick, estimate.header.sim_time_s, inputs),
            mode: mode.to_wire(),
            _pad: 0,
            torque_nm,
        };
        let compute_ns = started.elapsed().as_nanos() as u64;
        command.header.set_compute_ns(compute_ns);
        // A hot standby keeps its controller in step with the robot and stays silent until
        // the supervisor makes it the active VMC.
        let active = if heard_control {
            control.active_vmc == args.instance
        } else {
            !standby
        };
        if active {
            faults.publish(tick, &commands, command, |c, how| match how {
                Corruption::Nan => c.torque_nm[0] = f64::NAN,
                Corruption::Inf => c.torque_nm[1] = f64::INFINITY,
                // Far beyond any joint's limit: the sim refuses it rather than saturate it.
                Corruption::OutOfRange => c.torque_nm[2] = 1.0e6,
            })?;
        }
        status.set_input_counters(
            estimates.rejected() + plans.rejected() + controls.rejected(),
            late_plans + stale_plans,
        );
        status.set_faults_applied(faults.applied());
        status.cycle(tick, estimate.header.sim_time_s, compute_ns)?;
    }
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
        let target = leg_test::gait_target(&cfg.file, home_foot(vmc_leg), t);
        let tau_vmc = leg_test::vmc_torques(
            &cfg.vmc,
            kin.leg(vmc_leg),
            &target,
            &leg_slice(q, vmc_leg),
            &leg_slice(qd, vmc_leg),
        );
        let vmc_ns = vmc_started.elapsed().as_nanos() as u64;
        let id_started = Instant::now();
        let target = leg_test::gait_target(&cfg.file, home_foot(id_leg), t);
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
