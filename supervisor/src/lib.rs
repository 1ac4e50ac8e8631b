//! The real-time supervisor: launches the stack from a RON launch file, watches it (deadlines,
//! heartbeats, deaths), restarts and hot-swaps, injects faults, serves `supervisor ctl`, and
//! hands every sample it takes in to the run's [`recorder::Recorder`] (the `record` crate; the
//! binary composes the two).

pub mod children;
pub mod cli;
pub mod ctl;
pub mod deadlines;
pub mod deadlock;
pub mod events;
pub mod faults;
pub mod guard;
pub mod health;
pub mod launch;
pub mod lockstep;
pub mod recorder;
pub use node::role;
pub mod run;
pub mod start;
pub mod swap;

use std::path::PathBuf;

/// `supervisor run`'s arguments.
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
    /// Runs the stack's libraries in one process, in lockstep (the same run folder, the same
    /// truth.csv as the processes', several times faster): for sweeps and long studies. Faults,
    /// swaps and standbys need the processes.
    #[arg(long)]
    pub in_process: bool,
    /// Serves the run live over the Foxglove WebSocket protocol (Foxglove: Open connection →
    /// Foxglove WebSocket → ws://ADDR): the record's channels, the robot's frames and its scene.
    /// ADDR defaults to 127.0.0.1:8765; 0.0.0.0:8765 serves other machines too.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<std::net::SocketAddr>,
    /// With `--foxglove`: starts the stack only once a live client has subscribed to the
    /// robot's frames (`/tf`), so the viewer sees the run from its first tick.
    #[arg(long, requires = "foxglove")]
    pub foxglove_wait: bool,
    /// Checks the launch file and every file it names (robot, scenario, each process's config
    /// through its `--check-config`), then exits: 0 accepted, 2 refused (the error names the
    /// file and the field). Nothing is started, no file is written.
    #[arg(long, conflicts_with_all = ["in_process", "foxglove"])]
    pub check: bool,
}
