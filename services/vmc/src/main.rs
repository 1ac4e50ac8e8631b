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
use runtime::{ClockMode, Faults, Inbox, Outbox, Output, Process, ProcessArgs, Received, Standby};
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
            run(cli)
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
    let lockstep = args.mode == ClockMode::Lockstep;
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
    let mut faults = Faults::new(&node, names, me, args.mode)?;
    let waitset = runtime::waitset()?;
    let _g1 = runtime::attach(&waitset, &estimates)?;
    let _g2 = runtime::attach(&waitset, &plans)?;
    let _g3 = runtime::attach(&waitset, &controls)?;
    status.set_state(ProcessState::Ready)?;

    let mut vmc = VmcNode::new(cfg, &robot);
    // A hot standby keeps its controller in step with the robot and stays silent until the
    // supervisor makes it the active VMC. Until the supervisor says otherwise: planner
    // instance 0, nominal.
    let mut control = Standby::new(args.instance, standby, lockstep, |c| c.active_vmc);
    let take_in = |vmc: &mut VmcNode, control: &mut Standby<JointCommand>| -> Result<()> {
        plans.clear_events();
        controls.clear_events();
        while let Some(c) = controls.receive()? {
            if let Received::Valid(c) = c {
                control.offer(c);
            }
        }
        while let Some(r) = plans.receive()? {
            match r {
                Received::Valid(p) => vmc.offer_plan(p),
                Received::Withheld(h) | Received::Rejected(Some(h)) if lockstep => {
                    vmc.offer_plan_done(h.producer.instance, h.tick);
                }
                _ => {}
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
        take_in(&mut vmc, &mut control)?;
        if let Some(out) = control.take_retained() {
            faults.publish_output(&commands, out)?;
        }
        // Lockstep: every estimate in order, every tick an output; realtime: the newest.
        let inputs = estimates.pending(lockstep)?;
        for r in inputs {
            let out = match r {
                Received::Valid(estimate) => {
                    let tick = estimate.header.tick;
                    // Lockstep: the plan due at this tick must be the one used, for
                    // determinism; it comes for as long as its planner is up.
                    while lockstep && vmc.awaits_plan(&control.control_at(tick), tick) {
                        if let Wake::Terminate = wait(&waitset, runtime::WAIT_SLICE)? {
                            return Ok(());
                        }
                        status.idle()?;
                        take_in(&mut vmc, &mut control)?;
                    }
                    let started = Instant::now();
                    let mut command = vmc.step(&estimate, &control.control_at(tick));
                    command.header =
                        commands.header(tick, command.header.sim_time_s, command.header.inputs);
                    command
                        .header
                        .set_compute_ns(started.elapsed().as_nanos() as u64);
                    Output::Sample(command)
                }
                Received::Withheld(h) | Received::Rejected(Some(h)) => {
                    Output::Withheld(commands.header(h.tick, h.sim_time_s, h.inputs))
                }
                Received::Rejected(None) => continue,
            };
            let h = *out.header();
            let compute_ns = if matches!(out, Output::Sample(_)) {
                h.compute_ns
            } else {
                0
            };
            if let Some(out) = control.route(out) {
                faults.publish_output(&commands, out)?;
            }
            let (tick, t) = (h.tick, h.sim_time_s);
            status.set_input_counters(
                estimates.rejected() + plans.rejected() + controls.rejected(),
                vmc.stale_plans(),
            );
            status.set_faults_applied(faults.applied());
            status.cycle(tick, t, u64::from(compute_ns))?;
        }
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
