//! `estimator`: turns each sensor sample into a state estimate for the planner and the VMC. A
//! sample out of range is rejected and counted (the state is kept); in realtime mode a missing
//! sample is bridged by a prediction flagged as such. With `--standby` it is a hot standby:
//! it estimates from every sample (having taken over the running instance's state) and
//! publishes only once the supervisor's `Control` names it the active estimator.

use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Parser;
use estimator::{Estimator, EstimatorConfig, EstimatorMode, from_truth};
use robot_model::RobotDescription;
use runtime::iceoryx2::prelude::*;
use runtime::iceoryx2::waitset::WaitSetRunResult;
use runtime::ports::Qos;
use runtime::{ClockMode, Faults, Inbox, Outbox, Process, ProcessArgs, Received};
use scenario::Scenario;
use shm_types::{
    Control, Corruption, GroundTruth, ProcessState, ProducerKind, Provenance, SensorSample,
    StateEstimate, estimate_flags,
};

/// Ground-truth samples kept to match a sensor sample's tick (truth mode).
const TRUTH_WINDOW: usize = 64;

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
    runtime::process_main("estimator", || run(Cli::parse()))
}

fn run(cli: Cli) -> Result<()> {
    let cfg = EstimatorConfig::load(&cli.config)?;
    let standby = cli.standby;
    let args = cli.common;
    let robot = RobotDescription::load(&args.robot)?;
    if cfg.foot_compression_m >= robot.legs.foot_radius_m {
        anyhow::bail!(
            "{}: foot_compression_m: {} m is not less than the foot radius of {} ({} m)",
            cli.config.display(),
            cfg.foot_compression_m,
            args.robot.display(),
            robot.legs.foot_radius_m
        );
    }
    let scenario = Scenario::load(&args.scenario)?;
    let Process {
        mut status,
        me,
        node,
        domain,
    } = Process::start(&args, "estimator", ProducerKind::Estimator)?;
    let names = domain.names();
    let sensors = Inbox::<SensorSample>::new(&node, &names.sensors(), Qos::SENSORS)?
        .only_from(ProducerKind::Sim);
    // The truth mode only: the ground truth is the supervisor's service, and a subscriber maps
    // its publisher's large segment (memory a real-time process locks and must unmap on exit).
    let truth = if cfg.mode == EstimatorMode::Truth {
        Some(
            Inbox::<GroundTruth>::new(
                &node,
                &names.ground_truth(),
                Qos::RECORDED.with_buffer(Qos::CONTROL.buffer),
            )?
            .only_from(ProducerKind::Sim),
        )
    } else {
        None
    };
    let truth_rejected = |t: &Option<Inbox<GroundTruth>>| t.as_ref().map_or(0, |t| t.rejected());
    let estimate = Outbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL, me)?;
    let controls = Inbox::<Control>::new(&node, &names.control(), Qos::CONTROL)?
        .only_from(ProducerKind::Supervisor);
    // A standby's view of the running instance's estimates, to take its state over (not
    // attached to the WaitSet; an active instance has none, so it maps no more than before).
    let mut peers: Option<Inbox<StateEstimate>> = None;
    let mut faults = Faults::new(&node, names, me)?;
    let waitset = runtime::waitset()?;
    let _guard = runtime::attach(&waitset, &sensors)?;
    status.set_state(ProcessState::Ready)?;

    let mode = cfg.mode;
    let limits = cfg.limits.clone();
    let dt = scenario.sim.dt_s;
    // Realtime: a sample missing for this long is bridged by a prediction.
    let missing_after = Duration::from_secs_f64(cfg.missing_after_periods * dt);
    let mut estimator = Estimator::new(cfg, &robot, scenario.initial.xy_m);
    let mut recent_truth: VecDeque<GroundTruth> = VecDeque::with_capacity(TRUTH_WINDOW);
    let mut out_of_range: u64 = 0;
    let mut predicted: u64 = 0;
    let max_predictions = estimator.config().max_consecutive_predictions;
    let mut consecutive: u64 = 0;
    let mut last_tick: Option<u64> = None;
    let mut last_inputs = Provenance::default();
    let mut last_valid_at = Instant::now();
    let resync_after_s = estimator.config().standby_resync_after_periods * dt;
    let mut last_sample_s: Option<f64> = None;
    let mut control: Option<Control> = None;
    let mut peer: Option<StateEstimate> = None;
    // A restarted standby sees the active's estimates only from its next publish on, which may
    // come after its own first sensor sample: it hands over at the first peer estimate it has.
    let mut handed_over = false;
    loop {
        let bridging = consecutive < max_predictions;
        let result = if args.mode == ClockMode::Realtime && last_tick.is_some() && bridging {
            waitset.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                missing_after,
            )
        } else {
            waitset.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                runtime::WAIT_SLICE,
            )
        }
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        if matches!(result, WaitSetRunResult::TerminationRequest) {
            return Ok(());
        }
        status.idle()?;
        sensors.clear_events();
        if let Some(t) = &truth {
            t.clear_events();
        }
        let started = Instant::now();
        if let Some(c) = controls.latest()? {
            control = Some(c);
        }
        // Until the supervisor has spoken: the primary publishes, a standby does not.
        let active = control.map_or(!standby, |c| c.active_estimator == args.instance);
        if !active {
            let inbox = match peers.take() {
                Some(inbox) => inbox,
                None => Inbox::new(&node, &names.estimate(), Qos::CONTROL)?
                    .only_from(ProducerKind::Estimator),
            };
            if let Some(p) = newest_peer(&inbox, args.instance)? {
                peer = Some(p);
            }
            peers = Some(inbox);
        }
        let mut newest = None;
        while let Some(r) = sensors.receive()? {
            if let Received::Valid(s) = r {
                if limits.accepts(&s) {
                    newest = Some(s);
                } else {
                    out_of_range += 1;
                }
            }
        }
        if let Some(t) = truth.as_ref().map(|t| t.latest()).transpose()?.flatten() {
            if recent_truth.len() == TRUTH_WINDOW {
                recent_truth.pop_front();
            }
            recent_truth.push_back(t);
        }
        let mut e = match newest {
            Some(sensor) => {
                let tick = sensor.header.tick;
                // A standby goes on from the active instance's state once it has one and after
                // a gap in its own (a stall): its own would be the scenario's start point, or
                // stale.
                let t = sensor.header.sim_time_s;
                let gap = last_sample_s.is_none_or(|l| t - l > resync_after_s);
                if let (Some(p), true) = (peer, gap || !handed_over) {
                    estimator.hand_over(&p);
                    handed_over = true;
                }
                last_sample_s = Some(t);
                let mut e = if mode == EstimatorMode::Truth {
                    let contact = estimator.contacts(&sensor, dt);
                    let matched = recent_truth.iter().rev().find(|t| t.header.tick == tick);
                    let Some(reference) = matched.or(recent_truth.back()) else {
                        continue;
                    };
                    let mut e = from_truth(&sensor, reference, contact);
                    if matched.is_none() {
                        e.flags |= estimate_flags::PREDICTED;
                    }
                    e
                } else {
                    estimator.update(&sensor)
                };
                e.header = estimate.header(
                    tick,
                    sensor.header.sim_time_s,
                    Provenance {
                        sensor_tick: tick,
                        sensor_stamp_ns: sensor.header.stamp_ns,
                        ..Default::default()
                    },
                );
                last_tick = Some(tick);
                last_inputs = e.header.inputs;
                last_valid_at = Instant::now();
                consecutive = 0;
                e
            }
            None => {
                // Nothing valid arrived: in realtime, once the timeout has passed since the last
                // valid sample, bridge the gap (a wake-up by rejected samples alone is no gap).
                let gap = last_valid_at.elapsed() >= missing_after;
                let (Some(tick), true, true) = (last_tick, args.mode == ClockMode::Realtime, gap)
                else {
                    status.set_input_counters(
                        sensors.rejected() + truth_rejected(&truth) + out_of_range,
                        predicted,
                    );
                    continue;
                };
                let Some(mut e) = estimator.predict(dt) else {
                    continue;
                };
                predicted += 1;
                consecutive += 1;
                let t = e.header.sim_time_s;
                // A prediction is computed from the last sensor sample: its provenance is that
                // sample's, so downstream latencies stay honest.
                e.header = estimate.header(tick + 1, t, last_inputs);
                e.flags |= estimate_flags::PREDICTED;
                last_tick = Some(tick + 1);
                e
            }
        };
        let compute_ns = started.elapsed().as_nanos() as u64;
        e.header.set_compute_ns(compute_ns);
        if active {
            faults.publish(e.header.tick, &estimate, e, |e, how| match how {
                Corruption::Nan => e.position_m[2] = f64::NAN,
                Corruption::Inf => e.linear_velocity_mps[0] = f64::INFINITY,
                Corruption::OutOfRange => e.orientation_wxyz = [2.0, 0.0, 0.0, 0.0],
            })?;
        }
        status.set_faults_applied(faults.applied());
        status.set_input_counters(
            sensors.rejected() + truth_rejected(&truth) + out_of_range,
            predicted,
        );
        status.cycle(e.header.tick, e.header.sim_time_s, compute_ns)?;
        if active {
            // After the output: unmapping the peers' memory is no part of a cycle's latency.
            peers = None;
        }
    }
}

/// The newest valid estimate of another estimator instance (the active one), if any.
fn newest_peer(peers: &Inbox<StateEstimate>, me: u32) -> Result<Option<StateEstimate>> {
    let mut newest = None;
    while let Some(r) = peers.receive()? {
        if let Received::Valid(e) = r
            && e.header.producer.instance != me
        {
            newest = Some(e);
        }
    }
    Ok(newest)
}
