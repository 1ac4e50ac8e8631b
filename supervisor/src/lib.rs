//! The real-time supervisor: launches the stack from a RON launch file, watches it (deadlines,
//! heartbeats, deaths), restarts and hot-swaps, injects faults, serves `supervisor ctl`, and
//! hands every sample it takes in to the run's [`recorder::Recorder`] (the `record` crate; the
//! binary composes the two).

pub mod bridge;
pub mod children;
pub mod cli;
pub mod ctl;
pub mod deadlines;
pub mod deadlock;
pub mod events;
pub mod faults;
pub mod guard;
pub mod health;
pub mod inspect;
pub mod launch;
pub mod lockstep;
pub mod recorder;
pub use node::role;
pub mod run;
pub mod start;
pub mod swap;
pub mod teleop;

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
    /// Lockstep at most X × real time (`--pace 1`: real time; `max`: as fast as the stack
    /// goes), with the same trace. Default: the launch file's `pace`, else 1 with `--foxglove`
    /// (a viewer watches at real time), else as fast as it goes. Lockstep only.
    #[arg(long, value_name = "X|max", value_parser = parse_pace)]
    pub pace: Option<Pace>,
    /// Drives the run with a recorded run's operator commands (`ctl drive`, `ctl teleop`), each
    /// at its recorded tick: RUN is that run's folder or its run.mcap. Lockstep only; the run
    /// is then the same as the recorded one (its launch file must take operator commands).
    #[arg(long, value_name = "RUN")]
    pub operator_from: Option<PathBuf>,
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

/// `--pace`: how fast a lockstep run may go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// As fast as the stack goes.
    Max,
    /// At most this many times real time.
    Times(f64),
}

/// The most `--pace` asks for, × real time.
pub const MAX_PACE: f64 = 1000.0;

fn parse_pace(text: &str) -> Result<Pace, String> {
    if text == "max" {
        return Ok(Pace::Max);
    }
    let x: f64 = text
        .parse()
        .map_err(|_| format!("`{text}`: a number of times real time, or `max`"))?;
    config_io::check::within("pace", x, 1e-3, MAX_PACE)
        .map(|()| Pace::Times(x))
        .map_err(|i| i.reason)
}

impl Pace {
    /// How fast a lockstep run goes, × real time (`None`: as fast as it can): `--pace`, else
    /// the launch file's `pace`, else real time with a live viewer, else unpaced.
    pub fn resolve(arg: Option<Pace>, launch: Option<f64>, live_viewer: bool) -> Option<f64> {
        match arg {
            Some(Pace::Max) => None,
            Some(Pace::Times(x)) => Some(x),
            None => launch.or(live_viewer.then_some(1.0)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pace_is_the_flag_else_the_launch_files_else_real_time_for_a_viewer() {
        assert_eq!(
            Pace::resolve(Some(Pace::Times(2.0)), Some(1.0), true),
            Some(2.0)
        );
        assert_eq!(Pace::resolve(Some(Pace::Max), Some(1.0), true), None);
        assert_eq!(Pace::resolve(None, Some(0.5), true), Some(0.5));
        assert_eq!(Pace::resolve(None, None, true), Some(1.0));
        assert_eq!(Pace::resolve(None, None, false), None);
        assert_eq!(parse_pace("max"), Ok(Pace::Max));
        assert_eq!(parse_pace("1"), Ok(Pace::Times(1.0)));
        assert!(parse_pace("0").is_err() && parse_pace("fast").is_err());
    }
}
