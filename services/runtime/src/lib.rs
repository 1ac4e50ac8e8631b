//! The process executor: a `node::Task` ([`task::run`]) or `node::Source` ([`source::run`]) as
//! a process of the stack over iceoryx2 — the per-run [`Domain`] (iceoryx2 configuration and
//! service names), typed [`Outbox`]/[`Inbox`] ports built from the contract, a
//! [`StatusReporter`] heartbeat, the common command line ([`ProcessArgs`]) and [`realtime`]
//! set-up. Every decision of the loop is the `node::Driver`'s; this crate moves samples.
//!
//! Processes wait on an iceoryx2 `WaitSet` attached to their inboxes' listeners: no busy loops.
//! iceoryx2's signal handling turns SIGINT/SIGTERM into a `TerminationRequest` of the WaitSet,
//! on which a process leaves its loop and drops its ports, so nothing is left behind.

pub mod args;
pub mod check;
pub mod domain;
pub mod ports;
pub mod process;
pub mod realtime;
pub mod source;
pub mod status;
pub mod task;
pub mod trust;

pub use args::{ClockMode, ProcessArgs};
pub use check::ConfigFacts;
pub use domain::{Domain, MAX_DOMAIN_LEN};
pub use iceoryx2;
pub use node::{Received, commands};
pub use ports::{Inbox, Outbox};
pub use process::{Process, Wakers, attach};
pub use status::StatusReporter;

/// The `main` of every process of the stack: logging set up, iceoryx2 quieted, `run` called;
/// an error is logged with the process's name and exits with code 2.
pub fn process_main(
    process: &str,
    run: impl FnOnce() -> anyhow::Result<()>,
) -> std::process::ExitCode {
    init_logging(process);
    quiet_iceoryx2();
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{process}: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Longest single wait of a process loop. A termination signal that lands between the WaitSet's
/// check of the flag and its blocking call would otherwise go unseen until the next event, which
/// never comes once the supervisor and the sim are gone; every loop waits at most this long and
/// looks again.
pub const WAIT_SLICE: std::time::Duration = std::time::Duration::from_millis(50);

/// A WaitSet for a process loop (SIGINT/SIGTERM end its waits with a termination request).
pub fn waitset() -> anyhow::Result<iceoryx2::prelude::WaitSet<iceoryx2::prelude::ipc::Service>> {
    iceoryx2::prelude::WaitSetBuilder::new()
        .create::<iceoryx2::prelude::ipc::Service>()
        .map_err(|e| anyhow::anyhow!("creating a WaitSet: {e:?}"))
}

/// Sets up logging to stderr for a process (`RUST_LOG` overrides the level: `debug`, or per
/// target, `info,runtime=debug`). Colour only on a terminal and without `NO_COLOR`; on a
/// terminal each line first clears the line it lands on (the supervisor's live status line), so
/// a log line never runs on after it. The filter is by target and level only (no span or
/// field filters: they need a regex engine, a quarter of a minute of every fresh build).
pub fn init_logging(process: &str) {
    use std::io::IsTerminal;
    use tracing_subscriber::filter::Targets;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let default = Targets::new().with_default(tracing::Level::INFO);
    let (filter, refused) = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => match v.parse::<Targets>() {
            Ok(f) => (f, None),
            Err(e) => (
                default,
                Some(format!("RUST_LOG={v:?} ignored ({e}): logging at info")),
            ),
        },
        _ => (default, None),
    };
    let terminal = std::io::stderr().is_terminal();
    let colour = terminal && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty());
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(Stderr { terminal })
        .with_ansi(colour)
        .with_target(false);
    let _ = tracing_subscriber::registry()
        .with(fmt)
        .with(filter)
        .try_init();
    if let Some(warning) = refused {
        tracing::warn!("{process}: {warning}");
    }
    tracing::debug!(process, "logging ready");
}

/// stderr for the log; on a terminal a line starts by clearing the one it lands on.
struct Stderr {
    terminal: bool,
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for Stderr {
    type Writer = LogLine;
    fn make_writer(&'a self) -> LogLine {
        LogLine {
            clear_first: self.terminal,
        }
    }
}

/// One log line on its way to stderr.
struct LogLine {
    clear_first: bool,
}

impl std::io::Write for LogLine {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut err = std::io::stderr().lock();
        if std::mem::take(&mut self.clear_first) {
            err.write_all(b"\r\x1b[2K")?;
        }
        err.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// Quiets iceoryx2's own console logger unless asked for (its warnings about e.g. dead nodes are
/// handled by the supervisor).
pub fn quiet_iceoryx2() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}
