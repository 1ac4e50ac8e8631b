//! `summary.json`: what a run measured, written once at its end.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The scenario ran to its end.
    Completed,
    /// A process could not be kept up, or the run could not go on (`reason` says why).
    Failed,
    /// Stopped by a signal (Ctrl-C).
    Interrupted,
    /// Stopped by `supervisor ctl stop`.
    Stopped,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Failed => "failed",
            Outcome::Interrupted => "interrupted",
            Outcome::Stopped => "stopped",
        }
    }
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub launch: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    pub domain: String,
    pub outcome: Outcome,
    pub reason: String,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub ticks: u64,
    pub real_time_factor: f64,
    /// The trunk tilted beyond the fall limit or touched the ground (from the ground truth).
    pub fell: bool,
    pub fell_at_s: Option<f64>,
    /// Trunk height above the terrain after settling, m.
    pub trunk_height_m: Option<Stats>,
    pub stand_height_m: f64,
    pub processes: Vec<String>,
    pub rejected_samples: u64,
    pub late_commands: u64,
    pub watchdog_ticks: u64,
    pub truth_samples_lost: u64,
    /// Velocity, attitude, distance, CoT (eq. 37), dynamic stability (eq. 38) over the
    /// scenario's measurement window; flattened into the summary.
    #[serde(flatten)]
    pub locomotion: Option<Locomotion>,
    /// The state estimate against the ground truth.
    pub estimator: Option<EstimatorFigures>,
    /// Mean forward velocity per stretch of a sloped course.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segments: Option<Vec<Segment>>,
    /// The run's command stretches, scenario's and operator's, asked against done.
    #[serde(default)]
    pub commands: Vec<CommandSegment>,
    /// Largest lateral distance from where the measurement window began, m.
    pub lateral_deviation_m: f64,
    /// Tracking of the scenario's path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_tracking: Option<PathTracking>,
    /// What the planner planned (S_TCI, planned speed).
    pub planner: Option<PlannerFigures>,
    /// The run's log of every sample.
    pub mcap: McapFigures,
    /// The live view's clients (`--foxglove`): what they were sent and lost, per topic.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foxglove: Option<LiveFigures>,
    /// The run's 3-D replay page.
    pub replay: ReplayFigures,
    /// The recording's write errors (the run goes on through them).
    pub recording: RecordingFigures,
    /// How faithful the simulator was (from the ground truth).
    #[serde(default)]
    pub sim: SimFigures,
    /// The VMC-against-inverse-dynamics leg test (paper §VII-D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leg_test: Option<LegTestFigures>,
    /// Per-hop latency from the samples' stamps, µs.
    pub latency_us: BTreeMap<String, Percentiles>,
    /// Compute time per output of each process, µs.
    pub compute_us: BTreeMap<String, Percentiles>,
    /// Deadlines, modes, restarts, swaps and faults.
    #[serde(flatten)]
    pub supervisor: SupervisorFigures,
    /// Each process's own counters, summed over its restarts.
    pub process_counters: BTreeMap<String, ProcessCounters>,
    /// iceoryx2 files of the run's domain left in /dev/shm after it (a leak when not empty).
    pub leftover_files: Vec<String>,
}

impl Summary {
    /// A run folder's `summary.json`.
    pub fn read(run_dir: &Path) -> anyhow::Result<Self> {
        let path = run_dir.join(crate::files::SUMMARY);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a summary", path.display()))
    }
}

/// Minimum, mean and maximum of a series.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Stats {
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Velocity {
    /// Mean commanded forward velocity over the window, m/s.
    pub command_mps: f64,
    pub command_lateral_mps: f64,
    /// Mean forward / lateral velocity in the heading frame, m/s.
    pub mean_forward_mps: f64,
    pub mean_lateral_mps: f64,
    /// RMS of the heading-frame velocity error (forward and lateral together), m/s.
    pub rmse_mps: f64,
    /// Mean commanded and achieved yaw rate, rad/s.
    pub command_yaw_rate_rad_s: f64,
    pub mean_yaw_rate_rad_s: f64,
    /// The planner's speed limit, m/s, when the window's command was beyond it and the plan
    /// was clamped to it (the launch said so in a `warning` event before the run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clamped_to_mps: Option<f64>,
}

/// Attitude ranges `[min, max]`, rad.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Attitude {
    pub roll: [f64; 2],
    pub pitch: [f64; 2],
    /// Yaw range (unwrapped), rad.
    pub yaw: [f64; 2],
}

/// What summary.json reports of the locomotion.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Locomotion {
    pub window_s: [f64; 2],
    pub velocity: Velocity,
    pub attitude_rad: Attitude,
    /// Horizontal path length of the trunk over the window, m.
    pub distance_m: f64,
    /// Straight-line horizontal displacement over the window, m.
    pub displacement_m: f64,
    /// Largest horizontal distance from the window's start point, m (drift when marking time).
    pub max_excursion_m: f64,
    /// Largest |yaw − commanded yaw| (the command integrated from the window's start), rad.
    pub yaw_drift_rad: f64,
    /// Mechanical work ∫ Σ |τ θ̇| dt over the window, J.
    pub work_j: f64,
    /// Cost of transport, eq. (37): work / (m g s); null when the robot did not travel.
    pub cot: Option<f64>,
    /// Dynamic stability, eq. (38), per gait cycle, averaged.
    pub dynamic_stability: Option<f64>,
}

/// How the state estimate compared with the ground truth (`estimator` in summary.json).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EstimatorFigures {
    pub mode: String,
    /// Estimates compared (the supervisor samples the estimate stream; every tick of the truth).
    pub compared: u64,
    /// RMS of the horizontal velocity error over the measurement window, m/s.
    pub velocity_rmse_mps: f64,
    /// RMS of the vertical velocity error over the measurement window, m/s.
    #[serde(default)]
    pub vertical_velocity_rmse_mps: f64,
    /// The share of the window's compared estimates that found a stance foot slipping (and
    /// weighed it down).
    #[serde(default)]
    pub slipping_fraction: f64,
    /// Horizontal position error at the end of the run, m.
    pub position_drift_m: f64,
    /// |height error| of the trunk at the end of the run, m.
    #[serde(default)]
    pub height_drift_m: f64,
    /// Largest horizontal position error, m.
    pub max_position_error_m: f64,
    /// Largest |yaw error|, rad.
    pub yaw_drift_rad: f64,
    /// Input samples the estimator rejected.
    pub rejected_samples: u64,
}

/// One stretch of the run under one command, the scenario's or the operator's: what was asked
/// and what the robot did (its mean velocities in the heading frame, from `measured_from_s`,
/// a settling time after the command's start; none when the stretch is shorter).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CommandSegment {
    pub from_s: f64,
    pub to_s: f64,
    /// `scenario`, `operator` or `path` (the scenario's path followed).
    pub source: String,
    /// `trot` or `stand`; `path` for a path.
    pub gait: String,
    /// Forward and lateral m/s, yaw rate rad/s, as asked (none for a path).
    pub asked: Option<[f64; 3]>,
    pub measured_from_s: f64,
    /// Forward and lateral m/s, yaw rate rad/s, as done.
    pub did: Option<[f64; 3]>,
}

/// Mean forward velocity on one stretch of the course.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Segment {
    pub name: String,
    /// World x range of the stretch, m; `null` for an open end (the course's first and last).
    pub x_m: [Option<f64>; 2],
    pub mean_forward_mps: f64,
    pub samples: u64,
}

/// Path tracking against the desired point of the scenario's path.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PathTracking {
    /// Mean |lateral error| (perpendicular to the path at the desired point) once steady, m.
    pub lateral_steady_m: f64,
    /// Mean |forward error| (along the path) once steady, m.
    pub forward_steady_m: f64,
    /// Largest distance to the desired point while following, m.
    pub max_m: f64,
    /// The same errors of the *estimated* position (what the planner steers), once steady, m:
    /// the tracking itself, without the estimator's drift.
    pub lateral_steady_estimate_m: f64,
    pub forward_steady_estimate_m: f64,
    /// Attitude errors once steady (roll, pitch against 0; yaw against the path heading).
    pub roll_error_rad: [f64; 2],
    pub pitch_error_rad: [f64; 2],
    pub yaw_error_rad: [f64; 2],
}

/// What the planner planned (sampled from its plans).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PlannerFigures {
    pub plans_seen: u64,
    pub s_tci_mean_m: f64,
    pub s_tci_max_m: f64,
    pub planned_speed_mean_mps: f64,
    pub planned_speed_min_mps: f64,
}

/// `mcap` of summary.json.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct McapFigures {
    /// In the run's folder.
    pub file: String,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Of the streams with a sample every tick (sensors, ground truth): ticks missing from the
    /// log (the supervisor fell behind its subscriber buffer).
    pub lost: BTreeMap<String, u64>,
    /// The per-tick streams (sensors, ground truth, estimates, commands) are recorded every this
    /// many ticks (the launch file's `record.every_ticks`; 1: every sample).
    #[serde(default = "every_tick")]
    pub every_ticks: u64,
}

fn every_tick() -> u64 {
    1
}

/// `foxglove` of summary.json: the live clients that connected, and per topic what they were
/// sent and what was dropped because a client read slower than the run sent (the record keeps
/// every message whatever a client does).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LiveFigures {
    pub clients: u64,
    pub sent: u64,
    pub dropped: u64,
    pub topics: BTreeMap<String, TopicCount>,
}

/// One topic's messages over all live clients.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicCount {
    pub sent: u64,
    pub dropped: u64,
}

/// `replay` of summary.json.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReplayFigures {
    pub file: String,
    pub frames: usize,
}

/// `recording` of summary.json: writes of the run's files that failed. The run goes on through
/// them; each file's first error is also in events.jsonl (or on stderr when that cannot be
/// written).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct RecordingFigures {
    /// Failed writes over every file, and the samples not written to a file after its failure.
    pub errors: u64,
    /// The first error of each file that had one: file name → message.
    pub first_errors: BTreeMap<String, String>,
}

/// One leg's figures.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LegFigures {
    pub leg: String,
    /// Foot position error (3-D distance to the target), RMS and largest, m.
    pub foot_rmse_m: f64,
    pub foot_max_error_m: f64,
    /// Joint angle error against the target's inverse kinematics per joint (hip roll, hip
    /// pitch, knee), RMS and largest, rad.
    pub joint_rmse_rad: [f64; 3],
    pub joint_max_error_rad: [f64; 3],
    /// The law's compute time per control cycle, mean and worst, µs.
    pub mean_compute_us: f64,
    pub max_compute_us: f64,
}

/// `leg_test` of summary.json.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LegTestFigures {
    /// Gait (S, H, T_sw, T_sp) in m, m, s, s.
    pub step_length_m: f64,
    pub step_height_m: f64,
    pub swing_s: f64,
    pub stance_s: f64,
    /// Measured from the gait's start to the end of the run, s.
    pub window_s: [f64; 2],
    pub vmc: LegFigures,
    pub id: LegFigures,
    /// ID's mean compute time over VMC's (paper: 0.75 ms / 0.51 ms = 1.47).
    pub compute_ratio_id_to_vmc: f64,
}

/// `sim` of summary.json: what the ground truth shows of the simulator itself.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SimFigures {
    /// The joints' constraint error: per tick and foot, the distance between the foot sphere's
    /// centre as the simulator's calf body has it and where the trunk pose and the joint angles
    /// put it through the kinematics of eq. (1), mm. A rigid joint chain gives 0; a solver's
    /// joints that come apart give more (the Go1 on impulse joints at 2 substeps: 1.8 mm at most;
    /// at the default 8, 0.16). Over the legs with every joint inside its range; None: no
    /// ground truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_error_mm: Option<Spread>,
    /// The largest joint error of a leg with a joint at its range limit (within 1 mrad), mm:
    /// driven into its stop, the solver's limit fights the joint (a 180 N push's recovery: up to
    /// 1.8 mm). None: no joint reached a limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_error_at_limit_mm: Option<f64>,
    /// Leg-ticks with a joint at its range limit.
    #[serde(default)]
    pub leg_ticks_at_joint_limit: u64,
}

/// A distribution in brief: its median, 95th percentile and largest value.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Spread {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

/// Percentiles of one hop or compute time, µs.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Percentiles {
    pub count: u64,
    pub mean: f64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

/// A process's own counters (from its status), summed over its restarts.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct ProcessCounters {
    pub cycles: u64,
    pub rejected_samples: u64,
    pub late_samples: u64,
    pub faults_applied: u64,
    pub overruns: u64,
    pub mean_compute_us: f64,
    pub max_compute_us: f64,
}

/// Deadline misses of one stage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct MissCounts {
    pub total: u64,
    pub late: u64,
    pub missing: u64,
    pub budget_us: f64,
    pub policy: String,
}

/// A process that died, and how the run got over it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Incident {
    pub process: String,
    /// How it ended: "signal 9", "exit code 2", …
    pub cause: String,
    /// Sim time when it was detected, s.
    pub detected_at_s: f64,
    /// From the injected kill (when the supervisor sent it) to the detection, ms.
    pub detection_ms: Option<f64>,
    /// From the detection to the restarted process's first output (or to the hot standby
    /// taking over), ms.
    pub recovery_ms: Option<f64>,
    /// Sim time of that first output (or takeover), s.
    pub recovered_at_s: Option<f64>,
    pub restarted: bool,
    /// The hot standby took over (the robot was driven on at once).
    pub standby_took_over: bool,
}

/// A change of the system mode (names of `shm_types::SystemMode`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ModeChange {
    pub at_s: f64,
    pub from: String,
    pub to: String,
}

/// How a hot swap ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwapOutcome {
    Completed,
    RolledBack,
}

/// One hot swap.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SwapRecord {
    pub process: String,
    pub config: String,
    pub requested_at_s: f64,
    pub from_instance: u32,
    pub to_instance: u32,
    pub outcome: SwapOutcome,
    pub reason: String,
    /// The first tick served by the new process.
    pub switch_tick: Option<u64>,
    /// From the request to the switch, ms.
    pub switch_ms: Option<f64>,
}

/// How a fault was first seen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detection {
    DeadlineMiss,
    Exit,
    Rejected,
    Silent,
}

/// One injected fault: injected, detected, recovered.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FaultRecord {
    /// The launch file's fault name in snake case: `kill`, `delay`, `stall`, …
    pub kind: String,
    pub process: String,
    /// Sim time of the injection, s.
    pub at_s: f64,
    /// Ticks whose outputs it covers (outputs faults), `[from, to)`.
    pub from_tick: u64,
    pub to_tick: u64,
    pub detected_by: Option<Detection>,
    pub detected_at_s: Option<f64>,
    /// Wall-clock time from the injection to the first detection, ms (an outputs fault starts
    /// a few ticks after its injection; see `detection_sim_ms`).
    pub detection_ms: Option<f64>,
    /// Sim time from the first tick the fault affects to its detection, ms.
    pub detection_sim_ms: Option<f64>,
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
    pub recovered_at_s: Option<f64>,
    /// Into the process's hot standby, whose outputs the stack does not use: nothing of the
    /// stack's shows it but the standby's exit (a kill) or heartbeat (a stall).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub standby: bool,
}

/// What the supervisor itself measured: deadlines, modes, restarts, swaps and faults.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SupervisorFigures {
    /// Deadline misses per process with a deadline (late + missing outputs).
    pub deadline_misses: BTreeMap<String, u64>,
    /// The same, in detail.
    pub deadlines: BTreeMap<String, MissCounts>,
    pub mode_changes: Vec<ModeChange>,
    pub restarts: BTreeMap<String, u32>,
    /// Times a hot standby (VMC or estimator) took over from the dead active instance.
    pub standby_takeovers: u64,
    pub incidents: Vec<Incident>,
    pub swaps: Vec<SwapRecord>,
    /// Every injected fault: injected, detected, recovered.
    pub faults: Vec<FaultRecord>,
    /// Commands whose plan was missing or older than its validity, after the first plan.
    pub ticks_without_valid_plan: u64,
    /// Commands seen by the supervisor (every one, unless its buffer overflowed).
    pub commands_seen: u64,
    /// Samples refused for their port (a process the supervisor did not start, or its own
    /// `Rogue` fault), per service it watches.
    #[serde(default)]
    pub rogue_samples: BTreeMap<String, u64>,
    /// Lockstep: the chain of a deadlock that ended the run (who waits for whom, at which
    /// tick).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadlock: Option<Vec<crate::DeadlockLink>>,
}

impl SupervisorFigures {
    /// A run without a supervisor's events (the in-process runner) that saw `commands`.
    pub fn uneventful(commands: u64) -> Self {
        Self {
            commands_seen: commands,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_field_is_an_error_not_a_fall() {
        // The reading `s["fell"].as_bool().unwrap_or(true)` once made a renamed field a fall.
        let text = r#"{"scenario":"x"}"#;
        let e = serde_json::from_str::<Summary>(text).unwrap_err();
        assert!(e.to_string().contains("missing field"), "{e}");
    }
}
