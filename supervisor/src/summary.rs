//! The run's record and its summary: every sample of the stack goes through [`Meters`] (the
//! observers: the meters of summary.json and the files of the run folder), and
//! [`end_run`] finishes them into `summary.json`. Nothing here can fail a run that has
//! started: a recording error is counted and reported ([`RecordingErrors`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use results::{McapFigures, Outcome, ProcessCounters, ReplayFigures, Summary, SupervisorFigures};
use runtime::ClockMode;
use shm_types::{
    GroundTruth, JointCommand, PlanSample, ProcessStatus, ProducerKind, StateEstimate, WireEnum,
};

use crate::RunArgs;
use crate::latency::LatencyMeter;
use crate::launch::Launch;
use crate::leg_test::LegTestMeter;
use crate::mcap_log::{self, Logged, McapLog};
use crate::meters::{CourseMeter, EstimatorMeter, LocomotionMeter};
use crate::record::{self, TRUTH_FILE, TruthCsv, TruthMeter};
use crate::recording::RecordingErrors;
use crate::replay::{self, ReplayRecorder};
use crate::{latency, leg_test};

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

/// A meter of the run: it sees every sample it cares for, in the order the supervisor takes
/// them in, and cannot fail (its figures are finished into summary.json at the end).
pub trait Observer {
    fn add_truth(&mut self, _t: &GroundTruth) {}
    fn add_estimate(&mut self, _e: &StateEstimate) {}
    /// `active`: of the planner instance the VMC uses for it.
    fn add_plan(&mut self, _p: &PlanSample, _active: bool) {}
    fn add_command(&mut self, _c: &JointCommand) {}
    fn add_status(&mut self, _s: &ProcessStatus) {}
}

impl Observer for EstimatorMeter {
    fn add_truth(&mut self, t: &GroundTruth) {
        EstimatorMeter::add_truth(self, t);
    }
    fn add_estimate(&mut self, e: &StateEstimate) {
        EstimatorMeter::add_estimate(self, e);
    }
}

impl Observer for CourseMeter {
    fn add_truth(&mut self, t: &GroundTruth) {
        self.add(t);
    }
    fn add_estimate(&mut self, e: &StateEstimate) {
        CourseMeter::add_estimate(self, e);
    }
    fn add_plan(&mut self, p: &PlanSample, active: bool) {
        if active {
            CourseMeter::add_plan(self, p);
        }
    }
}

impl Observer for LatencyMeter {
    fn add_truth(&mut self, t: &GroundTruth) {
        LatencyMeter::add_truth(self, t);
    }
    fn add_estimate(&mut self, e: &StateEstimate) {
        LatencyMeter::add_estimate(self, e);
    }
    fn add_plan(&mut self, p: &PlanSample, _active: bool) {
        LatencyMeter::add_plan(self, p);
    }
    fn add_command(&mut self, c: &JointCommand) {
        LatencyMeter::add_command(self, c);
    }
}

impl Observer for LegTestMeter {
    fn add_truth(&mut self, t: &GroundTruth) {
        LegTestMeter::add_truth(self, t);
    }
    fn add_status(&mut self, s: &ProcessStatus) {
        if ProducerKind::from_wire(s.header.producer.kind) == Some(ProducerKind::Vmc) {
            LegTestMeter::add_status(self, s);
        }
    }
}

impl Observer for ReplayRecorder {
    fn add_truth(&mut self, t: &GroundTruth) {
        self.add(t);
    }
}

/// The measurements and the recording of a run: every sample of the stack goes through them.
/// None of them can fail the run: a file whose write fails is abandoned and reported
/// ([`RecordingErrors`]); the figures and the fall verdict come from the samples, not from a
/// writer.
pub struct Meters {
    /// The fall verdict, heights, locomotion: from the ground truth.
    truth: TruthMeter,
    /// None: the launch file's `record.truth_csv` is off.
    truth_csv: Option<TruthCsv>,
    estimator: EstimatorMeter,
    /// The joints' constraint error (`sim.joint_error_mm`).
    fidelity: crate::fidelity::JointErrorMeter,
    course: CourseMeter,
    latency: LatencyMeter,
    pub(crate) tallies: BTreeMap<String, ProcessTally>,
    /// The VMC-against-ID leg test, when the VMC runs it.
    leg_test: Option<LegTestMeter>,
    /// Every sample of the run (`run.mcap`).
    mcap: McapLog,
    /// The 3-D replay (`replay.html`).
    replay: ReplayRecorder,
    pub errors: RecordingErrors,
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

/// Ends the run's record: the `run_ended` event of `by` (the run's outcome and reason), the
/// event log flushed, then [`write_summary`] with the log's write errors counted.
pub fn end_run(
    log: &mut crate::events::EventLog,
    by: &str,
    meters: Meters,
    run: RunFacts,
    sup_figures: SupervisorFigures,
) -> Result<SummaryOut> {
    log.log(
        by,
        crate::events::Event::RunEnded {
            outcome: run.outcome,
            reason: run.reason.clone(),
        },
    );
    log.flush();
    write_summary(meters, run, sup_figures, log.write_errors)
}

/// Finishes the meters and writes `summary.json` and the files beside it; `events_write_errors`
/// counts the writes of events.jsonl that failed.
fn write_summary(
    meters: Meters,
    run: RunFacts,
    sup_figures: SupervisorFigures,
    events_write_errors: u64,
) -> Result<SummaryOut> {
    let (launch, out_dir, wall) = (run.launch, run.out_dir, run.wall_time_s);
    let Meters {
        truth,
        truth_csv,
        estimator,
        fidelity,
        course,
        latency,
        tallies,
        leg_test,
        mcap,
        replay,
        mut errors,
    } = meters;
    if let Some(csv) = truth_csv {
        errors.write(TRUTH_FILE, || csv.finish());
    }
    errors.write(record::SERIES_FILE, || truth.write_series(&out_dir));
    let mut rec = truth.finish();
    // A window's command beyond the planner's speed limit was clamped to it: say so beside it.
    if let (Some(l), Some(limit)) = (rec.locomotion.as_mut(), launch.planner_speed_limit_mps) {
        let v = &mut l.velocity;
        if v.command_mps.hypot(v.command_lateral_mps) > limit + 1e-9 {
            v.clamped_to_mps = Some(limit);
        }
    }
    let (mcap_messages, mcap_lost, mcap_error) = mcap.finish();
    if let Some(e) = mcap_error {
        errors.failed(mcap_log::FILE, format!("{e:#}"));
    }
    let mut replay_frames = 0;
    errors.write(replay::FILE, || {
        replay.write(&out_dir).map(|n| replay_frames = n)
    });
    errors.write(latency::HISTOGRAM_FILE, || latency.write(&out_dir));
    if let Some(m) = &leg_test {
        errors.write(leg_test::SERIES_FILE, || m.write_series(&out_dir));
    }
    if events_write_errors > 0 {
        let n = events_write_errors;
        errors.failed(results::files::EVENTS, format!("{n} writes failed"));
    }
    let estimator_rejected = tallies
        .get("estimator")
        .map_or(0, |f| f.counters.rejected_samples);
    let estimator = estimator.finish(estimator_rejected);
    let ticks = rec.truth_samples.saturating_sub(1);
    let sim_time_s = ticks as f64 * launch.scenario.sim.dt_s;
    let summary = Summary {
        scenario: launch.scenario.name.clone(),
        launch: launch.path.display().to_string(),
        mode: run.mode.as_str().to_owned(),
        domain: run.domain,
        outcome: run.outcome,
        reason: run.reason,
        sim_time_s,
        wall_time_s: wall,
        ticks,
        real_time_factor: if wall > 0.0 { sim_time_s / wall } else { 0.0 },
        fell: rec.fell,
        fell_at_s: rec.fell_at_s,
        trunk_height_m: rec.trunk_height_m,
        stand_height_m: launch.robot.home.trunk_height_m,
        processes: launch
            .processes
            .iter()
            .map(|p| launch.names.display(&p.spec.name).to_owned())
            .collect(),
        rejected_samples: tallies.values().map(|f| f.counters.rejected_samples).sum(),
        late_commands: rec.late_commands,
        watchdog_ticks: rec.watchdog_ticks,
        truth_samples_lost: rec.truth_samples_lost,
        locomotion: rec.locomotion,
        estimator,
        segments: course.segments(),
        lateral_deviation_m: course.lateral_deviation_m(),
        path_tracking: course.path_tracking(),
        planner: course.planner(),
        leg_test: leg_test.as_ref().map(LegTestMeter::finish),
        latency_us: latency.finish(),
        compute_us: latency.compute(),
        supervisor: sup_figures,
        sim: fidelity.finish(),
        process_counters: tallies
            .iter()
            .map(|(k, v)| (launch.names.display_instance(k), v.counters.clone()))
            .collect(),
        mcap: McapFigures {
            file: mcap_log::FILE.to_owned(),
            messages: mcap_messages
                .into_iter()
                .map(|(k, v)| (k.to_owned(), v))
                .collect(),
            lost: mcap_lost
                .into_iter()
                .map(|(k, v)| (k.to_owned(), v))
                .collect(),
            every_ticks: launch.file.record.every_ticks,
        },
        replay: ReplayFigures {
            file: replay::FILE.to_owned(),
            frames: replay_frames,
        },
        recording: errors.figures(),
        leftover_files: run.leftover_files,
    };
    // Where the summary itself cannot be written, stderr has had every error.
    let path = out_dir.join(results::files::SUMMARY);
    if let Err(e) = std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n") {
        eprintln!(
            "supervisor: writing {} failed: {e}; the run {}, fell: {}",
            path.display(),
            summary.outcome.as_str(),
            summary.fell
        );
    }
    let text = human(&summary, &out_dir);
    Ok(SummaryOut {
        out_dir,
        outcome: summary.outcome,
        reason: summary.reason,
        text,
    })
}

pub struct SummaryOut {
    pub out_dir: PathBuf,
    pub outcome: Outcome,
    pub reason: String,
    /// The run in a few lines for the terminal ([`human`]).
    pub text: String,
}

/// The end of a run for a person at the terminal: outcome, fall, distance and speed against
/// the command, deadline misses, restarts, and where to look next.
pub fn human(s: &Summary, out_dir: &Path) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = write!(
        t,
        "{}: {} after {:.1} s of sim time ({:.1} s wall, {:.1}× real time)",
        s.scenario,
        s.outcome.as_str(),
        s.sim_time_s,
        s.wall_time_s,
        s.real_time_factor
    );
    if !s.reason.is_empty() {
        let _ = write!(t, ": {}", s.reason);
    }
    t.push('\n');
    match s.fell_at_s {
        Some(at) if s.fell => {
            let _ = writeln!(t, "  FELL at {at:.2} s");
        }
        _ => t.push_str("  stayed up\n"),
    }
    if let Some(l) = &s.locomotion {
        let v = &l.velocity;
        let _ = writeln!(
            t,
            "  walked {:.2} m in {:.1}–{:.1} s: {:.3} m/s forward (command {:.3}), {:.3} m/s lateral (command {:.3}), {:.3} rad/s yaw (command {:.3})",
            l.distance_m,
            l.window_s[0],
            l.window_s[1],
            v.mean_forward_mps,
            v.command_mps,
            v.mean_lateral_mps,
            v.command_lateral_mps,
            v.mean_yaw_rate_rad_s,
            v.command_yaw_rate_rad_s
        );
    }
    let sup = &s.supervisor;
    let misses: u64 = sup.deadline_misses.values().sum();
    let restarts: u32 = sup.restarts.values().sum();
    let _ = writeln!(
        t,
        "  deadline misses {misses}{}, restarts {restarts}, rejected samples {}",
        if misses > 0 {
            format!(
                " ({})",
                sup.deadline_misses
                    .iter()
                    .filter(|(_, n)| **n > 0)
                    .map(|(p, n)| format!("{p} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } else {
            String::new()
        },
        s.rejected_samples
    );
    // Only what is there to open (a full disk may have left one out, or empty).
    for file in [replay::FILE, mcap_log::FILE, results::files::SUMMARY] {
        let path = out_dir.join(file);
        let failed = s.recording.first_errors.keys().any(|f| f.ends_with(file));
        if std::fs::metadata(&path).is_ok_and(|m| m.len() > 0) && !failed {
            let _ = writeln!(t, "  {}", path.display());
        } else if failed && std::fs::metadata(&path).is_ok_and(|m| m.len() > 0) {
            let _ = writeln!(t, "  {} is incomplete (its writing failed)", path.display());
        } else {
            let _ = writeln!(t, "  {} was not written", path.display());
        }
    }
    t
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

impl Meters {
    /// `threaded_log`: the MCAP log on a writer thread of its own (see [`McapLog::create`]).
    /// Fails only when the run folder's files cannot be created (nothing has started).
    /// `live`: serve the live view there too (`--foxglove`).
    pub fn new(
        out_dir: &Path,
        launch: &Launch,
        threaded_log: bool,
        live: Option<std::net::SocketAddr>,
    ) -> Result<Self> {
        Ok(Self {
            truth: TruthMeter::new(
                launch.robot.home.trunk_height_m,
                launch.scenario.settle_s,
                LocomotionMeter::new(
                    &launch.scenario,
                    launch.robot.total_mass_kg(),
                    launch.gait_cycle_s,
                ),
            ),
            truth_csv: if launch.file.record.truth_csv {
                Some(TruthCsv::create(out_dir)?)
            } else {
                None
            },
            estimator: EstimatorMeter::new(&launch.estimator_mode, &launch.scenario),
            fidelity: crate::fidelity::JointErrorMeter::new(&launch.robot),
            course: CourseMeter::new(&launch.scenario),
            latency: LatencyMeter::new(),
            mcap: McapLog::create(
                out_dir,
                threaded_log,
                mcap_log::RecordOptions {
                    robot: &launch.robot,
                    viz: launch.file.visualization.clone(),
                    live,
                    every_ticks: launch.file.record.every_ticks,
                },
            )?,
            replay: ReplayRecorder::new(
                &launch.file.name,
                &launch.robot,
                &launch.scenario,
                launch.file.visualization.force_m_per_n,
            ),
            leg_test: launch
                .leg_test
                .as_ref()
                .and_then(|facts| LegTestMeter::new(facts, &launch.robot)),
            tallies: BTreeMap::new(),
            errors: RecordingErrors::default(),
        })
    }

    /// Where the run's events go on the record's `/events` channel.
    pub fn event_tap(&self) -> mcap_log::EventTap {
        self.mcap.event_tap()
    }

    /// The live view's address, when it is served.
    pub fn live_addr(&self) -> Option<std::net::SocketAddr> {
        self.mcap.live_addr()
    }

    /// Blocks until a live client subscribes to the robot's frames (see
    /// [`McapLog::wait_for_subscriber`]).
    pub fn wait_for_viewer(&self) {
        self.mcap.wait_for_subscriber(mcap_log::topic::TF);
    }

    /// Logs `sample` in run.mcap.
    pub fn log(&mut self, sample: Logged) {
        let mcap = &mut self.mcap;
        self.errors.write(mcap_log::FILE, || mcap.log(sample));
    }

    pub fn sensors(&mut self, s: shm_types::SensorSample) {
        self.log(Logged::Sensors(s));
    }

    pub fn terrain_patch(&mut self, p: shm_types::TerrainPatch) {
        self.log(Logged::TerrainPatch(Box::new(p)));
    }

    /// The meters behind the [`Observer`] interface.
    fn observers(&mut self) -> impl Iterator<Item = &mut dyn Observer> {
        let always: [&mut dyn Observer; 5] = [
            &mut self.estimator,
            &mut self.fidelity,
            &mut self.course,
            &mut self.latency,
            &mut self.replay,
        ];
        always
            .into_iter()
            .chain(self.leg_test.as_mut().map(|m| m as &mut dyn Observer))
    }

    pub fn truth(&mut self, t: &GroundTruth) {
        self.log(Logged::Truth(*t));
        if self.truth.add(t)
            && let Some(csv) = &mut self.truth_csv
        {
            self.errors.write(TRUTH_FILE, || csv.add(t));
        }
        self.observers().for_each(|o| o.add_truth(t));
    }

    pub fn estimate(&mut self, e: &StateEstimate) {
        self.log(Logged::Estimate(*e));
        self.observers().for_each(|o| o.add_estimate(e));
    }

    /// A plan; `active`: of the planner instance the VMC uses for it.
    pub fn plan(&mut self, p: &PlanSample, active: bool) {
        self.log(Logged::Plan(*p));
        self.observers().for_each(|o| o.add_plan(p, active));
    }

    pub fn command(&mut self, c: &JointCommand) {
        self.log(Logged::Command(*c));
        self.observers().for_each(|o| o.add_command(c));
    }

    /// A process's status; returns its counters (summed over its restarts).
    pub fn status(&mut self, s: &ProcessStatus) -> Option<&ProcessTally> {
        self.log(Logged::Status(*s));
        let kind = ProducerKind::from_wire(s.header.producer.kind)?;
        let instance = s.header.producer.instance;
        let key = if instance == 0 {
            kind.process_name().to_owned()
        } else {
            format!("{}{instance}", kind.process_name())
        };
        self.observers().for_each(|o| o.add_status(s));
        let f = self.tallies.entry(key).or_default();
        f.update(s);
        Some(f)
    }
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
