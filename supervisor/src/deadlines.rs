//! Per-stage deadlines, measured from the samples' own stamps: a stage's output must be
//! published within its budget of the sensor sample it was computed from, and every tick it
//! serves must get an output. A late output is charged to the first stage of the chain that was
//! over its budget (a VMC behind a late estimate is not at fault). In lockstep the sim waits for
//! the stack, so only missing outputs count; wall-clock lateness is a realtime matter.

use crate::role::Role;
pub use results::MissCounts;
use std::collections::{BTreeMap, VecDeque};

use shm_types::{JointCommand, PlanSample, StateEstimate, estimate_flags};

use crate::events::{Event, Sink};
use crate::launch::{Deadline, MissPolicy};
use results::MissCause;

/// Estimate ticks remembered to tell a VMC's missing command from a missing estimate.
const RECENT_TICKS: usize = 512;
/// A stage whose outputs are this many of its periods behind the sim is silent (stalled, dead):
/// its policy engages before its next output would show the gap.
const SILENT_AFTER_PERIODS: u64 = 20;

/// A miss event for outputs missing at `tick`.
fn missing(tick: u64, ticks: Option<u64>, plans: Option<u64>) -> Event {
    Event::DeadlineMiss {
        cause: MissCause::Missing,
        tick,
        ticks,
        plans,
        latency_us: None,
        budget_us: None,
    }
}

/// A miss event for an output `latency_ns` after its sensor sample, over `budget_us`.
fn late_by(tick: u64, latency_ns: u64, budget_us: f64) -> Event {
    Event::DeadlineMiss {
        cause: MissCause::Late,
        tick,
        ticks: None,
        plans: None,
        latency_us: Some(latency_ns as f64 / 1e3),
        budget_us: Some(budget_us),
    }
}

/// Misses of one stage over a span of ticks, for the fault records.
#[derive(Clone, Copy, Debug)]
pub struct MissNote {
    pub role: Role,
    /// Late outputs (else missing ones).
    pub late: bool,
    pub first_tick: u64,
    pub last_tick: u64,
    pub count: u64,
}

/// One stage's deadline and its counts.
#[derive(Debug)]
pub struct Stage {
    role: Role,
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
    /// Ticks the consumers had been without a fresh output at the last miss.
    stale: u64,
    last_tick: Option<u64>,
    /// The newest tick served on time.
    pub last_on_time: Option<u64>,
    /// Ticks between two outputs.
    period: u64,
    silent: bool,
    /// Misses since the supervisor last took them.
    pub notes: Vec<MissNote>,
    /// The tick of the sample being judged (or the tick a silence began at).
    judged_tick: u64,
    /// Every engagement (true) and release (false) of the policy, with the tick it was judged
    /// at: lockstep acts on them a fixed number of ticks later.
    flips: Vec<(u64, bool)>,
}

impl Stage {
    fn new(role: Role, d: &Deadline, period: u64) -> Self {
        Self {
            last_on_time: None,
            period,
            silent: false,
            notes: Vec::new(),
            judged_tick: 0,
            flips: Vec::new(),
            role,
            budget_ns: (d.budget_us * 1e3) as u64,
            policy: d.on_miss,
            recover_after: d.recover_after,
            late: 0,
            missing: 0,
            consecutive_misses: 0,
            consecutive_ok: 0,
            engaged: false,
            stale: 0,
            last_tick: None,
        }
    }

    /// The stage's process.
    pub fn role(&self) -> Role {
        self.role
    }

    pub fn misses(&self) -> u64 {
        self.late + self.missing
    }

    /// A miss of `n` outputs over `ticks`, after which the consumers had been `stale` ticks
    /// without a fresh output.
    fn miss(&mut self, ticks: (u64, u64), n: u64, stale: u64, log: &mut dyn Sink, event: Event) {
        if n == 0 {
            return;
        }
        self.stale = stale;
        self.notes.push(MissNote {
            role: self.role,
            late: matches!(
                event,
                Event::DeadlineMiss {
                    cause: MissCause::Late,
                    ..
                }
            ),
            first_tick: ticks.0,
            last_tick: ticks.1,
            count: n,
        });
        self.consecutive_misses = self.consecutive_misses.saturating_add(n as u32);
        log.log(self.role.name(), event);
        match self.policy {
            // A late estimate that is still fresh (stale by fewer ticks than the limit) keeps
            // the safe stand away, and counts towards leaving it.
            MissPolicy::SafeStand { after } if stale < u64::from(after) => self.fresh(log),
            _ => {
                self.consecutive_ok = 0;
                self.engage_if_due(log);
            }
        }
    }

    fn engage_if_due(&mut self, log: &mut dyn Sink) {
        let engage = match self.policy {
            MissPolicy::Count => false,
            MissPolicy::HoldPlan | MissPolicy::Watchdog => true,
            // "Late beyond N ticks": the VMC has had no fresh estimate for N ticks.
            MissPolicy::SafeStand { after } => self.stale >= u64::from(after),
        };
        if engage && !self.engaged {
            self.engaged = true;
            self.flips.push((self.judged_tick, true));
            log.log(
                self.role.name(),
                Event::PolicyEngaged {
                    policy: format!("{:?}", self.policy),
                    misses_in_a_row: self.consecutive_misses,
                    stale_ticks: self.stale,
                },
            );
        }
    }

    /// Called with the sim's newest tick: a stage far behind it is silent.
    fn on_clock(&mut self, tick: u64, log: &mut dyn Sink) -> bool {
        let after = match self.policy {
            MissPolicy::SafeStand { after } => u64::from(after),
            _ => SILENT_AFTER_PERIODS,
        } * self.period;
        let Some(last) = self.last_tick else {
            return false;
        };
        if !self.silent && tick > last + after {
            self.silent = true;
            // The silence began at a tick of its own, however late the supervisor saw it.
            self.judged_tick = last + after + 1;
            self.consecutive_misses = self
                .consecutive_misses
                .saturating_add(((tick - last) / self.period) as u32);
            self.stale = tick - last;
            self.consecutive_ok = 0;
            log.log(
                self.role.name(),
                Event::StageSilent {
                    last_tick: last,
                    tick,
                },
            );
            self.engage_if_due(log);
            return true;
        }
        false
    }

    fn output(&mut self) {
        self.silent = false;
    }

    fn on_time(&mut self, tick: u64, log: &mut dyn Sink) {
        self.last_on_time = Some(tick);
        self.consecutive_misses = 0;
        self.stale = 0;
        self.fresh(log);
    }

    /// An output the consumers can use: towards releasing the policy.
    fn fresh(&mut self, log: &mut dyn Sink) {
        self.consecutive_ok = self.consecutive_ok.saturating_add(1);
        if self.engaged && self.consecutive_ok >= self.recover_after {
            self.engaged = false;
            self.flips.push((self.judged_tick, false));
            log.log(
                self.role.name(),
                Event::PolicyReleased {
                    on_time_in_a_row: self.consecutive_ok,
                },
            );
        }
    }

    /// Whether the policy was engaged by the judgement of the samples up to `tick`.
    pub fn engaged_as_of(&self, tick: u64) -> bool {
        self.flips
            .iter()
            .rev()
            .find(|(t, _)| *t <= tick)
            .is_some_and(|(_, on)| *on)
    }

    /// The ticks of the engagements and releases so far.
    pub fn flip_ticks(&self) -> impl Iterator<Item = u64> + '_ {
        self.flips.iter().map(|(t, _)| *t)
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
    /// One tick, ns.
    tick_ns: u64,
    /// The stages the launch file gives a deadline (the sim owns the clock: it has none).
    stages: BTreeMap<Role, Stage>,
    planner_period: u64,
    last_plan_next_tick: Option<u64>,
    recent_estimates: VecDeque<u64>,
}

impl Deadlines {
    pub fn new(
        wall_clock: bool,
        tick_s: f64,
        planner_period: u64,
        specs: &[(Role, Option<Deadline>)],
    ) -> Self {
        let stages = specs
            .iter()
            .filter_map(|(role, d)| {
                let period = match role {
                    Role::Sim => return None,
                    Role::Planner => planner_period,
                    Role::Estimator | Role::Vmc => 1,
                };
                d.as_ref().map(|d| (*role, Stage::new(*role, d, period)))
            })
            .collect();
        Self {
            wall_clock,
            tick_ns: ((tick_s * 1e9) as u64).max(1),
            stages,
            planner_period,
            last_plan_next_tick: None,
            recent_estimates: VecDeque::with_capacity(RECENT_TICKS),
        }
    }

    /// The sim's newest tick: stages far behind it are silent. Returns those that just fell
    /// silent.
    pub fn on_clock(&mut self, tick: u64, log: &mut dyn Sink) -> Vec<Role> {
        self.stages
            .values_mut()
            .filter_map(|s| s.on_clock(tick, log).then_some(s.role))
            .collect()
    }

    /// The misses noted since the last call.
    pub fn take_notes(&mut self) -> Vec<MissNote> {
        let mut out = Vec::new();
        for s in self.stages.values_mut() {
            out.append(&mut s.notes);
        }
        out
    }

    /// The deadline of `role`'s stage, if the launch file gives it one.
    pub fn stage(&self, role: Role) -> Option<&Stage> {
        self.stages.get(&role)
    }

    pub fn stage_mut(&mut self, role: Role) -> Option<&mut Stage> {
        self.stages.get_mut(&role)
    }

    /// The stages with a deadline, by role.
    pub fn stages(&self) -> impl Iterator<Item = &Stage> {
        self.stages.values()
    }

    /// Whether `role`'s policy is engaged now.
    pub fn engaged(&self, role: Role) -> bool {
        self.stage(role).is_some_and(|s| s.engaged)
    }

    fn latency_ns(stamp: u64, from: u64) -> u64 {
        stamp.saturating_sub(from)
    }

    fn over(&self, role: Role, latency_ns: u64) -> bool {
        self.wall_clock && self.stage(role).is_some_and(|s| latency_ns > s.budget_ns)
    }

    pub fn on_estimate(&mut self, e: &StateEstimate, log: &mut dyn Sink) {
        let tick = e.header.tick;
        if self.recent_estimates.len() == RECENT_TICKS {
            self.recent_estimates.pop_front();
        }
        self.recent_estimates.push_back(tick);
        // A prediction bridges a missing sensor sample: the sim's lateness, not the estimator's.
        let predicted = e.flags & estimate_flags::PREDICTED != 0;
        let latency = Self::latency_ns(e.header.stamp_ns, e.header.inputs.sensor_stamp_ns);
        let late = !predicted && self.over(Role::Estimator, latency);
        let tick_ns = self.tick_ns;
        let Some(s) = self.stages.get_mut(&Role::Estimator) else {
            return;
        };
        let gap = s.last_tick.map_or(0, |l| tick.saturating_sub(l + 1));
        s.judged_tick = tick;
        s.last_tick = Some(tick);
        s.output();
        if gap > 0 {
            s.missing += gap;
            let fields = missing(tick, Some(gap), None);
            s.miss((tick - gap, tick - 1), gap, gap + 1, log, fields);
        }
        if late {
            s.late += 1;
            let budget = s.budget_ns as f64 / 1e3;
            let fields = late_by(tick, latency, budget);
            s.miss((tick, tick), 1, latency / tick_ns, log, fields);
        } else if !predicted && gap == 0 {
            s.on_time(tick, log);
        }
    }

    /// A plan of the active planner.
    pub fn on_plan(&mut self, p: &PlanSample, log: &mut dyn Sink) {
        let latency = Self::latency_ns(p.header.stamp_ns, p.header.inputs.sensor_stamp_ns);
        let late = self.over(Role::Planner, latency);
        let tick_ns = self.tick_ns;
        let period = self.planner_period;
        let due = self.last_plan_next_tick.replace(p.header.next());
        let Some(s) = self.stages.get_mut(&Role::Planner) else {
            return;
        };
        let tick = p.header.tick;
        let skipped = due.map_or(0, |d| tick.saturating_sub(d) / period);
        s.judged_tick = tick;
        s.last_tick = Some(tick);
        s.output();
        if skipped > 0 {
            s.missing += skipped;
            let first = due.unwrap_or(tick);
            s.miss(
                (first, tick.saturating_sub(1).max(first)),
                skipped,
                (skipped + 1) * period,
                log,
                missing(tick, None, Some(skipped)),
            );
        }
        if late {
            s.late += 1;
            let budget = s.budget_ns as f64 / 1e3;
            let fields = late_by(tick, latency, budget);
            s.miss((tick, tick), 1, latency / tick_ns, log, fields);
        } else if skipped == 0 {
            s.on_time(tick, log);
        }
    }

    /// Forgets where the active planner was (a swap or a restart changes the producer); the
    /// active one plans every `period_ticks` (a swap's candidate may plan at its own rate).
    pub fn planner_changed(&mut self, period_ticks: u64) {
        self.last_plan_next_tick = None;
        self.planner_period = period_ticks.max(1);
        if let Some(s) = self.stages.get_mut(&Role::Planner) {
            s.period = period_ticks.max(1);
            s.restart();
        }
    }

    pub fn on_command(&mut self, c: &JointCommand, log: &mut dyn Sink) {
        let tick = c.header.tick;
        let i = &c.header.inputs;
        let total = Self::latency_ns(c.header.stamp_ns, i.sensor_stamp_ns);
        let upstream = Self::latency_ns(i.estimate_stamp_ns, i.sensor_stamp_ns);
        let estimator_late = self.over(Role::Estimator, upstream);
        let late = !estimator_late && self.over(Role::Vmc, total);
        let tick_ns = self.tick_ns;
        let gap_ticks: Vec<u64> = match self.stage(Role::Vmc).and_then(|s| s.last_tick) {
            Some(l) if tick > l + 1 => (l + 1..tick)
                .filter(|k| self.recent_estimates.contains(k))
                .collect(),
            _ => Vec::new(),
        };
        let Some(s) = self.stages.get_mut(&Role::Vmc) else {
            return;
        };
        s.judged_tick = tick;
        s.last_tick = Some(tick);
        s.output();
        let gap = gap_ticks.len() as u64;
        if let (Some(first), Some(last)) = (gap_ticks.first(), gap_ticks.last()) {
            s.missing += gap;
            let fields = missing(tick, Some(gap), None);
            s.miss((*first, *last), gap, gap + 1, log, fields);
        }
        if late {
            s.late += 1;
            let budget = s.budget_ns as f64 / 1e3;
            let fields = late_by(tick, total, budget);
            s.miss((tick, tick), 1, total / tick_ns, log, fields);
        } else if gap == 0 && !estimator_late {
            s.on_time(tick, log);
        }
    }

    /// `deadline_misses` of summary.json.
    pub fn summary(&self) -> BTreeMap<String, MissCounts> {
        self.stages
            .values()
            .map(|s| {
                (
                    s.role.name().to_owned(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use results::Event;

    const TICK_NS: u64 = 1_000_000;

    fn deadline(budget_us: f64, on_miss: MissPolicy) -> Option<Deadline> {
        Some(Deadline {
            budget_us,
            on_miss,
            recover_after: 3,
        })
    }

    /// Realtime deadlines of 400 µs (estimator), 1000 µs (planner), 600 µs (VMC, end to end).
    fn deadlines() -> Deadlines {
        let specs = [
            (
                Role::Estimator,
                deadline(400.0, MissPolicy::SafeStand { after: 20 }),
            ),
            (Role::Planner, deadline(1000.0, MissPolicy::HoldPlan)),
            (Role::Vmc, deadline(600.0, MissPolicy::Watchdog)),
        ];
        Deadlines::new(true, 0.001, 5, &specs)
    }

    /// The estimate of `tick`, published `latency_us` after its sensor sample.
    fn estimate(tick: u64, latency_us: u64) -> StateEstimate {
        let mut e = StateEstimate::default();
        e.header.tick = tick;
        e.header.inputs.sensor_stamp_ns = tick * TICK_NS;
        e.header.stamp_ns = tick * TICK_NS + latency_us * 1000;
        e
    }

    /// The command of `tick`: its estimate `estimate_us`, itself `total_us` after the sensors.
    fn command(tick: u64, estimate_us: u64, total_us: u64) -> JointCommand {
        let mut c = JointCommand::default();
        c.header.tick = tick;
        c.header.inputs.sensor_stamp_ns = tick * TICK_NS;
        c.header.inputs.estimate_stamp_ns = tick * TICK_NS + estimate_us * 1000;
        c.header.stamp_ns = tick * TICK_NS + total_us * 1000;
        c
    }

    fn misses(d: &Deadlines) -> (u64, u64) {
        let s = d.summary();
        (s["estimator"].total, s["vmc"].total)
    }

    #[test]
    fn a_late_command_behind_a_late_estimate_is_charged_to_the_estimator() {
        let mut d = deadlines();
        let mut log: Vec<(String, Event)> = Vec::new();
        for k in 0..10 {
            d.on_estimate(&estimate(k, 100), &mut log);
            d.on_command(&command(k, 100, 300), &mut log);
        }
        assert_eq!(misses(&d), (0, 0), "on time");
        // The estimate of tick 10 is 500 µs late; the command behind it 700 µs: over the
        // VMC's budget too, but the VMC is not at fault.
        d.on_estimate(&estimate(10, 500), &mut log);
        d.on_command(&command(10, 500, 700), &mut log);
        assert_eq!(misses(&d), (1, 0));
        // A VMC slow on its own (estimate on time) is the VMC's.
        d.on_estimate(&estimate(11, 100), &mut log);
        d.on_command(&command(11, 100, 700), &mut log);
        assert_eq!(misses(&d), (1, 1));
        let charged: Vec<&str> = log
            .iter()
            .filter(|(_, e)| matches!(e, Event::DeadlineMiss { .. }))
            .map(|(p, _)| p.as_str())
            .collect();
        assert_eq!(charged, ["estimator", "vmc"]);
    }

    #[test]
    fn ticks_without_an_output_are_missing_and_engage_the_policy() {
        let mut d = deadlines();
        let mut log: Vec<(String, Event)> = Vec::new();
        d.on_estimate(&estimate(0, 100), &mut log);
        d.on_command(&command(0, 100, 200), &mut log);
        // The VMC skips ticks 1–3 (the estimates came): three missing, the watchdog engages.
        for k in 1..=4 {
            d.on_estimate(&estimate(k, 100), &mut log);
        }
        d.on_command(&command(4, 100, 200), &mut log);
        let vmc = &d.summary()["vmc"];
        assert_eq!((vmc.missing, vmc.late), (3, 0));
        assert!(d.engaged(Role::Vmc));
        // Three on time in a row (recover_after) release it.
        for k in 5..=7 {
            d.on_estimate(&estimate(k, 100), &mut log);
            d.on_command(&command(k, 100, 200), &mut log);
        }
        assert!(!d.engaged(Role::Vmc));
        let kinds: Vec<&str> = log.iter().map(|(_, e)| e.kind()).collect();
        assert_eq!(
            kinds,
            ["deadline_miss", "policy_engaged", "policy_released"]
        );
    }

    #[test]
    fn a_stage_far_behind_the_clock_is_silent_before_its_next_output() {
        let mut d = deadlines();
        let mut log: Vec<(String, Event)> = Vec::new();
        d.on_estimate(&estimate(0, 100), &mut log);
        // The estimator's limit is its SafeStand's 20 ticks.
        assert!(d.on_clock(20, &mut log).is_empty());
        assert_eq!(d.on_clock(21, &mut log), [Role::Estimator]);
        assert!(d.on_clock(30, &mut log).is_empty(), "said once");
        assert!(d.engaged(Role::Estimator), "the safe stand");
    }

    #[test]
    fn lockstep_counts_no_wall_clock_lateness() {
        let specs = [(Role::Vmc, deadline(600.0, MissPolicy::Watchdog))];
        let mut d = Deadlines::new(false, 0.001, 5, &specs);
        let mut log: Vec<(String, Event)> = Vec::new();
        for k in 0..5 {
            d.on_estimate(&estimate(k, 100), &mut log);
            d.on_command(&command(k, 100, 5_000), &mut log);
        }
        assert_eq!(d.summary()["vmc"].total, 0);
    }
}
