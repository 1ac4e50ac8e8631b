//! The estimator as a stage of the stack ([`node::Task`]): on each sensor sample, the estimate
//! of its tick ([`EstimatorNode`]); the truth mode reads the ground truth, a hot standby the
//! active instance's estimates until it has handed over; in realtime a missing sample is
//! bridged by a prediction. No transport: the executors deliver its inputs.

use std::path::Path;
use std::time::Duration;

use anyhow::Result;
use node::{ConfigFacts, Due, Setup, SideInput, SideSample, Task};
use shm_types::{Awaits, Control, ProducerKind, SensorSample, StateEstimate};

use crate::{EstimatorConfig, EstimatorMode, EstimatorNode, HandOver};

/// The estimator stage.
pub struct EstimatorTask {
    node: EstimatorNode,
    instance: u32,
    missing_after: Duration,
    lockstep: bool,
}

impl EstimatorTask {
    /// How this instance goes on from the active one's state at `control`'s tick.
    fn handover(&self, control: &Control) -> HandOver {
        match (self.lockstep, control.active_estimator == self.instance) {
            (false, _) => HandOver::Newest,
            (true, true) => HandOver::Never,
            (true, false) => HandOver::AtTick,
        }
    }
}

impl Task for EstimatorTask {
    type Config = EstimatorConfig;
    type Input = SensorSample;
    type Output = StateEstimate;
    const KIND: ProducerKind = ProducerKind::Estimator;
    const ACTIVE_OF: Option<fn(&Control) -> u32> = Some(|c| c.active_estimator);

    fn load(path: &Path) -> Result<EstimatorConfig> {
        Ok(EstimatorConfig::load(path)?)
    }
    /// The mode goes in the run's summary.
    fn facts(cfg: &EstimatorConfig) -> ConfigFacts {
        ConfigFacts {
            estimator_mode: Some(cfg.mode.name().to_owned()),
            ..Default::default()
        }
    }
    fn open(cfg: EstimatorConfig, setup: &Setup) -> Result<Self> {
        let missing_after = cfg.missing_after_periods * setup.scenario.sim.dt_s;
        let node = EstimatorNode::new(cfg, setup.robot, setup.scenario)
            .map_err(|e| anyhow::anyhow!("{e} (robot {})", setup.robot_path.display()))?;
        Ok(Self {
            node,
            instance: setup.instance,
            missing_after: Duration::from_secs_f64(missing_after),
            lockstep: setup.lockstep(),
        })
    }
    /// The truth mode reads the ground truth. The active instance's estimates are read until
    /// the hand-over in lockstep, named or not (the tick it hands over at is the one in force,
    /// not the newest control's); in realtime while not named.
    fn wants(&self, side: SideInput, named: bool) -> bool {
        match side {
            SideInput::GroundTruth => self.node.mode() == EstimatorMode::Truth,
            SideInput::PeerEstimates if self.lockstep => !self.node.handed_over(),
            SideInput::PeerEstimates => !named,
            _ => false,
        }
    }
    fn offer(&mut self, side: SideSample<'_>) {
        match side {
            SideSample::GroundTruth(t) => self.node.offer_truth(*t),
            SideSample::PeerEstimate(e) if e.header.producer.instance != self.instance => {
                self.node.offer_peer(*e);
            }
            _ => {}
        }
    }
    fn accepts(&mut self, s: &SensorSample) -> bool {
        self.node.accepts(s)
    }
    /// Lockstep, a standby: the active instance's estimate of its first tick, to hand over
    /// from.
    fn awaits(&mut self, tick: u64, control: &Control) -> Option<Awaits> {
        (self.handover(control) == HandOver::AtTick && self.node.awaits_peer(tick))
            .then_some(Awaits::Estimate)
    }
    fn step(&mut self, s: &SensorSample, due: Due) -> Option<StateEstimate> {
        let handover = self.handover(&due.control);
        self.node.on_sensor(s, handover)
    }
    fn silence(&self) -> Option<Duration> {
        self.node.can_bridge().then_some(self.missing_after)
    }
    fn on_silence(&mut self) -> Option<StateEstimate> {
        self.node.predict()
    }
    fn rejected(&self) -> u64 {
        self.node.out_of_range()
    }
    fn late(&self) -> u64 {
        self.node.predicted()
    }
}
