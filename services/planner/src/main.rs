//! `planner`: publishes the plan the VMC latches, at its own rate, on the estimator's ticks
//! ([`planner::PlannerNode`]). In lockstep every plan tick gets an output: a plan, or a withheld
//! marker when the estimate of that tick was unusable.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use planner::{PlannerConfig, PlannerNode};
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{ClockMode, Faults, Inbox, Outbox, Process, ProcessArgs, Received};
use scenario::Scenario;
use shm_types::{Corruption, PlanSample, ProcessState, ProducerKind, StateEstimate, TerrainPatch};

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
    runtime::check::main_with_check("planner", check, || run(Cli::parse()))
}

/// `planner --check-config FILE`: the plan period the deadlines judge, and the gait cycle of
/// eq. (38)'s stability figure.
fn check(config: &std::path::Path, _: &[String]) -> Result<runtime::ConfigFacts> {
    let p = PlannerConfig::load(config)?;
    Ok(runtime::ConfigFacts {
        planner: Some(runtime::check::PlannerFacts {
            period_s: 1.0 / p.rate_hz,
            gait_cycle_s: p.stance_s + p.swing_s,
        }),
        ..Default::default()
    })
}

fn run(cli: Cli) -> Result<()> {
    let cfg = PlannerConfig::load(&cli.config)?;
    let args = cli.common;
    let scenario = Scenario::load(&args.scenario)?;
    let lockstep = args.mode == ClockMode::Lockstep;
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
    let mut faults = Faults::new(&node, names, me, args.mode)?;
    let waitset = runtime::waitset()?;
    let _guard = runtime::attach(&waitset, &estimates)?;
    status.set_state(ProcessState::Ready)?;

    let mut planner = PlannerNode::new(cfg, &scenario);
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
        // Lockstep: every estimate in order (a due tick gets a plan or a withheld marker);
        // realtime: the newest valid one.
        let inputs = estimates.pending(lockstep)?;
        let mut planned = false;
        for r in inputs {
            match r {
                Received::Valid(e) => {
                    let started = Instant::now();
                    let Some(mut plan) = planner.on_estimate(&e) else {
                        continue;
                    };
                    let (tick, t) = (plan.header.tick, plan.header.sim_time_s);
                    plan.header = plans.header(tick, t, plan.header.inputs);
                    let compute_ns = started.elapsed().as_nanos() as u64;
                    plan.header.set_compute_ns(compute_ns);
                    faults.publish(tick, &plans, plan, |p, how| match how {
                        Corruption::Nan => p.forward_mps = f64::NAN,
                        Corruption::Inf => p.yaw_rate_rad_s = f64::INFINITY,
                        Corruption::OutOfRange => p.height_m = -1.0,
                    })?;
                    planned = true;
                    status.set_faults_applied(faults.applied());
                    status.cycle(tick, t, compute_ns)?;
                }
                // Lockstep, a due tick without a usable estimate: the VMC waiting for this
                // plan learns that none comes and holds the last one.
                Received::Withheld(h) | Received::Rejected(Some(h)) if planner.due(h.tick) => {
                    plans.publish_withheld(plans.header(h.tick, h.sim_time_s, h.inputs))?;
                    planned = true;
                }
                _ => {}
            }
        }
        if !planned {
            // Between plans: a restarted VMC gets the current plan now, not at the next one.
            plans.update_connections()?;
        }
        status.set_input_counters(estimates.rejected() + patches.rejected(), 0);
    }
}
