//! `estimator`: turns each sensor sample into a state estimate for the planner and the VMC
//! ([`estimator::EstimatorNode`]). In realtime mode a missing sample is bridged by a prediction
//! flagged as such; in lockstep every sample is taken in order and every tick gets an output (a
//! withheld marker when the sample was unusable). With `--standby` it is a hot standby: it
//! estimates from every sample (having taken over the running instance's state) and publishes
//! only once the supervisor's `Control` names it the active estimator.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Parser;
use estimator::{EstimatorConfig, EstimatorMode, EstimatorNode};
use robot_model::RobotDescription;
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{ClockMode, Faults, Inbox, Outbox, Output, Process, ProcessArgs, Received, Standby};
use scenario::Scenario;
use shm_types::{Control, GroundTruth, ProcessState, ProducerKind, SensorSample, StateEstimate};

#[derive(Parser, Debug)]
#[command(about = "Trunk state estimation from the robot's sensors.")]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Estimator settings (RON).
    #[arg(long)]
    config: std::path::PathBuf,
    /// Start as a hot standby: estimate from every sample, publish only once a `Control`
    /// names this instance the active estimator.
    #[arg(long)]
    standby: bool,
}

fn main() -> ExitCode {
    runtime::check::main_with_check("estimator", check, || run(Cli::parse()))
}

/// `estimator --check-config FILE`: the mode goes in the run's summary.
fn check(config: &std::path::Path, _: &[String]) -> Result<runtime::ConfigFacts> {
    let cfg = EstimatorConfig::load(config)?;
    Ok(runtime::ConfigFacts {
        estimator_mode: Some(cfg.mode.name().to_owned()),
        ..Default::default()
    })
}

fn run(cli: Cli) -> Result<()> {
    let cfg = EstimatorConfig::load(&cli.config)?;
    let standby = cli.standby;
    let args = cli.common;
    let robot = RobotDescription::load(&args.robot)?;
    let scenario = Scenario::load(&args.scenario)?;
    let missing_after = Duration::from_secs_f64(cfg.missing_after_periods * scenario.sim.dt_s);
    let mut node = EstimatorNode::new(cfg, &robot, &scenario).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e} (robot {})",
            cli.config.display(),
            args.robot.display()
        )
    })?;
    let lockstep = args.mode == ClockMode::Lockstep;
    let Process {
        mut status,
        me,
        node: ipc_node,
        domain,
    } = Process::start(&args, "estimator", ProducerKind::Estimator)?;
    let names = domain.names();
    let sensors = Inbox::<SensorSample>::new(&ipc_node, &names.sensors(), Qos::SENSORS)?
        .only_from(ProducerKind::Sim);
    // The truth mode only: the ground truth is the supervisor's service, and a subscriber maps
    // its publisher's large segment (memory a real-time process locks and must unmap on exit).
    let truth = if node.mode() == EstimatorMode::Truth {
        Some(
            Inbox::<GroundTruth>::new(
                &ipc_node,
                &names.ground_truth(),
                Qos::RECORDED.with_buffer(Qos::CONTROL.buffer),
            )?
            .only_from(ProducerKind::Sim),
        )
    } else {
        None
    };
    let truth_rejected = |t: &Option<Inbox<GroundTruth>>| t.as_ref().map_or(0, |t| t.rejected());
    let estimate = Outbox::<StateEstimate>::new(&ipc_node, &names.estimate(), Qos::CONTROL, me)?;
    let controls = Inbox::<Control>::new(&ipc_node, &names.control(), Qos::CONTROL)?
        .only_from(ProducerKind::Supervisor);
    // A standby's view of the running instance's estimates, to take its state over (not
    // attached to the WaitSet; an active instance has none, so it maps no more than before).
    let mut peers: Option<Inbox<StateEstimate>> = None;
    let mut faults = Faults::new(&ipc_node, names, me, args.mode)?;
    let waitset = runtime::waitset()?;
    let _guard = runtime::attach(&waitset, &sensors)?;
    status.set_state(ProcessState::Ready)?;

    let mut control = Standby::new(args.instance, standby, lockstep, |c| c.active_estimator);
    let mut last_valid_at = Instant::now();
    loop {
        let timeout = if !lockstep && node.can_bridge() {
            missing_after
        } else {
            runtime::WAIT_SLICE
        };
        let result = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        if matches!(result, WaitSetRunResult::TerminationRequest) {
            return Ok(());
        }
        status.idle()?;
        sensors.clear_events();
        let started = Instant::now();
        while let Some(c) = controls.latest()? {
            control.offer(c);
        }
        if let Some(out) = control.take_retained() {
            faults.publish_output(&estimate, out)?;
        }
        // A standby takes the running instance's state over from its estimates.
        if !control.named() {
            let inbox = match peers.take() {
                Some(inbox) => inbox,
                None => Inbox::new(&ipc_node, &names.estimate(), Qos::CONTROL)?
                    .only_from(ProducerKind::Estimator),
            };
            while let Some(r) = inbox.receive()? {
                if let Received::Valid(e) = r
                    && e.header.producer.instance != args.instance
                {
                    node.offer_peer(e);
                }
            }
            peers = Some(inbox);
        }
        if let Some(t) = &truth {
            t.clear_events();
            while let Some(r) = t.receive()? {
                if let Received::Valid(g) = r {
                    node.offer_truth(g);
                }
            }
        }
        // Lockstep: every sample in order, every tick an output. Realtime: the newest valid
        // sample; none for a while is a gap that a prediction bridges.
        let mut outputs = Vec::new();
        let mut newest = None;
        while let Some(r) = sensors.receive()? {
            match (r, lockstep) {
                (Received::Valid(s), true) => outputs.push(match node.on_sensor(&s) {
                    Some(e) => Output::Sample(e),
                    None => Output::Withheld(s.header),
                }),
                (Received::Valid(s), false) if node.accepts(&s) => newest = Some(s),
                (Received::Withheld(h) | Received::Rejected(Some(h)), true) => {
                    outputs.push(Output::Withheld(h));
                }
                _ => {}
            }
        }
        if let Some(s) = newest
            && let Some(e) = node.on_sensor(&s)
        {
            outputs.push(Output::Sample(e));
            last_valid_at = Instant::now();
        }
        if !lockstep && outputs.is_empty() && last_valid_at.elapsed() >= missing_after {
            // Nothing valid arrived for a while: bridge the gap (a wake-up by rejected samples
            // alone is no gap).
            if let Some(e) = node.predict() {
                outputs.push(Output::Sample(e));
            }
        }
        let counters = |status: &mut runtime::StatusReporter, node: &EstimatorNode| {
            status.set_input_counters(
                sensors.rejected() + truth_rejected(&truth) + node.out_of_range(),
                node.predicted(),
            );
        };
        counters(&mut status, &node);
        for out in outputs {
            let compute_ns = started.elapsed().as_nanos() as u64;
            let (tick, t) = (out.tick(), out.header().sim_time_s);
            let out = match out {
                Output::Sample(mut e) => {
                    let inputs = e.header.inputs;
                    e.header = estimate.header(tick, t, inputs);
                    e.header.set_compute_ns(compute_ns);
                    Output::Sample(e)
                }
                Output::Withheld(h) => Output::Withheld(estimate.header(tick, t, h.inputs)),
            };
            if let Some(out) = control.route(out) {
                faults.publish_output(&estimate, out)?;
            }
            status.set_faults_applied(faults.applied());
            status.cycle(tick, t, compute_ns)?;
        }
        if peers.is_some() && control.named() {
            // After the output: unmapping the peers' memory is no part of a cycle's latency.
            peers = None;
        }
    }
}
