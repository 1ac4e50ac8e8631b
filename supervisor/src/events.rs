//! `DIR/events.jsonl`: one [`EventLine`] per line for every deadline miss, mode change, process
//! exit, restart, swap step and injected fault, stamped with wall-clock and sim time.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
pub use results::Event;
use results::EventLine;

/// Deadline-miss lines written at most (a run that misses every tick would otherwise write one
/// line per tick); the counts in summary.json stay complete.
const MAX_MISS_LINES: u64 = 10_000;

/// Where the parts' events go: the run's [`EventLog`], or a `Vec` in a unit test.
pub trait Sink {
    fn log(&mut self, process: &str, event: Event);
}

impl Sink for Vec<(String, Event)> {
    fn log(&mut self, process: &str, event: Event) {
        self.push((process.to_owned(), event));
    }
}

impl Sink for EventLog {
    fn log(&mut self, process: &str, event: Event) {
        EventLog::log(self, process, event);
    }
}

/// Says before the run, as the planner's `warning` events, which of the scenario's commands
/// its speed limit clamps ([`crate::launch::speed_clamps`]).
pub fn warn_of_speed_clamps(launch: &crate::launch::Launch, log: &mut impl Sink) {
    for message in crate::launch::speed_clamps(&launch.scenario, launch.planner_speed_limit_mps) {
        log.log(
            crate::role::Role::Planner.name(),
            Event::Warning { message },
        );
    }
}

pub struct EventLog {
    out: std::io::BufWriter<std::fs::File>,
    started: Instant,
    miss_lines: u64,
    /// Writes that failed (a full disk): the run goes on, stderr says it once.
    pub write_errors: u64,
    /// Sim time of the newest ground truth, s.
    pub sim_time_s: f64,
    /// The launch file's names of the processes (a line names a process as the file does).
    pub names: crate::launch::ProcessNames,
    /// The record's `/events` channel, once the record is open.
    pub tap: Option<Box<dyn crate::recorder::EventSink>>,
}

impl EventLog {
    pub fn create(dir: &Path, started: Instant) -> Result<Self> {
        let path = dir.join(results::files::EVENTS);
        let f =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            out: std::io::BufWriter::new(f),
            started,
            miss_lines: 0,
            write_errors: 0,
            sim_time_s: 0.0,
            names: Default::default(),
            tap: None,
        })
    }

    /// Wall-clock seconds since the run started.
    pub fn wall_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Writes `{wall_s, sim_time_s, process, kind, ...fields}`.
    pub fn log(&mut self, process: &str, event: Event) {
        let miss = matches!(event, Event::DeadlineMiss { .. });
        if miss {
            self.miss_lines += 1;
            if self.miss_lines > MAX_MISS_LINES {
                return;
            }
        }
        let line = EventLine {
            wall_s: self.wall_s(),
            sim_time_s: self.sim_time_s,
            process: self.names.display(process).to_owned(),
            event,
        };
        let text = match serde_json::to_string(&line) {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!("supervisor: an event could not be written as JSON: {e}");
                return;
            }
        };
        // One line per event on stderr (events.jsonl has the whole record).
        match (warns(&line.event), &line.event) {
            (_, Event::DeadlineMiss { .. }) => {}
            (true, _) => tracing::warn!("{}", human(&line, &text)),
            (false, _) => tracing::info!("{}", human(&line, &text)),
        }
        if let Some(tap) = &self.tap {
            tap.log(&line, &text);
        }
        // A full disk must not stop the robot's supervisor; the summary still has the counts.
        if let Err(e) = writeln!(self.out, "{text}") {
            self.failed(&e);
        }
        // Each event on disk at once: a killed supervisor's events.jsonl ends at its last one.
        // (Misses, the only frequent kind, are capped lines and flushed with the next event.)
        if !miss {
            self.flush();
        }
    }

    pub fn flush(&mut self) {
        if let Err(e) = self.out.flush() {
            self.failed(&e);
        }
    }

    fn failed(&mut self, e: &std::io::Error) {
        if self.write_errors == 0 {
            eprintln!("supervisor: writing events.jsonl failed (the run goes on): {e}");
        }
        self.write_errors += 1;
    }
}

/// Whether an event is a WARN on stderr: what a person watching must notice (a policy engaging,
/// a stage silent or unresponsive, a mode change, a death, a refusal, a recording error, a
/// rogue port).
fn warns(e: &Event) -> bool {
    matches!(
        e,
        Event::PolicyEngaged { .. }
            | Event::StageSilent { .. }
            | Event::Unresponsive { .. }
            | Event::ModeChange { .. }
            | Event::ProcessExited { .. }
            | Event::FaultRefused { .. }
            | Event::SwapRefused { .. }
            | Event::RecordingError { .. }
            | Event::Warning { .. }
            | Event::Deadlock { .. }
            | Event::RogueSample { .. }
    )
}

/// An event as one line for a person: `[sim 12.345 s] planner: policy_engaged {"policy":…}`,
/// its fields without the ones the line already says.
fn human(line: &EventLine, json: &str) -> String {
    let mut fields = match serde_json::from_str::<serde_json::Value>(json) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => Default::default(),
    };
    for k in ["wall_s", "sim_time_s", "process", "kind"] {
        fields.remove(k);
    }
    let rest = match fields.is_empty() {
        true => String::new(),
        false => format!(" {}", serde_json::Value::Object(fields)),
    };
    format!(
        "[sim {:.3} s] {}: {}{rest}",
        line.sim_time_s,
        line.process,
        line.event.kind()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use results::MissCause;

    #[test]
    fn every_event_reads_back_typed_and_misses_are_capped() {
        let dir = std::env::temp_dir().join(format!("qv-unit-events-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut log = EventLog::create(&dir, Instant::now()).unwrap();
        log.sim_time_s = 1.5;
        log.log(
            "vmc",
            Event::Restarted {
                pid: 7,
                restarts: 1,
            },
        );
        for tick in 0..MAX_MISS_LINES + 5 {
            log.log(
                "vmc",
                Event::DeadlineMiss {
                    cause: MissCause::Missing,
                    tick,
                    ticks: Some(1),
                    plans: None,
                    latency_us: None,
                    budget_us: None,
                },
            );
        }
        log.log("supervisor", Event::StopRequested);
        log.flush();
        let lines = results::read_events(&dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(lines.len() as u64, 1 + MAX_MISS_LINES + 1);
        assert_eq!(
            lines[0].event,
            Event::Restarted {
                pid: 7,
                restarts: 1
            }
        );
        assert_eq!(
            (lines[0].process.as_str(), lines[0].sim_time_s),
            ("vmc", 1.5)
        );
        assert_eq!(
            lines.last().unwrap().event,
            Event::StopRequested,
            "logged after the cap"
        );
        assert_eq!(log.write_errors, 0);
    }
}
