//! `planner`: publishes the plan the VMC latches, at its own rate, on the estimator's ticks.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use planner::{Planner, PlannerConfig};
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{Faults, Inbox, Outbox, Process, ProcessArgs};
use scenario::Scenario;
use shm_types::{
    Corruption, PlanSample, ProcessState, ProducerKind, Provenance, StateEstimate, TerrainPatch,
};

#[derive(Parser, Debug)]
#[command(about = "The upper controller: plans velocity, height and gait timing for the VMC.")]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Planner settings (RON).
    #[arg(long)]
    config: std::path::PathBuf,
}

fn main() -> ExitCode {
    runtime::process_main("planner", || run(Cli::parse()))
}

fn run(cli: Cli) -> Result<()> {
    let cfg = PlannerConfig::load(&cli.config)?;
    let args = cli.common;
    let scenario = Scenario::load(&args.scenario)?;
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(
        &args,
        &format!("planner{}", args.instance),
        ProducerKind::Planner,
    )?;
    let names = domain.names();
    let estimates = Inbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL)?
        .only_from(ProducerKind::Estimator);
    let patches = Inbox::<TerrainPatch>::new(&node, &names.terrain_patch(), Qos::CONTROL)?
        .only_from(ProducerKind::Sim);
    let plans = Outbox::<PlanSample>::new(&node, &names.plan(), Qos::CONTROL, me)?;
    let mut faults = Faults::new(&node, names, me)?;
    let waitset = runtime::waitset()?;
    let _guard = runtime::attach(&waitset, &estimates)?;
    status.set_state(ProcessState::Ready)?;

    let period = cfg.period_ticks(scenario.sim.dt_s);
    let mut planner = Planner::new(cfg, &scenario);
    let mut next_tick = 0;
    loop {
        let woke = waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                runtime::WAIT_SLICE,
            )
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        // Interrupt (another signal, e.g. SIGCONT after a stall) is not a reason to stop.
        if woke == WaitSetRunResult::TerminationRequest {
            return Ok(());
        }
        estimates.clear_events();
        patches.clear_events();
        status.idle()?;
        if let Some(p) = patches.latest()? {
            planner.set_terrain(&p);
        }
        let Some(estimate) = estimates.latest()? else {
            plans.update_connections()?;
            continue;
        };
        let tick = estimate.header.tick;
        if tick < next_tick {
            // Between plans: a restarted VMC gets the current plan now, not at the next one.
            plans.update_connections()?;
            continue;
        }
        let started = Instant::now();
        // Plans fall on multiples of the period, whatever tick this planner started at.
        next_tick = (tick / period + 1) * period;
        let t = estimate.header.sim_time_s;
        let mut plan = planner.plan(&scenario, &estimate, t);
        plan.next_tick = next_tick;
        plan.header = plans.header(
            tick,
            t,
            Provenance {
                sensor_tick: estimate.header.inputs.sensor_tick,
                sensor_stamp_ns: estimate.header.inputs.sensor_stamp_ns,
                estimate_tick: tick,
                estimate_stamp_ns: estimate.header.stamp_ns,
                ..Default::default()
            },
        );
        let compute_ns = started.elapsed().as_nanos() as u64;
        plan.header.set_compute_ns(compute_ns);
        faults.publish(tick, &plans, plan, |p, how| match how {
            Corruption::Nan => p.forward_mps = f64::NAN,
            Corruption::Inf => p.yaw_rate_rad_s = f64::INFINITY,
            Corruption::OutOfRange => p.height_m = -1.0,
        })?;
        status.set_faults_applied(faults.applied());
        status.set_input_counters(estimates.rejected() + patches.rejected(), 0);
        status.cycle(tick, t, compute_ns)?;
    }
}
