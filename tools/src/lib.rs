//! The front binary, `supervisor`: the real-time supervisor's commands (`supervisor` crate:
//! run, ctl, urdf) with the run's recorder (`record`), the in-process runner (`inproc`), and the
//! offline side of the project — the paper's report, a run's latency profile, a stage replayed
//! from its record (`replay`), fault campaigns, the rate sweep, the benches. One binary, so no
//! command hands over to another program; the real-time supervisor's library links none of
//! the offline tools, plotters, the controllers or the simulator.
//!
//! ```text
//! supervisor run LAUNCH [--in-process]     supervisor ctl …     supervisor urdf ROBOT
//! supervisor report RUN_DIR... [--out DIR] supervisor profile RUN_DIR
//! supervisor resim RUN_DIR --process STAGE [--config FILE]
//! supervisor campaign | rate-sweep | bench-pipeline | bench-lockstep | sim2sim | contract | repair
//! ```

pub mod bench_lockstep;
pub mod campaign;
pub mod contract;
pub mod pipeline;
pub mod plot;
pub mod profile;
pub mod rate_sweep;
pub mod repair;
pub mod report;
pub mod resim;
pub mod sim2sim;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use supervisor::RunArgs;

#[derive(Parser, Debug)]
#[command(
    name = "supervisor",
    about = "Launches, watches and stops the quadruped stack; reports, profiles, replays and benches its runs."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    #[command(flatten)]
    Supervisor(supervisor::cli::Command),
    /// A fault campaign: N random faults over M minutes of trot from a seed; prints detections
    /// (p50, p99, max), recoveries, falls and leaks. Not part of the test suite.
    Campaign(CampaignArgs),
    /// The same launch files on each robot (A1, Go1) and each simulator (rapier3d, MuJoCo),
    /// as processes: one table of their figures and falls (OUT/sim2sim.md). Not part of the
    /// test suite.
    Sim2sim(Sim2SimArgs),
    /// The pipeline benchmark: the raw iceoryx2 hop, the stack's hops, and the same pipeline
    /// in one process over crossbeam, with ratios. Not part of the test suite.
    BenchPipeline(BenchArgs),
    /// A run's latency and compute profile: prints the table, writes DIR/profile.md,
    /// DIR/profile_latency.png (every hop's distribution) and DIR/profile_compute.png (compute
    /// time over the run, deadline budgets drawn in).
    Profile {
        /// The run's output folder.
        dir: PathBuf,
    },
    /// The paper's table and figures for runs: DIR/report.md, report.json and PNGs (motion
    /// over time per run, the slope with and without k_F, VMC against ID).
    Report {
        /// Run folders (of `supervisor run`).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "runs/report")]
        out: PathBuf,
    },
    /// The highest sustainable control rate: the realtime trot at each rate (period, budgets and
    /// solver iterations scaled), misses and latency per rate. Not part of the test suite.
    RateSweep(RateSweepArgs),
    /// Lockstep × real time of a launch file, as processes and in one process, several runs
    /// each (their traces compared). Not part of the test suite.
    BenchLockstep(BenchLockstepArgs),
    /// The contract's tables in docs/contract.md and the Python package's ctypes structs,
    /// generated from the Rust types.
    Contract {
        /// Fail if a committed file differs, instead of writing it.
        #[arg(long)]
        check: bool,
        /// The workspace root.
        #[arg(long, default_value = ".")]
        root: PathBuf,
    },
    /// Mends the run.mcap of a run that did not end (a killed supervisor, a full disk): its
    /// messages up to the last complete chunk, written again as an indexed file
    /// (RUN.repaired.mcap beside it).
    Repair {
        /// The run's run.mcap.
        file: PathBuf,
        /// Where to write the mended file (default: RUN.repaired.mcap beside it).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// One stage of a recorded lockstep run driven again from its run.mcap: its outputs against
    /// the recorded ones (identical bit for bit, or where they first depart), and with
    /// `--config` another config's figures against the record.
    Resim(resim::ResimArgs),
    /// The echo end of the benchmark's raw hop (started by bench-pipeline).
    #[command(hide = true)]
    BenchEcho(EchoArgs),
}

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// The stack's run (realtime).
    #[arg(long, default_value = "configs/launch/pipeline_bench.ron")]
    pub launch: PathBuf,
    /// Pings of the raw hop and ticks of the in-process pipeline.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Ping rate, Hz (at most 100 kHz).
    #[arg(long, default_value_t = 1000.0, value_parser = rate_hz)]
    pub rate_hz: f64,
}

/// `--rate-hz`: a rate in (0, 100 000] Hz.
fn rate_hz(text: &str) -> Result<f64, String> {
    let r: f64 = text.parse().map_err(|e| format!("{e}"))?;
    config_io::check::up_to("rate_hz", r, 1e5)
        .map(|()| r)
        .map_err(|i| i.reason)
}

#[derive(clap::Args, Debug)]
pub struct BenchLockstepArgs {
    #[arg(long, default_value = "configs/launch/trot_forward_0_3.ron")]
    pub launch: PathBuf,
    /// Runs of each.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct RateSweepArgs {
    /// Control rates, Hz.
    #[arg(long, value_delimiter = ',', default_value = "1000,2000,4000")]
    pub rates_hz: Vec<f64>,
    /// Trot time per rate, s.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Output folder (default: runs/rate-sweep).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct Sim2SimArgs {
    /// Launch files by name (`trot_forward_1_0`: configs/launch/trot_forward_1_0.ron, and its
    /// go1/, mujoco/ and mujoco/go1_ twins); default: the trots, the sine, the hits, the slope,
    /// rough and slippery ground.
    pub launches: Vec<String>,
    /// Output folder (default: runs/sim2sim).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct EchoArgs {
    #[arg(long)]
    pub domain: String,
    #[arg(long)]
    pub count: usize,
}

#[derive(clap::Args, Debug)]
pub struct CampaignArgs {
    #[arg(long, default_value_t = 100)]
    pub faults: usize,
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Clock mode (default: the base launch file's, realtime).
    #[arg(long, value_enum)]
    pub mode: Option<runtime::ClockMode>,
    /// Output folder (default: runs/campaign-<seed>-<faults>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Lockstep: run the campaign a second time and compare the two truth.csv byte for byte
    /// (exit 1 when they differ).
    #[arg(long)]
    pub twice: bool,
}

/// `supervisor ctl --zenoh ENDPOINT status|stop|drive|list|echo|hz`: through the run's bridge
/// on another host. Exit code 0 when done, 1 when refused, 2 when no run answered.
fn remote_ctl(args: &supervisor::cli::CtlArgs) -> ExitCode {
    use bridge::remote::{RemoteRequest, Watch};
    use supervisor::cli::CtlCommand;
    let Some(at) = args.zenoh.as_deref() else {
        return ExitCode::from(2);
    };
    let endpoint = bridge::remote::Endpoint {
        at,
        config: args.zenoh_config.as_deref(),
    };
    let timeout = std::time::Duration::from_secs_f64(args.timeout_s.min(10.0));
    let watched = match &args.command {
        CtlCommand::List => Some(bridge::remote::list(endpoint, timeout)),
        CtlCommand::Echo {
            service,
            rate,
            count,
        } => Some(bridge::remote::watch(
            endpoint,
            service,
            Watch::Echo {
                rate_hz: *rate,
                count: *count,
            },
        )),
        CtlCommand::Hz {
            service,
            window,
            count,
        } => Some(bridge::remote::watch(
            endpoint,
            service,
            Watch::Hz {
                window: std::time::Duration::from_secs_f64(*window),
                count: *count,
            },
        )),
        _ => None,
    };
    if let Some(result) = watched {
        return match result {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("supervisor ctl --zenoh: {e:#}");
                ExitCode::from(2)
            }
        };
    }
    let request = match args.command {
        CtlCommand::Status => RemoteRequest::Status,
        CtlCommand::Stop => RemoteRequest::Stop,
        CtlCommand::Drive {
            forward,
            lateral,
            yaw,
            stand,
            for_s: Some(for_s),
        } => RemoteRequest::Drive {
            forward_mps: forward,
            lateral_mps: lateral,
            yaw_rate_rad_s: yaw,
            stand,
            for_s,
        },
        CtlCommand::Drive { for_s: None, .. } => {
            eprintln!("supervisor ctl --zenoh drive: give --for S (a held drive is local only)");
            return ExitCode::from(2);
        }
        _ => {
            eprintln!(
                "supervisor ctl --zenoh: status, stop, drive --for, list, echo and hz only (the \
                 rest on the run's host)"
            );
            return ExitCode::from(2);
        }
    };
    match bridge::remote::call(endpoint, args.domain.as_deref(), request, timeout) {
        Ok(answers) => {
            let mut all_ok = true;
            for a in &answers {
                if answers.len() > 1 {
                    println!("{}: {}", a.domain, a.text);
                } else if a.ok {
                    println!("{}", a.text);
                } else {
                    eprintln!("supervisor ctl --zenoh: {}: {}", a.domain, a.text);
                }
                all_ok &= a.ok;
            }
            if all_ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("supervisor ctl --zenoh: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// The front binary's `main`.
pub fn main() -> ExitCode {
    supervisor::cli::prepare();
    let cli = Cli::parse();
    match cli.command {
        Command::Supervisor(supervisor::cli::Command::Run(args)) => run(args),
        Command::Supervisor(supervisor::cli::Command::Ctl(args)) if args.zenoh.is_some() => {
            remote_ctl(&args)
        }
        Command::Supervisor(c) => supervisor::cli::dispatch(c, RECORD_IO),
        Command::Campaign(args) => exit_code("supervisor campaign", campaign::run(&args), 1),
        Command::Sim2sim(args) => exit_code("supervisor sim2sim", sim2sim::run(&args), 1),
        Command::BenchPipeline(args) => exit_code("bench-pipeline", pipeline::run(&args), 1),
        Command::BenchEcho(args) => exit_code("bench-echo", pipeline::run_echo(&args), 2),
        Command::Contract { check, root } => {
            exit_code("supervisor contract", contract::run(&root, check), 2)
        }
        Command::RateSweep(args) => exit_code("supervisor rate-sweep", rate_sweep::run(&args), 1),
        Command::BenchLockstep(args) => exit_code("bench-lockstep", bench_lockstep::run(&args), 1),
        Command::Report { dirs, out } => {
            exit_code("supervisor report", report::main(&dirs, &out), 2)
        }
        Command::Resim(args) => exit_code("supervisor resim", resim::main(&args), 2),
        Command::Profile { dir } => exit_code("supervisor profile", profile::main(&dir), 2),
        Command::Repair { file, out } => {
            exit_code("supervisor repair", repair::main(&file, out.as_deref()), 2)
        }
    }
}

/// A run of `launch` as processes (`supervisor run`), into `out`, in clock `mode`.
fn run_processes(
    launch: PathBuf,
    out: &std::path::Path,
    mode: runtime::ClockMode,
    bin_dir: Option<PathBuf>,
) -> ExitCode {
    run(RunArgs {
        launch,
        out: Some(out.to_path_buf()),
        mode: Some(mode),
        domain: None,
        bin_dir,
        in_process: false,
        foxglove: None,
        foxglove_wait: false,
        pace: None,
        operator_from: None,
        check: false,
    })
}

/// `out`, or `runs/<default>`, made.
fn output_dir(out: &Option<PathBuf>, default: &str) -> anyhow::Result<PathBuf> {
    use anyhow::Context;
    let dir = out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(default));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// The record's side of a run: the recorder (`record`), and a recorded run read back (`replay`).
pub const RECORD_IO: supervisor::recorder::RecordIo = supervisor::recorder::RecordIo {
    open: record::open,
    operator_commands: replay::operator_commands,
};

/// A run, as processes (`supervisor run`) or in this process.
fn run(args: RunArgs) -> ExitCode {
    if args.in_process {
        inproc::launch::main(args)
    } else {
        supervisor::run::main(args, RECORD_IO)
    }
}

/// A subcommand's result as the exit code: success, or its error printed after `command`
/// and `failure`.
fn exit_code(command: &str, result: anyhow::Result<()>, failure: u8) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{command}: {e:#}");
            ExitCode::from(failure)
        }
    }
}
