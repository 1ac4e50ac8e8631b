//! `supervisor resim RUN_DIR --process STAGE [--config FILE]`: one stage of a recorded lockstep run
//! driven again from the run's record (`replay`): its recorded inputs, side inputs, controls
//! and fault orders in, its outputs compared with the recorded ones. Unchanged, it says the
//! outputs are identical bit for bit; with another config (or a changed build), where they
//! first depart and the stage's figures against the record (the estimator's velocity RMSE
//! against the recorded ground truth).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use node::{Source, Task};
use replay::{Record, Replayed};
use shm_types::{GroundTruth, ProducerId, ProducerKind, ServiceNames, StateEstimate, WireBytes};
use supervisor::launch::Launch;

/// A stage that can be replayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Stage {
    /// The rapier sim (`sim_process`): its ground truth, sensors and terrain patches.
    Sim,
    Estimator,
    Planner,
    Vmc,
}

impl Stage {
    fn kind(self) -> ProducerKind {
        match self {
            Stage::Sim => ProducerKind::Sim,
            Stage::Estimator => ProducerKind::Estimator,
            Stage::Planner => ProducerKind::Planner,
            Stage::Vmc => ProducerKind::Vmc,
        }
    }
}

#[derive(clap::Args, Debug)]
pub struct ResimArgs {
    /// The run's folder (summary.json and run.mcap of a lockstep run).
    pub run_dir: PathBuf,
    /// The stage to replay.
    #[arg(long, value_enum)]
    pub process: Stage,
    /// Its config (default: the one the launch file gave it).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The instance of the stage whose outputs are compared.
    #[arg(long, default_value_t = 0)]
    pub instance: u32,
    /// The launch file (default: the one summary.json names).
    #[arg(long)]
    pub launch: Option<PathBuf>,
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

pub fn main(args: &ResimArgs) -> Result<()> {
    let summary_path = args.run_dir.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("reading {}", summary_path.display()))?;
    let summary: results::Summary = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a run's summary", summary_path.display()))?;
    if summary.mode != "lockstep" {
        bail!(
            "{}: mode: a {} run; only a lockstep run is a function of its record",
            summary_path.display(),
            summary.mode
        );
    }
    let launch_path = args
        .launch
        .clone()
        .unwrap_or(PathBuf::from(&summary.launch));
    let bin_dir = args
        .bin_dir
        .clone()
        .or_else(supervisor::run::own_dir)
        .context("the programs' folder")?;
    let launch = Launch::load(&launch_path, &bin_dir)
        .with_context(|| format!("{} (the run's launch file)", launch_path.display()))?;
    let name = args.process.kind().process_name();
    let mcap = args.run_dir.join(record::mcap_log::FILE);
    if args.process == Stage::Sim {
        return resim_sim(&launch, &mcap);
    }
    let config = match &args.config {
        Some(c) => c.clone(),
        None => launch
            .processes
            .iter()
            .find(|p| p.role.kind() == args.process.kind())
            .and_then(|p| p.config.clone())
            .with_context(|| format!("{}: no {name} with a config", launch_path.display()))?,
    };
    let record = Record::open(&mcap)?;
    let setup = launch.setup(node::ClockMode::Lockstep, args.instance);
    let open = |what: &str| format!("{}: the {what}", config.display());
    match args.process {
        Stage::Estimator => {
            let task = estimator::EstimatorTask::load(&config)
                .and_then(|c| estimator::EstimatorTask::open(c, &setup))
                .with_context(|| open("estimator"))?;
            let replayed = replay::replay_task(&record, task, args.instance)?;
            say(name, &replayed);
            estimator_figures(&record, &launch, &replayed)?;
        }
        Stage::Sim => unreachable!("replayed above"),
        Stage::Planner => {
            let task = planner::PlannerTask::load(&config)
                .and_then(|c| planner::PlannerTask::open(c, &setup))
                .with_context(|| open("planner"))?;
            say(name, &replay::replay_task(&record, task, args.instance)?);
        }
        Stage::Vmc => {
            let task = vmc::VmcTask::load(&config)
                .and_then(|c| vmc::VmcTask::open(c, &setup))
                .with_context(|| open("vmc"))?;
            let replayed = replay::replay_task(&record, task, args.instance)?;
            say(name, &replayed);
            let recorded = &replayed.recorded;
            let (mut sum, mut n) = (0.0, 0usize);
            for (a, b) in replayed.outputs.iter().zip(recorded) {
                sum += a
                    .torque_nm
                    .iter()
                    .zip(&b.torque_nm)
                    .map(|(x, y)| (x - y).powi(2))
                    .sum::<f64>();
                n += a.torque_nm.len();
            }
            if n > 0 {
                println!(
                    "vmc: torques against the recorded ones: RMS difference {:.6} N·m over {} commands",
                    (sum / n as f64).sqrt(),
                    replayed.outputs.len().min(recorded.len())
                );
            }
        }
    }
    Ok(())
}

/// The sim through the record's commands: its streams against the record.
fn resim_sim(launch: &Launch, mcap: &std::path::Path) -> Result<()> {
    let sim = launch
        .processes
        .iter()
        .find(|p| p.role.kind() == ProducerKind::Sim)
        .context("the launch file has no sim")?;
    let program = sim.program.file_name().and_then(|n| n.to_str());
    if program != Some("sim_process") {
        bail!(
            "{}: process `sim`: resim replays the rapier sim (`sim_process`), not {}",
            launch.path.display(),
            sim.program.display()
        );
    }
    let setup = launch.setup(node::ClockMode::Lockstep, 0);
    let source = sim::hardware::SimSource::<sim::Simulation>::open(&setup)?;
    let record = Record::open(mcap)?;
    let r = replay::replay_source(&record, source)?;
    say_but("sim: ground truth", &r.truth, ", and when its step began");
    say("sim: sensors", &r.sensors);
    say("sim: terrain patches", &r.patches);
    Ok(())
}

/// Prints whether the replay reproduced the record.
fn say<O: WireBytes>(name: &str, r: &Replayed<O>) {
    say_but(name, r, "");
}

/// [`say`], `but` naming the other fields that are the machine's.
fn say_but<O: WireBytes>(name: &str, r: &Replayed<O>, but: &str) {
    println!(
        "{name}: {} outputs replayed, {} recorded",
        r.outputs.len(),
        r.recorded.len()
    );
    match &r.first_difference {
        None => println!(
            "{name}: identical to the record bit for bit (but each output's own stamp and compute time{but})"
        ),
        Some(d) => println!(
            "{name}: departs from the record at output {} (tick {}): {}",
            d.index, d.tick, d.field
        ),
    }
}

/// The estimator's figures against the recorded ground truth, replayed and recorded.
fn estimator_figures(
    record: &Record,
    launch: &Launch,
    replayed: &Replayed<StateEstimate>,
) -> Result<()> {
    let names = ServiceNames::new("replay");
    let truth: Vec<GroundTruth> = record.valid_from(
        &replay::topic(&names, &names.ground_truth()),
        ProducerId::new(ProducerKind::Sim, 0),
    )?;
    let figures = |estimates: &[StateEstimate]| {
        let mut meter =
            record::meters::EstimatorMeter::new(&launch.estimator_mode, &launch.scenario);
        let mut next = 0;
        for e in estimates {
            // The truth of a tick comes before its estimate.
            while next < truth.len() && truth[next].header.tick <= e.header.tick {
                meter.add_truth(&truth[next]);
                next += 1;
            }
            meter.add_estimate(e);
        }
        meter.finish(0)
    };
    if let (Some(now), Some(then)) = (figures(&replayed.outputs), figures(&replayed.recorded)) {
        println!(
            "estimator: velocity RMSE against the recorded truth {:.5} m/s (the record's {:.5}), vertical {:.5} ({:.5}), position drift {:.4} m ({:.4})",
            now.velocity_rmse_mps,
            then.velocity_rmse_mps,
            now.vertical_velocity_rmse_mps,
            then.vertical_velocity_rmse_mps,
            now.position_drift_m,
            then.position_drift_m
        );
    }
    Ok(())
}
