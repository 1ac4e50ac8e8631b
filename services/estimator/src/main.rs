//! `estimator`: turns each sensor sample into a state estimate for the planner and the VMC
//! ([`estimator::EstimatorNode`]), on the runtime's loop ([`runtime::Task`]). In realtime a
//! missing sample is bridged by a prediction flagged as such; in lockstep every tick gets an
//! output (a withheld marker when its sample was unusable). With `--standby` it is a hot
//! standby: it estimates from every sample, having taken the active instance's state over, and
//! publishes once the supervisor's `Control` names it the active estimator.

use std::path::Path;
use std::time::Duration;

use anyhow::Result;
use estimator::{EstimatorConfig, EstimatorMode, EstimatorNode, HandOver};
use robot_model::RobotDescription;
use runtime::{ClockMode, ConfigFacts, Due, Inbox, Received, Setup, Side, Task};
use shm_types::{Awaits, Control, GroundTruth, ProducerKind, SensorSample, StateEstimate};

struct Estimator {
    node: EstimatorNode,
    /// The truth mode's ground truth.
    truth: Option<Side<GroundTruth>>,
    /// A standby's view of the active instance's estimates (open only while it is one).
    peers: Option<Inbox<StateEstimate>>,
    instance: u32,
    missing_after: Duration,
    lockstep: bool,
}

impl Estimator {
    /// How this instance goes on from the active one's state at `control`'s tick.
    fn handover(&self, control: &Control) -> HandOver {
        match (self.lockstep, control.active_estimator == self.instance) {
            (false, _) => HandOver::Newest,
            (true, true) => HandOver::Never,
            (true, false) => HandOver::AtTick,
        }
    }
}

impl Task for Estimator {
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
        let robot = RobotDescription::load(&setup.args.robot)?;
        let missing_after = cfg.missing_after_periods * setup.scenario.sim.dt_s;
        let node = EstimatorNode::new(cfg, &robot, setup.scenario)
            .map_err(|e| anyhow::anyhow!("{e} (robot {})", setup.args.robot.display()))?;
        // The truth mode only: a subscriber maps the ground truth's large segment.
        let truth = match node.mode() {
            EstimatorMode::Truth => {
                Some(setup.side(&setup.names().ground_truth(), ProducerKind::Sim)?)
            }
            _ => None,
        };
        // A standby reads the active instance's estimates from before it reports ready: in
        // lockstep it hands over from the one of its first tick, which the active one
        // publishes once the supervisor has seen this one ready and let the sim go on.
        let peers = match setup.standby {
            true => Some(setup.inbox(&setup.names().estimate(), ProducerKind::Estimator)?),
            false => None,
        };
        Ok(Self {
            node,
            truth,
            peers,
            instance: setup.args.instance,
            missing_after: Duration::from_secs_f64(missing_after),
            lockstep: setup.args.mode == ClockMode::Lockstep,
        })
    }
    fn standby(&mut self, setup: &Setup, named: bool) -> Result<()> {
        // Lockstep: the peer's estimates are read until the hand-over, named or not (the tick it
        // hands over at is the one in force, not the newest control's).
        let needed = match self.lockstep {
            true => !self.node.handed_over(),
            false => !named,
        };
        if !needed {
            self.peers = None;
            return Ok(());
        }
        let peers = match self.peers.take() {
            Some(p) => p,
            None => setup.inbox(&setup.names().estimate(), ProducerKind::Estimator)?,
        };
        while let Some(r) = peers.receive()? {
            if let Received::Valid(e) = r
                && e.header.producer.instance != self.instance
            {
                self.node.offer_peer(e);
            }
        }
        self.peers = Some(peers);
        Ok(())
    }
    fn poll(&mut self) -> Result<()> {
        if let Some(t) = &self.truth {
            while let Some(r) = t.receive()? {
                if let Received::Valid(g) = r {
                    self.node.offer_truth(g);
                }
            }
        }
        Ok(())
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

fn main() -> std::process::ExitCode {
    runtime::task::main::<Estimator>()
}
