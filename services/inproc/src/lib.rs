//! The in-process executor: a [`Source`] and the estimator, planner and VMC [`Task`]s in one
//! process, in lockstep. Each tick goes as the processes' lockstep orders it — the source's
//! ground truth, terrain patch and sensors; the estimate; the plan when one is due; the
//! command; the step — through the same [`Driver`]s and the same command picker, so its
//! trace is the processes' byte for byte (tests/tests/lockstep.rs). Samples are stamped as a
//! transport would and handed to an observer (the recorder) in the order they are sent.
//!
//! No transport means no faults, standbys or swaps: a task that would wait in lockstep for
//! something only another process could send is an error naming what it waits for, never a
//! hang.

pub mod launch;

use std::time::Instant;

use anyhow::{Result, bail};
use node::commands::CommandPicker;
use node::{Driver, DriverSetup, Output, Received, Setup, SideInput, SideSample, Source, Task};
use shm_types::{
    Control, GroundTruth, Header, JointCommand, PlanSample, ProcessState, ProcessStatus,
    ProducerId, ProducerKind, Provenance, SensorSample, StateEstimate, TerrainPatch, WireEnum,
    header_flags, monotonic_ns,
};

/// A sample the loop sent, for the observer.
#[allow(clippy::large_enum_variant)] // by value into a batch: no allocation per sample
#[derive(Clone, Debug)]
pub enum Sample {
    Truth(GroundTruth),
    Patch(Box<TerrainPatch>),
    Sensors(SensorSample),
    Estimate(StateEstimate),
    Plan(PlanSample),
    Command(JointCommand),
    Status(ProcessStatus),
}

/// One stage's cycles and compute time, reported at the end as its process's last heartbeat
/// would.
#[derive(Default)]
struct Stage {
    cycles: u64,
    total_ns: u64,
    max_ns: u64,
}

impl Stage {
    fn add(&mut self, ns: u64) {
        self.cycles += 1;
        self.total_ns += ns;
        self.max_ns = self.max_ns.max(ns);
    }

    fn add_turn<O>(&mut self, turn: &node::Turn<O>) {
        for c in &turn.cycles {
            self.add(c.compute_ns);
        }
    }

    fn status(&self, kind: ProducerKind, rejected: u64, late: u64) -> ProcessStatus {
        let mut s = ProcessStatus {
            state: ProcessState::Stopping.to_wire(),
            pid: u64::from(std::process::id()),
            cycles: self.cycles,
            rejected_samples: rejected,
            late_samples: late,
            max_compute_ns: self.max_ns,
            total_compute_ns: self.total_ns,
            ..Default::default()
        };
        s.header = Header::new(0, 0.0, ProducerId::new(kind, 0), Provenance::default());
        s
    }
}

/// What a run in one process counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Commands the VMC sent.
    pub commands: u64,
}

/// Stamps a sample as a transport does at send.
fn stamped<T: shm_types::Sample>(mut sample: T) -> T {
    sample.header_mut().stamp_ns = monotonic_ns();
    sample
}

/// What a lockstep output is to its readers: a sample, or a withheld marker.
fn received<T: shm_types::Sample>(out: &Output<T>) -> Received<T> {
    match out {
        Output::Sample(s) => Received::Valid(*s),
        Output::Withheld(h) => Received::Withheld(Header {
            flags: h.flags | header_flags::WITHHELD,
            ..*h
        }),
    }
}

/// The stack in one process.
pub struct Stack<S, E, P, V>
where
    S: Source,
    E: Task<Input = SensorSample, Output = StateEstimate>,
    P: Task<Input = StateEstimate, Output = PlanSample>,
    V: Task<Input = StateEstimate, Output = JointCommand>,
{
    source: S,
    estimator: Driver<E>,
    planner: Option<Driver<P>>,
    vmc: Driver<V>,
    picker: CommandPicker,
}

fn driver<T: Task>(task: T, control: Control) -> Driver<T> {
    let setup = DriverSetup {
        me: ProducerId::new(T::KIND, 0),
        standby: false,
        mode: node::ClockMode::Lockstep,
    };
    let mut d = Driver::new(task, setup, Instant::now());
    // The control a multi-process run's supervisor publishes before anything starts.
    d.offer_control(control);
    d
}

impl<S, E, P, V> Stack<S, E, P, V>
where
    S: Source,
    E: Task<Input = SensorSample, Output = StateEstimate>,
    P: Task<Input = StateEstimate, Output = PlanSample>,
    V: Task<Input = StateEstimate, Output = JointCommand>,
{
    /// The stack on `setup`'s run (lockstep, instance 0), without a planner if `planner` is
    /// `None` (the VMC stands).
    pub fn open(
        setup: &Setup,
        estimator: E::Config,
        planner: Option<P::Config>,
        vmc: V::Config,
    ) -> Result<Self> {
        let mut control = Control::default();
        control.set_down(ProducerKind::Planner, planner.is_none());
        let source = S::open(setup)?;
        let picker = CommandPicker::new(source.torque_limits_nm());
        Ok(Self {
            estimator: driver(E::open(estimator, setup)?, control),
            planner: match planner {
                Some(c) => Some(driver(P::open(c, setup)?, control)),
                None => None,
            },
            vmc: driver(V::open(vmc, setup)?, control),
            source,
            picker,
        })
    }

    /// Runs the scenario to its last tick, handing every sample to `observe` as it is sent and
    /// each stage's last heartbeat at the end.
    pub fn run(&mut self, mut observe: impl FnMut(Sample)) -> Result<Counts> {
        let mut stages: [Stage; 4] = Default::default();
        let [sim_stage, est_stage, plan_stage, vmc_stage] = &mut stages;
        let (mut counts, mut late) = (Counts::default(), 0u64);
        loop {
            let k = self.source.tick();
            let samples = self.source.samples()?;
            let truth = stamped(samples.truth);
            observe(Sample::Truth(truth));
            if self.estimator.wants(SideInput::GroundTruth) {
                self.estimator.offer_side(SideSample::GroundTruth(&truth));
            }
            if let Some(patch) = samples.patch {
                let patch = Box::new(stamped(*patch));
                if let Some(p) = self
                    .planner
                    .as_mut()
                    .filter(|p| p.wants(SideInput::TerrainPatch))
                {
                    p.offer_side(SideSample::TerrainPatch(&patch));
                }
                observe(Sample::Patch(patch));
            }
            let sensors = stamped(samples.sensors);
            observe(Sample::Sensors(sensors));

            self.estimator.offer_input(Received::Valid(sensors));
            let turn = self.estimator.turn(Instant::now());
            est_stage.add_turn(&turn);
            refuse_a_wait(&turn, "estimator")?;
            for send in turn.sends {
                let out = match send.output {
                    Output::Sample(e) => {
                        let e = stamped(e);
                        observe(Sample::Estimate(e));
                        if self.estimator.wants(SideInput::PeerEstimates) {
                            self.estimator.offer_side(SideSample::PeerEstimate(&e));
                        }
                        Output::Sample(e)
                    }
                    withheld => withheld,
                };
                let estimate = received(&out);
                if let Some(p) = self.planner.as_mut() {
                    p.offer_input(estimate);
                    let turn = p.turn(Instant::now());
                    plan_stage.add_turn(&turn);
                    refuse_a_wait(&turn, "planner")?;
                    for send in turn.sends {
                        let plan = match send.output {
                            Output::Sample(p) => {
                                let p = stamped(p);
                                observe(Sample::Plan(p));
                                Output::Sample(p)
                            }
                            withheld => withheld,
                        };
                        self.vmc.offer_side(SideSample::Plan(&received(&plan)));
                    }
                }
                self.vmc.offer_input(estimate);
            }
            let turn = self.vmc.turn(Instant::now());
            vmc_stage.add_turn(&turn);
            refuse_a_wait(&turn, "vmc")?;
            let mut commands = Vec::new();
            for send in turn.sends {
                let command = match send.output {
                    Output::Sample(c) => {
                        let c = stamped(c);
                        observe(Sample::Command(c));
                        counts.commands += 1;
                        Output::Sample(c)
                    }
                    withheld => withheld,
                };
                commands.push(received(&command));
            }
            // The stack computes the last tick's command too (the source ends before applying
            // it).
            if k >= self.source.last_tick() {
                break;
            }
            let fresh = self.picker.for_tick(k, 0, commands).command;
            if fresh.is_none() {
                late += 1;
            }
            sim_stage.add(self.source.step(node::Command {
                fresh,
                late: None,
                step_at_ns: monotonic_ns(),
            }));
        }
        let rejected = self.picker.over_limit() + self.picker.not_active();
        observe(Sample::Status(sim_stage.status(
            ProducerKind::Sim,
            rejected,
            late,
        )));
        let e = self.estimator.task();
        observe(Sample::Status(est_stage.status(
            ProducerKind::Estimator,
            e.rejected(),
            e.late(),
        )));
        let v = self.vmc.task();
        observe(Sample::Status(vmc_stage.status(
            ProducerKind::Vmc,
            v.rejected(),
            v.late(),
        )));
        if let Some(p) = &self.planner {
            let p = p.task();
            observe(Sample::Status(plan_stage.status(
                ProducerKind::Planner,
                p.rejected(),
                p.late(),
            )));
        }
        Ok(counts)
    }
}

/// In one process nothing else can come: a stage waiting in lockstep is an error.
fn refuse_a_wait<O>(turn: &node::Turn<O>, stage: &str) -> Result<()> {
    if turn.blocked {
        let (awaits, tick) = turn.awaits;
        bail!(
            "the {stage} waits for {} at tick {tick}, which nothing in one process sends",
            awaits.service()
        );
    }
    Ok(())
}
