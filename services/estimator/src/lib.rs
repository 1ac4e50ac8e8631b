//! Trunk state estimation, without IPC (§III-B-4: position "by a back-calculation of foot
//! position", attitude "via an on-body IMU").
//!
//! Modes: [`EstimatorMode::Kalman`] (default) fuses the stance feet's kinematics with the IMU's
//! acceleration in a linear Kalman filter ([`kalman`]); [`EstimatorMode::Kinematic`] is the
//! paper's back-calculation alone; [`EstimatorMode::Truth`] passes the simulator's ground truth
//! through, for debugging and comparison only. Attitude and angular rate come from the IMU in
//! every mode but `Truth`; contacts from the foot force sensors with hysteresis.

pub mod kalman;
pub mod node;
pub mod task;

use std::path::Path;

use config_io::{ConfigError, Invalid, Validate, check};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use robot_model::{Kinematics, RobotDescription};
use serde::Deserialize;
use shm_types::{GroundTruth, Leg, NUM_LEGS, SensorSample, StateEstimate, estimate_flags};

pub use self::node::{EstimatorNode, HandOver};
pub use kalman::{Kalman, KalmanNoise, LegMeasurement};
pub use task::EstimatorTask;

use shm_types::GRAVITY_MPS2;

/// Where the estimate comes from.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum EstimatorMode {
    /// Linear Kalman filter: kinematics of the stance feet + IMU acceleration.
    Kalman,
    /// The paper's back-calculation from the stance feet alone.
    Kinematic,
    /// The simulator's ground truth, passed through (debugging only).
    Truth,
}

impl EstimatorMode {
    pub fn name(self) -> &'static str {
        match self {
            EstimatorMode::Kalman => "kalman",
            EstimatorMode::Kinematic => "kinematic",
            EstimatorMode::Truth => "truth",
        }
    }
}

/// Plausible ranges of sensor values; a sample outside them is rejected.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorLimits {
    pub joint_position_rad: f64,
    pub joint_velocity_rad_s: f64,
    pub gyro_rad_s: f64,
    pub accel_mps2: f64,
    pub foot_force_n: f64,
    /// Allowed deviation of the IMU quaternion's norm from 1.
    pub quaternion_norm_tolerance: f64,
}

/// `configs/controllers/estimator.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    pub mode: EstimatorMode,
    /// Contact is detected when a foot's force rises above this, N.
    pub contact_on_n: f64,
    /// Contact is released when a foot's force falls below this, N.
    pub contact_off_n: f64,
    pub kalman: KalmanNoise,
    pub limits: SensorLimits,
    /// Realtime: without a sensor sample for this many periods the estimate is predicted.
    pub missing_after_periods: f64,
    /// At most this many predictions in a row; then the estimator waits (the sensors are gone).
    pub max_consecutive_predictions: u64,
    /// How much closer to the ground a loaded foot's centre is than its radius (a rubber foot's
    /// compression; the simulator's contact penetration), m: a stance foot rolls on the radius
    /// less this. Calibrated on a straight trot against the ground truth.
    pub foot_compression_m: f64,
    /// A hot standby whose sensor samples stopped for this many periods (it was stalled or
    /// starved) goes on from the active estimator's estimate, not from its own stale state.
    pub standby_resync_after_periods: f64,
}

impl EstimatorConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        config_io::load(path)
    }
}

impl Validate for EstimatorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        // Ranges: a robot of up to a tonne (forces to 1e5 N), rates a sensor can report.
        check::within("contact_off_n", self.contact_off_n, 0.0, 1e4)?;
        check::up_to("contact_on_n", self.contact_on_n, 1e4)?;
        if self.contact_on_n < self.contact_off_n {
            return Err(Invalid::new(
                "contact_on_n",
                "must be ≥ contact_off_n (hysteresis)",
            ));
        }
        let k = &self.kalman;
        for (f, v) in [
            ("kalman.accel_std_mps2", k.accel_std_mps2),
            ("kalman.position_std_m", k.position_std_m),
            ("kalman.foot_stance_std_m", k.foot_stance_std_m),
            ("kalman.foot_swing_std_m", k.foot_swing_std_m),
            ("kalman.kinematics_std_m", k.kinematics_std_m),
            ("kalman.foot_velocity_std_mps", k.foot_velocity_std_mps),
        ] {
            check::up_to(f, v, 1e3)?;
        }
        check::within(
            "kalman.touchdown_inflation",
            k.touchdown_inflation,
            1.0,
            1e6,
        )?;
        check::within("kalman.touchdown_blend_s", k.touchdown_blend_s, 0.0, 10.0)?;
        check::up_to("kalman.slip_threshold_mps", k.slip_threshold_mps, 100.0)?;
        check::within("kalman.slip_inflation", k.slip_inflation, 1.0, 1e6)?;
        let l = &self.limits;
        for (f, v, hi) in [
            ("limits.joint_position_rad", l.joint_position_rad, 1e3),
            ("limits.joint_velocity_rad_s", l.joint_velocity_rad_s, 1e4),
            ("limits.gyro_rad_s", l.gyro_rad_s, 1e4),
            ("limits.accel_mps2", l.accel_mps2, 1e4),
            ("limits.foot_force_n", l.foot_force_n, 1e5),
            (
                "limits.quaternion_norm_tolerance",
                l.quaternion_norm_tolerance,
                1.0,
            ),
        ] {
            check::up_to(f, v, hi)?;
        }
        // A minute of sensor periods at 1 kHz: a longer silence is a dead sim, not a gap.
        check::up_to("missing_after_periods", self.missing_after_periods, 6e4)?;
        check::within(
            "max_consecutive_predictions",
            self.max_consecutive_predictions as f64,
            0.0,
            6e4,
        )?;
        check::within("foot_compression_m", self.foot_compression_m, 0.0, 0.1)?;
        check::up_to(
            "standby_resync_after_periods",
            self.standby_resync_after_periods,
            6e4,
        )
    }
}

impl SensorLimits {
    /// Whether every value of `s` is within range (finiteness is checked on receipt).
    pub fn accepts(&self, s: &SensorSample) -> bool {
        let within = |v: &[f64], limit: f64| v.iter().all(|x| x.abs() <= limit);
        let norm = s
            .imu
            .orientation_wxyz
            .iter()
            .map(|x| x * x)
            .sum::<f64>()
            .sqrt();
        within(&s.joints.position_rad, self.joint_position_rad)
            && within(&s.joints.velocity_rad_s, self.joint_velocity_rad_s)
            && within(&s.imu.angular_velocity_rad_s, self.gyro_rad_s)
            && within(&s.imu.linear_acceleration_mps2, self.accel_mps2)
            && s.foot_force_n
                .iter()
                .all(|f| (-1e-9..=self.foot_force_n).contains(f))
            && (norm - 1.0).abs() <= self.quaternion_norm_tolerance
    }
}

/// Contact state per leg from the foot force sensors, with hysteresis; also the time since each
/// leg's last touchdown.
#[derive(Clone, Debug, Default)]
pub struct ContactDetector {
    contact: [bool; NUM_LEGS],
    since_touchdown_s: [f64; NUM_LEGS],
}

impl ContactDetector {
    /// Updates with the forces of one sample `dt_s` after the last; returns the contact state.
    pub fn update(
        &mut self,
        cfg: &EstimatorConfig,
        force_n: &[f64; NUM_LEGS],
        dt_s: f64,
    ) -> [bool; NUM_LEGS] {
        for ((contact, since), force) in self
            .contact
            .iter_mut()
            .zip(self.since_touchdown_s.iter_mut())
            .zip(force_n)
        {
            let was = *contact;
            if *force >= cfg.contact_on_n {
                *contact = true;
            } else if *force < cfg.contact_off_n {
                *contact = false;
            }
            if *contact && !was {
                *since = 0.0;
            } else {
                *since += dt_s;
            }
        }
        self.contact
    }

    pub fn since_touchdown_s(&self) -> [f64; NUM_LEGS] {
        self.since_touchdown_s
    }
}

/// The estimate of `Truth` mode: trunk state from the ground truth, joints and forces from the
/// sensors, contacts from `contact`. The caller fills in the header.
pub fn from_truth(
    sensor: &SensorSample,
    truth: &GroundTruth,
    contact: [bool; NUM_LEGS],
) -> StateEstimate {
    let rot = quaternion(&truth.trunk_orientation_wxyz);
    let p = Vector3::from(truth.trunk_position_m);
    let w_body = rot.inverse() * Vector3::from(truth.trunk_angular_velocity_rad_s);
    let foot_body = truth
        .foot_position_m
        .map(|f| (rot.inverse() * (Vector3::from(f) - p)).into());
    StateEstimate {
        position_m: truth.trunk_position_m,
        orientation_wxyz: truth.trunk_orientation_wxyz,
        linear_velocity_mps: truth.trunk_linear_velocity_mps,
        angular_velocity_rad_s: w_body.into(),
        foot_position_body_m: foot_body,
        foot_position_world_m: truth.foot_position_m,
        joints: sensor.joints,
        foot_force_n: sensor.foot_force_n,
        contact: contact.map(u8::from),
        flags: estimate_flags::FROM_TRUTH,
        ..Default::default()
    }
}

fn quaternion(wxyz: &[f64; 4]) -> UnitQuaternion<f64> {
    let [w, x, y, z] = *wxyz;
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
}

/// One leg's kinematics in one sample.
#[derive(Clone, Copy, Debug)]
struct LegKin {
    /// Foot in the body frame, m.
    body: Vector3<f64>,
    /// Foot minus trunk, world frame, m.
    relative: Vector3<f64>,
    /// Its rate (trunk rotation included), world frame, m/s.
    relative_velocity: Vector3<f64>,
    /// Velocity of the foot centre rolling on the ground, world frame, m/s.
    rolling: Vector3<f64>,
}

/// The estimator's state between samples (Kalman and Kinematic modes).
#[derive(Clone, Debug)]
pub struct Estimator {
    cfg: EstimatorConfig,
    kin: Kinematics,
    /// The loaded foot's rolling radius (its radius less its compression), m.
    rolling_radius_m: f64,
    start_xy: [f64; 2],
    contacts: ContactDetector,
    kalman: Option<Kalman>,
    /// Kinematic mode: position, velocity, stance foot anchors (world).
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    anchors: [Option<Vector3<f64>>; NUM_LEGS],
    last: Option<StateEstimate>,
    last_t: Option<f64>,
    /// Another instance's estimate to go on from at the next sample (a hand-over).
    handover: Option<StateEstimate>,
    /// A foot has touched the ground since the start: the trunk's height is the legs' above it.
    grounded: bool,
}

impl Estimator {
    /// An estimator for `robot` that starts at world (x, y) = `start_xy` (where the robot was
    /// put down; the trunk height comes from the legs).
    pub fn new(cfg: EstimatorConfig, robot: &RobotDescription, start_xy: [f64; 2]) -> Self {
        let rolling_radius_m = (robot.legs.foot_radius_m - cfg.foot_compression_m).max(0.0);
        Self {
            cfg,
            kin: Kinematics::new(robot),
            rolling_radius_m,
            start_xy,
            contacts: ContactDetector::default(),
            kalman: None,
            position: Vector3::zeros(),
            velocity: Vector3::zeros(),
            anchors: [None; NUM_LEGS],
            last: None,
            last_t: None,
            handover: None,
            grounded: false,
        }
    }

    /// Goes on from another estimator's estimate `peer` at the next sample: the trunk where
    /// `peer` puts it (moved on at its velocity to the sample's time), the feet where the legs
    /// then say. A hot standby or a restarted estimator takes over the running instance's
    /// position this way instead of the scenario's start point, which the robot has left.
    pub fn hand_over(&mut self, peer: &StateEstimate) {
        self.handover = Some(*peer);
    }

    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Contacts from one sample's foot forces.
    pub fn contacts(&mut self, sensor: &SensorSample, dt_s: f64) -> [bool; NUM_LEGS] {
        self.contacts.update(&self.cfg, &sensor.foot_force_n, dt_s)
    }

    /// Per leg: the foot in the body frame; foot minus trunk and its rate in the world frame;
    /// the rolling velocity of the foot centre in stance.
    fn leg_kinematics(
        &self,
        sensor: &SensorSample,
        rot: &UnitQuaternion<f64>,
    ) -> [LegKin; NUM_LEGS] {
        let omega = Vector3::from(sensor.imu.angular_velocity_rad_s);
        Leg::ALL.map(|leg| {
            let i = 3 * leg.index();
            let q = [
                sensor.joints.position_rad[i],
                sensor.joints.position_rad[i + 1],
                sensor.joints.position_rad[i + 2],
            ];
            let qd = Vector3::new(
                sensor.joints.velocity_rad_s[i],
                sensor.joints.velocity_rad_s[i + 1],
                sensor.joints.velocity_rad_s[i + 2],
            );
            let k = self.kin.leg(leg);
            let body = k.foot(&q);
            let v_body = k.jacobian(&q) * qd + omega.cross(&body);
            // The calf turns with the trunk, about x by the hip roll rate, and about the rolled
            // y axis by the hip pitch and knee rates; its sphere rolls on the ground under it.
            let (s1, c1) = q[0].sin_cos();
            let calf_omega =
                omega + Vector3::x() * qd.x + Vector3::new(0.0, c1, s1) * (qd.y + qd.z);
            let rolling = (rot * calf_omega).cross(&Vector3::new(0.0, 0.0, self.rolling_radius_m));
            LegKin {
                body,
                relative: rot * body,
                relative_velocity: rot * v_body,
                rolling,
            }
        })
    }

    /// The estimate for one valid sensor sample (Kalman or Kinematic mode; `Truth` is the
    /// caller's, with [`from_truth`], and is filtered like `Kalman` here).
    pub fn update(&mut self, sensor: &SensorSample) -> StateEstimate {
        let t = sensor.header.sim_time_s;
        let handover = self.handover.take();
        let dt = match (handover, self.last_t) {
            (None, Some(l)) => (t - l).max(0.0),
            _ => 0.0,
        };
        self.last_t = Some(t);
        let contact = self.contacts(sensor, dt);
        let rot = quaternion(&sensor.imu.orientation_wxyz);
        let legs = self.leg_kinematics(sensor, &rot);
        if handover.is_some() || (self.kalman.is_none() && self.last.is_none()) {
            self.initialize(&legs, handover.as_ref(), t);
            self.grounded = handover.is_some();
        }
        if !self.grounded && contact.iter().any(|c| *c) {
            // Put down from a height (a scenario's clearance), the robot fell onto its feet:
            // the trunk is as high above the first feet on the ground as their legs say.
            self.touch_down(&legs, &contact);
            self.grounded = true;
        }
        let since = self.contacts.since_touchdown_s();
        let mut slipping = [false; NUM_LEGS];
        let (position, velocity) = match self.cfg.mode {
            EstimatorMode::Kalman | EstimatorMode::Truth => {
                let blend = self.cfg.kalman.touchdown_blend_s;
                let accel = rot * Vector3::from(sensor.imu.linear_acceleration_mps2)
                    + Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
                let measurements: [LegMeasurement; NUM_LEGS] =
                    std::array::from_fn(|i| LegMeasurement {
                        foot_relative_m: legs[i].relative,
                        foot_relative_velocity_mps: legs[i].relative_velocity,
                        rolling_velocity_mps: legs[i].rolling,
                        trust: if !contact[i] {
                            0.0
                        } else if blend > 0.0 {
                            (since[i] / blend).clamp(1e-3, 1.0)
                        } else {
                            1.0
                        },
                    });
                let kf = self.kalman.as_mut().expect("initialized above");
                if dt > 0.0 {
                    kf.predict(dt, &accel, &contact, &legs.map(|l| l.rolling));
                }
                kf.update(&measurements);
                slipping = kf.slipping();
                (kf.position(), kf.velocity())
            }
            EstimatorMode::Kinematic => self.back_calculate(&legs, &contact, dt),
        };
        let mut e = StateEstimate {
            position_m: position.into(),
            orientation_wxyz: sensor.imu.orientation_wxyz,
            linear_velocity_mps: velocity.into(),
            angular_velocity_rad_s: sensor.imu.angular_velocity_rad_s,
            joints: sensor.joints,
            foot_force_n: sensor.foot_force_n,
            contact: contact.map(u8::from),
            flags: Leg::ALL
                .iter()
                .filter(|l| slipping[l.index()])
                .map(|l| estimate_flags::slipping(*l))
                .sum(),
            ..Default::default()
        };
        // The sample's tick and time: a prediction goes on from them (with the default header
        // a prediction said sim time 0.001 s, and the VMC's gait clock jumped back by minutes).
        e.header.tick = sensor.header.tick;
        e.header.sim_time_s = t;
        for (i, leg) in legs.iter().enumerate() {
            e.foot_position_body_m[i] = leg.body.into();
            e.foot_position_world_m[i] = (position + leg.relative).into();
        }
        self.last = Some(e);
        e
    }

    /// The estimate `dt_s` after the last one without a sensor sample: moved on at the last
    /// velocity, flagged as predicted. None before the first sample.
    pub fn predict(&mut self, dt_s: f64) -> Option<StateEstimate> {
        let mut e = self.last?;
        for i in 0..3 {
            e.position_m[i] += e.linear_velocity_mps[i] * dt_s;
        }
        e.header.tick += 1;
        e.header.sim_time_s += dt_s;
        e.flags |= estimate_flags::PREDICTED;
        self.last = Some(e);
        Some(e)
    }

    /// The state at the first sample (or a hand-over's) at sim time `t_s`.
    fn initialize(&mut self, legs: &[LegKin; NUM_LEGS], peer: Option<&StateEstimate>, t_s: f64) {
        let (p, v) = match peer {
            Some(e) => {
                let v = Vector3::from(e.linear_velocity_mps);
                let ahead_s = (t_s - e.header.sim_time_s).max(0.0);
                (Vector3::from(e.position_m) + v * ahead_s, v)
            }
            // The feet stand on the ground (z = 0 at the start point) or will, at the first
            // touchdown ([`Self::touch_down`]).
            None => {
                let xy = self.start_xy;
                let p = Vector3::new(xy[0], xy[1], self.height_above(legs, &[true; NUM_LEGS]));
                (p, Vector3::zeros())
            }
        };
        self.start_at(legs, p, v);
    }

    /// The first touchdown: the trunk's height from the feet on the ground (`contact`), the
    /// horizontal position and the velocity as estimated so far (the fall's).
    fn touch_down(&mut self, legs: &[LegKin; NUM_LEGS], contact: &[bool; NUM_LEGS]) {
        let (p, v) = match (&self.kalman, self.cfg.mode) {
            (Some(kf), EstimatorMode::Kalman | EstimatorMode::Truth) => {
                (kf.position(), kf.velocity())
            }
            _ => (self.position, self.velocity),
        };
        let z = self.height_above(legs, contact);
        self.start_at(legs, Vector3::new(p.x, p.y, z), v);
    }

    /// The trunk's height above z = 0 when the feet `on_ground` stand there, m.
    fn height_above(&self, legs: &[LegKin; NUM_LEGS], on_ground: &[bool; NUM_LEGS]) -> f64 {
        let z: Vec<f64> = (0..NUM_LEGS)
            .filter(|i| on_ground[*i])
            .map(|i| legs[i].relative.z)
            .collect();
        self.rolling_radius_m - z.iter().sum::<f64>() / z.len().max(1) as f64
    }

    /// Trunk at `p` moving at `v`, the feet where the legs put them from there.
    fn start_at(&mut self, legs: &[LegKin; NUM_LEGS], p: Vector3<f64>, v: Vector3<f64>) {
        self.position = p;
        self.velocity = v;
        self.anchors = [None; NUM_LEGS];
        let feet = std::array::from_fn(|i| p + legs[i].relative);
        self.kalman = Some(Kalman::new(self.cfg.kalman.clone(), p, feet).moving_at(v));
    }

    /// The paper's back-calculation: the trunk is where the anchored stance feet say, moving as
    /// their kinematics say.
    fn back_calculate(
        &mut self,
        legs: &[LegKin; NUM_LEGS],
        contact: &[bool; NUM_LEGS],
        dt: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let stance: Vec<usize> = (0..NUM_LEGS).filter(|i| contact[*i]).collect();
        if stance.is_empty() {
            self.position += self.velocity * dt;
        } else {
            let n = stance.len() as f64;
            self.velocity = stance
                .iter()
                .map(|i| legs[*i].rolling - legs[*i].relative_velocity)
                .sum::<Vector3<f64>>()
                / n;
            let predicted = self.position + self.velocity * dt;
            // Feet touching down are anchored where the predicted trunk puts them; anchored feet
            // roll on.
            for i in 0..NUM_LEGS {
                if contact[i] {
                    let anchor = self.anchors[i].get_or_insert(predicted + legs[i].relative);
                    *anchor += legs[i].rolling * dt;
                } else {
                    self.anchors[i] = None;
                }
            }
            self.position = stance
                .iter()
                .map(|i| {
                    self.anchors[*i].unwrap_or(predicted + legs[*i].relative) - legs[*i].relative
                })
                .sum::<Vector3<f64>>()
                / n;
        }
        (self.position, self.velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> EstimatorConfig {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/controllers/estimator.ron"
        );
        EstimatorConfig::load(Path::new(path)).unwrap()
    }

    fn robot() -> RobotDescription {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        RobotDescription::load(Path::new(path)).unwrap()
    }

    /// A sample of the level robot in its home posture, no foot force.
    fn at_home(robot: &RobotDescription) -> SensorSample {
        let mut s = SensorSample::default();
        s.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
        s.joints.position_rad = std::array::from_fn(|k| robot.home.q_rad[k % 3]);
        s
    }

    #[test]
    fn contact_has_hysteresis_and_counts_time_since_touchdown() {
        let mut d = ContactDetector::default();
        assert_eq!(
            d.update(&cfg(), &[20.0, 10.0, 0.0, 0.0], 0.001)[..2],
            [true, false]
        );
        // 10 N is between the thresholds: the first leg stays in contact.
        assert!(d.update(&cfg(), &[10.0, 10.0, 0.0, 0.0], 0.001)[0]);
        assert!((d.since_touchdown_s()[0] - 0.001).abs() < 1e-12);
        assert!(!d.update(&cfg(), &[4.0, 10.0, 0.0, 0.0], 0.001)[0]);
    }

    #[test]
    fn a_prediction_goes_on_from_the_last_sample_s_time() {
        let robot = robot();
        let mut est = Estimator::new(cfg(), &robot, [0.0, 0.0]);
        let mut s = at_home(&robot);
        s.foot_force_n = [30.0; 4];
        s.header.tick = 5000;
        s.header.sim_time_s = 5.0;
        let e = est.update(&s);
        assert_eq!((e.header.tick, e.header.sim_time_s), (5000, 5.0));
        let p = est.predict(0.001).unwrap();
        assert_eq!(p.header.tick, 5001);
        assert!(
            (p.header.sim_time_s - 5.001).abs() < 1e-12,
            "{}",
            p.header.sim_time_s
        );
        assert_ne!(p.flags & estimate_flags::PREDICTED, 0);
    }

    #[test]
    fn a_robot_put_down_from_a_height_is_as_high_as_its_legs_at_touchdown() {
        let robot = robot();
        let mut est = Estimator::new(cfg(), &robot, [0.0, 0.0]);
        let mut s = at_home(&robot);
        let standing = est.update(&s).position_m[2];
        // 50 ms of free fall (no specific force, no foot force): the filter follows it down.
        for k in 1..=50 {
            s.header.sim_time_s = k as f64 * 0.001;
            est.update(&s);
        }
        let fallen = est.last.unwrap().position_m[2];
        assert!(standing - fallen > 0.005, "{standing} → {fallen}");
        // Touchdown: the trunk is the legs' height above the ground again, still falling.
        s.imu.linear_acceleration_mps2 = [0.0, 0.0, GRAVITY_MPS2];
        s.foot_force_n = [30.0; 4];
        s.header.sim_time_s = 0.051;
        let e = est.update(&s);
        assert!((e.position_m[2] - standing).abs() < 1e-3, "{e:?}");
        assert!(
            e.linear_velocity_mps[2] < -0.2,
            "{:?}",
            e.linear_velocity_mps
        );
    }

    #[test]
    fn a_hand_over_goes_on_from_the_peer_s_position_not_the_start_point() {
        let robot = robot();
        let mut s = at_home(&robot);
        s.foot_force_n = [30.0; 4];
        s.header.sim_time_s = 10.002;
        let mut peer = StateEstimate::default();
        peer.header.sim_time_s = 10.0;
        peer.position_m = [1.5, -0.2, 0.31];
        peer.linear_velocity_mps = [0.3, 0.0, 0.0];
        let mut est = Estimator::new(cfg(), &robot, [0.0, 0.0]);
        est.update(&s);
        est.hand_over(&peer);
        s.header.sim_time_s = 10.002;
        let e = est.update(&s);
        // Moved on 2 ms at 0.3 m/s; the legs' measurement may pull the velocity a little.
        assert!(
            (e.position_m[0] - 1.5006).abs() < 1e-4,
            "{:?}",
            e.position_m
        );
        assert!((e.position_m[1] + 0.2).abs() < 1e-6, "{:?}", e.position_m);
        assert!((e.position_m[2] - 0.31).abs() < 1e-3, "{:?}", e.position_m);
        assert!(
            e.linear_velocity_mps[0] > 0.1,
            "{:?}",
            e.linear_velocity_mps
        );
    }

    #[test]
    fn out_of_range_sensor_values_are_refused() {
        let limits = cfg().limits;
        let mut s = SensorSample::default();
        s.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
        assert!(limits.accepts(&s));
        let mut bad = s;
        bad.joints.position_rad[4] = 40.0;
        assert!(!limits.accepts(&bad));
        let mut bad = s;
        bad.imu.orientation_wxyz = [0.5, 0.0, 0.0, 0.0];
        assert!(!limits.accepts(&bad));
        let mut bad = s;
        bad.foot_force_n[1] = -3.0;
        assert!(!limits.accepts(&bad));
    }

    #[test]
    fn truth_feet_are_expressed_in_the_body_frame() {
        let mut truth = GroundTruth::default();
        // Yawed by 90°: world +y is body +x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        truth.trunk_orientation_wxyz = [h, 0.0, 0.0, h];
        truth.trunk_position_m = [1.0, 2.0, 0.3];
        truth.foot_position_m[0] = [1.0, 2.5, 0.0];
        let e = from_truth(&SensorSample::default(), &truth, [true; 4]);
        let f = e.foot_position_body_m[0];
        assert!((f[0] - 0.5).abs() < 1e-12 && f[1].abs() < 1e-12 && (f[2] + 0.3).abs() < 1e-12);
    }
}
