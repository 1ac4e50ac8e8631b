//! `events.jsonl`: one [`EventLine`] per line for every deadline miss, mode change, process
//! exit, restart, swap step and injected fault, stamped with wall-clock and sim time.

use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use crate::{Outcome, SwapOutcome};

/// One line of `events.jsonl`: `{wall_s, sim_time_s, process, kind, ...fields}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventLine {
    /// Wall-clock seconds since the run started.
    pub wall_s: f64,
    /// Sim time of the newest ground truth the supervisor had, s.
    pub sim_time_s: f64,
    /// The launch entry's name, or `supervisor` for the run itself.
    pub process: String,
    #[serde(flatten)]
    pub event: Event,
}

/// One link of a lockstep deadlock's chain: `process` waits for the sample of `tick` on
/// `service`, which `from` has not published.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeadlockLink {
    pub process: String,
    pub service: String,
    pub tick: u64,
    /// Who publishes it (a process's name; `supervisor` for the clock gate).
    pub from: String,
    /// The first tick of that stream not yet published, if it has published any.
    pub stream_at: Option<u64>,
}

/// Why a stage missed its deadline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissCause {
    /// Its output came after its budget.
    Late,
    /// Ticks (or plans) without an output.
    Missing,
}

/// What happened. Serialized with its name in `kind`, its fields beside it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Event {
    /// A process reported Ready.
    Ready {
        pid: u32,
        #[serde(default)]
        instance: u32,
    },
    /// A stage's output came late or not at all (at most 10 000 such lines a run; the counts in
    /// summary.json stay complete).
    DeadlineMiss {
        cause: MissCause,
        tick: u64,
        /// Ticks without an output (`missing` of a per-tick stage).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ticks: Option<u64>,
        /// Plans without an output (`missing` of the planner).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        plans: Option<u64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        latency_us: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        budget_us: Option<f64>,
    },
    /// A stage's miss policy took effect.
    PolicyEngaged {
        policy: String,
        misses_in_a_row: u32,
        stale_ticks: u64,
    },
    /// A stage's miss policy let go after outputs on time.
    PolicyReleased {
        on_time_in_a_row: u32,
    },
    /// A stage's newest output is far behind the sim's clock.
    StageSilent {
        last_tick: u64,
        tick: u64,
    },
    /// No heartbeat of a live process for the heartbeat timeout (in lockstep: reported only).
    Unresponsive {
        silent_ms: f64,
    },
    /// An unresponsive process was heard again.
    Responsive {
        pid: u32,
    },
    /// The system mode changed (names of `shm_types::SystemMode`).
    ModeChange {
        from: String,
        to: String,
    },
    /// A process the supervisor asked to stop has exited.
    Stopped {
        instance: u32,
        status: String,
    },
    /// A process exited by itself or was killed.
    ProcessExited {
        instance: u32,
        status: String,
        /// From the injected kill to the detection, ms.
        detection_ms: Option<f64>,
        dead_nodes_removed: usize,
    },
    RestartScheduled {
        backoff_ms: f64,
    },
    Restarted {
        pid: u32,
        restarts: u32,
    },
    /// A restarted process's first output.
    Recovered {
        recovery_ms: Option<f64>,
    },
    StandbyTookOver {
        from_instance: u32,
        to_instance: u32,
        detection_ms: Option<f64>,
    },
    FaultInjected {
        /// The launch file's RON of the fault.
        fault: String,
        pid: u32,
        from_tick: u64,
    },
    FaultEnded {
        fault: String,
    },
    FaultRefused {
        reason: String,
    },
    SwapStarted {
        config: String,
        program: String,
        from_instance: u32,
        to_instance: u32,
        pid: u32,
    },
    SwapSwitching {
        at_tick: u64,
        warmup_plans: u64,
    },
    /// A swap ended: completed or rolled back.
    SwapEnded {
        outcome: SwapOutcome,
        to_instance: u32,
        first_tick: Option<u64>,
        ms: f64,
        reason: String,
    },
    SwapRefused {
        reason: String,
    },
    StopRequested,
    /// A push of the scenario's on the trunk begins (logged at the first ground truth of its
    /// tick): its force (N) and point of application in the trunk frame (m), as the scenario
    /// gives them.
    Push {
        at_s: f64,
        duration_s: f64,
        force_n: [f64; 3],
        point_m: [f64; 3],
    },
    /// An operator's command (`supervisor ctl drive`, `ctl teleop`, `--operator-from`) that
    /// changes what is asked, holding from `at_tick` for `valid_for_s` (its deadman); the
    /// repeats that keep a command alive are no events.
    OperatorCommand {
        at_tick: u64,
        gait: String,
        forward_mps: f64,
        lateral_mps: f64,
        yaw_rate_rad_s: f64,
        valid_for_s: f64,
    },
    /// A recording file's write failed: the run goes on, the file has a hole.
    RecordingError {
        file: String,
        message: String,
    },
    Warning {
        message: String,
    },
    /// Samples from a port that is not the run's (a process the supervisor did not start) on a
    /// service it watches: refused by every reader; said once per port. `injected`: the
    /// supervisor's own rogue publisher (a `Rogue` fault).
    RogueSample {
        service: String,
        pid: u32,
        injected: bool,
    },
    /// Lockstep: every live process waits on another and none of the samples awaited is on
    /// its way; the run ends failed.
    Deadlock {
        chain: Vec<DeadlockLink>,
        /// How long nothing had moved when it was found (wall time), ms.
        still_ms: f64,
    },
    RunEnded {
        outcome: Outcome,
        reason: String,
    },
}

impl Event {
    /// The `kind` it is written with.
    pub fn kind(&self) -> &'static str {
        match self {
            Event::Ready { .. } => "ready",
            Event::DeadlineMiss { .. } => "deadline_miss",
            Event::PolicyEngaged { .. } => "policy_engaged",
            Event::PolicyReleased { .. } => "policy_released",
            Event::StageSilent { .. } => "stage_silent",
            Event::Unresponsive { .. } => "unresponsive",
            Event::Responsive { .. } => "responsive",
            Event::ModeChange { .. } => "mode_change",
            Event::Stopped { .. } => "stopped",
            Event::ProcessExited { .. } => "process_exited",
            Event::RestartScheduled { .. } => "restart_scheduled",
            Event::Restarted { .. } => "restarted",
            Event::Recovered { .. } => "recovered",
            Event::StandbyTookOver { .. } => "standby_took_over",
            Event::FaultInjected { .. } => "fault_injected",
            Event::FaultEnded { .. } => "fault_ended",
            Event::FaultRefused { .. } => "fault_refused",
            Event::SwapStarted { .. } => "swap_started",
            Event::SwapSwitching { .. } => "swap_switching",
            Event::SwapEnded { .. } => "swap_ended",
            Event::SwapRefused { .. } => "swap_refused",
            Event::StopRequested => "stop_requested",
            Event::Push { .. } => "push",
            Event::OperatorCommand { .. } => "operator_command",
            Event::RecordingError { .. } => "recording_error",
            Event::Warning { .. } => "warning",
            Event::Deadlock { .. } => "deadlock",
            Event::RogueSample { .. } => "rogue_sample",
            Event::RunEnded { .. } => "run_ended",
        }
    }
}

/// Every line of a run folder's `events.jsonl`; a line that is not an [`EventLine`] is an
/// error naming the line.
pub fn read_events(run_dir: &Path) -> anyhow::Result<Vec<EventLine>> {
    let path = run_dir.join(crate::files::EVENTS);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{}:{}: not an event: {l}", path.display(), i + 1))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_event_line_reads_back_as_written() {
        let lines = [
            EventLine {
                wall_s: 1.5,
                sim_time_s: 2.0,
                process: "vmc".into(),
                event: Event::DeadlineMiss {
                    cause: MissCause::Late,
                    tick: 7,
                    ticks: None,
                    plans: None,
                    latency_us: Some(450.0),
                    budget_us: Some(400.0),
                },
            },
            EventLine {
                wall_s: 3.0,
                sim_time_s: 4.0,
                process: "supervisor".into(),
                event: Event::StopRequested,
            },
        ];
        for line in lines {
            let text = serde_json::to_string(&line).unwrap();
            assert!(text.contains(&format!("\"kind\":\"{}\"", line.event.kind())));
            let back: EventLine = serde_json::from_str(&text).unwrap();
            assert_eq!(back, line);
        }
    }

    #[test]
    fn an_unknown_kind_is_an_error_not_a_default() {
        let text = r#"{"wall_s":0,"sim_time_s":0,"process":"vmc","kind":"restrated","pid":1,"restarts":1}"#;
        assert!(serde_json::from_str::<EventLine>(text).is_err());
    }
}
