//! `PROGRAM --check-config FILE`: a process checks its own config and tells the supervisor what
//! the supervisor needs to know of it, as one JSON [`ConfigFacts`] line on stdout (exit 0), or
//! prints the error (file:line:column and the field) on stderr (exit 2). The supervisor runs it
//! before anything starts, so it never parses a process's private config itself.

use std::path::Path;

pub use node::facts::{ConfigFacts, LegTestFacts, PlannerFacts};

/// The flag.
pub const FLAG: &str = "--check-config";

/// A process's `main` with its config check: `PROGRAM --check-config FILE [ARGS]` calls
/// `check(FILE, ARGS)` and prints its facts; any other command line goes to `run`, as
/// [`crate::process_main`].
pub fn main_with_check(
    process: &str,
    check: impl FnOnce(&Path, &[String]) -> anyhow::Result<ConfigFacts>,
    run: impl FnOnce() -> anyhow::Result<()>,
) -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(at) = args.iter().position(|a| a == FLAG) else {
        return crate::process_main(process, run);
    };
    let Some(file) = args.get(at + 1) else {
        eprintln!("{process}: {FLAG} needs a file");
        return std::process::ExitCode::from(2);
    };
    let rest: Vec<String> = args
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != at && i != at + 1)
        .map(|(_, a)| a.clone())
        .collect();
    match check(Path::new(file), &rest).and_then(|f| Ok(serde_json::to_string(&f)?)) {
        Ok(json) => {
            println!("{json}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
