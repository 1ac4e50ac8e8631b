//! Starting real runs of the stack for the tests: the supervisor binary of this build, a domain
//! and an output folder of the test's own, and checks that a run left nothing behind.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod remote;
mod shared;
#[allow(unused_imports)]
pub use remote::{OtherHost, RemotePlanner, proxy_config, remote_planned};
#[allow(unused_imports)]
pub use shared::{Held, SHARED_LAUNCHES, Shared, run_as_it_stands, shared_run, shared_runs};

#[allow(unused_imports)]
pub use results::{Event, EventLine, Outcome, Summary, SwapOutcome};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Folder of this build's binaries (the test executable sits in `<target>/<profile>/deps`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("<target>/<profile>")
        .to_owned()
}

pub fn supervisor() -> PathBuf {
    let p = bin_dir().join("supervisor");
    assert!(
        p.is_file(),
        "{} is missing: build the binaries first (cargo build --release --workspace --bins)",
        p.display()
    );
    p
}

/// A run of the test's own: unique domain and output folder.
pub struct Run {
    pub domain: String,
    pub out: PathBuf,
    pub output: Output,
}

impl Run {
    /// The run's summary.json, typed: a field the supervisor no longer writes fails here.
    pub fn summary(&self) -> Summary {
        Summary::read(&self.out).unwrap_or_else(|e| {
            panic!(
                "{e:#}; stderr:\n{}",
                String::from_utf8_lossy(&self.output.stderr)
            )
        })
    }

    /// The run's events.jsonl, typed.
    pub fn events(&self) -> Vec<EventLine> {
        results::read_events(&self.out).unwrap_or_else(|e| panic!("{e:#}"))
    }

    pub fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.output.stderr).into_owned()
    }

    pub fn truth(&self) -> Vec<u8> {
        std::fs::read(self.out.join("truth.csv")).expect("truth.csv")
    }
}

/// A unique name for `label` in this test process.
pub fn unique(label: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}{}{}",
        std::process::id(),
        label,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// `supervisor run <launch> --out <out> --domain <domain>` from the workspace root, for a
/// fresh domain and output folder named after `label`: the command, the domain, the folder.
/// Every test's run goes through it.
pub fn run_command(launch: &str, label: &str) -> (Command, String, PathBuf) {
    let domain = unique(label);
    let out = std::env::temp_dir().join(format!("qv-test-{domain}"));
    let _ = std::fs::remove_dir_all(&out);
    let mut cmd = Command::new(supervisor());
    cmd.current_dir(root())
        .arg("run")
        .arg(launch)
        .arg("--out")
        .arg(&out)
        .arg("--domain")
        .arg(&domain);
    (cmd, domain, out)
}

/// Runs `supervisor run <launch>` (relative to the workspace root) to its end.
pub fn run_launch(launch: &str, label: &str, extra: &[&str]) -> Run {
    let (mut cmd, domain, out) = run_command(launch, label);
    let output = cmd.args(extra).output().expect("supervisor runs");
    Run {
        domain,
        out,
        output,
    }
}

/// Two runs of the same launch file at once (a lockstep run's trace depends on its inputs
/// alone, so the two must be the same, however they share the machine).
pub fn run_twice(launch: &str, label: &str) -> (Run, Run) {
    std::thread::scope(|s| {
        let a = s.spawn(|| run_launch(launch, label, &[]));
        let b = run_launch(launch, label, &[]);
        (a.join().expect("the first run"), b)
    })
}

/// Files of `domain` left in /dev/shm or iceoryx2's folder.
pub fn leftover_files(domain: &str) -> Vec<PathBuf> {
    let prefix = format!("iox2_qv_{domain}_");
    let mut out = Vec::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        collect(Path::new(dir), &prefix, &mut out);
    }
    out
}

fn collect(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(p);
        } else if p.is_dir() {
            collect(&p, prefix, out);
        }
    }
}

/// Waits until the run of `domain` answers `ctl status`: its supervisor has checked the domain
/// free and is under way, so a process of the test may join it now (one that joined before
/// would be refused as a stray). Panics if `supervisor` ends first or after 60 s.
pub fn wait_until_the_run_answers(domain: &str, supervisor: &mut std::process::Child) {
    let started = std::time::Instant::now();
    loop {
        let o = Command::new(self::supervisor())
            .current_dir(root())
            .args(["ctl", "--domain", domain, "--timeout-s", "5", "status"])
            .output()
            .expect("supervisor ctl runs");
        if o.status.success() {
            return;
        }
        assert!(
            supervisor.try_wait().expect("try_wait").is_none(),
            "the run of {domain} ended before it answered"
        );
        assert!(
            started.elapsed().as_secs() < 60,
            "{domain} did not answer in 60 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The summary of a `run` of `launch` that exited 0, completed and did not fall, with no
/// sample rejected.
pub fn completed_upright(run: &Run, launch: &str) -> Summary {
    assert!(run.output.status.success(), "{launch}: {}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed, "{launch}");
    assert!(!s.fell, "{launch} fell at {:?} s", s.fell_at_s);
    assert_eq!(s.rejected_samples, 0, "{launch}");
    s
}

/// Processes of the run in `domain`: an argument of their command line is the domain (the
/// stack's `--domain D`), not only mentions it (`supervisor report` of the run's folder
/// `/tmp/qv-test-D`, run by another test at the same time, is not the run's).
pub fn processes_of(domain: &str) -> Vec<String> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return found;
    };
    for e in entries.flatten() {
        let cmdline = e.path().join("cmdline");
        if let Ok(bytes) = std::fs::read(&cmdline) {
            let text = String::from_utf8_lossy(&bytes);
            let of_run = text.split('\0').any(|arg| {
                arg == domain || arg.strip_suffix(domain).is_some_and(|a| a.ends_with('='))
            });
            if of_run && !text.contains("system_tests") {
                found.push(text.replace('\0', " "));
            }
        }
    }
    found
}

/// Asserts the run left no process and no iceoryx2 file behind.
/// A run's output folder goes with it, unless the test failed (then it is kept to look at).
impl Drop for Run {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.out);
        }
    }
}

pub fn assert_clean(run: &Run) {
    let files = leftover_files(&run.domain);
    assert!(files.is_empty(), "iceoryx2 files left behind: {files:?}");
    let procs = processes_of(&run.domain);
    assert!(procs.is_empty(), "processes left behind: {procs:?}");
}

/// Runs a stand (in a domain of its own) and asserts that it removed, before it started, every
/// file `domain`'s dead run left, and left nothing itself.
pub fn assert_the_next_run_removes_what_was_left(domain: &str) {
    let next = run_launch("configs/launch/stand.ron", "next", &[]);
    assert!(next.output.status.success(), "{}", next.stderr());
    assert!(
        leftover_files(domain).is_empty(),
        "files of the dead run remain: {:?}",
        leftover_files(domain)
    );
    assert_clean(&next);
}

/// A file in a folder of the test's own; the folder goes when it is dropped (unless the test
/// failed: then it is kept to look at).
pub struct TempFile {
    path: PathBuf,
}

impl std::ops::Deref for TempFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<std::ffi::OsStr> for TempFile {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.path.as_os_str()
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !std::thread::panicking()
            && let Some(dir) = self.path.parent()
        {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// Writes `text` to a fresh file named `name` in a folder of the test's own.
pub fn temp_file(name: &str, text: &str) -> TempFile {
    let dir = std::env::temp_dir().join(format!("qv-test-files-{}", unique("f")));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    TempFile { path }
}

/// A run started in the background, to be driven with `supervisor ctl` while it goes on.
pub struct Background {
    pub domain: String,
    pub out: PathBuf,
    child: std::process::Child,
}

impl Background {
    pub fn start(launch: &str, label: &str) -> Self {
        Self::start_with(launch, label, &[])
    }

    /// With more arguments of `supervisor run` (its INFO lines in supervisor.stderr).
    pub fn start_with(launch: &str, label: &str, extra: &[&str]) -> Self {
        let (mut cmd, domain, out) = run_command(launch, label);
        cmd.args(extra).env("RUST_LOG", "info");
        std::fs::create_dir_all(&out).expect("output folder");
        // Files, not pipes: a pipe nobody reads would block the supervisor once full.
        let file = |n: &str| std::fs::File::create(out.join(n)).expect("log file");
        let child = cmd
            .stdout(file("supervisor.stdout"))
            .stderr(file("supervisor.stderr"))
            .spawn()
            .expect("supervisor starts");
        Self { domain, out, child }
    }

    /// Kills the supervisor (SIGKILL) and reaps it; its children and folder stay as it left
    /// them.
    pub fn kill(&mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().expect("reaped");
    }

    /// The supervisor's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// `supervisor ctl --domain D <args>`: exit success and its stdout or stderr.
    pub fn ctl(&self, args: &[&str]) -> (bool, String) {
        let o = Command::new(supervisor())
            .current_dir(root())
            .arg("ctl")
            .arg("--domain")
            .arg(&self.domain)
            .args(args)
            .output()
            .expect("supervisor ctl runs");
        let text = if o.status.success() {
            o.stdout
        } else {
            o.stderr
        };
        (
            o.status.success(),
            String::from_utf8_lossy(&text).into_owned(),
        )
    }

    /// The run's status (`ctl status`), once the supervisor answers.
    pub fn status(&self) -> Option<serde_json::Value> {
        let (ok, text) = self.ctl(&["--timeout-s", "5", "status"]);
        ok.then(|| serde_json::from_str(&text).expect("status is JSON"))
    }

    /// Polls the status until the sim time reaches `t_s` (the run's own progress is the
    /// condition; the pause between polls only spaces them out).
    pub fn wait_for_sim_time(&mut self, t_s: f64) -> serde_json::Value {
        let started = std::time::Instant::now();
        loop {
            let (ok, text) = self.ctl(&["--timeout-s", "5", "status"]);
            // What this poll said, for the failure's message.
            let last = match ok {
                true => {
                    let s: serde_json::Value = serde_json::from_str(&text).expect("status is JSON");
                    if s["sim_time_s"].as_f64().unwrap_or(0.0) >= t_s {
                        return s;
                    }
                    format!("sim time {} s", s["sim_time_s"])
                }
                false => text,
            };
            assert!(
                self.child.try_wait().expect("try_wait").is_none(),
                "the run ended before sim time {t_s} s; the last status: {last}"
            );
            assert!(
                started.elapsed().as_secs() < 300,
                "sim time {t_s} s not reached in 300 s"
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }

    /// Waits for the run to end.
    pub fn finish(mut self) -> Run {
        let status = self.child.wait().expect("supervisor exits");
        let read = |n: &str| std::fs::read(self.out.join(n)).unwrap_or_default();
        let output = Output {
            status,
            stdout: read("supervisor.stdout"),
            stderr: read("supervisor.stderr"),
        };
        Run {
            domain: self.domain,
            out: self.out,
            output,
        }
    }
}

/// Mean forward speed (world x) of the trunk between `from` and `to` s, from truth.csv.
pub fn mean_forward_mps(run: &Run, from: f64, to: f64) -> f64 {
    let text = String::from_utf8(run.truth()).expect("truth.csv is text");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).expect("column");
    let (t, x) = (col("sim_time_s"), col("x_m"));
    let mut first = None;
    let mut last = None;
    for line in lines {
        let c: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        if c[t] >= from && c[t] <= to {
            first.get_or_insert((c[t], c[x]));
            last = Some((c[t], c[x]));
        }
    }
    let ((t0, x0), (t1, x1)) = (first.expect("samples"), last.expect("samples"));
    (x1 - x0) / (t1 - t0)
}

/// The run's events.jsonl.
pub fn events(run: &Run) -> Vec<EventLine> {
    run.events()
}

/// The summary's locomotion figures (present once the measurement window began).
pub fn locomotion(s: &Summary) -> &results::Locomotion {
    s.locomotion
        .as_ref()
        .unwrap_or_else(|| panic!("no locomotion figures in {s:?}"))
}

/// The summary's estimator figures.
pub fn estimator(s: &Summary) -> &results::EstimatorFigures {
    s.estimator
        .as_ref()
        .unwrap_or_else(|| panic!("no estimator figures in {s:?}"))
}

/// The Python that has the `quadvmc` package and iceoryx2: `$QV_PYTHON`, else the workspace's
/// `.venv` (`.ci/run` sets it up).
pub fn python() -> PathBuf {
    let p = std::env::var_os("QV_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        p.is_file(),
        "{} is missing: python3 -m venv .venv && .venv/bin/pip install ./python (or run .ci/run)",
        p.display()
    );
    p
}

/// An executable script of the test's own (removed with its folder).
pub fn executable_file(name: &str, text: &str) -> TempFile {
    use std::os::unix::fs::PermissionsExt;
    let f = temp_file(name, text);
    std::fs::set_permissions(&*f, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    f
}

/// A lockstep launch file of the project's stack on `scenario` (under configs/scenarios/),
/// every path absolute: `planner` is the planner entry's fields after its name and config
/// (e.g. `command: Some("…")`), `extra` more of the launch file's fields (`swaps: […],`).
pub fn stack_launch(name: &str, scenario: &str, planner: &str, extra: &str) -> TempFile {
    launch_file(name, "Lockstep", scenario, planner, "", extra)
}

/// [`stack_launch`] in `mode` (`Lockstep`, `Realtime`), with `vmc` the VMC entry's fields
/// after its name and config (e.g. `standby: true`).
pub fn launch_file(
    name: &str,
    mode: &str,
    scenario: &str,
    planner: &str,
    vmc: &str,
    extra: &str,
) -> TempFile {
    let c = root().join("configs");
    let ctrl = c.join("controllers");
    let text = format!(
        r#"Launch(
    name: "{name}",
    robot: "{robot}",
    scenario: "{scenario}",
    mode: {mode},
    {extra}
    processes: [
        (name: "estimator", config: Some("{ctrl}/estimator.ron")),
        (name: "planner", config: Some("{ctrl}/planner.ron"), {planner}),
        (name: "vmc", config: Some("{ctrl}/vmc.ron"), {vmc}),
        (name: "sim"),
    ],
)"#,
        robot = c.join("robots/a1.ron").display(),
        scenario = c.join("scenarios").join(scenario).display(),
        ctrl = ctrl.display(),
    );
    temp_file(&format!("{name}.ron"), &text)
}

/// The stand, shoved sideways at 2 s far beyond what any controller holds: its scenario and
/// its launch file (keep both while the run lasts).
pub fn shoved_stand() -> (TempFile, TempFile) {
    let stand = std::fs::read_to_string(root().join("configs/scenarios/stand.ron")).unwrap();
    let shove = "    disturbances: [(at_s: 2.0, duration_s: 0.2, force_n: (0.0, 400.0, 0.0), \
                 point_m: (0.0, 0.0, 0.0))],\n    commands:";
    let scenario = temp_file(
        "shoved_stand.ron",
        &stand.replacen("    commands:", shove, 1),
    );
    let launch = stack_launch("shoved", scenario.to_str().unwrap(), "", "");
    (scenario, launch)
}

/// A fixture of the tests, `tests/fixtures/NAME`, as an argument.
pub fn fixture(name: &str) -> String {
    root()
        .join("tests/fixtures")
        .join(name)
        .display()
        .to_string()
}

/// Runs a Python fixture with `args` and reads the JSON report it prints.
pub fn python_json(args: &[&str]) -> serde_json::Value {
    let out = std::process::Command::new(python())
        .args(args)
        .env("PYTHONPATH", root().join("python"))
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{args:?}:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("a JSON report")
}

/// truth.csv's columns `names` at every tick, in order.
pub fn truth_columns(run: &Run, names: &[&str]) -> Vec<Vec<f64>> {
    let text = String::from_utf8(run.truth()).expect("truth.csv is text");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let cols: Vec<usize> = names
        .iter()
        .map(|n| header.iter().position(|h| h == n).expect("column"))
        .collect();
    lines
        .map(|line| {
            let c: Vec<&str> = line.split(',').collect();
            cols.iter()
                .map(|&k| c[k].parse().expect("a number"))
                .collect()
        })
        .collect()
}

/// The trunk's heading (yaw about world z, rad, unwrapped) at sim time `t_s`, from truth.csv.
pub fn heading_at(run: &Run, t_s: f64) -> f64 {
    let rows = truth_columns(run, &["sim_time_s", "qw", "qx", "qy", "qz"]);
    let mut heading = 0.0f64;
    let mut last: Option<f64> = None;
    for r in rows {
        let yaw = shm_types::roll_pitch_yaw(&[r[1], r[2], r[3], r[4]])[2];
        heading = match last {
            None => yaw,
            Some(l) => {
                let mut d = yaw - l;
                while d > std::f64::consts::PI {
                    d -= std::f64::consts::TAU;
                }
                while d < -std::f64::consts::PI {
                    d += std::f64::consts::TAU;
                }
                heading + d
            }
        };
        last = Some(yaw);
        if r[0] >= t_s {
            break;
        }
    }
    heading
}

/// The sim time a `ctl drive` answer says the command holds from (`… (sim 4.213 s)`).
pub fn driven_from_s(answer: &str) -> f64 {
    answer
        .split("(sim ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no sim time in the answer `{answer}`"))
}

/// `supervisor ctl <args>` from the workspace root: exit code, stdout, stderr.
pub fn ctl_output(args: &[&str]) -> (Option<i32>, String, String) {
    let o = Command::new(supervisor())
        .current_dir(root())
        .arg("ctl")
        .args(args)
        .output()
        .expect("supervisor ctl runs");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}
