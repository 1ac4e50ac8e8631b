//! The record of every injected fault: when it was injected, when and how it was detected, when
//! the stack recovered (`faults` of summary.json).

use std::time::Instant;

pub use results::{Detection, FaultRecord};

use crate::deadlines::MissNote;
use crate::role::Role;

/// What a fault does, as a launch file names it (`launch::Fault`, its `kill` split by signal):
/// the book's detectors and recoveries match on it, so a new kind is a compile error where
/// it must be handled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Delay,
    Drop,
    Corrupt,
    /// SIGKILL.
    Kill,
    /// SIGTERM.
    Terminate,
    Stall,
    Rogue,
}

impl Kind {
    /// Its name in summary.json and the events.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Delay => "delay",
            Kind::Drop => "drop",
            Kind::Corrupt => "corrupt",
            Kind::Kill => "kill",
            Kind::Terminate => "terminate",
            Kind::Stall => "stall",
            Kind::Rogue => "rogue",
        }
    }

    /// Faults of a process's outputs: it applies them itself and counts them.
    fn applied_by_the_process(self) -> bool {
        matches!(self, Kind::Delay | Kind::Drop | Kind::Corrupt)
    }

    /// Faults that make a stage late or silent (deadline misses are theirs).
    pub const LATENESS: [Kind; 3] = [Kind::Delay, Kind::Drop, Kind::Stall];
    /// Faults whose samples the readers refuse.
    pub const BAD_SAMPLES: [Kind; 2] = [Kind::Corrupt, Kind::Rogue];
    /// Faults that end a process.
    pub const EXITS: [Kind; 2] = [Kind::Kill, Kind::Terminate];
}

/// One injected fault: its record in summary.json, and the book-keeping behind it.
#[derive(Clone, Debug)]
pub struct Entry {
    pub record: FaultRecord,
    pub kind: Kind,
    /// The process it was injected into (its record names it as the launch file does).
    pub role: Role,
    /// Sim time from which the fault affects outputs, s (the injection's, or its window's
    /// first tick).
    pub start_s: f64,
    /// The process's `faults_applied` at the injection.
    applied_base: u64,
    /// Whether the process's applications still count towards this fault.
    counting: bool,
    pub injected_at: Instant,
    /// Set when the fault has ended (window over, process continued or restarted).
    pub over: bool,
    /// A delay long enough to silence its process's heartbeat: until when a silence is its
    /// doing (the delays of its window, and the heartbeat's timeout after them).
    pub silences_until: Option<Instant>,
}

impl std::ops::Deref for Entry {
    type Target = FaultRecord;
    fn deref(&self) -> &FaultRecord {
        &self.record
    }
}

impl std::ops::DerefMut for Entry {
    fn deref_mut(&mut self) -> &mut FaultRecord {
        &mut self.record
    }
}

impl Entry {
    pub fn new(kind: Kind, role: Role, at_s: f64, window: (u64, u64), applied_base: u64) -> Self {
        Self {
            record: FaultRecord {
                late: 0,
                missing: 0,
                rejected: 0,
                injected: 0,
                kind: kind.name().to_owned(),
                process: role.name().to_owned(),
                at_s,
                from_tick: window.0,
                to_tick: window.1,
                detected_by: None,
                detected_at_s: None,
                detection_ms: None,
                detection_sim_ms: None,
                detected: 0,
                recovered_at_s: None,
                standby: false,
            },
            kind,
            role,
            applied_base,
            counting: kind.applied_by_the_process(),
            start_s: at_s,
            injected_at: Instant::now(),
            over: false,
            silences_until: None,
        }
    }

    /// Into the process's hot standby: its outputs reach nobody, so the stage's misses are
    /// not its doing.
    pub fn into_standby(mut self) -> Self {
        self.record.standby = true;
        self.counting = false;
        self
    }

    fn detect(&mut self, by: Detection, n: u64, sim_time_s: f64) {
        self.detect_at(by, n, sim_time_s, Instant::now());
    }

    fn detect_at(&mut self, by: Detection, n: u64, sim_time_s: f64, at: Instant) {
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
    pub records: Vec<Entry>,
}

impl FaultBook {
    pub fn add(&mut self, r: Entry) {
        // The process's later applications belong to the new fault.
        for o in self.records.iter_mut().filter(|o| o.role == r.role) {
            o.counting = false;
        }
        self.records.push(r);
    }

    /// The process's `faults_applied` so far (summed over its restarts).
    pub fn on_applied(&mut self, role: Role, applied: u64) {
        if let Some(r) = self
            .records
            .iter_mut()
            .rev()
            .find(|r| r.role == role && r.counting)
        {
            r.injected = applied.saturating_sub(r.applied_base);
        }
    }

    /// Deadline misses: those of a process inside a fault's window are that fault's.
    pub fn on_misses(&mut self, notes: &[MissNote], sim_time_s: f64) {
        for n in notes {
            for r in self.records.iter_mut().filter(|r| {
                r.role == n.role
                    && Kind::LATENESS.contains(&r.kind)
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
                r.detect(Detection::DeadlineMiss, count, sim_time_s);
            }
        }
    }

    /// A stage found silent (stalled, dead, or blocked in a long delay).
    pub fn on_silent(&mut self, role: Role, sim_time_s: f64) {
        let now = Instant::now();
        for r in self.open(role, &[Kind::Stall, Kind::Delay]) {
            if r.kind == Kind::Stall || r.silences_until.is_some_and(|until| now <= until) {
                r.detect(Detection::Silent, 0, sim_time_s);
            }
        }
    }

    /// Samples of `role`'s output stream that the supervisor's inbox rejected.
    pub fn on_rejected(&mut self, role: Role, n: u64, sim_time_s: f64) {
        if n == 0 {
            return;
        }
        if let Some(r) = self
            .records
            .iter_mut()
            .rev()
            .find(|r| r.role == role && Kind::BAD_SAMPLES.contains(&r.kind))
        {
            r.rejected += n;
            r.detect(Detection::Rejected, n, sim_time_s);
        }
    }

    /// `role`'s process exited; the supervisor saw it at `seen`.
    pub fn on_exit(&mut self, role: Role, seen: Instant, sim_time_s: f64) {
        for r in self.open(role, &Kind::EXITS) {
            r.detect_at(Detection::Exit, 1, sim_time_s, seen);
        }
    }

    /// `role`'s process is back: restarted and cycling (kills), or serving on time again past
    /// the fault's window (outputs faults, stalls).
    pub fn on_back(&mut self, role: Role, kinds: &[Kind], on_time_tick: Option<u64>, t: f64) {
        for r in self.open(role, kinds) {
            let past = on_time_tick.is_none_or(|k| k >= r.to_tick);
            if past && r.detected_at_s.is_some() {
                r.recovered_at_s = Some(t);
                r.over = true;
            }
        }
    }

    /// The records of summary.json.
    pub fn finish(&mut self) -> Vec<FaultRecord> {
        std::mem::take(&mut self.records)
            .into_iter()
            .map(|e| e.record)
            .collect()
    }

    /// The faults of `role` of these kinds that are not over.
    fn open<'a>(
        &'a mut self,
        role: Role,
        kinds: &'a [Kind],
    ) -> impl Iterator<Item = &'a mut Entry> {
        self.records
            .iter_mut()
            .filter(move |r| r.role == role && !r.over && kinds.contains(&r.kind))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn note(role: Role, late: bool, ticks: (u64, u64), count: u64) -> MissNote {
        MissNote {
            role,
            late,
            first_tick: ticks.0,
            last_tick: ticks.1,
            count,
        }
    }

    #[test]
    fn misses_inside_a_faults_window_are_its_own() {
        let mut book = FaultBook::default();
        // A drop of the VMC's outputs over ticks [100, 110).
        book.add(Entry::new(Kind::Drop, Role::Vmc, 0.1, (100, 110), 0));
        book.on_misses(
            &[
                note(Role::Vmc, false, (95, 99), 5), // before it: a natural miss
                note(Role::Vmc, false, (105, 114), 10), // half in it
                note(Role::Estimator, true, (104, 104), 1),
            ],
            0.12,
        );
        let r = &book.records[0];
        assert_eq!((r.missing, r.late), (5, 0), "the 5 ticks of 105–109");
        assert_eq!(r.detected_by, Some(Detection::DeadlineMiss));
        assert_eq!(r.detected_at_s, Some(0.12));
    }

    #[test]
    fn a_silence_while_a_long_delay_lasts_detects_it_and_a_short_delays_does_not() {
        let mut book = FaultBook::default();
        let mut long = Entry::new(Kind::Delay, Role::Estimator, 3.0, (3000, 3005), 0);
        long.silences_until = Some(Instant::now() + std::time::Duration::from_secs(60));
        book.add(long);
        // A 5 ms delay: no silence is its doing.
        book.add(Entry::new(Kind::Delay, Role::Planner, 3.0, (3000, 3010), 0));
        book.on_silent(Role::Estimator, 3.5);
        book.on_silent(Role::Planner, 3.5);
        assert_eq!(book.records[0].detected_by, Some(Detection::Silent));
        assert_eq!(book.records[0].detected_at_s, Some(3.5));
        assert_eq!(book.records[1].detected_by, None);
    }

    #[test]
    fn an_exit_detects_a_kill_and_the_restart_recovers_it() {
        let mut book = FaultBook::default();
        book.add(Entry::new(Kind::Kill, Role::Planner, 3.0, (0, 0), 0));
        book.on_back(Role::Planner, &[Kind::Kill], None, 3.1);
        assert_eq!(
            book.records[0].recovered_at_s, None,
            "not before its detection"
        );
        book.on_exit(Role::Planner, Instant::now(), 3.0);
        // Its restart died too before it was back: the same fault, detected at the first.
        book.on_exit(Role::Planner, Instant::now(), 3.05);
        book.on_back(Role::Planner, &[Kind::Kill], None, 3.2);
        book.on_exit(Role::Planner, Instant::now(), 4.0);
        let r = book.finish().remove(0);
        assert_eq!(r.detected_by, Some(Detection::Exit));
        assert_eq!(
            (r.detected, r.detected_at_s),
            (2, Some(3.0)),
            "a later death is not its"
        );
        assert_eq!(r.recovered_at_s, Some(3.2));
    }

    #[test]
    fn a_later_fault_on_the_same_process_takes_over_its_counts() {
        let mut book = FaultBook::default();
        book.add(Entry::new(Kind::Corrupt, Role::Vmc, 1.0, (1000, 1010), 0));
        book.on_applied(Role::Vmc, 10);
        book.add(Entry::new(Kind::Corrupt, Role::Vmc, 2.0, (2000, 2010), 10));
        book.on_applied(Role::Vmc, 17);
        book.on_rejected(Role::Vmc, 7, 2.01);
        let rs = book.finish();
        assert_eq!((rs[0].injected, rs[1].injected), (10, 7));
        assert_eq!(
            (rs[0].rejected, rs[1].rejected),
            (0, 7),
            "the newest fault's"
        );
    }
}
