//! `vmc`: on every state estimate, joint torques from the bottom controller, with the latched
//! plan of the planner.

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
    /// Controller settings (RON).
    #[arg(long)]
    config: std::path::PathBuf,
}

fn main() -> ExitCode {
    runtime::process_main("vmc", || run(Cli::parse()))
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
        estimates.clear_events();
        take_plans(&mut latch)?;
        if let Some(c) = controls.latest()? {
            control = c;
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
        faults.publish(tick, &commands, command, |c, how| match how {
            Corruption::Nan => c.torque_nm[0] = f64::NAN,
            Corruption::Inf => c.torque_nm[1] = f64::INFINITY,
            // Far beyond any joint's limit: the sim refuses it rather than saturate it.
            Corruption::OutOfRange => c.torque_nm[2] = 1.0e6,
        })?;
        status.set_input_counters(
            estimates.rejected() + plans.rejected() + controls.rejected(),
            late_plans + stale_plans,
        );
        status.set_faults_applied(faults.applied());
        status.cycle(tick, estimate.header.sim_time_s, compute_ns)?;
    }
}
