//! `estimator`: turns each sensor sample into a state estimate for the planner and the VMC.

use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use estimator::{ContactDetector, EstimatorConfig, from_truth};
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{Inbox, Outbox, ProcessArgs, StatusReporter};
use shm_types::{
    GroundTruth, ProcessState, ProducerId, ProducerKind, Provenance, SensorSample, StateEstimate,
    estimate_flags,
};

/// Ground-truth samples kept to match a sensor sample's tick.
const TRUTH_WINDOW: usize = 64;

#[derive(Parser, Debug)]
#[command(about = "Trunk state estimation from the robot's sensors.")]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Estimator settings (RON).
    #[arg(long)]
    config: std::path::PathBuf,
}

fn main() -> ExitCode {
    runtime::init_logging("estimator");
    runtime::quiet_iceoryx2();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("estimator: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let cfg = EstimatorConfig::load(&cli.config)?;
    let args = cli.common;
    for w in runtime::realtime::apply(&args) {
        tracing::warn!("estimator: {w}");
    }
    let domain = runtime::Domain::new(&args.domain)?;
    let names = domain.names();
    let node = domain.node("estimator")?;
    let me = ProducerId::new(ProducerKind::Estimator, args.instance);
    let sensors = Inbox::<SensorSample>::new(&node, &names.sensors(), Qos::CONTROL)?;
    let truth = Inbox::<GroundTruth>::new(&node, &names.ground_truth(), Qos::CONTROL)?;
    let estimate = Outbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL, me)?;
    let mut status = StatusReporter::new(&node, names, me)?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _guard = waitset
        .attach_notification(sensors.listener())
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    status.set_state(ProcessState::Ready)?;

    let mut contacts = ContactDetector::default();
    let mut recent_truth: VecDeque<GroundTruth> = VecDeque::with_capacity(TRUTH_WINDOW);
    loop {
        match waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
        {
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => return Ok(()),
            _ => {}
        }
        sensors.clear_events();
        truth.clear_events();
        let Some(sensor) = sensors.latest()? else {
            continue;
        };
        let started = Instant::now();
        if let Some(t) = truth.latest()? {
            if recent_truth.len() == TRUTH_WINDOW {
                recent_truth.pop_front();
            }
            recent_truth.push_back(t);
        }
        let tick = sensor.header.tick;
        let matched = recent_truth.iter().rev().find(|t| t.header.tick == tick);
        let (reference, predicted) = match matched.or(recent_truth.back()) {
            Some(t) => (t, matched.is_none()),
            None => continue,
        };
        let contact = contacts.update(&cfg, &sensor.foot_force_n);
        let mut e = from_truth(&sensor, reference, contact);
        if predicted {
            e.flags |= estimate_flags::PREDICTED;
        }
        e.header = estimate.header(
            tick,
            sensor.header.sim_time_s,
            Provenance {
                sensor_tick: tick,
                sensor_stamp_ns: sensor.header.stamp_ns,
                ..Default::default()
            },
        );
        estimate.publish(e)?;
        status.set_input_counters(sensors.rejected() + truth.rejected(), 0);
        status.cycle(
            tick,
            sensor.header.sim_time_s,
            started.elapsed().as_nanos() as u64,
        )?;
    }
}
