//! Every decision of a stage's loop, written once and tested without a transport: which inputs
//! are due an output, what a lockstep input waits for, what a withheld or refused input makes,
//! which instance sends, which fault orders apply, when a realtime silence is bridged, and the
//! counters. An executor hands samples in (`offer_*`) and carries out each [`Turn`]; inputs and
//! instants in, actions out.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use shm_types::{Awaits, Control, Corrupt, FaultOrder, Header, ProducerId, Sample};

use crate::faults::{Action, FaultBook};
use crate::{ClockMode, Output, Received, Schedule, SideInput, SideSample, Standby, Task};

/// An output to send: after `delay` (a fault order's), through the transport, which stamps it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Send<O> {
    pub output: Output<O>,
    pub delay: Duration,
}

/// One output made (sent or not): what the heartbeat counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cycle {
    pub tick: u64,
    pub sim_time_s: f64,
    pub compute_ns: u64,
}

/// What the executor does after handing samples in.
#[derive(Debug)]
pub struct Turn<O> {
    /// What to send, in order.
    pub sends: Vec<Send<O>>,
    /// The outputs made, sent or not (a standby's, a dropped one's), in order.
    pub cycles: Vec<Cycle>,
    /// What the loop waits for now and the tick (the heartbeat's `awaits`): the next input, or
    /// in lockstep what the input at the head of the queue still needs.
    pub awaits: (Awaits, u64),
    /// Whether the loop is blocked in a lockstep wait (an input is queued behind it).
    pub blocked: bool,
}

/// What a driver is started with.
#[derive(Clone, Copy, Debug)]
pub struct DriverSetup {
    /// Who it publishes as.
    pub me: ProducerId,
    /// Started as a hot standby.
    pub standby: bool,
    pub mode: ClockMode,
}

/// A task's loop as a state machine.
pub struct Driver<T: Task> {
    task: T,
    me: ProducerId,
    lockstep: bool,
    schedule: Schedule,
    gate: Standby<T::Output>,
    faults: FaultBook,
    /// Lockstep: every trusted input in arrival order; realtime: the newest accepted one.
    queue: VecDeque<Received<T::Input>>,
    /// Lockstep: the input tick the loop waits for next.
    next_input_tick: u64,
    /// Realtime: when the last valid input came.
    last_valid_at: Instant,
}

impl<T: Task> Driver<T> {
    /// `now`: the start of the loop (a realtime silence counts from it).
    pub fn new(task: T, setup: DriverSetup, now: Instant) -> Self {
        let lockstep = setup.mode == ClockMode::Lockstep;
        // Without a standby the task is its stage's one instance, active for every tick.
        let gate = match T::ACTIVE_OF {
            Some(active_of) => Standby::new(setup.me.instance, setup.standby, lockstep, active_of),
            None => Standby::new(0, false, lockstep, |_| 0),
        };
        Self {
            schedule: Schedule::new(task.period_ticks()),
            task,
            me: setup.me,
            lockstep,
            gate,
            faults: FaultBook::new(setup.me),
            queue: VecDeque::new(),
            next_input_tick: 0,
            last_valid_at: now,
        }
    }

    pub fn task(&self) -> &T {
        &self.task
    }

    /// Whether it takes the supervisor's controls (a stage with a standby).
    pub fn controlled() -> bool {
        T::ACTIVE_OF.is_some()
    }

    /// Whether the newest control names this instance active (before any: whether it was not
    /// started as a standby).
    pub fn named(&self) -> bool {
        self.gate.named()
    }

    /// Whether the task reads `side` now.
    pub fn wants(&self, side: SideInput) -> bool {
        self.task.wants(side, self.gate.named())
    }

    /// Takes in a control from the supervisor (ignored by a stage without a standby).
    pub fn offer_control(&mut self, c: Control) {
        if Self::controlled() {
            self.gate.offer(c);
        }
    }

    /// Takes in a fault order from the supervisor.
    pub fn offer_fault(&mut self, o: FaultOrder) {
        self.faults.offer(o);
    }

    /// Hands a side input's sample to the task.
    pub fn offer_side(&mut self, s: SideSample<'_>) {
        self.task.offer(s);
    }

    /// Takes in an input. Lockstep: every one whose producer can be trusted, in order (each
    /// due tick gets an output or a withheld marker). Realtime: the newest valid one the task
    /// accepts; the one it supersedes, if due in an earlier period, gets no output (a drop
    /// order covering it counts as carried out).
    pub fn offer_input(&mut self, r: Received<T::Input>) {
        match r {
            Received::Rejected(None) => {}
            _ if self.lockstep => self.queue.push_back(r),
            Received::Valid(i) if self.task.accepts(&i) => {
                if let Some(Received::Valid(older)) = self.queue.front() {
                    let skipped = older.header().tick;
                    if self.schedule.due(skipped)
                        && !self.schedule.same_period(skipped, i.header().tick)
                    {
                        self.faults.skipped(skipped);
                    }
                }
                self.queue.clear();
                self.queue.push_back(r);
            }
            _ => {}
        }
    }

    /// Acts on what came in: the output a standby kept, once it is named for its tick; each
    /// queued input in order, until one must wait (lockstep); a silence bridged (realtime).
    pub fn turn(&mut self, now: Instant) -> Turn<T::Output> {
        let mut turn = Turn {
            sends: Vec::new(),
            cycles: Vec::new(),
            awaits: (Awaits::Nothing, 0),
            blocked: false,
        };
        if let Some(out) = self.gate.take_retained() {
            self.send(out, &mut turn);
        }
        let had_input = !self.queue.is_empty();
        while let Some(r) = self.queue.front().copied() {
            if let Some(t) = r.done_tick() {
                self.next_input_tick = self.next_input_tick.max(t + 1);
            }
            let out = match r {
                Received::Valid(input) if self.schedule.due(input.header().tick) => {
                    let tick = input.header().tick;
                    if let Some(awaited) = self.awaited(tick) {
                        turn.awaits = (awaited, tick);
                        turn.blocked = true;
                        return turn;
                    }
                    self.queue.pop_front();
                    match self.step(&input) {
                        Some(out) => out,
                        None => continue,
                    }
                }
                // Lockstep, a due tick without a usable input: the consumers waiting for this
                // tick learn that nothing comes. The schedule is not taken: the next input is
                // due at once, so a planner plans on the first valid estimate after a withheld
                // one, whatever its period.
                Received::Withheld(h) | Received::Rejected(Some(h))
                    if self.schedule.due(h.tick) =>
                {
                    self.queue.pop_front();
                    Output::Withheld(self.withheld(&h, h.tick + 1))
                }
                _ => {
                    self.queue.pop_front();
                    continue;
                }
            };
            self.made(out, &mut turn);
        }
        if !self.lockstep {
            if had_input {
                self.last_valid_at = now;
            } else if self
                .task
                .silence()
                .is_some_and(|after| now.duration_since(self.last_valid_at) >= after)
            {
                // Nothing valid for a while: bridge the gap (a wake-up by refused inputs alone
                // is no gap).
                if let Some(mut out) = self.task.on_silence() {
                    let h = *out.header();
                    *out.header_mut() = Header::new(h.tick, h.sim_time_s, self.me, h.inputs);
                    self.made(Output::Sample(out), &mut turn);
                }
            }
        }
        turn.awaits = (
            Awaits::output_of(self.input_producer()),
            self.next_input_tick,
        );
        turn
    }

    /// How long the loop may wait before the next turn is due without an input (realtime: the
    /// task's silence); `None`: only inputs wake it.
    pub fn wait_at_most(&self) -> Option<Duration> {
        match self.lockstep {
            true => None,
            false => self.task.silence(),
        }
    }

    /// Whether the heartbeat should go out every cycle (lockstep, a standby: the supervisor
    /// paces the sim on its ticks).
    pub fn reports_every_cycle(&self) -> bool {
        self.lockstep && !self.gate.named()
    }

    /// Outputs a fault order was applied to so far.
    pub fn faults_applied(&self) -> u64 {
        self.faults.applied()
    }

    /// Lockstep: what the input of `tick` still waits for: the supervisor's first control (a
    /// stage with a standby steps under the control in force at its tick: a restarted one has
    /// none until the supervisor's reaches it), or what the task awaits.
    fn awaited(&mut self, tick: u64) -> Option<Awaits> {
        if !self.lockstep {
            return None;
        }
        if Self::controlled() && !self.gate.heard() {
            return Some(Awaits::Control);
        }
        let control = self.gate.control_at(tick);
        self.task.awaits(tick, &control)
    }

    /// Steps the task on a due input.
    fn step(&mut self, input: &T::Input) -> Option<Output<T::Output>> {
        let tick = input.header().tick;
        let started = Instant::now();
        let due = crate::Due {
            control: self.gate.control_at(tick),
            ..self.schedule.take(tick)
        };
        match self.task.step(input, due) {
            Some(mut out) => {
                let h = *out.header();
                let header = out.header_mut();
                *header = Header::new(h.tick, h.sim_time_s, self.me, h.inputs);
                header.next_tick = due.next_tick;
                header.set_compute_ns(started.elapsed().as_nanos() as u64);
                Some(Output::Sample(out))
            }
            // Nothing usable from this input: the next is due at the schedule's next tick, as
            // after an output.
            None if self.lockstep => Some(Output::Withheld(
                self.withheld(input.header(), due.next_tick),
            )),
            None => None,
        }
    }

    /// An output made: counted, and sent if this instance is active for its tick.
    fn made(&mut self, out: Output<T::Output>, turn: &mut Turn<T::Output>) {
        let h = *out.header();
        turn.cycles.push(Cycle {
            tick: h.tick,
            sim_time_s: h.sim_time_s,
            compute_ns: u64::from(h.compute_ns),
        });
        if let Some(out) = self.gate.route(out) {
            self.send(out, turn);
        }
    }

    /// Sends an output through the fault orders covering it: late, not at all (lockstep: a
    /// withheld marker), or corrupted as its type defines. A withheld marker goes as it is.
    fn send(&mut self, out: Output<T::Output>, turn: &mut Turn<T::Output>) {
        let Output::Sample(mut sample) = out else {
            turn.sends.push(Send {
                output: out,
                delay: Duration::ZERO,
            });
            return;
        };
        let applied = self.faults.apply(sample.header().tick);
        let output = match applied.action {
            Action::Drop if self.lockstep => Output::Withheld(*sample.header()),
            Action::Drop => return,
            Action::Corrupt(c) => {
                sample.corrupt(c);
                Output::Sample(sample)
            }
            Action::Publish => Output::Sample(sample),
        };
        turn.sends.push(Send {
            output,
            delay: applied.delay,
        });
    }

    /// The header of a withheld marker for `input`'s tick, whose next output comes at
    /// `next_tick`.
    fn withheld(&self, input: &Header, next_tick: u64) -> Header {
        Header {
            next_tick,
            ..Header::new(input.tick, input.sim_time_s, self.me, input.inputs)
        }
    }

    fn input_producer(&self) -> shm_types::ProducerKind {
        shm_types::ServiceNames::input_producer(T::KIND)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{
        Corruption, FaultKind, JointCommand, PlanSample, ProducerKind, StateEstimate, WireEnum,
    };

    /// Plans are due every `PLAN_PERIOD` ticks in these tests.
    const PLAN_PERIOD: u64 = 10;

    /// A task whose every decision the tests set. `S`: a stage with a standby (the VMC's).
    #[derive(Default)]
    struct Probe<const S: bool> {
        period: u64,
        /// `step` gives nothing for this tick.
        nothing_at: Option<u64>,
        /// `accepts` refuses this tick.
        refuses: Option<u64>,
        silence: Option<Duration>,
        /// Awaits the plan due at each tick (every `PLAN_PERIOD`), as the VMC does.
        awaits_plans: bool,
        plans_done_through: Option<u64>,
        /// Wants its peers while not named (a realtime standby estimator).
        wants_peers: bool,
        peers: usize,
        truths: usize,
        stepped: Vec<(u64, Control)>,
        bridged: u64,
    }

    fn active_vmc(c: &Control) -> u32 {
        c.active_vmc
    }

    impl<const S: bool> Task for Probe<S> {
        type Config = ();
        type Input = StateEstimate;
        type Output = JointCommand;
        const KIND: ProducerKind = ProducerKind::Vmc;
        const ACTIVE_OF: Option<fn(&Control) -> u32> = if S { Some(active_vmc) } else { None };

        fn load(_: &std::path::Path) -> anyhow::Result<()> {
            Ok(())
        }
        fn facts(_: &()) -> crate::ConfigFacts {
            crate::ConfigFacts::default()
        }
        fn open(_: (), _: &crate::Setup) -> anyhow::Result<Self> {
            Ok(Self::default())
        }
        fn wants(&self, side: SideInput, named: bool) -> bool {
            side == SideInput::PeerEstimates && self.wants_peers && !named
        }
        fn offer(&mut self, side: SideSample<'_>) {
            match side {
                SideSample::Plan(r) => {
                    self.plans_done_through = r.done_tick().max(self.plans_done_through);
                }
                SideSample::PeerEstimate(_) => self.peers += 1,
                SideSample::GroundTruth(_) => self.truths += 1,
                SideSample::TerrainPatch(_) | SideSample::Operator(_) => {}
            }
        }
        fn period_ticks(&self) -> u64 {
            self.period.max(1)
        }
        fn accepts(&mut self, e: &StateEstimate) -> bool {
            self.refuses != Some(e.header.tick)
        }
        fn silence(&self) -> Option<Duration> {
            self.silence
        }
        fn on_silence(&mut self) -> Option<JointCommand> {
            self.bridged += 1;
            let mut c = JointCommand::default();
            c.header.tick = 1000 + self.bridged;
            Some(c)
        }
        fn awaits(&mut self, tick: u64, _: &Control) -> Option<Awaits> {
            let due_plan = tick - tick % PLAN_PERIOD;
            (self.awaits_plans && self.plans_done_through.is_none_or(|t| t < due_plan))
                .then_some(Awaits::Plan)
        }
        fn step(&mut self, e: &StateEstimate, due: crate::Due) -> Option<JointCommand> {
            self.stepped.push((due.tick, due.control));
            if self.nothing_at == Some(e.header.tick) {
                return None;
            }
            let mut c = JointCommand {
                header: Header::from_estimate(e),
                ..Default::default()
            };
            c.torque_nm[0] = e.header.tick as f64;
            Some(c)
        }
    }

    const ME: ProducerId = ProducerId {
        kind: ProducerKind::Vmc as u32,
        instance: 0,
    };

    fn driver<const S: bool>(probe: Probe<S>, mode: ClockMode) -> Driver<Probe<S>> {
        driver_from(probe, mode, Instant::now())
    }

    /// A driver whose loop started at `start`.
    fn driver_from<const S: bool>(
        probe: Probe<S>,
        mode: ClockMode,
        start: Instant,
    ) -> Driver<Probe<S>> {
        let setup = DriverSetup {
            me: ME,
            standby: false,
            mode,
        };
        Driver::new(probe, setup, start)
    }

    fn standby(mode: ClockMode) -> Driver<Probe<true>> {
        Driver::new(
            Probe::default(),
            DriverSetup {
                me: ProducerId::new(ProducerKind::Vmc, 1),
                standby: true,
                mode,
            },
            Instant::now(),
        )
    }

    fn estimate(tick: u64) -> Received<StateEstimate> {
        let mut e = StateEstimate::default();
        e.header.tick = tick;
        e.header.sim_time_s = tick as f64 * 1e-3;
        e.header.producer = ProducerId::new(ProducerKind::Estimator, 0);
        Received::Valid(e)
    }

    fn marker(tick: u64) -> Header {
        Header {
            tick,
            next_tick: tick + 1,
            ..Default::default()
        }
    }

    fn control(active_vmc: u32, from_tick: u64) -> Control {
        Control {
            active_vmc,
            from_tick,
            ..Default::default()
        }
    }

    fn order(kind: FaultKind, from_tick: u64, ticks: u64) -> FaultOrder {
        FaultOrder {
            target: ME,
            kind: kind.to_wire(),
            from_tick,
            ticks,
            delay_us: 250,
            ..Default::default()
        }
    }

    /// The ticks of what a turn sends: `Ok(tick)` a sample, `Err(tick)` a withheld marker.
    fn sent(turn: &Turn<JointCommand>) -> Vec<Result<u64, u64>> {
        turn.sends
            .iter()
            .map(|s| match s.output {
                Output::Sample(c) => Ok(c.header.tick),
                Output::Withheld(h) => Err(h.tick),
            })
            .collect()
    }

    fn feed<const S: bool>(
        d: &mut Driver<Probe<S>>,
        inputs: impl IntoIterator<Item = Received<StateEstimate>>,
    ) -> Turn<JointCommand> {
        for r in inputs {
            d.offer_input(r);
        }
        d.turn(Instant::now())
    }

    #[test]
    fn a_due_input_gets_one_output_from_this_producer_with_the_next_due_tick() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        let turn = feed(&mut d, [estimate(0)]);
        assert_eq!(sent(&turn), [Ok(0)]);
        let Output::Sample(c) = turn.sends[0].output else {
            panic!("a sample")
        };
        assert_eq!(c.header.producer, ME);
        assert_eq!(c.header.next_tick, 1);
        assert_eq!(
            c.header.inputs.estimate_tick, 0,
            "the task's provenance kept"
        );
        assert_eq!(turn.cycles.len(), 1);
    }

    #[test]
    fn inputs_between_due_ticks_get_nothing_and_the_next_multiple_of_the_period_an_output() {
        let probe = Probe::<false> {
            period: 5,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        // Started mid-period (a restart): due at once, then on the period's multiples.
        let turn = feed(&mut d, (7..=11).map(estimate));
        assert_eq!(sent(&turn), [Ok(7), Ok(10)]);
        let Output::Sample(c) = turn.sends[0].output else {
            panic!("a sample")
        };
        assert_eq!(c.header.next_tick, 10);
    }

    #[test]
    fn lockstep_a_withheld_input_on_a_due_tick_sends_a_marker_and_the_next_input_is_due_at_once() {
        let probe = Probe::<false> {
            period: 10,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        let turn = feed(&mut d, [Received::Withheld(marker(20)), estimate(21)]);
        assert_eq!(sent(&turn), [Err(20), Ok(21)]);
        let Output::Withheld(h) = turn.sends[0].output else {
            panic!("a marker")
        };
        assert_eq!((h.next_tick, h.producer), (21, ME));
    }

    #[test]
    fn lockstep_a_withheld_input_between_due_ticks_sends_nothing() {
        let probe = Probe::<false> {
            period: 10,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        let turn = feed(&mut d, [estimate(0), Received::Withheld(marker(3))]);
        assert_eq!(sent(&turn), [Ok(0)]);
    }

    #[test]
    fn lockstep_a_refused_input_with_a_trusted_header_is_answered_like_a_withheld_one() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        let turn = feed(&mut d, [Received::Rejected(Some(marker(4)))]);
        assert_eq!(sent(&turn), [Err(4)]);
        assert_eq!(turn.awaits, (Awaits::Estimate, 5));
    }

    #[test]
    fn an_input_whose_producer_cannot_be_trusted_is_never_answered() {
        for mode in [ClockMode::Lockstep, ClockMode::Realtime] {
            let mut d = driver(Probe::<false>::default(), mode);
            let turn = feed(&mut d, [Received::Rejected(None)]);
            assert!(turn.sends.is_empty() && turn.cycles.is_empty(), "{mode:?}");
        }
    }

    #[test]
    fn lockstep_a_step_without_output_sends_a_marker_for_the_schedules_next_tick() {
        let probe = Probe::<false> {
            period: 5,
            nothing_at: Some(5),
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        let turn = feed(&mut d, [estimate(5), estimate(6)]);
        assert_eq!(sent(&turn), [Err(5)]);
        let Output::Withheld(h) = turn.sends[0].output else {
            panic!("a marker")
        };
        assert_eq!(h.next_tick, 10, "the schedule was taken");
    }

    #[test]
    fn realtime_a_step_without_output_sends_nothing() {
        let probe = Probe::<false> {
            nothing_at: Some(5),
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Realtime);
        let turn = feed(&mut d, [estimate(5)]);
        assert!(turn.sends.is_empty() && turn.cycles.is_empty());
    }

    #[test]
    fn lockstep_an_input_waits_for_what_its_task_awaits_and_later_inputs_wait_behind_it() {
        let probe = Probe::<false> {
            awaits_plans: true,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        let turn = feed(&mut d, [estimate(0), estimate(1)]);
        assert!(turn.sends.is_empty() && turn.blocked);
        assert_eq!(turn.awaits, (Awaits::Plan, 0));
        let mut plan = PlanSample::default();
        plan.header.tick = 0;
        d.offer_side(SideSample::Plan(&Received::Valid(plan)));
        let turn = d.turn(Instant::now());
        assert_eq!(sent(&turn), [Ok(0), Ok(1)], "in order, once the plan is in");
        assert!(!turn.blocked);
        assert_eq!(turn.awaits, (Awaits::Estimate, 2));
    }

    #[test]
    fn lockstep_a_withheld_plan_releases_the_inputs_up_to_the_next_due_plan() {
        let probe = Probe::<false> {
            awaits_plans: true,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        let mut plan = PlanSample::default();
        plan.header.tick = 0;
        d.offer_side(SideSample::Plan(&Received::Valid(plan)));
        assert_eq!(sent(&feed(&mut d, (0..10).map(estimate))).len(), 10);
        // The planner withholds its plan of tick 10: the ticks up to its next one (20) are
        // served, tick 20 waits.
        d.offer_side(SideSample::Plan(&Received::Withheld(marker(10))));
        let turn = feed(&mut d, (10..=20).map(estimate));
        assert_eq!(turn.sends.len(), 10);
        assert_eq!(turn.awaits, (Awaits::Plan, 20));
    }

    #[test]
    fn lockstep_a_stage_with_a_standby_waits_for_the_supervisors_first_control() {
        let mut d = driver(Probe::<true>::default(), ClockMode::Lockstep);
        let turn = feed(&mut d, [estimate(0)]);
        assert!(turn.sends.is_empty());
        assert_eq!(turn.awaits, (Awaits::Control, 0));
        d.offer_control(control(0, 0));
        assert_eq!(sent(&d.turn(Instant::now())), [Ok(0)]);
    }

    #[test]
    fn realtime_never_waits() {
        let probe = Probe::<true> {
            awaits_plans: true,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Realtime);
        assert_eq!(sent(&feed(&mut d, [estimate(0)])), [Ok(0)]);
    }

    #[test]
    fn realtime_the_newest_valid_input_supersedes_the_older_ones() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Realtime);
        let turn = feed(
            &mut d,
            [estimate(3), estimate(4), Received::Withheld(marker(5))],
        );
        assert_eq!(sent(&turn), [Ok(4)]);
        assert_eq!(d.task().stepped.len(), 1);
    }

    #[test]
    fn realtime_an_input_the_task_refuses_neither_steps_nor_supersedes() {
        let probe = Probe::<false> {
            refuses: Some(4),
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Realtime);
        assert_eq!(sent(&feed(&mut d, [estimate(3), estimate(4)])), [Ok(3)]);
    }

    #[test]
    fn realtime_a_superseded_due_input_in_a_drop_window_counts_the_drop_as_carried_out() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Realtime);
        d.offer_fault(order(FaultKind::Drop, 3, 1));
        let turn = feed(&mut d, [estimate(3), estimate(4)]);
        assert_eq!(sent(&turn), [Ok(4)]);
        assert_eq!(d.faults_applied(), 1);
    }

    #[test]
    fn realtime_a_superseded_input_in_the_newer_ones_period_is_no_skip() {
        let probe = Probe::<false> {
            period: 10,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Realtime);
        d.offer_fault(order(FaultKind::Drop, 0, 100));
        // Ticks 21 and 25 share one period: one output serves both, nothing was skipped. (The
        // output of 25 is dropped: that one is applied.)
        let _ = feed(&mut d, [estimate(21), estimate(25)]);
        assert_eq!(d.faults_applied(), 1);
        let _ = feed(&mut d, [estimate(29), estimate(30)]);
        assert_eq!(d.faults_applied(), 2, "30's output dropped, 29 not due");
    }

    #[test]
    fn realtime_a_silence_of_the_input_is_bridged_once_it_lasts_the_tasks_silence() {
        let probe = Probe::<false> {
            silence: Some(Duration::from_millis(3)),
            ..Default::default()
        };
        let start = Instant::now();
        let mut d = driver_from(probe, ClockMode::Realtime, start);
        assert_eq!(d.wait_at_most(), Some(Duration::from_millis(3)));
        assert!(d.turn(start + Duration::from_millis(2)).sends.is_empty());
        let turn = d.turn(start + Duration::from_millis(3));
        assert_eq!(sent(&turn), [Ok(1001)]);
        let Output::Sample(c) = turn.sends[0].output else {
            panic!("a sample")
        };
        assert_eq!(c.header.producer, ME);
    }

    #[test]
    fn realtime_an_input_restarts_the_silence() {
        let probe = Probe::<false> {
            silence: Some(Duration::from_millis(3)),
            ..Default::default()
        };
        let start = Instant::now();
        let mut d = driver_from(probe, ClockMode::Realtime, start);
        d.offer_input(estimate(0));
        assert_eq!(sent(&d.turn(start + Duration::from_millis(2))), [Ok(0)]);
        assert!(d.turn(start + Duration::from_millis(4)).sends.is_empty());
        assert_eq!(sent(&d.turn(start + Duration::from_millis(5))), [Ok(1001)]);
        // A wake-up by a refused input alone is no input: the silence goes on.
        d.offer_input(Received::Rejected(None));
        assert_eq!(sent(&d.turn(start + Duration::from_millis(6))), [Ok(1002)]);
    }

    #[test]
    fn lockstep_never_bridges_a_silence() {
        let probe = Probe::<false> {
            silence: Some(Duration::ZERO),
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        assert_eq!(d.wait_at_most(), None);
        assert!(
            d.turn(Instant::now() + Duration::from_secs(1))
                .sends
                .is_empty()
        );
    }

    #[test]
    fn a_standby_makes_every_output_and_sends_none_until_named() {
        let mut d = standby(ClockMode::Realtime);
        assert!(!d.named());
        let turn = feed(&mut d, [estimate(0)]);
        assert!(turn.sends.is_empty());
        assert_eq!(turn.cycles.len(), 1, "computed all the same");
        d.offer_control(control(1, 0));
        assert!(d.named());
        assert_eq!(sent(&feed(&mut d, [estimate(1)])), [Ok(1)]);
    }

    #[test]
    fn a_lockstep_standby_named_for_a_tick_it_made_sends_that_output_at_the_next_turn() {
        let mut d = standby(ClockMode::Lockstep);
        d.offer_control(control(0, 0));
        assert!(feed(&mut d, [estimate(41), estimate(42)]).sends.is_empty());
        assert!(d.reports_every_cycle(), "a lockstep standby paces the sim");
        // The active one died while the sim waited for tick 42: from 42 on, this one.
        d.offer_control(control(1, 42));
        assert_eq!(sent(&d.turn(Instant::now())), [Ok(42)]);
        assert!(d.turn(Instant::now()).sends.is_empty(), "sent once");
        assert!(!d.reports_every_cycle());
    }

    #[test]
    fn the_step_gets_the_control_in_force_at_its_tick() {
        let mut d = driver(Probe::<true>::default(), ClockMode::Lockstep);
        d.offer_control(control(0, 0));
        let mut later = control(0, 2);
        later.mode = 7;
        d.offer_control(later);
        let _ = feed(&mut d, (0..3).map(estimate));
        let modes: Vec<_> = d.task().stepped.iter().map(|(t, c)| (*t, c.mode)).collect();
        assert_eq!(modes, [(0, 0), (1, 0), (2, 7)]);
    }

    #[test]
    fn a_drop_order_in_lockstep_sends_a_withheld_marker_in_place_of_the_output() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        d.offer_fault(order(FaultKind::Drop, 1, 1));
        let turn = feed(&mut d, (0..3).map(estimate));
        assert_eq!(sent(&turn), [Ok(0), Err(1), Ok(2)]);
        assert_eq!(d.faults_applied(), 1);
    }

    #[test]
    fn a_drop_order_in_realtime_sends_nothing_but_the_output_counts_as_made() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Realtime);
        d.offer_fault(order(FaultKind::Drop, 1, 1));
        let turn = feed(&mut d, [estimate(1)]);
        assert!(turn.sends.is_empty());
        assert_eq!(turn.cycles.len(), 1);
    }

    #[test]
    fn a_corrupt_order_corrupts_the_output_as_its_type_says() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        let mut o = order(FaultKind::Corrupt, 0, 1);
        o.corruption = Corruption::Nan.to_wire();
        d.offer_fault(o);
        let turn = feed(&mut d, [estimate(0)]);
        let Output::Sample(c) = turn.sends[0].output else {
            panic!("a sample")
        };
        assert!(c.torque_nm[0].is_nan());
    }

    #[test]
    fn a_delay_order_holds_the_output() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        d.offer_fault(order(FaultKind::Delay, 0, 1));
        let turn = feed(&mut d, [estimate(0), estimate(1)]);
        let delays: Vec<_> = turn.sends.iter().map(|s| s.delay).collect();
        assert_eq!(delays, [Duration::from_micros(250), Duration::ZERO]);
    }

    #[test]
    fn withheld_markers_go_out_whatever_the_fault_orders() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        d.offer_fault(order(FaultKind::Corrupt, 0, 10));
        d.offer_fault(order(FaultKind::Delay, 0, 10));
        let turn = feed(&mut d, [Received::Withheld(marker(0))]);
        assert_eq!(sent(&turn), [Err(0)]);
        assert_eq!(turn.sends[0].delay, Duration::ZERO);
        assert_eq!(d.faults_applied(), 0);
    }

    #[test]
    fn idle_the_loop_awaits_the_tick_after_the_last_one_its_producer_has_done() {
        let probe = Probe::<false> {
            period: 10,
            ..Default::default()
        };
        let mut d = driver(probe, ClockMode::Lockstep);
        assert_eq!(d.turn(Instant::now()).awaits, (Awaits::Estimate, 0));
        let turn = feed(
            &mut d,
            [estimate(0), estimate(1), Received::Withheld(marker(2))],
        );
        assert_eq!(turn.awaits, (Awaits::Estimate, 3));
    }

    #[test]
    fn a_task_reads_a_side_input_only_while_it_wants_it() {
        let mut probe = Probe::<true> {
            wants_peers: true,
            ..Default::default()
        };
        probe.peers = 0;
        let mut d = Driver::new(
            probe,
            DriverSetup {
                me: ProducerId::new(ProducerKind::Vmc, 1),
                standby: true,
                mode: ClockMode::Realtime,
            },
            Instant::now(),
        );
        assert!(d.wants(SideInput::PeerEstimates));
        assert!(!d.wants(SideInput::GroundTruth));
        d.offer_side(SideSample::PeerEstimate(&StateEstimate::default()));
        assert_eq!(d.task().peers, 1);
        d.offer_control(control(1, 0));
        assert!(
            !d.wants(SideInput::PeerEstimates),
            "named: it has its own state"
        );
    }

    #[test]
    fn a_stage_without_a_standby_ignores_controls_and_sends_every_tick() {
        let mut d = driver(Probe::<false>::default(), ClockMode::Lockstep);
        d.offer_control(control(5, 0));
        assert!(d.named());
        assert_eq!(sent(&feed(&mut d, [estimate(0)])), [Ok(0)]);
        assert_eq!(d.task().stepped[0].1, Control::default());
    }
}
