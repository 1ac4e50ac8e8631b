//! `supervisor`: launches the stack from a RON launch file, waits until every process is ready,
//! runs the scenario, stops everything cleanly and writes the run's summary.
//!
//! ```text
//! supervisor run configs/launch/demo.ron [--out DIR] [--mode lockstep|realtime]
//! ```

mod figures;
mod latency;
mod launch;
mod record;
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
}

fn main() -> ExitCode {
    runtime::init_logging("supervisor");
    runtime::quiet_iceoryx2();
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => run::main(args),
    }
}
