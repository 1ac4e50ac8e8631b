//! `supervisor`'s own commands: launch the stack from a RON launch file, wait until every
//! process is ready, run the scenario, stop everything cleanly and write the run's summary;
//! talk to a running one (`ctl`); write a robot's URDF.
//!
//! ```text
//! supervisor run configs/launch/demo.ron [--out DIR] [--mode lockstep|realtime]
//! supervisor ctl status | stop | swap planner --config FILE | inject PROCESS FAULT
//! supervisor urdf configs/robots/a1.ron [--out a1.urdf]
//! ```
//!
//! The front binary (`tools/`) adds the offline tools (report, profile, resim, campaign, …) and
//! the in-process runner beside these commands, and the run's recorder (`record`): this
//! library links none of them.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;

use crate::recorder::RecordIo;
use crate::{RunArgs, ctl, run};

/// The supervisor's commands (the front binary adds the offline tools beside them).
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Runs a launch file to the end of its scenario and writes DIR/summary.json.
    Run(RunArgs),
    /// Talks to a running supervisor: status, hot swap, fault injection, stop.
    Ctl(CtlArgs),
    /// The run's guard, started by `run` itself: ends the run's processes and removes its
    /// files if the supervisor dies without doing it.
    #[command(hide = true)]
    Guard {
        #[arg(long)]
        supervisor: u32,
        #[arg(long)]
        domain: String,
    },
    /// Writes a robot description as URDF (links named as the run's frame transforms).
    Urdf {
        /// The robot description (RON), e.g. configs/robots/a1.ron.
        robot: PathBuf,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// `--timeout-s`: a number of seconds in (0, 3600].
fn timeout_s(text: &str) -> Result<f64, String> {
    let s: f64 = text.parse().map_err(|e| format!("{e}"))?;
    config_io::check::up_to("timeout_s", s, 3600.0)
        .map(|()| s)
        .map_err(|i| i.reason)
}

#[derive(clap::Args, Debug)]
pub struct CtlArgs {
    /// Domain of the run (`supervisor run` prints it). `status` may leave it out when one run
    /// is going on; a command that changes a run (stop, swap, inject, drive, teleop) never: it is never aimed
    /// at a run picked by default. Accepted anywhere on the line.
    #[arg(long, global = true)]
    pub domain: Option<String>,
    /// Seconds to wait for the answer (a swap answers when it has completed or rolled back),
    /// at most an hour.
    #[arg(long, global = true, default_value_t = 60.0, value_parser = timeout_s)]
    pub timeout_s: f64,
    /// Talk to a run on another host through its bridge (a launch file's `bridge` block):
    /// its Zenoh endpoint, `tcp/HOST:7447`. `status`, `list`, `echo`, `hz`; `stop` and
    /// `drive --for S` where the launch file allows remote writes.
    #[arg(long, global = true, value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
    /// With `--zenoh`: the client's Zenoh config (JSON5; TLS, user and password as Zenoh
    /// configures them), for a bridge that asks for them.
    #[arg(long, global = true, value_name = "FILE", requires = "zenoh")]
    pub zenoh_config: Option<PathBuf>,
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
    /// Drives the robot (a launch file with `operator`): trots at these velocities (heading
    /// frame) in place of the scenario's commands, for `--for` s of sim time; without
    /// `--for`, held (its half-second deadman renewed) until Ctrl-C. The planner's speed limits
    /// apply; once the command runs out the launch file's `operator` says what follows.
    Drive {
        /// m/s, forward positive.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        forward: f64,
        /// m/s, left positive.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        lateral: f64,
        /// rad/s, counter-clockwise positive.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        yaw: f64,
        /// Stand still instead (the velocities are ignored).
        #[arg(long)]
        stand: bool,
        /// How long the command holds, s of sim time (its deadman).
        #[arg(long = "for", value_name = "S", value_parser = positive_s)]
        for_s: Option<f64>,
    },
    /// Lists the runs going on on this machine: domain, clock, sim time, wall time, launch file.
    List,
    /// Prints a service's samples as JSON lines (`estimator/estimate`, `/sim/sensors`, …), the
    /// newest at most `--rate` times a second.
    Echo {
        service: String,
        /// Lines a second at most.
        #[arg(long, default_value_t = 10.0, value_parser = positive_s)]
        rate: f64,
        /// Stop after this many lines (default: Ctrl-C).
        #[arg(long)]
        count: Option<u64>,
    },
    /// Prints a service's rate (from the samples' publish stamps) once a window.
    Hz {
        service: String,
        /// The window, s.
        #[arg(long, default_value_t = 1.0, value_parser = positive_s)]
        window: f64,
        /// Stop after this many windows (default: Ctrl-C).
        #[arg(long)]
        count: Option<u64>,
    },
    /// Prints the run's processes and the services each publishes and reads.
    Graph,
    /// Drives the robot from the keyboard: ↑/w ↓/s speed, ←/a →/d turn, z/c step sideways,
    /// space stand, q quit; the command is shown live and held while the teleop runs.
    Teleop {
        /// Speed step per key press, m/s.
        #[arg(long, default_value_t = 0.1, value_parser = positive_s)]
        speed_step: f64,
        /// Yaw-rate step per key press, rad/s.
        #[arg(long, default_value_t = 0.2, value_parser = positive_s)]
        yaw_step: f64,
    },
}

/// A positive, finite number.
fn positive_s(s: &str) -> Result<f64, String> {
    let x: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("{s}: must be a positive number"))
    }
}

/// What the `supervisor` process sets up before anything: logging, and the file-size and
/// file-mode rules of a run's files.
pub fn prepare() {
    runtime::init_logging("supervisor");
    runtime::quiet_iceoryx2();
    // A file-size limit must not kill the robot's supervisor: with SIGXFSZ ignored a write
    // beyond it fails (EFBIG) and is reported as a recording error, as a full disk's is.
    // SAFETY: setting a signal's disposition to ignore, before any thread is started.
    unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
    // Every file of a run is its user's alone (the run folder, the logs, the owner file; the
    // children inherit it): another user cannot read the record nor alter what drives it.
    // SAFETY: umask only sets this process's file creation mask.
    unsafe { libc::umask(0o077) };
}

/// Carries out a supervisor command; a run records through `record`. `run --in-process` is the
/// in-process executor's (the front binary's `inproc`): refused here.
pub fn dispatch(command: Command, record: RecordIo) -> ExitCode {
    match command {
        Command::Run(args) if args.in_process => {
            eprintln!("supervisor: --in-process: this build has no in-process runner");
            ExitCode::from(2)
        }
        Command::Run(args) => run::main(args, record),
        Command::Ctl(args) => ctl_main(args),
        Command::Urdf { robot, out } => urdf_main(&robot, out.as_deref()),
        Command::Guard { supervisor, domain } => crate::guard::main(supervisor, &domain),
    }
}

/// `supervisor urdf`: exit code 0 when written, 1 when the description or the output failed.
fn urdf_main(robot: &std::path::Path, out: Option<&std::path::Path>) -> ExitCode {
    let description = match robot_model::RobotDescription::load(robot) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("supervisor urdf: {e}");
            return ExitCode::from(1);
        }
    };
    let text = robot_model::urdf::urdf(&description);
    let written = match out {
        Some(path) => {
            std::fs::write(path, text).map_err(|e| format!("writing {}: {e}", path.display()))
        }
        None => {
            use std::io::Write;
            std::io::stdout()
                .write_all(text.as_bytes())
                .map_err(|e| format!("writing standard output: {e}"))
        }
    };
    match written {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("supervisor urdf: {e}");
            ExitCode::from(1)
        }
    }
}

/// A held command's (`drive`, `teleop`) exit code: 0 done, 1 refused or failed.
fn held(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("supervisor ctl: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// `supervisor ctl`: exit code 0 when the supervisor did it, 1 when it refused or failed, 2 when
/// it could not be reached.
fn ctl_main(args: CtlArgs) -> ExitCode {
    if args.zenoh.is_some() {
        eprintln!("supervisor ctl: --zenoh: this build has no Zenoh client (the front binary's)");
        return ExitCode::from(2);
    }
    if matches!(args.command, CtlCommand::List) {
        return held(crate::inspect::list());
    }
    let changes_the_run = !matches!(
        args.command,
        CtlCommand::Status | CtlCommand::Echo { .. } | CtlCommand::Hz { .. } | CtlCommand::Graph
    );
    let domain = match args.domain.clone() {
        Some(d) => d,
        // Another terminal's or another user's run could be the one going on: a command that
        // changes a run must name it.
        None if changes_the_run => {
            let live = runtime::domain::live_domains();
            eprintln!(
                "supervisor ctl: a command that changes a run needs --domain (`supervisor run` prints it); runs going on: {}",
                if live.is_empty() {
                    "none".to_owned()
                } else {
                    live.join(", ")
                }
            );
            return ExitCode::from(2);
        }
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
    let connect = || runtime::Domain::new(&domain).and_then(|d| crate::ctl::CtlClient::connect(&d));
    let request = match args.command {
        CtlCommand::Drive {
            forward,
            lateral,
            yaw,
            stand,
            for_s,
        } => {
            let ask = crate::teleop::Ask::drive(stand, forward, lateral, yaw);
            return held(connect().and_then(|c| crate::teleop::drive(&c, ask, for_s)));
        }
        CtlCommand::Echo {
            service,
            rate,
            count,
        } => {
            return held(
                runtime::Domain::new(&domain)
                    .and_then(|d| crate::inspect::echo(&d, &service, rate, count)),
            );
        }
        CtlCommand::Hz {
            service,
            window,
            count,
        } => {
            let window = std::time::Duration::from_secs_f64(window);
            return held(
                runtime::Domain::new(&domain)
                    .and_then(|d| crate::inspect::hz(&d, &service, window, count)),
            );
        }
        CtlCommand::Graph => {
            return held(runtime::Domain::new(&domain).and_then(|d| crate::inspect::graph(&d)));
        }
        CtlCommand::List => return held(crate::inspect::list()),
        CtlCommand::Teleop {
            speed_step,
            yaw_step,
        } => {
            let steps = crate::teleop::Steps {
                speed_mps: speed_step,
                yaw_rate_rad_s: yaw_step,
            };
            return held(connect().and_then(|c| crate::teleop::teleop(&c, steps)));
        }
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
            // A bare name is looked up as a launch file's `command:` is: beside the
            // supervisor, then on PATH; a path is the working directory's.
            let bin_dir = crate::run::own_dir().unwrap_or_default();
            let found = command.as_deref().map(|c| {
                crate::launch::find_program(
                    &c.to_string_lossy(),
                    std::path::Path::new("."),
                    &bin_dir,
                )
            });
            let resolved = match found.transpose() {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("supervisor ctl: {e:#}");
                    return ExitCode::from(2);
                }
            };
            let program = match resolved.as_deref().map(absolute).transpose() {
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
    let status = matches!(request, ctl::Request::Status);
    let timeout = std::time::Duration::from_secs_f64(args.timeout_s);
    let result = runtime::Domain::new(&domain).and_then(|d| {
        let client = crate::ctl::CtlClient::connect(&d)?;
        // Every answer names its run; a status is the JSON that does.
        let who = (!status).then(|| client.run_label(timeout));
        Ok((client.call(&request, timeout)?, who))
    });
    match result.map(|((ok, text), who)| (ok, text, who)) {
        Ok((true, text, who)) => {
            match who {
                Some(who) => println!("{who}: {text}"),
                None => println!("{text}"),
            }
            ExitCode::SUCCESS
        }
        Ok((false, text, _)) => {
            eprintln!("supervisor ctl: {text}");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("supervisor ctl: {e:#}");
            ExitCode::from(2)
        }
    }
}
