//! The run's record and its summary: every sample of the stack goes through [`Meters`] (the
//! observers: the meters of summary.json and the files of the run folder), and
//! [`end_run`] finishes them into `summary.json`. Nothing here can fail a run that has
//! started: a recording error is counted and reported ([`RecordingErrors`]).

use std::path::Path;

use anyhow::Result;
use results::{McapFigures, ReplayFigures, Summary, SupervisorFigures};
use shm_types::{
    GroundTruth, JointCommand, PlanSample, ProcessStatus, ProducerKind, StateEstimate, WireEnum,
};

use supervisor::launch::Launch;
use supervisor::recorder::{EventSink, Recorder, RunFacts, SummaryOut, Tallies};

use crate::latency::LatencyMeter;
use crate::leg_test::LegTestMeter;
use crate::mcap_log::{self, Logged, McapLog};
use crate::meters::{CourseMeter, EstimatorMeter, LocomotionMeter};
use crate::record::{self, TRUTH_FILE, TruthCsv, TruthMeter};
use crate::recording::RecordingErrors;
use crate::replay::{self, ReplayRecorder};
use crate::{latency, leg_test};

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
    fn add_plan(&mut self, p: &PlanSample, active: bool) {
        ReplayRecorder::add_plan(self, p, active);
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
    /// The command stretches, asked against done (`commands`).
    commands: crate::commands::CommandMeter,
    latency: LatencyMeter,
    /// The VMC-against-ID leg test, when the VMC runs it.
    leg_test: Option<LegTestMeter>,
    /// Every sample of the run (`run.mcap`).
    mcap: McapLog,
    /// The 3-D replay (`replay.html`).
    replay: ReplayRecorder,
    pub errors: RecordingErrors,
}

/// Finishes the meters and writes `summary.json` and the files beside it; `events_write_errors`
/// counts the writes of events.jsonl that failed.
fn write_summary(
    meters: Meters,
    run: RunFacts,
    sup_figures: SupervisorFigures,
    tallies: &Tallies,
    events_write_errors: u64,
) -> Result<SummaryOut> {
    let (launch, out_dir, wall) = (run.launch, run.out_dir, run.wall_time_s);
    let Meters {
        truth,
        truth_csv,
        estimator,
        fidelity,
        course,
        commands,
        latency,
        leg_test,
        mcap,
        replay,
        mut errors,
    } = meters;
    if let Some(csv) = truth_csv {
        errors.write(TRUTH_FILE, || csv.finish());
    }
    errors.write(record::SERIES_FILE, || truth.write_series(&out_dir));
    errors.write(record::PATH_FILE, || truth.write_path(&out_dir));
    let mut rec = truth.finish();
    // A window's command beyond the planner's speed limit was clamped to it: say so beside it.
    if let (Some(l), Some(limit)) = (rec.locomotion.as_mut(), launch.planner_speed_limit_mps) {
        let v = &mut l.velocity;
        if v.command_mps.hypot(v.command_lateral_mps) > limit + 1e-9 {
            v.clamped_to_mps = Some(limit);
        }
    }
    let mcap_log::Finished {
        messages: mcap_messages,
        lost: mcap_lost,
        error: mcap_error,
        live,
    } = mcap.finish();
    if let Some(e) = mcap_error {
        errors.failed(mcap_log::FILE, format!("{e:#}"));
    }
    let mut replay_frames = 0;
    errors.write(replay::FILE, || {
        replay
            .write(&out_dir, rec.fell_at_s)
            .map(|n| replay_frames = n)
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
        rejected_samples: tallies
            .0
            .values()
            .map(|f| f.counters.rejected_samples)
            .sum(),
        late_commands: rec.late_commands,
        watchdog_ticks: rec.watchdog_ticks,
        truth_samples_lost: rec.truth_samples_lost,
        locomotion: rec.locomotion,
        estimator,
        segments: course.segments(),
        commands: commands.finish(),
        lateral_deviation_m: course.lateral_deviation_m(),
        path_tracking: course.path_tracking(),
        planner: course.planner(),
        leg_test: leg_test.as_ref().map(LegTestMeter::finish),
        latency_us: latency.finish(),
        compute_us: latency.compute(),
        supervisor: sup_figures,
        sim: fidelity.finish(),
        process_counters: tallies
            .0
            .iter()
            .map(|(k, v)| (launch.names.display_instance(k), v.counters.clone()))
            .collect(),
        foxglove: live,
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
        fell_at_s: summary
            .fell
            .then_some(summary.fell_at_s.unwrap_or(summary.sim_time_s)),
        text,
    })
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
    command_lines(&mut t, &s.commands);
    let sup = &s.supervisor;
    supervisor_lines(&mut t, s);
    let misses: u64 = sup.deadline_misses.values().sum();
    let restarts: u32 = sup.restarts.values().sum();
    let deadlines = match sup.deadlines.is_empty() {
        true => "no deadlines set (the launch file's `deadline` fields)".to_owned(),
        false => format!("deadline misses {misses}"),
    };
    let _ = writeln!(
        t,
        "  {deadlines}{}, restarts {restarts}, rejected samples {}",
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

/// End-of-run lines shown at most for this many command stretches (all are in summary.json).
const MAX_COMMAND_LINES: usize = 12;

/// A line per command stretch: what was asked, against what the robot did.
fn command_lines(t: &mut String, commands: &[results::CommandSegment]) {
    use std::fmt::Write;
    for c in commands.iter().take(MAX_COMMAND_LINES) {
        let asked = match (c.gait.as_str(), c.asked) {
            ("trot", Some([f, l, y])) => format!("trot {f:.2} m/s fwd, {l:.2} left, {y:.2} rad/s"),
            ("path", _) => "the scenario's path".to_owned(),
            (g, _) => g.to_owned(),
        };
        let did = match c.did {
            Some([f, l, y]) => format!(
                " → did {f:.3} m/s fwd, {l:.3} left, {y:.3} rad/s (from {:.1} s)",
                c.measured_from_s
            ),
            None => String::new(),
        };
        let _ = writeln!(
            t,
            "  {:5.1}–{:5.1} s {}: {asked}{did}",
            c.from_s, c.to_s, c.source
        );
    }
    if commands.len() > MAX_COMMAND_LINES {
        let _ = writeln!(
            t,
            "  … {} more command stretches in summary.json `commands`",
            commands.len() - MAX_COMMAND_LINES
        );
    }
}

/// The supervisor's story: swaps and their outcome, faults injected and whether detected, mode
/// changes, and the realtime counters.
fn supervisor_lines(t: &mut String, s: &Summary) {
    use std::fmt::Write;
    let sup = &s.supervisor;
    for sw in &sup.swaps {
        let _ = writeln!(
            t,
            "  swap of {} at {:.1} s: {}{}",
            sw.process,
            sw.requested_at_s,
            match sw.outcome {
                results::SwapOutcome::Completed => "completed",
                results::SwapOutcome::RolledBack => "rolled back",
            },
            match (&sw.switch_tick, sw.reason.is_empty()) {
                (Some(k), _) => format!(" (switched at tick {k})"),
                (None, false) => format!(" ({})", sw.reason),
                (None, true) => String::new(),
            }
        );
    }
    if !sup.faults.is_empty() {
        let detected = sup
            .faults
            .iter()
            .filter(|f| f.detected_by.is_some())
            .count();
        let _ = writeln!(
            t,
            "  faults injected {}, detected {detected}, not detected {}",
            sup.faults.len(),
            sup.faults.len() - detected
        );
        for f in sup.faults.iter().filter(|f| f.detected_by.is_none()) {
            let why = match sup.deadlines.contains_key(&f.process) {
                true => "",
                false => " (it has no deadline set)",
            };
            let _ = writeln!(
                t,
                "    not detected: {} on {} at {:.1} s{why}",
                f.kind, f.process, f.at_s
            );
        }
    }
    if !sup.mode_changes.is_empty() {
        let shown: Vec<String> = sup
            .mode_changes
            .iter()
            .take(6)
            .map(|m| format!("{} → {} at {:.2} s", m.from, m.to, m.at_s))
            .collect();
        let more = sup.mode_changes.len().saturating_sub(shown.len());
        let _ = writeln!(
            t,
            "  mode changes {}: {}{}",
            sup.mode_changes.len(),
            shown.join(", "),
            if more > 0 {
                format!(", … {more} more")
            } else {
                String::new()
            }
        );
    }
    if s.mode == "realtime" {
        let overruns = s.process_counters.get("sim").map_or(0, |c| c.overruns);
        let _ = writeln!(
            t,
            "  realtime: late commands {}, sim overruns {overruns}, ticks on the sim's watchdog {}",
            s.late_commands, s.watchdog_ticks
        );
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
            commands: crate::commands::CommandMeter::new(&launch.scenario),
            latency: LatencyMeter::new(),
            mcap: McapLog::create(
                out_dir,
                threaded_log,
                mcap_log::RecordOptions {
                    robot: &launch.robot,
                    viz: launch.file.visualization.clone(),
                    live,
                    every_ticks: launch.file.record.every_ticks,
                    teleop: launch.file.operator.is_some(),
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
        self.commands.add_truth(t);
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

    pub fn status(&mut self, s: &ProcessStatus) {
        self.log(Logged::Status(*s));
        self.observers().for_each(|o| o.add_status(s));
    }
}

impl EventSink for mcap_log::EventTap {
    fn log(&self, line: &results::EventLine, text: &str) {
        mcap_log::EventTap::log(self, line, text);
    }
}

impl Recorder for Meters {
    fn sensors(&mut self, s: shm_types::SensorSample) {
        Meters::sensors(self, s);
    }
    fn terrain_patch(&mut self, p: shm_types::TerrainPatch) {
        Meters::terrain_patch(self, p);
    }
    fn truth(&mut self, t: &GroundTruth) {
        Meters::truth(self, t);
    }
    fn estimate(&mut self, e: &StateEstimate) {
        Meters::estimate(self, e);
    }
    fn plan(&mut self, p: &PlanSample, active: bool) {
        Meters::plan(self, p, active);
    }
    fn command(&mut self, c: &JointCommand) {
        Meters::command(self, c);
    }
    fn status(&mut self, s: &ProcessStatus) {
        Meters::status(self, s);
    }
    fn control(&mut self, c: shm_types::Control) {
        self.log(Logged::Control(c));
    }
    fn fault(&mut self, o: shm_types::FaultOrder) {
        self.log(Logged::Fault(o));
    }
    fn operator(&mut self, c: &shm_types::OperatorCommand) {
        self.log(Logged::Operator(*c));
        self.commands.add_operator(c);
    }
    fn take_errors(&mut self) -> Vec<(String, String)> {
        self.errors.take_unreported()
    }
    fn take_warnings(&mut self) -> Vec<String> {
        self.mcap.take_live_warnings()
    }
    fn take_teleop(&mut self) -> Vec<crate::teleop::TeleopTwist> {
        self.mcap.take_teleop()
    }
    fn event_sink(&self) -> Box<dyn EventSink> {
        Box::new(self.event_tap())
    }
    fn live_addr(&self) -> Option<std::net::SocketAddr> {
        Meters::live_addr(self)
    }
    fn wait_for_viewer(&self) {
        Meters::wait_for_viewer(self);
    }
    fn finish(
        self: Box<Self>,
        run: RunFacts,
        figures: SupervisorFigures,
        tallies: &Tallies,
        events_write_errors: u64,
    ) -> Result<SummaryOut> {
        write_summary(*self, run, figures, tallies, events_write_errors)
    }
}

/// The supervisor's [`supervisor::recorder::OpenRecorder`]: the meters and the record of a run
/// in `out_dir`.
pub fn open(
    out_dir: &Path,
    launch: &Launch,
    threaded_log: bool,
    live: Option<std::net::SocketAddr>,
) -> Result<Box<dyn Recorder>> {
    Ok(Box::new(Meters::new(out_dir, launch, threaded_log, live)?))
}
