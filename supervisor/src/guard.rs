//! The run's guard: a small process of its own that outlives a supervisor killed with SIGKILL.
//! The children's PR_SET_PDEATHSIG sends them SIGTERM then, but a stopped child (SIGSTOP, a
//! debugger) does not act on it until continued, and nothing is left to clean the domain's
//! files. The guard waits on a pipe whose other end only the supervisor holds: at the
//! supervisor's normal end it reads `done` and exits; at end of file without it (the
//! supervisor died, whatever killed it), it continues and terminates every process of the run
//! (those whose environment names the supervisor), kills what is left after the grace, and
//! removes the domain's files.

use std::io::{Read, Write};
use std::process::{Child, ChildStdin, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

/// What the supervisor writes at its normal end.
const DONE: &[u8] = b"done\n";

/// The supervisor's side: the guard's process and the pipe to it.
pub struct Guard {
    child: Child,
    stdin: Option<ChildStdin>,
}

impl Guard {
    /// Starts `supervisor guard` (the binary in `bin_dir`) for this process and `domain`.
    pub fn start(bin_dir: &std::path::Path, domain: &str) -> Result<Self> {
        let program = bin_dir.join("supervisor");
        let mut child = Command::new(&program)
            .arg("guard")
            .arg("--supervisor")
            .arg(std::process::id().to_string())
            .arg("--domain")
            .arg(domain)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the run's guard ({})", program.display()))?;
        let stdin = child.stdin.take();
        Ok(Self { child, stdin })
    }

    /// The run ended normally: the guard exits doing nothing.
    pub fn dismiss(mut self) {
        if let Some(mut s) = self.stdin.take() {
            let _ = s.write_all(DONE);
        }
        let _ = self.child.wait();
    }
}

/// A process of the run: its environment names the supervisor `supervisor`.
fn processes_of(supervisor: u32) -> Vec<libc::pid_t> {
    let needle = format!("{}={supervisor}\0", runtime::trust::SUPERVISOR_PID_ENV);
    let me = std::process::id() as libc::pid_t;
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<libc::pid_t>().ok())
        .filter(|pid| *pid != me)
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/environ"))
                .is_ok_and(|env| env.windows(needle.len()).any(|w| w == needle.as_bytes()))
        })
        .collect()
}

fn signal_all(pids: &[libc::pid_t], signal: libc::c_int) {
    for pid in pids {
        // SAFETY: kill only sends a signal.
        unsafe { libc::kill(*pid, signal) };
    }
}

/// `supervisor guard --supervisor PID --domain D`: the guard process.
pub fn main(supervisor: u32, domain: &str) -> ExitCode {
    // A terminal's Ctrl-C reaches the whole foreground group: the guard stays to do its job.
    // SAFETY: setting signal dispositions to ignore, before any thread is started.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
        libc::signal(libc::SIGTERM, libc::SIG_IGN);
        libc::signal(libc::SIGHUP, libc::SIG_IGN);
    }
    let mut said = Vec::new();
    // End of file comes when the supervisor's end closes: at its exit, whatever the cause.
    let _ = std::io::stdin().take(64).read_to_end(&mut said);
    if said.starts_with(DONE) {
        return ExitCode::SUCCESS;
    }
    // The pipe also closes when the supervisor leaves on an error before its clean-up: it is
    // on its way out; what it left is done once it is gone.
    let alive = || {
        // SAFETY: signal 0 only checks whether the process exists.
        let exists = unsafe { libc::kill(supervisor as libc::pid_t, 0) } == 0;
        // A zombie (its parent has not reaped it yet) is gone all the same.
        let zombie = runtime::trust::stat_fields(supervisor)
            .is_some_and(|f| f.first().is_some_and(|state| state == "Z"));
        exists && !zombie
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while alive() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "supervisor guard: the supervisor {supervisor} ended without its clean-up; ending its run"
    );
    let mut left = processes_of(supervisor);
    signal_all(&left, libc::SIGCONT);
    signal_all(&left, libc::SIGTERM);
    let deadline = Instant::now() + crate::children::STOP_GRACE;
    while !left.is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
        left = processes_of(supervisor);
    }
    if !left.is_empty() {
        eprintln!(
            "supervisor guard: {} processes killed after the grace",
            left.len()
        );
        signal_all(&left, libc::SIGKILL);
        let deadline = Instant::now() + Duration::from_secs(1);
        while !processes_of(supervisor).is_empty() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    match runtime::Domain::new(domain) {
        Ok(d) => {
            let files = d.remove_abandoned();
            d.release();
            eprintln!("supervisor guard: removed the domain {domain} ({files} files)");
        }
        Err(e) => eprintln!("supervisor guard: {e:#}"),
    }
    ExitCode::SUCCESS
}
