//! What the supervisor hands its run's record: every sample it takes in, in order, and at the
//! end the run's facts and its own figures, for summary.json. The recorder is a crate of its
//! own (`record`: the meters, run.mcap and the live view, the replay page); the supervisor
//! knows it only as a [`Recorder`], and the binary composes the two.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use results::{Outcome, ProcessCounters, SupervisorFigures};
use runtime::ClockMode;
use shm_types::{
    Control, FaultOrder, GroundTruth, JointCommand, OperatorCommand, PlanSample, ProcessStatus,
    ProducerKind, SensorSample, StateEstimate, TerrainPatch, WireEnum,
};

use crate::RunArgs;
use crate::launch::Launch;

/// The run's record, as the supervisor feeds it. None of it can fail the run: a file whose
/// write fails is abandoned and reported ([`Recorder::take_errors`]).
pub trait Recorder: Send {
    fn sensors(&mut self, s: SensorSample);
    fn terrain_patch(&mut self, p: TerrainPatch);
    fn truth(&mut self, t: &GroundTruth);
    fn estimate(&mut self, e: &StateEstimate);
    /// A plan; `active`: of the planner instance the VMC uses for it.
    fn plan(&mut self, p: &PlanSample, active: bool);
    fn command(&mut self, c: &JointCommand);
    fn status(&mut self, s: &ProcessStatus);
    fn control(&mut self, c: Control);
    fn fault(&mut self, o: FaultOrder);
    /// An operator's command as published (its tick is the one it holds from).
    fn operator(&mut self, c: &OperatorCommand);
    /// The files whose writing failed since the last call: (file, what failed).
    fn take_errors(&mut self) -> Vec<(String, String)>;
    /// What the record warns of since the last call (a live client losing messages).
    fn take_warnings(&mut self) -> Vec<String> {
        Vec::new()
    }
    /// The velocities a live client asked for since the last call (Foxglove's Teleop panel,
    /// [`TELEOP_TOPIC`]), oldest first; only where the launch file takes operator commands.
    fn take_teleop(&mut self) -> Vec<TeleopTwist> {
        Vec::new()
    }
    /// Where the run's events go on the record (its `/events` channel).
    fn event_sink(&self) -> Box<dyn EventSink>;
    /// The live view's address, when it is served (`--foxglove`).
    fn live_addr(&self) -> Option<std::net::SocketAddr> {
        None
    }
    /// Blocks until a live viewer has subscribed to the robot's frames (`--foxglove-wait`).
    fn wait_for_viewer(&self) {}
    /// Ends the record: summary.json and the files beside it; `events_write_errors` counts
    /// the writes of events.jsonl that failed.
    fn finish(
        self: Box<Self>,
        run: RunFacts,
        figures: SupervisorFigures,
        tallies: &Tallies,
        events_write_errors: u64,
    ) -> Result<SummaryOut>;
}

/// The topic a live client publishes `geometry_msgs/Twist` on to drive the robot (Foxglove's
/// Teleop panel's default).
pub const TELEOP_TOPIC: &str = "/cmd_vel";

/// A velocity a live client asked for: `linear.x`, `linear.y` and `angular.z` of its
/// `geometry_msgs/Twist`, in the robot's heading frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeleopTwist {
    pub forward_mps: f64,
    pub lateral_mps: f64,
    pub yaw_rate_rad_s: f64,
}

/// Opens a run's recorder in its folder: `threaded_log`, the log written on a thread of its
/// own; `live`, the live view served there too.
pub type OpenRecorder = fn(
    out_dir: &Path,
    launch: &Launch,
    threaded_log: bool,
    live: Option<std::net::SocketAddr>,
) -> Result<Box<dyn Recorder>>;

/// Reads a recorded run's operator commands back, in order (`supervisor run --operator-from`):
/// from its run folder or its run.mcap.
pub type ReadOperator = fn(run: &Path) -> Result<Vec<OperatorCommand>>;

/// The record's side of a run, as the binary composes it: opening the recorder, and reading a
/// record back.
#[derive(Clone, Copy)]
pub struct RecordIo {
    pub open: OpenRecorder,
    pub operator_commands: ReadOperator,
}

/// An event of events.jsonl (and its JSON line), on the record.
pub trait EventSink: Send {
    fn log(&self, line: &results::EventLine, text: &str);
}

/// What a run's summary says about the run itself.
pub struct RunFacts<'a> {
    pub launch: &'a Launch,
    pub mode: ClockMode,
    pub domain: String,
    pub out_dir: PathBuf,
    pub outcome: Outcome,
    pub reason: String,
    pub wall_time_s: f64,
    pub leftover_files: Vec<String>,
}

/// The run as it ended.
pub struct SummaryOut {
    pub out_dir: PathBuf,
    pub outcome: Outcome,
    pub reason: String,
    /// The robot fell, and when (sim time, s).
    pub fell_at_s: Option<f64>,
    /// The run in a few lines for the terminal.
    pub text: String,
}

/// Ends the run's record: the `run_ended` event of `by` (the run's outcome and reason), the
/// event log flushed, then the recorder's summary with the log's write errors counted.
pub fn end_run(
    log: &mut crate::events::EventLog,
    by: &str,
    recorder: Box<dyn Recorder>,
    run: RunFacts,
    figures: SupervisorFigures,
    tallies: &Tallies,
) -> Result<SummaryOut> {
    log.log(
        by,
        crate::events::Event::RunEnded {
            outcome: run.outcome,
            reason: run.reason.clone(),
        },
    );
    log.flush();
    recorder.finish(run, figures, tallies, log.write_errors)
}

/// Each process's counters by its name (`planner`, `planner1` for instance 1).
#[derive(Clone, Debug, Default)]
pub struct Tallies(pub BTreeMap<String, ProcessTally>);

impl Tallies {
    /// A process's status; returns its counters (summed over its restarts).
    pub fn update(&mut self, s: &ProcessStatus) -> Option<&ProcessTally> {
        let kind = ProducerKind::from_wire(s.header.producer.kind)?;
        let instance = s.header.producer.instance;
        let key = if instance == 0 {
            kind.process_name().to_owned()
        } else {
            format!("{}{instance}", kind.process_name())
        };
        let f = self.0.entry(key).or_default();
        f.update(s);
        Some(f)
    }

    /// The counters of the process named `name`.
    pub fn get(&self, name: &str) -> Option<&ProcessTally> {
        self.0.get(name)
    }
}

/// A process's counters, summed over its restarts.
#[derive(Clone, Debug, Default)]
pub struct ProcessTally {
    pub counters: ProcessCounters,
    /// The counters of earlier lives (a restarted process counts from zero again).
    carried: Counters,
    current: Counters,
    pid: u64,
}

#[derive(Clone, Copy, Debug, Default)]
struct Counters {
    cycles: u64,
    rejected: u64,
    late: u64,
    faults: u64,
    overruns: u64,
    compute_ns: u64,
}

impl Counters {
    fn of(s: &ProcessStatus) -> Self {
        Self {
            cycles: s.cycles,
            rejected: s.rejected_samples,
            late: s.late_samples,
            faults: s.faults_applied,
            overruns: s.overruns,
            compute_ns: s.total_compute_ns,
        }
    }

    fn plus(self, o: Self) -> Self {
        Self {
            cycles: self.cycles + o.cycles,
            rejected: self.rejected + o.rejected,
            late: self.late + o.late,
            faults: self.faults + o.faults,
            overruns: self.overruns + o.overruns,
            compute_ns: self.compute_ns + o.compute_ns,
        }
    }
}

impl ProcessTally {
    fn update(&mut self, s: &ProcessStatus) {
        if self.pid != 0 && self.pid != s.pid {
            self.carried = self.carried.plus(self.current);
        }
        self.pid = s.pid;
        self.current = Counters::of(s);
        let t = self.carried.plus(self.current);
        let c = &mut self.counters;
        c.cycles = t.cycles;
        c.rejected_samples = t.rejected;
        c.late_samples = t.late;
        c.faults_applied = t.faults;
        c.overruns = t.overruns;
        c.max_compute_us = c.max_compute_us.max(s.max_compute_ns as f64 / 1e3);
        c.mean_compute_us = if t.cycles > 0 {
            t.compute_ns as f64 / t.cycles as f64 / 1e3
        } else {
            0.0
        };
    }
}

/// The run's folder: `--out`, or `runs/<launch name>-<unix time>`; created with its `logs/`.
pub fn output_folder(args: &RunArgs, launch: &Launch) -> Result<PathBuf> {
    let out_dir = match &args.out {
        Some(d) => d.clone(),
        None => fresh_folder(&PathBuf::from("runs"), &launch.file.name)?,
    };
    std::fs::create_dir_all(out_dir.join("logs"))
        .with_context(|| format!("creating {}", out_dir.display()))?;
    Ok(out_dir)
}

/// A folder of `parent` no run has used: `<name>-<unix time>`, then `-2`, `-3`… when two runs
/// start within a second (made with `create_dir`, which fails on one that exists).
fn fresh_folder(parent: &std::path::Path, name: &str) -> Result<PathBuf> {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    for n in 1..10_000 {
        let leaf = match n {
            1 => format!("{name}-{secs}"),
            n => format!("{name}-{secs}-{n}"),
        };
        let dir = parent.join(leaf);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("creating {}", dir.display())),
        }
    }
    anyhow::bail!("{}: no free run folder for `{name}`", parent.display())
}

#[cfg(test)]
mod folder_tests {
    #[test]
    fn two_runs_of_one_launch_in_one_second_get_two_folders() {
        let parent = std::env::temp_dir().join(format!("qv-fresh-{}", std::process::id()));
        let a = super::fresh_folder(&parent, "demo").unwrap();
        let b = super::fresh_folder(&parent, "demo").unwrap();
        assert_ne!(a, b);
        let _ = std::fs::remove_dir_all(&parent);
    }
}
