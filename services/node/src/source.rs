//! The stage that owns the clock (the sim, or a robot's hardware driver) as the executors see
//! it: a [`Source`] makes the samples of its tick and steps with the tick's command. No
//! transport: the executor sends the samples in [`TickSamples`]' order and picks the command
//! ([`crate::commands::CommandPicker`]); in lockstep it waits for the supervisor's clock gate
//! and for the tick's command, in real time it keeps a wall-clock schedule.

use anyhow::Result;
use shm_types::{GroundTruth, NUM_JOINTS, SensorSample, TerrainPatch};

use crate::Setup;
use crate::commands::Torques;

/// The tick's command as the source applies it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// The command of this tick and its publish stamp; none: it did not come (in time).
    pub fresh: Option<(Torques, u64)>,
    /// Real time only: the newest command that came after its own tick (a live but late
    /// controller), at most `hold_ticks` old.
    pub late: Option<Torques>,
    /// CLOCK_MONOTONIC when the step began, ns.
    pub step_at_ns: u64,
}

/// The samples of one tick, in the order they go out: the ground truth (what the recorder and
/// the truth-mode estimator read), the terrain patch when one is due, then the sensors that
/// wake the estimator. Headers carry the tick, the sim time, the producer and the compute
/// time; the transport stamps them.
#[derive(Clone, Debug)]
pub struct TickSamples {
    pub truth: GroundTruth,
    pub patch: Option<Box<TerrainPatch>>,
    pub sensors: SensorSample,
}

/// The stage that owns the clock.
pub trait Source: Sized {
    /// Opens it on the run (instance 0, never a standby).
    fn open(setup: &Setup) -> Result<Self>;
    /// The tick about to be sent, and its sim time, s.
    fn tick(&self) -> u64;
    fn time_s(&self) -> f64;
    /// The run's last tick: once it is sent the source has finished.
    fn last_tick(&self) -> u64;
    /// The drives' torque limit, N·m: a command beyond it is refused.
    fn torque_limits_nm(&self) -> [f64; NUM_JOINTS];
    /// How old a late command may be to be applied, ticks (the watchdog's window).
    fn hold_ticks(&self) -> u64;
    /// The samples of the current tick; an error: the world cannot go on (its engine died).
    fn samples(&mut self) -> Result<TickSamples>;
    /// Steps with the tick's command; the compute time of the cycle, ns.
    fn step(&mut self, command: Command) -> u64;
}
