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
use runtime::{ClockMode, Inbox, Outbox, Process, ProcessArgs};
use scenario::Scenario;
use shm_types::{
    JointCommand, PlanSample, ProcessState, ProducerKind, Provenance, StateEstimate, WireEnum,
};
use vmc::{Controller, VmcConfig};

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
        WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => Wake::Terminate,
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
    let estimates = Inbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL)?;
    let plans = Inbox::<PlanSample>::new(&node, &names.plan(), Qos::CONTROL)?;
    let commands = Outbox::<JointCommand>::new(&node, &names.command(), Qos::CONTROL, me)?;
    let waitset = runtime::waitset()?;
    let _g1 = runtime::attach(&waitset, &estimates)?;
    let _g2 = runtime::attach(&waitset, &plans)?;
    status.set_state(ProcessState::Ready)?;

    let lockstep_wait = Duration::from_secs_f64(scenario.sim.lockstep_wait_ms / 1000.0);
    let stale_hold_s = cfg.stale_plan_hold_s;
    let mut controller = Controller::new(cfg, &robot);
    let mut stale_plans: u64 = 0;
    let mut plan: Option<PlanSample> = None;
    let mut late_plans = 0;
    loop {
        if let Wake::Terminate = wait(&waitset, runtime::WAIT_SLICE)? {
            return Ok(());
        }
        estimates.clear_events();
        plans.clear_events();
        if let Some(p) = plans.latest()? {
            plan = Some(p);
        }
        let Some(estimate) = estimates.latest()? else {
            continue;
        };
        let tick = estimate.header.tick;
        // Lockstep: the plan due at this tick must be the one used, for determinism.
        if args.mode == ClockMode::Lockstep {
            let deadline = Instant::now() + lockstep_wait;
            while plan.is_none_or(|p| p.next_tick <= tick) {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    late_plans += 1;
                    break;
                }
                match wait(&waitset, left.min(runtime::WAIT_SLICE))? {
                    Wake::Terminate => return Ok(()),
                    Wake::Timeout | Wake::Events => {}
                }
                plans.clear_events();
                if let Some(p) = plans.latest()? {
                    plan = Some(p);
                }
            }
        }
        let started = Instant::now();
        // A stale plan (older than its validity) is held, then replaced by a stop-and-stand.
        let t = estimate.header.sim_time_s;
        let used = plan.map(|p| {
            let age = t - p.header.sim_time_s;
            if age <= p.valid_for_s {
                return p;
            }
            stale_plans += 1;
            if age <= p.valid_for_s + stale_hold_s {
                p
            } else {
                PlanSample {
                    gait: shm_types::Gait::Stand.to_wire(),
                    forward_mps: 0.0,
                    lateral_mps: 0.0,
                    yaw_rate_rad_s: 0.0,
                    yaw_absolute: 0,
                    ..p
                }
            }
        });
        let (mode, torque_nm) = controller.update(&estimate, used.as_ref());
        let inputs = Provenance {
            sensor_tick: estimate.header.inputs.sensor_tick,
            sensor_stamp_ns: estimate.header.inputs.sensor_stamp_ns,
            estimate_tick: tick,
            estimate_stamp_ns: estimate.header.stamp_ns,
            plan_tick: plan.map_or(0, |p| p.header.tick),
            plan_stamp_ns: plan.map_or(0, |p| p.header.stamp_ns),
        };
        commands.publish(JointCommand {
            header: commands.header(tick, estimate.header.sim_time_s, inputs),
            mode: mode.to_wire(),
            _pad: 0,
            torque_nm,
        })?;
        status.set_input_counters(
            estimates.rejected() + plans.rejected(),
            late_plans + stale_plans,
        );
        status.cycle(
            tick,
            estimate.header.sim_time_s,
            started.elapsed().as_nanos() as u64,
        )?;
    }
}
