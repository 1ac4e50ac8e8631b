//! Starting real runs of the stack for the tests: the supervisor binary of this build, a domain
//! and an output folder of the test's own, and checks that a run left nothing behind.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
    pub fn summary(&self) -> serde_json::Value {
        let text = std::fs::read_to_string(self.out.join("summary.json")).unwrap_or_else(|e| {
            panic!(
                "no summary.json in {} ({e}); stderr:\n{}",
                self.out.display(),
                String::from_utf8_lossy(&self.output.stderr)
            )
        });
        serde_json::from_str(&text).expect("summary.json is JSON")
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

/// Runs `supervisor run <launch>` (relative to the workspace root) to its end.
pub fn run_launch(launch: &str, label: &str, extra: &[&str]) -> Run {
    let domain = unique(label);
    let out = std::env::temp_dir().join(format!("qv-test-{domain}"));
    let _ = std::fs::remove_dir_all(&out);
    let output = Command::new(supervisor())
        .current_dir(root())
        .arg("run")
        .arg(launch)
        .arg("--out")
        .arg(&out)
        .arg("--domain")
        .arg(&domain)
        .args(extra)
        .output()
        .expect("supervisor runs");
    Run {
        domain,
        out,
        output,
    }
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

/// Processes whose command line mentions `domain`.
pub fn processes_of(domain: &str) -> Vec<String> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return found;
    };
    for e in entries.flatten() {
        let cmdline = e.path().join("cmdline");
        if let Ok(bytes) = std::fs::read(&cmdline) {
            let text = String::from_utf8_lossy(&bytes).replace('\0', " ");
            if text.contains(domain) && !text.contains("system_tests") {
                found.push(text);
            }
        }
    }
    found
}

/// Asserts the run left no process and no iceoryx2 file behind.
pub fn assert_clean(run: &Run) {
    let files = leftover_files(&run.domain);
    assert!(files.is_empty(), "iceoryx2 files left behind: {files:?}");
    let procs = processes_of(&run.domain);
    assert!(procs.is_empty(), "processes left behind: {procs:?}");
}

/// Writes `text` to a fresh file named `name` in a folder of the test's own (copying the
/// configs it refers to relative to the repository's `configs/launch`).
pub fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qv-test-files-{}", unique("f")));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}
