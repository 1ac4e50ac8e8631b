//! Per-stage deadlines, measured from the samples' own stamps: a stage's output must be
//! published within its budget of the sensor sample it was computed from, and every tick it
//! serves must get an output. A late output is charged to the first stage of the chain that was
//! over its budget (a VMC behind a late estimate is not at fault). In lockstep the sim waits for
//! the stack, so only missing outputs count; wall-clock lateness is a realtime matter.

use std::collections::{BTreeMap, VecDeque};

use serde_json::json;
use shm_types::{JointCommand, PlanSample, StateEstimate, estimate_flags};

use crate::events::EventLog;
use crate::launch::{Deadline, MissPolicy};

/// Estimate ticks remembered to tell a VMC's missing command from a missing estimate.
const RECENT_TICKS: usize = 512;

/// One stage's deadline and its counts.
#[derive(Debug)]
pub struct Stage {
    process: &'static str,
    budget_ns: u64,
    pub policy: MissPolicy,
    recover_after: u32,
    /// Outputs published over budget.
    pub late: u64,
    /// Ticks the stage should have served and did not.
    pub missing: u64,
    consecutive_misses: u32,
    consecutive_ok: u32,
    /// The policy's mode is on.
    pub engaged: bool,
    last_tick: Option<u64>,
}

impl Stage {
    fn new(process: &'static str, d: &Deadline) -> Self {
        Self {
            process,
            budget_ns: (d.budget_us * 1e3) as u64,
            policy: d.on_miss,
            recover_after: d.recover_after,
            late: 0,
            missing: 0,
            consecutive_misses: 0,
            consecutive_ok: 0,
            engaged: false,
            last_tick: None,
        }
    }

    pub fn misses(&self) -> u64 {
        self.late + self.missing
    }

    fn miss(&mut self, n: u64, log: &mut EventLog, fields: serde_json::Value) {
        if n == 0 {
            return;
        }
        self.consecutive_misses = self.consecutive_misses.saturating_add(n as u32);
        self.consecutive_ok = 0;
        log.log("deadline_miss", self.process, fields);
        let engage = match self.policy {
            MissPolicy::Count => false,
            MissPolicy::HoldPlan | MissPolicy::Watchdog => true,
            MissPolicy::SafeStand { after } => self.consecutive_misses >= after,
        };
        if engage && !self.engaged {
            self.engaged = true;
            log.log(
                "policy_engaged",
                self.process,
                json!({"policy": format!("{:?}", self.policy), "misses_in_a_row": self.consecutive_misses}),
            );
        }
    }

    fn on_time(&mut self, log: &mut EventLog) {
        self.consecutive_misses = 0;
        self.consecutive_ok = self.consecutive_ok.saturating_add(1);
        if self.engaged && self.consecutive_ok >= self.recover_after {
            self.engaged = false;
            log.log(
                "policy_released",
                self.process,
                json!({"on_time_in_a_row": self.consecutive_ok}),
            );
        }
    }

    /// Forgets the last tick (after a restart, the gap is the crash's, already an incident).
    pub fn restart(&mut self) {
        self.last_tick = None;
        self.consecutive_misses = 0;
        self.consecutive_ok = 0;
    }
}

/// The deadlines of one run.
pub struct Deadlines {
    /// Wall-clock lateness counts (realtime runs).
    wall_clock: bool,
    pub estimator: Option<Stage>,
    pub planner: Option<Stage>,
    pub vmc: Option<Stage>,
    planner_period: u64,
    last_plan_next_tick: Option<u64>,
    recent_estimates: VecDeque<u64>,
}

impl Deadlines {
    pub fn new(
        wall_clock: bool,
        planner_period: u64,
        specs: &[(String, Option<Deadline>)],
    ) -> Self {
        let find = |name: &'static str| {
            specs
                .iter()
                .find(|(n, _)| n == name)
                .and_then(|(_, d)| d.as_ref())
                .map(|d| Stage::new(name, d))
        };
        Self {
            wall_clock,
            estimator: find("estimator"),
            planner: find("planner"),
            vmc: find("vmc"),
            planner_period,
            last_plan_next_tick: None,
            recent_estimates: VecDeque::with_capacity(RECENT_TICKS),
        }
    }

    pub fn stage_mut(&mut self, process: &str) -> Option<&mut Stage> {
        match process {
            "estimator" => self.estimator.as_mut(),
            "planner" => self.planner.as_mut(),
            "vmc" => self.vmc.as_mut(),
            _ => None,
        }
    }

    fn latency_ns(stamp: u64, from: u64) -> u64 {
        stamp.saturating_sub(from)
    }

    fn over(&self, stage: &Option<Stage>, latency_ns: u64) -> bool {
        self.wall_clock && stage.as_ref().is_some_and(|s| latency_ns > s.budget_ns)
    }

    pub fn on_estimate(&mut self, e: &StateEstimate, log: &mut EventLog) {
        let tick = e.header.tick;
        if self.recent_estimates.len() == RECENT_TICKS {
            self.recent_estimates.pop_front();
        }
        self.recent_estimates.push_back(tick);
        // A prediction bridges a missing sensor sample: the sim's lateness, not the estimator's.
        let predicted = e.flags & estimate_flags::PREDICTED != 0;
        let latency = Self::latency_ns(e.header.stamp_ns, e.header.inputs.sensor_stamp_ns);
        let late = !predicted && self.over(&self.estimator, latency);
        let Some(s) = self.estimator.as_mut() else {
            return;
        };
        let gap = s.last_tick.map_or(0, |l| tick.saturating_sub(l + 1));
        s.last_tick = Some(tick);
        if gap > 0 {
            s.missing += gap;
            s.miss(
                gap,
                log,
                json!({"cause": "missing", "tick": tick, "ticks": gap}),
            );
        }
        if late {
            s.late += 1;
            let budget = s.budget_ns as f64 / 1e3;
            s.miss(1, log, json!({"cause": "late", "tick": tick, "latency_us": latency as f64 / 1e3, "budget_us": budget}));
        } else if !predicted && gap == 0 {
            s.on_time(log);
        }
    }

    /// A plan of the active planner.
    pub fn on_plan(&mut self, p: &PlanSample, log: &mut EventLog) {
        let latency = Self::latency_ns(p.header.stamp_ns, p.header.inputs.sensor_stamp_ns);
        let late = self.over(&self.planner, latency);
        let period = self.planner_period;
        let due = self.last_plan_next_tick.replace(p.next_tick);
        let Some(s) = self.planner.as_mut() else {
            return;
        };
        let skipped = due.map_or(0, |d| p.header.tick.saturating_sub(d) / period);
        if skipped > 0 {
            s.missing += skipped;
            s.miss(
                skipped,
                log,
                json!({"cause": "missing", "tick": p.header.tick, "plans": skipped}),
            );
        }
        if late {
            s.late += 1;
            let budget = s.budget_ns as f64 / 1e3;
            s.miss(1, log, json!({"cause": "late", "tick": p.header.tick, "latency_us": latency as f64 / 1e3, "budget_us": budget}));
        } else if skipped == 0 {
            s.on_time(log);
        }
    }

    /// Forgets where the active planner was (a swap or a restart changes the producer).
    pub fn planner_changed(&mut self) {
        self.last_plan_next_tick = None;
        if let Some(s) = self.planner.as_mut() {
            s.restart();
        }
    }

    pub fn on_command(&mut self, c: &JointCommand, log: &mut EventLog) {
        let tick = c.header.tick;
        let i = &c.header.inputs;
        let total = Self::latency_ns(c.header.stamp_ns, i.sensor_stamp_ns);
        let upstream = Self::latency_ns(i.estimate_stamp_ns, i.sensor_stamp_ns);
        let estimator_late = self.over(&self.estimator, upstream);
        let late = !estimator_late && self.over(&self.vmc, total);
        let gap_ticks: Vec<u64> = match self.vmc.as_ref().and_then(|s| s.last_tick) {
            Some(l) if tick > l + 1 => (l + 1..tick)
                .filter(|k| self.recent_estimates.contains(k))
                .collect(),
            _ => Vec::new(),
        };
        let Some(s) = self.vmc.as_mut() else {
            return;
        };
        s.last_tick = Some(tick);
        let gap = gap_ticks.len() as u64;
        if gap > 0 {
            s.missing += gap;
            s.miss(
                gap,
                log,
                json!({"cause": "missing", "tick": tick, "ticks": gap}),
            );
        }
        if late {
            s.late += 1;
            let budget = s.budget_ns as f64 / 1e3;
            s.miss(1, log, json!({"cause": "late", "tick": tick, "latency_us": total as f64 / 1e3, "budget_us": budget}));
        } else if gap == 0 && !estimator_late {
            s.on_time(log);
        }
    }

    /// `deadline_misses` of summary.json.
    pub fn summary(&self) -> BTreeMap<String, MissCounts> {
        [&self.estimator, &self.planner, &self.vmc]
            .into_iter()
            .flatten()
            .map(|s| {
                (
                    s.process.to_owned(),
                    MissCounts {
                        total: s.misses(),
                        late: s.late,
                        missing: s.missing,
                        budget_us: s.budget_ns as f64 / 1e3,
                        policy: format!("{:?}", s.policy),
                    },
                )
            })
            .collect()
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct MissCounts {
    pub total: u64,
    pub late: u64,
    pub missing: u64,
    pub budget_us: f64,
    pub policy: String,
}
