//! `DIR/events.jsonl`: one JSON object per line for every deadline miss, mode change, process
//! exit, restart, swap step and injected fault, stamped with wall-clock and sim time.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::{Value, json};

/// Deadline-miss lines written at most (a run that misses every tick would otherwise write one
/// line per tick); the counts in summary.json stay complete.
const MAX_MISS_LINES: u64 = 10_000;

pub struct EventLog {
    out: std::io::BufWriter<std::fs::File>,
    started: Instant,
    miss_lines: u64,
    /// Sim time of the newest ground truth, s.
    pub sim_time_s: f64,
}

impl EventLog {
    pub fn create(dir: &Path, started: Instant) -> Result<Self> {
        let path = dir.join("events.jsonl");
        let f =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            out: std::io::BufWriter::new(f),
            started,
            miss_lines: 0,
            sim_time_s: 0.0,
        })
    }

    /// Wall-clock seconds since the run started.
    pub fn wall_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Writes `{wall_s, sim_time_s, kind, process, ...fields}`.
    pub fn log(&mut self, kind: &str, process: &str, fields: Value) {
        if kind == "deadline_miss" {
            self.miss_lines += 1;
            if self.miss_lines > MAX_MISS_LINES {
                return;
            }
        }
        let mut line = json!({
            "wall_s": self.wall_s(),
            "sim_time_s": self.sim_time_s,
            "kind": kind,
            "process": process,
        });
        if let (Some(obj), Value::Object(extra)) = (line.as_object_mut(), fields) {
            obj.extend(extra);
        }
        if kind != "deadline_miss" {
            tracing::info!("supervisor: {kind} {process} {}", line);
        }
        // A full disk must not stop the robot's supervisor; the summary still has the counts.
        let _ = writeln!(self.out, "{line}");
    }

    pub fn flush(&mut self) {
        let _ = self.out.flush();
    }
}
