//! A processing node of the stack as the executors see it: a [`Task`] says what wakes it, how
//! often it is due, which side inputs it reads, and what it makes of one input. It knows no
//! transport: the executor opens its ports, delivers its side inputs ([`Task::offer`]) and
//! carries out what the [`crate::Driver`] decides.
//!
//! A planner written outside the project is a `Task` and a one-line `main`
//! (`examples/cruise_planner/`).

use std::path::Path;

use anyhow::Result;
use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::{
    Awaits, Control, Corrupt, GroundTruth, OperatorCommand, PlanSample, ProducerKind, Sample,
    ServiceNames, StateEstimate, TerrainPatch,
};

use crate::{ClockMode, ConfigFacts, Due, Received};

/// A processing node of the stack: woken by each sample of its input (its role's in the
/// contract's graph, [`ServiceNames::input_of`]), it answers the due ones with one output each.
pub trait Task: Sized {
    /// Its config file's contents, loaded and checked.
    type Config;
    /// The sample that wakes it.
    type Input: Sample;
    /// What it publishes; a fault order corrupts it as its type defines.
    type Output: Sample + Corrupt;
    /// What it is on the bus (its role).
    const KIND: ProducerKind;
    /// A stage that can run a hot standby: the instance a `Control` names active for it. The
    /// driver then takes the supervisor's controls, hands the one in force to `awaits` and
    /// `step`, and sends only the ticks this instance is active for ([`crate::Standby`]).
    const ACTIVE_OF: Option<fn(&Control) -> u32> = None;

    /// Loads and checks `path` (errors name the file, line, column and field).
    fn load(path: &Path) -> Result<Self::Config>;
    /// What the supervisor learns of the config (`--check-config`).
    fn facts(config: &Self::Config) -> ConfigFacts;
    /// The task, from its config and the run.
    fn open(config: Self::Config, setup: &Setup) -> Result<Self>;

    /// Whether it reads `side` now; `named`: the newest control names this instance active.
    /// A side input that wakes the loop ([`SideInput::wakes`]) is asked once, at open; the
    /// others at every wake-up (a standby reads its peers only while it needs them).
    fn wants(&self, _side: SideInput, _named: bool) -> bool {
        false
    }
    /// A sample of a side input it wants, in arrival order, before the wake-up's inputs are
    /// stepped ([`SideInput::after_inputs`] says which are taken in after them).
    fn offer(&mut self, _side: SideSample<'_>) {}
    /// Ticks between two outputs: an input is due an output at a multiple of it (or at once
    /// after a start mid-period).
    fn period_ticks(&self) -> u64 {
        1
    }
    /// Realtime: whether to take this valid input at all (the newest one taken is stepped).
    fn accepts(&mut self, _input: &Self::Input) -> bool {
        true
    }
    /// Realtime: after this long without a valid input, [`Task::on_silence`] is asked.
    fn silence(&self) -> Option<std::time::Duration> {
        None
    }
    /// Realtime: an output that bridges a silence of the input (the estimator predicts).
    fn on_silence(&mut self) -> Option<Self::Output> {
        None
    }
    /// Inputs it refused itself so far, beside those the ports refused (the heartbeat's
    /// `rejected_samples`).
    fn rejected(&self) -> u64 {
        0
    }
    /// Lockstep: what the output of `tick` still needs besides its input (the VMC: the plan
    /// due at that tick), `None` once it is in. The executor waits, delivering the side
    /// inputs, and says what for in its heartbeat ([`shm_types::ProcessStatus::awaits`]).
    fn awaits(&mut self, _tick: u64, _control: &Control) -> Option<Awaits> {
        None
    }
    /// The output for `input`, due at `due.tick`; its header's tick, time and inputs are the
    /// task's, the rest is the driver's and the transport's. `None`: nothing usable for this
    /// tick (lockstep: a withheld marker goes out).
    fn step(&mut self, input: &Self::Input, due: Due) -> Option<Self::Output>;
    /// The compute time of up to two stages of the last step timed apart (the leg test's two
    /// laws), ns: the heartbeat's `stage_*_compute_ns`.
    fn stage_ns(&self) -> Option<[u64; 2]> {
        None
    }
    /// Inputs it found too old to use so far (the heartbeat's `late_samples`).
    fn late(&self) -> u64 {
        0
    }
}

/// What a task is opened with: the run, and which instance of its stage it is.
#[derive(Clone, Copy, Debug)]
pub struct Setup<'a> {
    pub robot: &'a RobotDescription,
    /// Where the robot came from (for errors).
    pub robot_path: &'a Path,
    pub scenario: &'a Scenario,
    pub scenario_path: &'a Path,
    /// The run's domain, for a process of a run (a task that reaches beyond its process keys
    /// its traffic by it: the remote task's Zenoh keys); `None` in one process or a replay.
    pub domain: Option<&'a str>,
    pub mode: ClockMode,
    pub instance: u32,
    /// Started as a hot standby (`--standby`).
    pub standby: bool,
}

impl Setup<'_> {
    /// Ticks in `period_s` of this run's simulation (at least one).
    pub fn ticks(&self, period_s: f64) -> u64 {
        ((period_s / self.scenario.sim.dt_s).round() as u64).max(1)
    }

    pub fn lockstep(&self) -> bool {
        self.mode == ClockMode::Lockstep
    }
}

/// A stream a task reads beside its input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SideInput {
    /// The sim's ground truth, every valid sample in order (the estimator's truth mode).
    GroundTruth,
    /// The sim's terrain patch, the newest valid one (the planner).
    TerrainPatch,
    /// The planner's plans, every one in order, lockstep's withheld markers and refused plans
    /// included (the VMC waits for the plan due at a tick).
    Plans,
    /// The estimates of the stage's instances, every valid one (a standby's view of the
    /// active one; its own come too).
    PeerEstimates,
    /// The operator's commands, every valid one in order (the planner, in runs whose launch
    /// file takes them).
    Operator,
}

impl SideInput {
    pub const ALL: [SideInput; 5] = [
        SideInput::GroundTruth,
        SideInput::TerrainPatch,
        SideInput::Plans,
        SideInput::PeerEstimates,
        SideInput::Operator,
    ];

    /// Who publishes it (samples from any other kind of producer are refused).
    pub fn producer(self) -> ProducerKind {
        match self {
            SideInput::GroundTruth | SideInput::TerrainPatch => ProducerKind::Sim,
            SideInput::Plans => ProducerKind::Planner,
            SideInput::PeerEstimates => ProducerKind::Estimator,
            SideInput::Operator => ProducerKind::Supervisor,
        }
    }

    /// Its service in the run's domain.
    pub fn service(self, names: &ServiceNames) -> String {
        match self {
            SideInput::GroundTruth => names.ground_truth(),
            SideInput::TerrainPatch => names.terrain_patch(),
            SideInput::Plans => names.plan(),
            SideInput::PeerEstimates => names.estimate(),
            SideInput::Operator => names.operator(),
        }
    }

    /// Whether its samples wake the loop (a lockstep wait may be for them).
    pub fn wakes(self) -> bool {
        matches!(self, SideInput::GroundTruth | SideInput::Plans)
    }

    /// Whether only its newest sample matters (older ones pending are dropped unread).
    pub fn newest_only(self) -> bool {
        self == SideInput::TerrainPatch
    }

    /// Whether its refused samples and lockstep markers are handed over too (else only
    /// valid samples are).
    pub fn every_verdict(self) -> bool {
        self == SideInput::Plans
    }

    /// Whether it is taken in after the wake-up's inputs (before they are stepped): a sample
    /// published before an input was sent is then there by that input's step, whatever the
    /// timing. The operator's commands: the supervisor publishes one for tick k before it
    /// releases tick k, so in lockstep the plan of k has it in every run.
    pub fn after_inputs(self) -> bool {
        self == SideInput::Operator
    }
}

/// One sample of a side input, as delivered.
#[derive(Clone, Copy, Debug)]
pub enum SideSample<'a> {
    GroundTruth(&'a GroundTruth),
    TerrainPatch(&'a TerrainPatch),
    Plan(&'a Received<PlanSample>),
    PeerEstimate(&'a StateEstimate),
    Operator(&'a OperatorCommand),
}

impl SideSample<'_> {
    /// The side input it is a sample of.
    pub fn input(&self) -> SideInput {
        match self {
            SideSample::GroundTruth(_) => SideInput::GroundTruth,
            SideSample::TerrainPatch(_) => SideInput::TerrainPatch,
            SideSample::Plan(_) => SideInput::Plans,
            SideSample::PeerEstimate(_) => SideInput::PeerEstimates,
            SideSample::Operator(_) => SideInput::Operator,
        }
    }
}
