//! The record of every injected fault: when it was injected, when and how it was detected, when
//! the stack recovered (`faults` of summary.json).

use std::time::Instant;

use serde::Serialize;

use crate::deadlines::MissNote;

/// One injected fault.
#[derive(Clone, Debug, Serialize)]
pub struct FaultRecord {
    pub kind: &'static str,
    pub process: String,
    /// Sim time of the injection, s.
    pub at_s: f64,
    /// Ticks whose outputs it covers (outputs faults), `[from, to)`.
    pub from_tick: u64,
    pub to_tick: u64,
    /// How it was seen: "deadline_miss", "exit", "rejected", "silent".
    pub detected_by: Option<&'static str>,
    pub detected_at_s: Option<f64>,
    /// Wall-clock time from the injection to the first detection, ms (an outputs fault starts
    /// a few ticks after its injection; see `detection_sim_ms`).
    pub detection_ms: Option<f64>,
    /// Sim time from the first tick the fault affects to its detection, ms.
    pub detection_sim_ms: Option<f64>,
    #[serde(skip)]
    pub start_s: f64,
    /// Outputs (or samples) found faulty: late or missing outputs in its window, rejected
    /// samples, 1 for an exit.
    pub detected: u64,
    /// Of those: late outputs, missing outputs, rejected samples.
    pub late: u64,
    pub missing: u64,
    pub rejected: u64,
    /// Outputs the process itself applied the fault to (its `faults_applied`, from the
    /// injection to the next fault on it or the end).
    pub injected: u64,
    #[serde(skip)]
    applied_base: u64,
    #[serde(skip)]
    counting: bool,
    pub recovered_at_s: Option<f64>,
    #[serde(skip)]
    pub injected_at: Instant,
    /// Set when the fault has ended (window over, process continued or restarted).
    #[serde(skip)]
    pub over: bool,
}

impl FaultRecord {
    pub fn new(
        kind: &'static str,
        process: &str,
        at_s: f64,
        window: (u64, u64),
        applied_base: u64,
    ) -> Self {
        Self {
            late: 0,
            missing: 0,
            rejected: 0,
            injected: 0,
            applied_base,
            counting: matches!(kind, "delay" | "drop" | "corrupt"),
            kind,
            process: process.to_owned(),
            at_s,
            from_tick: window.0,
            to_tick: window.1,
            detected_by: None,
            detected_at_s: None,
            detection_ms: None,
            detection_sim_ms: None,
            start_s: at_s,
            detected: 0,
            recovered_at_s: None,
            injected_at: Instant::now(),
            over: false,
        }
    }

    fn detect(&mut self, by: &'static str, n: u64, sim_time_s: f64) {
        self.detect_at(by, n, sim_time_s, Instant::now());
    }

    fn detect_at(&mut self, by: &'static str, n: u64, sim_time_s: f64, at: Instant) {
        self.detected += n;
        if self.detected_at_s.is_none() {
            self.detected_by = Some(by);
            self.detected_at_s = Some(sim_time_s);
            let ms = at.saturating_duration_since(self.injected_at).as_secs_f64() * 1e3;
            self.detection_ms = Some(ms);
            self.detection_sim_ms = Some(((sim_time_s - self.start_s) * 1e3).max(0.0));
        }
    }
}

/// Every fault of the run.
#[derive(Default)]
pub struct FaultBook {
    pub records: Vec<FaultRecord>,
}

impl FaultBook {
    pub fn add(&mut self, r: FaultRecord) {
        // The process's later applications belong to the new fault.
        for o in self.records.iter_mut().filter(|o| o.process == r.process) {
            o.counting = false;
        }
        self.records.push(r);
    }

    /// The process's `faults_applied` so far (summed over its restarts).
    pub fn on_applied(&mut self, process: &str, applied: u64) {
        if let Some(r) = self
            .records
            .iter_mut()
            .rev()
            .find(|r| r.process == process && r.counting)
        {
            r.injected = applied.saturating_sub(r.applied_base);
        }
    }

    /// Deadline misses: those of a process inside a fault's window are that fault's.
    pub fn on_misses(&mut self, notes: &[MissNote], sim_time_s: f64) {
        for n in notes {
            for r in self.records.iter_mut().filter(|r| {
                r.process == n.process
                    && matches!(r.kind, "delay" | "drop" | "stall")
                    && n.last_tick >= r.from_tick
                    && n.first_tick < r.to_tick.max(r.from_tick + 1)
            }) {
                let overlap = n.last_tick.min(r.to_tick.saturating_sub(1)) + 1
                    - n.first_tick.max(r.from_tick);
                let count = if n.count == 1 {
                    1
                } else {
                    overlap.min(n.count)
                };
                if n.late {
                    r.late += count;
                } else {
                    r.missing += count;
                }
                r.detect("deadline_miss", count, sim_time_s);
            }
        }
    }

    /// A stage found silent (stalled or dead).
    pub fn on_silent(&mut self, process: &str, sim_time_s: f64) {
        for r in self.open(process, &["stall"]) {
            r.detect("silent", 0, sim_time_s);
        }
    }

    /// Samples of `process`'s output stream that the supervisor's inbox rejected.
    pub fn on_rejected(&mut self, process: &str, n: u64, sim_time_s: f64) {
        if n == 0 {
            return;
        }
        if let Some(r) = self
            .records
            .iter_mut()
            .rev()
            .find(|r| r.process == process && matches!(r.kind, "corrupt" | "rogue"))
        {
            r.rejected += n;
            r.detect("rejected", n, sim_time_s);
        }
    }

    /// `process` exited; the supervisor saw it at `seen`.
    pub fn on_exit(&mut self, process: &str, seen: Instant, sim_time_s: f64) {
        for r in self.open(process, &["kill", "terminate"]) {
            r.detect_at("exit", 1, sim_time_s, seen);
        }
    }

    /// `process` is back: restarted and cycling (kills), or serving on time again past the
    /// fault's window (outputs faults, stalls).
    pub fn on_back(&mut self, process: &str, kinds: &[&str], on_time_tick: Option<u64>, t: f64) {
        for r in self
            .records
            .iter_mut()
            .filter(|r| r.process == process && !r.over && kinds.contains(&r.kind))
        {
            let past = on_time_tick.is_none_or(|k| k >= r.to_tick);
            if past && r.detected_at_s.is_some() {
                r.recovered_at_s = Some(t);
                r.over = true;
            }
        }
    }

    fn open<'a>(
        &'a mut self,
        process: &'a str,
        kinds: &'a [&str],
    ) -> impl Iterator<Item = &'a mut FaultRecord> {
        self.records
            .iter_mut()
            .filter(move |r| r.process == process && !r.over && kinds.contains(&r.kind))
    }
}
