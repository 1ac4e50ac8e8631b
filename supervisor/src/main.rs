//! `supervisor`: launches the stack from a RON launch file, waits until every process is ready,
//! runs the scenario, stops everything cleanly and writes the run's summary.
//!
//! ```text
//! supervisor run configs/launch/demo.ron [--out DIR] [--mode lockstep|realtime]
//! ```

mod bench_lockstep;
mod campaign;
mod children;
mod ctl;
mod deadlines;
mod events;
mod faults;
mod figures;
mod inprocess;
mod latency;
mod launch;
mod leg_test;
mod lockstep;
mod mcap_log;
mod pipeline;
mod plot;
mod profile;
mod rate_sweep;
mod record;
mod replay;
mod report;
mod run;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(about = "Launches, watches and stops the quadruped stack.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Runs a launch file to the end of its scenario and writes DIR/summary.json.
    Run(RunArgs),
    /// Talks to a running supervisor: status, hot swap, fault injection, stop.
    Ctl(CtlArgs),
    /// A fault campaign: N random faults over M minutes of trot from a seed; prints detections
    /// (p50, p99, max), recoveries, falls and leaks. Not part of the test suite.
    Campaign(CampaignArgs),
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
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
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
}

#[derive(clap::Args, Debug)]
pub struct CtlArgs {
    /// Domain of the run (default: the only run going on).
    #[arg(long)]
    pub domain: Option<String>,
    /// Seconds to wait for the answer (a swap answers when it has completed or rolled back).
    #[arg(long, default_value_t = 60.0)]
    pub timeout_s: f64,
    #[command(subcommand)]
    pub command: CtlCommand,
}

#[derive(Subcommand, Debug)]
pub enum CtlCommand {
    /// Prints the run's state as JSON.
    Status,
    /// Ends the run (children stop in reverse order, the summary is written).
    Stop,
    /// Hot-swaps a process (the planner) to a new config while the robot runs.
    Swap {
        process: String,
        #[arg(long)]
        config: PathBuf,
        /// Program to run instead of the project's own binary.
        #[arg(long)]
        command: Option<PathBuf>,
    },
    /// Injects a fault, given in the launch file's RON syntax, e.g. `Delay(delay_ms: 5.0, ticks: 10)`.
    Inject { process: String, fault: String },
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The launch file (RON).
    pub launch: PathBuf,
    /// Output folder (default: runs/<launch name>-<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overrides the launch file's clock mode.
    #[arg(long, value_enum)]
    pub mode: Option<runtime::ClockMode>,
    /// iceoryx2 domain of the run (default: unique per run).
    #[arg(long)]
    pub domain: Option<String>,
    /// Folder of the process binaries (default: the supervisor's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Runs the stack's libraries in this one process, in lockstep (the same run folder, the
    /// same truth.csv as the processes', 10 × faster): for sweeps and long studies. Faults,
    /// swaps and standbys need the processes.
    #[arg(long)]
    pub in_process: bool,
}

fn main() -> ExitCode {
    runtime::init_logging("supervisor");
    runtime::quiet_iceoryx2();
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => run::main(args),
        Command::Ctl(args) => ctl_main(args),
        Command::Campaign(args) => exit_code("supervisor campaign", campaign::run(&args), 1),
        Command::BenchPipeline(args) => exit_code("bench-pipeline", pipeline::run(&args), 1),
        Command::BenchEcho(args) => exit_code("bench-echo", pipeline::run_echo(&args), 2),
        Command::RateSweep(args) => exit_code("supervisor rate-sweep", rate_sweep::run(&args), 1),
        Command::BenchLockstep(args) => exit_code("bench-lockstep", bench_lockstep::run(&args), 1),
        Command::Report { dirs, out } => {
            exit_code("supervisor report", report::main(&dirs, &out), 2)
        }
        Command::Profile { dir } => exit_code("supervisor profile", profile::main(&dir), 2),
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

/// `supervisor ctl`: exit code 0 when the supervisor did it, 1 when it refused or failed, 2 when
/// it could not be reached.
fn ctl_main(args: CtlArgs) -> ExitCode {
    let domain = match args.domain.clone() {
        Some(d) => d,
        None => match runtime::domain::live_domains().as_slice() {
            [one] => one.clone(),
            [] => {
                eprintln!("supervisor ctl: no run is going on (no live supervisor found)");
                return ExitCode::from(2);
            }
            many => {
                eprintln!(
                    "supervisor ctl: {} runs are going on; pick one with --domain: {}",
                    many.len(),
                    many.join(", ")
                );
                return ExitCode::from(2);
            }
        },
    };
    let live = runtime::domain::live_domains();
    if !live.contains(&domain) {
        // Checked before opening anything: a node of a domain nobody owns would leave files.
        eprintln!(
            "supervisor ctl: no run is going on in domain `{domain}` (runs going on: {})",
            if live.is_empty() {
                "none".to_owned()
            } else {
                live.join(", ")
            }
        );
        return ExitCode::from(2);
    }
    let absolute = |p: &std::path::Path| -> Result<String, String> {
        std::fs::canonicalize(p)
            .map(|p| p.display().to_string())
            .map_err(|e| format!("{}: {e}", p.display()))
    };
    let request = match args.command {
        CtlCommand::Status => ctl::Request::Status,
        CtlCommand::Stop => ctl::Request::Stop,
        CtlCommand::Swap {
            process,
            config,
            command,
        } => {
            let config = match absolute(&config) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("supervisor ctl: the config {e}");
                    return ExitCode::from(2);
                }
            };
            let program = match command.as_deref().map(absolute).transpose() {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("supervisor ctl: the command {e}");
                    return ExitCode::from(2);
                }
            };
            ctl::Request::Swap {
                process,
                config,
                program,
            }
        }
        CtlCommand::Inject { process, fault } => ctl::Request::Inject {
            process,
            fault_ron: fault,
        },
    };
    let result = runtime::Domain::new(&domain).and_then(|d| {
        ctl::call(
            &d,
            &request,
            std::time::Duration::from_secs_f64(args.timeout_s.max(0.0)),
        )
    });
    match result {
        Ok((true, text)) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Ok((false, text)) => {
            eprintln!("supervisor ctl: {text}");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("supervisor ctl: {e:#}");
            ExitCode::from(2)
        }
    }
}
