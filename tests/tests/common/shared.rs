//! Runs shared by the tests of one binary: a lockstep run's outputs depend on its launch file
//! alone, so the tests that only read a launch file's run as it stands (no extra arguments)
//! read one run of it instead of each making their own. The folders go when the binary exits,
//! unless a test that held one failed: then they stay to look at.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, OnceLock};

use super::{Run, run_launch};

/// Set when a test that held a shared run failed.
static KEEP: AtomicBool = AtomicBool::new(false);
/// Each launch file's run, made by the first test that asks for it (the others wait for it).
static RUNS: Mutex<BTreeMap<&'static str, &'static OnceLock<Run>>> = Mutex::new(BTreeMap::new());

/// At the binary's exit (a static is never dropped): the shared runs' folders go.
extern "C" fn remove_shared_runs() {
    if KEEP.load(Ordering::Relaxed) {
        return;
    }
    let runs = RUNS.lock().unwrap_or_else(|e| e.into_inner());
    for run in runs.values().filter_map(|cell| cell.get()) {
        let _ = std::fs::remove_dir_all(&run.out);
    }
}

/// A shared run, held by a test: if the test panics, every shared folder is kept.
pub struct Shared(&'static Run);

impl std::ops::Deref for Shared {
    type Target = Run;
    fn deref(&self) -> &Run {
        self.0
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        if std::thread::panicking() {
            KEEP.store(true, Ordering::Relaxed);
        }
    }
}

fn cell(launch: &'static str) -> &'static OnceLock<Run> {
    let mut runs = RUNS.lock().unwrap_or_else(|e| e.into_inner());
    if runs.is_empty() {
        // SAFETY: registers a plain function without arguments to run at exit.
        unsafe { libc::atexit(remove_shared_runs) };
    }
    runs.entry(launch)
        .or_insert_with(|| Box::leak(Box::new(OnceLock::new())))
}

/// The label of a shared run's domain and folder: the launch file's name, short.
fn label(launch: &str) -> String {
    let stem = std::path::Path::new(launch)
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().replace('_', ""));
    format!("sh{}", &stem[..stem.len().min(12)])
}

/// The run of `launch` (relative to the workspace root) as it stands, made once.
pub fn shared_run(launch: &'static str) -> Shared {
    Shared(cell(launch).get_or_init(|| run_launch(launch, &label(launch), &[])))
}

/// The runs of `launches`, those not made yet made side by side.
pub fn shared_runs<const N: usize>(launches: [&'static str; N]) -> [Shared; N] {
    std::thread::scope(|s| {
        for launch in launches {
            s.spawn(move || shared_run(launch));
        }
    });
    launches.map(shared_run)
}

/// The launch files whose run as it stands several tests read (the paper's runs are planner.rs's).
pub const SHARED_LAUNCHES: [&str; 3] = [
    "configs/launch/trot_forward_0_3.ron",
    "configs/launch/demo.ron",
    "configs/launch/hot_swap.ron",
];

/// A shared run or a run of the test's own.
pub enum Held {
    Shared(Shared),
    Own(Run),
}

impl std::ops::Deref for Held {
    type Target = Run;
    fn deref(&self) -> &Run {
        match self {
            Held::Shared(run) => run,
            Held::Own(run) => run,
        }
    }
}

/// The run of `launch` as it stands: the shared one for the [`SHARED_LAUNCHES`], else a run
/// of the test's own named after `label`.
pub fn run_as_it_stands(launch: &'static str, label: &str) -> Held {
    if SHARED_LAUNCHES.contains(&launch) {
        Held::Shared(shared_run(launch))
    } else {
        Held::Own(run_launch(launch, label, &[]))
    }
}
