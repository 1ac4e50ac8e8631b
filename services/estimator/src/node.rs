//! The estimator as a node of the stack: sensor samples in, one estimate per tick out, with what
//! `main.rs` used to hold — the sensor limits, the truth mode's matching, a hot standby's
//! hand-over from the running instance, and the realtime prediction across a missing sample.
//! No IPC: the estimator process and the in-process runner both drive it, so their estimates
//! are the same.

use std::collections::VecDeque;

use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::{
    GroundTruth, Header, ProducerId, Provenance, SensorSample, StateEstimate, estimate_flags,
};

use crate::{Estimator, EstimatorConfig, EstimatorMode, SensorLimits, from_truth};

/// Ground-truth samples kept to match a sensor sample's tick (truth mode).
const TRUTH_WINDOW: usize = 64;
/// The running instance's estimates a standby keeps to hand over from the one of its first
/// tick (lockstep; the gate keeps a standby within 8 ticks of the sim).
const PEER_WINDOW: usize = 64;

/// How a standby goes on from the running instance's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HandOver {
    /// Realtime: from the newest peer estimate it has, at its first sample and after a gap in
    /// its own (a stall).
    Newest,
    /// Lockstep: from the peer's estimate of exactly its first sample's tick (it waits for it,
    /// [`EstimatorNode::awaits_peer`]), so what it goes on from does not depend on when it
    /// read its peer; no gaps (the gate paces the sim on it).
    AtTick,
    /// The instance active at this tick: its own state.
    Never,
}

/// Why a configuration cannot run on a robot.
#[derive(Debug, thiserror::Error)]
#[error(
    "foot_compression_m: {compression_m} m is not less than the robot's foot radius ({radius_m} m)"
)]
pub struct CompressionTooLarge {
    pub compression_m: f64,
    pub radius_m: f64,
}

/// One estimator instance's state between samples.
pub struct EstimatorNode {
    estimator: Estimator,
    mode: EstimatorMode,
    limits: SensorLimits,
    dt_s: f64,
    recent_truth: VecDeque<GroundTruth>,
    out_of_range: u64,
    predicted: u64,
    max_predictions: u64,
    consecutive_predictions: u64,
    last_tick: Option<u64>,
    last_inputs: Provenance,
    resync_after_s: f64,
    last_sample_s: Option<f64>,
    /// The running instance's newest estimates (a standby's view of it).
    peers: VecDeque<StateEstimate>,
    /// A restarted standby sees the active's estimates only from its next publish on, which may
    /// come after its own first sensor sample: it hands over at the first peer estimate it has.
    handed_over: bool,
}

impl EstimatorNode {
    pub fn new(
        cfg: EstimatorConfig,
        robot: &RobotDescription,
        scenario: &Scenario,
    ) -> Result<Self, CompressionTooLarge> {
        if cfg.foot_compression_m >= robot.legs.foot_radius_m {
            return Err(CompressionTooLarge {
                compression_m: cfg.foot_compression_m,
                radius_m: robot.legs.foot_radius_m,
            });
        }
        let dt_s = scenario.sim.dt_s;
        Ok(Self {
            mode: cfg.mode,
            limits: cfg.limits.clone(),
            max_predictions: cfg.max_consecutive_predictions,
            resync_after_s: cfg.standby_resync_after_periods * dt_s,
            dt_s,
            estimator: Estimator::new(cfg, robot, scenario.initial.xy_m),
            recent_truth: VecDeque::with_capacity(TRUTH_WINDOW),
            out_of_range: 0,
            predicted: 0,
            consecutive_predictions: 0,
            last_tick: None,
            last_inputs: Provenance::default(),
            last_sample_s: None,
            peers: VecDeque::with_capacity(PEER_WINDOW),
            handed_over: false,
        })
    }

    pub fn mode(&self) -> EstimatorMode {
        self.mode
    }

    /// Takes in a ground-truth sample (truth mode).
    pub fn offer_truth(&mut self, t: GroundTruth) {
        if self.recent_truth.len() == TRUTH_WINDOW {
            self.recent_truth.pop_front();
        }
        self.recent_truth.push_back(t);
    }

    /// Takes in the running instance's estimate (a standby's view of it).
    pub fn offer_peer(&mut self, e: StateEstimate) {
        if self.peers.len() == PEER_WINDOW {
            self.peers.pop_front();
        }
        self.peers.push_back(e);
    }

    /// Whether it has gone on from a peer's state yet.
    pub fn handed_over(&self) -> bool {
        self.handed_over
    }

    /// Lockstep, a standby: whether it still needs the peer's estimate of `tick` to hand over
    /// from before it can estimate `tick` ([`HandOver::AtTick`]): until one of that tick or a
    /// later one has come (a later one: that tick's was published before this reader was
    /// there; it hands over at the first tick it has both for, and never waits for nothing).
    pub fn awaits_peer(&self, tick: u64) -> bool {
        !self.handed_over && !self.peers.iter().any(|p| p.header.tick >= tick)
    }

    /// The estimate of `sensor`'s tick, handing over from a peer as `handover` says; `None`
    /// when the sample is out of the configured ranges (counted, the state kept) or, in truth
    /// mode, no ground truth has come yet.
    pub fn on_sensor(
        &mut self,
        sensor: &SensorSample,
        handover: HandOver,
    ) -> Option<StateEstimate> {
        if !self.accepts(sensor) {
            return None;
        }
        let tick = sensor.header.tick;
        let t = sensor.header.sim_time_s;
        let peer = match handover {
            // A standby goes on from the active instance's state once it has one and after a
            // gap in its own (a stall): its own would be the scenario's start point, or stale.
            HandOver::Newest => {
                let gap = self
                    .last_sample_s
                    .is_none_or(|l| t - l > self.resync_after_s);
                self.peers.back().filter(|_| gap || !self.handed_over)
            }
            HandOver::AtTick if !self.handed_over => {
                self.peers.iter().find(|p| p.header.tick == tick)
            }
            HandOver::AtTick | HandOver::Never => None,
        };
        if let Some(p) = peer.copied() {
            tracing::info!(
                "estimator: goes on from instance {}'s estimate of tick {} at tick {tick}",
                p.header.producer.instance,
                p.header.tick
            );
            self.estimator.hand_over(&p);
            self.handed_over = true;
        }
        self.last_sample_s = Some(t);
        let mut e = if self.mode == EstimatorMode::Truth {
            let contact = self.estimator.contacts(sensor, self.dt_s);
            let matched = self
                .recent_truth
                .iter()
                .rev()
                .find(|t| t.header.tick == tick);
            let reference = matched.or(self.recent_truth.back())?;
            let mut e = from_truth(sensor, reference, contact);
            if matched.is_none() {
                e.flags |= estimate_flags::PREDICTED;
            }
            e
        } else {
            self.estimator.update(sensor)
        };
        let inputs = Provenance {
            sensor_tick: tick,
            sensor_stamp_ns: sensor.header.stamp_ns,
            ..Default::default()
        };
        e.header = Header::new(tick, t, ProducerId::default(), inputs);
        self.last_tick = Some(tick);
        self.last_inputs = inputs;
        self.consecutive_predictions = 0;
        Some(e)
    }

    /// Whether `sensor` is within the configured ranges (a refusal is counted).
    pub fn accepts(&mut self, sensor: &SensorSample) -> bool {
        let ok = self.limits.accepts(sensor);
        if !ok {
            self.out_of_range += 1;
        }
        ok
    }

    /// Realtime, a sensor sample missing: the estimate of the next tick predicted from the last
    /// one, flagged [`estimate_flags::PREDICTED`] (at most `max_consecutive_predictions` in a
    /// row; then the estimator waits, the sensors are gone).
    pub fn predict(&mut self) -> Option<StateEstimate> {
        let tick = self.last_tick?;
        if !self.can_bridge() {
            return None;
        }
        let mut e = self.estimator.predict(self.dt_s)?;
        self.predicted += 1;
        self.consecutive_predictions += 1;
        // A prediction is computed from the last sensor sample: its provenance is that
        // sample's, so downstream latencies stay honest.
        e.header = Header::new(
            tick + 1,
            e.header.sim_time_s,
            ProducerId::default(),
            self.last_inputs,
        );
        e.flags |= estimate_flags::PREDICTED;
        self.last_tick = Some(tick + 1);
        Some(e)
    }

    /// Whether a missing sample would be bridged by a prediction now.
    pub fn can_bridge(&self) -> bool {
        self.last_tick.is_some() && self.consecutive_predictions < self.max_predictions
    }

    /// Sensor samples refused for their ranges so far.
    pub fn out_of_range(&self) -> u64 {
        self.out_of_range
    }

    /// Predictions made so far.
    pub fn predicted(&self) -> u64 {
        self.predicted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(mode: &str) -> (EstimatorNode, SensorSample) {
        let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
        let robot = RobotDescription::load(&root.join("configs/robots/a1.ron")).unwrap();
        let scenario = Scenario::load(&root.join("configs/scenarios/stand.ron")).unwrap();
        let mut cfg =
            EstimatorConfig::load(&root.join("configs/controllers/estimator.ron")).unwrap();
        cfg.mode = match mode {
            "truth" => EstimatorMode::Truth,
            _ => EstimatorMode::Kalman,
        };
        let mut s = SensorSample::default();
        s.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
        s.joints.position_rad = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
        (EstimatorNode::new(cfg, &robot, &scenario).unwrap(), s)
    }

    #[test]
    fn an_out_of_range_sample_gives_no_estimate_and_is_counted() {
        let (mut n, mut s) = node("kalman");
        assert!(n.on_sensor(&s, HandOver::Never).is_some());
        s.header.tick = 1;
        s.imu.angular_velocity_rad_s[0] = 1e6;
        assert!(n.on_sensor(&s, HandOver::Never).is_none());
        assert_eq!(n.out_of_range(), 1);
    }

    #[test]
    fn a_missing_sample_is_bridged_by_a_prediction_of_the_next_tick() {
        let (mut n, mut s) = node("kalman");
        assert!(n.predict().is_none(), "nothing to predict from yet");
        s.header.tick = 7;
        s.header.sim_time_s = 0.007;
        s.header.stamp_ns = 123;
        n.on_sensor(&s, HandOver::Never).unwrap();
        let p = n.predict().unwrap();
        assert_eq!(p.header.tick, 8);
        assert_ne!(p.flags & estimate_flags::PREDICTED, 0);
        // Its provenance is the last real sample's.
        assert_eq!(p.header.inputs.sensor_stamp_ns, 123);
        assert_eq!(n.predicted(), 1);
    }

    #[test]
    fn a_standby_goes_on_from_the_running_instance() {
        let (mut n, mut s) = node("kalman");
        n.offer_peer(StateEstimate {
            position_m: [3.0, -1.0, 0.3],
            ..Default::default()
        });
        s.header.sim_time_s = 0.001;
        let e = n.on_sensor(&s, HandOver::Newest).unwrap();
        assert!((e.position_m[0] - 3.0).abs() < 0.01, "{:?}", e.position_m);
        assert!((e.position_m[1] + 1.0).abs() < 0.01, "{:?}", e.position_m);
    }

    #[test]
    fn the_truth_mode_waits_for_a_ground_truth_and_flags_an_unmatched_one() {
        let (mut n, mut s) = node("truth");
        s.header.tick = 5;
        assert!(n.on_sensor(&s, HandOver::Never).is_none());
        let mut t = GroundTruth::default();
        t.header.tick = 4;
        t.trunk_orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
        n.offer_truth(t);
        let e = n.on_sensor(&s, HandOver::Never).unwrap();
        assert_ne!(e.flags & estimate_flags::PREDICTED, 0);
    }
}
