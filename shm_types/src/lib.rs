//! The wire contract: every sample that crosses a process boundary.
//!
//! Rules that hold for every type here:
//! - `#[repr(C)]`, iceoryx2's `ZeroCopySend` (feature `iceoryx2`), fixed size: no heap, no pointers, so a sample lives in
//!   iceoryx2 shared memory as is and every process reads it without copying or parsing.
//! - SI units, named in the field (`_m`, `_mps`, `_rad`, `_rad_s`, `_nm`, `_n`, `_s`, `_ns`).
//! - Frames: **world** is z up, x forward at the start, right-handed. **Body** (trunk) is x forward,
//!   y left, z up, origin at the trunk's reference point (the robot base origin, RBO).
//! - Leg order is the paper's: [`Leg::RF`], [`Leg::LF`], [`Leg::RH`], [`Leg::LH`]; joint order
//!   inside a leg is hip roll, hip pitch, knee. Joint `j` of leg `l` is index `3 l + j`.
//! - Quaternions are `[w, x, y, z]`, rotating body vectors into the world frame.
//! - Every sample starts with a [`Header`]; its [`Provenance`] names the inputs it was computed
//!   from, so each hop's latency can be measured downstream.
//!
//! Service names live in [`ServiceNames`], under a per-run domain, so two stacks on one machine
//! never see each other.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

#[macro_use]
mod wire;
pub mod spec;

pub use wire::Finite;

/// Version of this contract; bumped on any change of layout or meaning.
pub const CONTRACT_VERSION: u32 = 7;
/// Legs of the robot.
pub const NUM_LEGS: usize = 4;
/// Actuated joints in one leg: hip roll, hip pitch, knee.
pub const JOINTS_PER_LEG: usize = 3;
/// Actuated joints of the robot.
pub const NUM_JOINTS: usize = NUM_LEGS * JOINTS_PER_LEG;
/// Cells per side of the square terrain height patch.
pub const PATCH_CELLS: usize = 16;
/// Gravity of the world, along −z of the world frame, m/s².
pub const GRAVITY_MPS2: f64 = 9.81;

/// The paper's leg order (right front, left front, right hind, left hind).
#[repr(usize)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Leg {
    RF = 0,
    LF = 1,
    RH = 2,
    LH = 3,
}

impl Leg {
    /// All legs in contract order.
    pub const ALL: [Leg; NUM_LEGS] = [Leg::RF, Leg::LF, Leg::RH, Leg::LH];

    /// Index of this leg in every per-leg array of the contract.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Short paper name: "RF", "LF", "RH", "LH".
    pub const fn name(self) -> &'static str {
        match self {
            Leg::RF => "RF",
            Leg::LF => "LF",
            Leg::RH => "RH",
            Leg::LH => "LH",
        }
    }

    /// +1 for a front leg, −1 for a hind leg (sign of the hip's body x).
    pub const fn fore_aft_sign(self) -> f64 {
        match self {
            Leg::RF | Leg::LF => 1.0,
            Leg::RH | Leg::LH => -1.0,
        }
    }

    /// +1 for a left leg, −1 for a right leg (sign of the hip's body y).
    pub const fn side_sign(self) -> f64 {
        match self {
            Leg::LF | Leg::LH => 1.0,
            Leg::RF | Leg::RH => -1.0,
        }
    }
}

/// Index of joint `joint` (0 hip roll, 1 hip pitch, 2 knee) of `leg` in a joint array.
pub const fn joint_index(leg: Leg, joint: usize) -> usize {
    leg.index() * JOINTS_PER_LEG + joint
}

/// Which kind of process produced a sample.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ProducerKind {
    #[default]
    Unknown = 0,
    Sim = 1,
    Estimator = 2,
    Planner = 3,
    Vmc = 4,
    Supervisor = 5,
}

impl ProducerKind {
    /// Process name as used in launch files and node names.
    pub const fn process_name(self) -> &'static str {
        match self {
            ProducerKind::Unknown => "unknown",
            ProducerKind::Sim => "sim",
            ProducerKind::Estimator => "estimator",
            ProducerKind::Planner => "planner",
            ProducerKind::Vmc => "vmc",
            ProducerKind::Supervisor => "supervisor",
        }
    }
}

/// The producer of a sample: its kind and an instance number (two planners during a hot swap
/// have different instances).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ProducerId {
    /// A [`ProducerKind`] as `u32`.
    pub kind: u32,
    pub instance: u32,
}

wire_type!(ProducerId, None, [kind, instance]);

/// Tick and publish stamp of the inputs a sample was computed from. Fields of inputs a producer
/// does not use stay zero. `sensor_*` is carried through every stage, so the end-to-end latency
/// sensor → command is measurable at the command.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Provenance {
    pub sensor_tick: u64,
    /// CLOCK_MONOTONIC at the sensor sample's publish, ns.
    pub sensor_stamp_ns: u64,
    pub estimate_tick: u64,
    pub estimate_stamp_ns: u64,
    pub plan_tick: u64,
    pub plan_stamp_ns: u64,
    /// Instance of the planner whose plan was used (changes at a hot swap).
    pub plan_instance: u32,
    pub _pad: u32,
}

wire_type!(
    Provenance,
    None,
    [
        sensor_tick,
        sensor_stamp_ns,
        estimate_tick,
        estimate_stamp_ns,
        plan_tick,
        plan_stamp_ns,
        plan_instance,
        _pad
    ]
);

impl Provenance {
    /// The provenance of an output computed from `estimate`: the sensor sample's tick and
    /// stamp carried on, the estimate's added.
    pub fn from_estimate(estimate: &StateEstimate) -> Self {
        let h = &estimate.header;
        Self {
            sensor_tick: h.inputs.sensor_tick,
            sensor_stamp_ns: h.inputs.sensor_stamp_ns,
            estimate_tick: h.tick,
            estimate_stamp_ns: h.stamp_ns,
            ..Default::default()
        }
    }
}

/// The header every sample starts with.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Header {
    /// Simulation tick this sample belongs to (the control tick for commands).
    pub tick: u64,
    /// Simulated time of that tick, s.
    pub sim_time_s: f64,
    /// CLOCK_MONOTONIC at publish, ns.
    pub stamp_ns: u64,
    pub producer: ProducerId,
    pub contract_version: u32,
    /// The producer's compute time for this sample, ns (saturating; 0 when not measured).
    pub compute_ns: u32,
    pub inputs: Provenance,
    /// [`header_flags`]: what kind of sample this is.
    pub flags: u32,
    pub _pad: u32,
    /// The tick of this producer's next output on this service (a sample or a withheld
    /// marker): lockstep consumers need not wait for this stream before it. tick + 1 for a stage
    /// that answers every tick (0 is read as that); a planner's next due tick (a plan must say
    /// it: `next_tick > tick`).
    pub next_tick: u64,
}

wire_type!(
    Header,
    None,
    [
        tick,
        sim_time_s,
        stamp_ns,
        producer,
        contract_version,
        compute_ns,
        inputs,
        flags,
        _pad,
        next_tick
    ]
);

/// Bits of [`Header::flags`].
pub mod header_flags {
    /// Lockstep only: the producer has done this tick and publishes nothing for it (its output
    /// was dropped by an injected fault, or its input of this tick was unusable). The payload
    /// is zeroed and must never be used; it tells the consumers waiting for this tick that
    /// nothing will come, as a deadline passing does in real time.
    pub const WITHHELD: u32 = 1;
}

impl Header {
    /// A header for `tick` from `producer`; the stamp is set at publish.
    pub fn new(tick: u64, sim_time_s: f64, producer: ProducerId, inputs: Provenance) -> Self {
        Self {
            tick,
            sim_time_s,
            stamp_ns: 0,
            producer,
            contract_version: CONTRACT_VERSION,
            compute_ns: 0,
            inputs,
            flags: 0,
            _pad: 0,
            next_tick: tick + 1,
        }
    }

    /// The header of an output computed from `estimate`: its tick and time, and
    /// [`Provenance::from_estimate`]; the producer and stamp are set at publish.
    pub fn from_estimate(estimate: &StateEstimate) -> Self {
        let h = &estimate.header;
        Self::new(
            h.tick,
            h.sim_time_s,
            ProducerId::default(),
            Provenance::from_estimate(estimate),
        )
    }

    /// The tick of the producer's next output on this stream ([`Header::next_tick`]; 0 or a
    /// tick not past this one reads as `tick + 1`).
    pub fn next(&self) -> u64 {
        self.next_tick.max(self.tick.saturating_add(1))
    }

    /// Whether this is a lockstep "nothing for this tick" marker ([`header_flags::WITHHELD`]).
    pub fn is_withheld(&self) -> bool {
        self.flags & header_flags::WITHHELD != 0
    }

    /// Sets the compute time (saturating at u32::MAX ns).
    pub fn set_compute_ns(&mut self, ns: u64) {
        self.compute_ns = u32::try_from(ns).unwrap_or(u32::MAX);
    }

    /// Whether the producer speaks this contract version.
    pub fn is_compatible(&self) -> bool {
        self.contract_version == CONTRACT_VERSION
    }
}

/// What a sample needs to live in shared memory as it is: with the `iceoryx2` feature (the
/// transport's crates enable it), iceoryx2's [`ZeroCopySend`]; without it nothing, so the nodes
/// and their libraries build without a transport.
#[cfg(feature = "iceoryx2")]
pub trait Shareable: ZeroCopySend {}
#[cfg(feature = "iceoryx2")]
impl<T: ZeroCopySend> Shareable for T {}
/// What a sample needs to live in shared memory as it is: nothing without a transport (the
/// `iceoryx2` feature adds iceoryx2's `ZeroCopySend`).
#[cfg(not(feature = "iceoryx2"))]
pub trait Shareable {}
#[cfg(not(feature = "iceoryx2"))]
impl<T> Shareable for T {}

/// Implemented by every sample type: access to its header and a finiteness check of its
/// floating-point payload (a sample with a NaN or inf is rejected, never acted on).
pub trait Sample: Copy + Default + core::fmt::Debug + Shareable + 'static {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
    /// True when every floating-point value of the payload is finite.
    fn is_finite(&self) -> bool;
    /// True when the payload keeps its type's invariants (a unit quaternion, positive
    /// durations, an enum in range): an out-of-range sample is rejected like a non-finite one.
    fn is_consistent(&self) -> bool {
        true
    }
}

/// A wire type's bytes as they lie in shared memory: every byte is a named field (no padding
/// the compiler added, `spec` tests it), so they are the sample's CDR message body too
/// (`spec::cdr_is_c_layout`, `spec::ros2msg`). Implemented by the contract's sample types only.
pub trait WireBytes: Sample {
    fn wire_bytes(&self) -> &[u8] {
        // SAFETY: `Self` is one of the `#[repr(C)]` wire types below, `Copy`, with no
        // uninitialised padding (spec test `no_wire_type_has_a_padding_byte_the_contract_does_not_name`);
        // the slice lives as long as the borrow of `self`.
        unsafe {
            core::slice::from_raw_parts(
                (self as *const Self).cast::<u8>(),
                core::mem::size_of::<Self>(),
            )
        }
    }

    /// The sample these bytes are ([`WireBytes::wire_bytes`] read back, a recording's), or
    /// `None` if they are not its size. Nothing is checked beyond the size: a reader checks
    /// the sample as a port does ([`Sample::is_finite`], the header).
    fn from_wire_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != core::mem::size_of::<Self>() {
            return None;
        }
        let mut sample = Self::default();
        // SAFETY: every field of a wire type is an f64, u64, u32 or u8, or an array or wire
        // struct of them (spec test `every_field_of_every_wire_type_is_made_of_plain_numbers`),
        // so any bytes of its size are a value of it; the two regions do not overlap.
        unsafe {
            core::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (&mut sample as *mut Self).cast::<u8>(),
                bytes.len(),
            );
        }
        Some(sample)
    }
}

impl WireBytes for SensorSample {}
impl WireBytes for GroundTruth {}
impl WireBytes for StateEstimate {}
impl WireBytes for PlanSample {}
impl WireBytes for JointCommand {}
impl WireBytes for TerrainPatch {}
impl WireBytes for ProcessStatus {}
impl WireBytes for Control {}
impl WireBytes for FaultOrder {}
impl WireBytes for LockstepRelease {}
impl WireBytes for OperatorCommand {}

/// How a fault-injected output of this type goes bad ([`FaultKind::Corrupt`]): the corruption
/// is defined beside the type, so every producer of it corrupts it the same way and every
/// consumer's check ([`Sample::is_finite`], [`Sample::is_consistent`]) is exercised.
pub trait Corrupt {
    fn corrupt(&mut self, how: Corruption);
}

/// Whether `q` is a unit quaternion (to the tolerance a producer's rounding needs).
pub fn is_unit_quaternion(q: &[f64; 4]) -> bool {
    let n2: f64 = q.iter().map(|v| v * v).sum();
    (n2 - 1.0).abs() < 1e-3
}

/// Joint state as measured by the encoders, in contract joint order.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct JointState {
    /// Joint angles, rad (zero: the robot description's zero pose).
    pub position_rad: [f64; NUM_JOINTS],
    /// Joint velocities, rad/s.
    pub velocity_rad_s: [f64; NUM_JOINTS],
    /// Torque applied during the step that ended at this tick, N·m.
    pub torque_nm: [f64; NUM_JOINTS],
}

wire_type!(JointState, None, [position_rad, velocity_rad_s, torque_nm]);

/// The trunk IMU.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Imu {
    /// Trunk orientation, body → world, `[w, x, y, z]`.
    pub orientation_wxyz: [f64; 4],
    /// Angular velocity in the body frame, rad/s (gyro).
    pub angular_velocity_rad_s: [f64; 3],
    /// Specific force (acceleration minus gravity) in the body frame, m/s² (accelerometer). The
    /// simulator measures it at the trunk's reference point (its origin, not its centre of mass):
    /// the backward difference of that point's world velocity over the step, gravity taken off,
    /// rotated into the body frame, plus the scenario's bias and noise.
    pub linear_acceleration_mps2: [f64; 3],
}

wire_type!(
    Imu,
    None,
    [
        orientation_wxyz,
        angular_velocity_rad_s,
        linear_acceleration_mps2
    ]
);

/// What the robot's hardware measures every tick. Service [`ServiceNames::sensors`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::SensorSample"))]
pub struct SensorSample {
    pub header: Header,
    pub joints: JointState,
    pub imu: Imu,
    /// Contact normal force of each foot, N (foot force sensor).
    pub foot_force_n: [f64; NUM_LEGS],
}

wire_type!(
    SensorSample,
    Some("qv::SensorSample"),
    [header, joints, imu, foot_force_n]
);

sample!(SensorSample, |s| is_unit_quaternion(
    &s.imu.orientation_wxyz
));

/// Bit flags of [`GroundTruth::flags`].
pub mod truth_flags {
    /// The hardware watchdog is applying joint damping (no fresh command).
    pub const WATCHDOG: u32 = 1;
    /// The command applied during the step ending at this tick was held from an earlier tick.
    pub const COMMAND_HELD: u32 = 2;
}

/// The simulator's ground truth, every tick. Service [`ServiceNames::ground_truth`]. For
/// evaluation and the estimator's pass-through mode, never for control by default.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::GroundTruth"))]
pub struct GroundTruth {
    pub header: Header,
    /// Trunk reference point in the world, m.
    pub trunk_position_m: [f64; 3],
    /// Trunk orientation, body → world, `[w, x, y, z]`.
    pub trunk_orientation_wxyz: [f64; 4],
    /// Trunk linear velocity in the world frame, m/s.
    pub trunk_linear_velocity_mps: [f64; 3],
    /// Trunk angular velocity in the world frame, rad/s.
    pub trunk_angular_velocity_rad_s: [f64; 3],
    /// Foot sphere centres in the world, m.
    pub foot_position_m: [[f64; 3]; NUM_LEGS],
    /// The ground's normal force on each foot, world frame, N: along the contact normal, from
    /// the simulator's normal impulses over the step divided by the step. It has no friction
    /// (tangential) part.
    pub foot_normal_force_n: [[f64; 3]; NUM_LEGS],
    pub joints: JointState,
    /// Height of the terrain under the trunk reference point, m.
    pub terrain_height_m: f64,
    /// [`truth_flags`].
    pub flags: u32,
    pub _pad: u32,
    /// Ticks so far at which no fresh command had arrived in time.
    pub late_commands: u64,
    /// Ticks so far spent under the hardware watchdog.
    pub watchdog_ticks: u64,
    /// The publish stamp of the command applied in the step that ended at this tick (0: none,
    /// or a held one), and CLOCK_MONOTONIC when that step began, ns: the command → applied hop.
    pub applied_command_stamp_ns: u64,
    pub applied_at_ns: u64,
}

wire_type!(
    GroundTruth,
    Some("qv::GroundTruth"),
    [
        header,
        trunk_position_m,
        trunk_orientation_wxyz,
        trunk_linear_velocity_mps,
        trunk_angular_velocity_rad_s,
        foot_position_m,
        foot_normal_force_n,
        joints,
        terrain_height_m,
        flags,
        _pad,
        late_commands,
        watchdog_ticks,
        applied_command_stamp_ns,
        applied_at_ns
    ]
);

sample!(GroundTruth);

/// Bit flags of [`StateEstimate::flags`].
pub mod estimate_flags {
    /// Predicted forward without a fresh sensor sample.
    pub const PREDICTED: u32 = 1;
    /// Passed through from the simulator's ground truth (debugging only).
    pub const FROM_TRUTH: u32 = 2;
    /// The leg's stance foot was found slipping and weighed down (one bit per leg from
    /// `SLIPPING_RF`, in the legs' order).
    pub const SLIPPING_RF: u32 = 4;

    /// The bit of `leg`'s slipping foot.
    pub const fn slipping(leg: crate::Leg) -> u32 {
        SLIPPING_RF << leg.index()
    }
}

/// The estimated trunk state. Service [`ServiceNames::estimate`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::StateEstimate"))]
pub struct StateEstimate {
    pub header: Header,
    /// Trunk reference point in the world, m.
    pub position_m: [f64; 3],
    /// Trunk orientation, body → world, `[w, x, y, z]`.
    pub orientation_wxyz: [f64; 4],
    /// Trunk linear velocity in the world frame, m/s.
    pub linear_velocity_mps: [f64; 3],
    /// Trunk angular velocity in the body frame, rad/s.
    pub angular_velocity_rad_s: [f64; 3],
    /// Foot positions relative to the trunk in the body frame, m.
    pub foot_position_body_m: [[f64; 3]; NUM_LEGS],
    /// Foot positions in the world, m.
    pub foot_position_world_m: [[f64; 3]; NUM_LEGS],
    /// Joint state, copied from the sensor sample it was computed from.
    pub joints: JointState,
    /// Contact normal force of each foot, N, copied from the sensor sample.
    pub foot_force_n: [f64; NUM_LEGS],
    /// Contact state per leg: 1 in contact, 0 not.
    pub contact: [u8; NUM_LEGS],
    /// [`estimate_flags`].
    pub flags: u32,
}

wire_type!(
    StateEstimate,
    Some("qv::StateEstimate"),
    [
        header,
        position_m,
        orientation_wxyz,
        linear_velocity_mps,
        angular_velocity_rad_s,
        foot_position_body_m,
        foot_position_world_m,
        joints,
        foot_force_n,
        contact,
        flags
    ]
);

sample!(StateEstimate, |s| is_unit_quaternion(&s.orientation_wxyz));

/// Gait the planner asks for.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Gait {
    /// Four-leg stand.
    #[default]
    Stand = 0,
    /// Trot (diagonal pairs RF+LH and LF+RH).
    Trot = 1,
}

impl Gait {
    pub const fn name(self) -> &'static str {
        match self {
            Gait::Stand => "stand",
            Gait::Trot => "trot",
        }
    }
}

/// The upper controller's plan, latched by the VMC. Service [`ServiceNames::plan`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::PlanSample"))]
pub struct PlanSample {
    pub header: Header,
    /// A [`Gait`] as `u32`.
    pub gait: u32,
    pub _pad: u32,
    /// Desired forward velocity in the heading frame, m/s.
    pub forward_mps: f64,
    /// Desired lateral velocity in the heading frame, m/s.
    pub lateral_mps: f64,
    /// Desired yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
    /// Desired trunk height above the terrain, m.
    pub height_m: f64,
    /// Swing foot lift height, m.
    pub step_height_m: f64,
    /// Stance duration of one leg pair, s.
    pub stance_s: f64,
    /// Swing duration of one leg pair, s.
    pub swing_s: f64,
    /// How long after its sim time this plan may be used before it is stale, s.
    pub valid_for_s: f64,
    /// 1: `yaw_rad` is the desired heading (path following); 0: integrate `yaw_rate_rad_s`.
    pub yaw_absolute: u32,
    /// 1: exploratory swing, eq. (27) — end the swing on early touchdown.
    pub exploratory: u32,
    /// Desired heading, rad (with `yaw_absolute`).
    pub yaw_rad: f64,
    /// Foothold offset of the attitude adjustment, eq. (28)–(29), heading frame (x, y), m.
    pub foothold_offset_m: [f64; 2],
    /// Slope feed-forward proportions of eq. (30), k_Fx, k_Fy ∈ [0, 1].
    pub k_fx: f64,
    pub k_fy: f64,
    /// Descent speed after a late touchdown, eq. (27), m/s.
    pub k_sw_mps: f64,
    /// Terrain complexity index of eq. (32) behind this plan, m.
    pub s_tci_m: f64,
    /// Planned speed of eq. (31), m/s.
    pub planned_speed_mps: f64,
}

wire_type!(
    PlanSample,
    Some("qv::PlanSample"),
    [
        header,
        gait,
        _pad,
        forward_mps,
        lateral_mps,
        yaw_rate_rad_s,
        height_m,
        step_height_m,
        stance_s,
        swing_s,
        valid_for_s,
        yaw_absolute,
        exploratory,
        yaw_rad,
        foothold_offset_m,
        k_fx,
        k_fy,
        k_sw_mps,
        s_tci_m,
        planned_speed_mps
    ]
);

sample!(PlanSample, |s| Gait::from_wire(s.gait).is_some()
    && s.height_m > 0.0
    && s.stance_s > 0.0
    && s.swing_s > 0.0
    && s.valid_for_s > 0.0
    && s.header.next_tick > s.header.tick);

/// What the bottom controller is doing.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ControlMode {
    /// Joint-space PD stand holding the home posture (also the safe fallback).
    #[default]
    PdStand = 0,
    /// Joint damping only.
    Damping = 1,
    /// Whole-body virtual model control.
    Vmc = 2,
}

/// Joint torques for one tick. Service [`ServiceNames::command`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::JointCommand"))]
pub struct JointCommand {
    pub header: Header,
    /// A [`ControlMode`] as `u32`.
    pub mode: u32,
    pub _pad: u32,
    /// Joint torques, N·m, contract joint order.
    pub torque_nm: [f64; NUM_JOINTS],
}

wire_type!(
    JointCommand,
    Some("qv::JointCommand"),
    [header, mode, _pad, torque_nm]
);

impl JointCommand {
    /// Whether every torque is within its joint's limit (`limits_nm`, contract joint order):
    /// the drives' gate refuses a command beyond one, it does not saturate it.
    pub fn within(&self, limits_nm: &[f64; NUM_JOINTS]) -> bool {
        self.torque_nm
            .iter()
            .zip(limits_nm)
            .all(|(t, limit)| t.abs() <= *limit)
    }
}

sample!(JointCommand, |s| ControlMode::from_wire(s.mode).is_some());

impl Corrupt for StateEstimate {
    fn corrupt(&mut self, how: Corruption) {
        match how {
            Corruption::Nan => self.position_m[2] = f64::NAN,
            Corruption::Inf => self.linear_velocity_mps[0] = f64::INFINITY,
            Corruption::OutOfRange => self.orientation_wxyz = [2.0, 0.0, 0.0, 0.0],
        }
    }
}

impl Corrupt for PlanSample {
    fn corrupt(&mut self, how: Corruption) {
        match how {
            Corruption::Nan => self.forward_mps = f64::NAN,
            Corruption::Inf => self.yaw_rate_rad_s = f64::INFINITY,
            Corruption::OutOfRange => self.height_m = -1.0,
        }
    }
}

impl Corrupt for JointCommand {
    fn corrupt(&mut self, how: Corruption) {
        match how {
            Corruption::Nan => self.torque_nm[0] = f64::NAN,
            Corruption::Inf => self.torque_nm[1] = f64::INFINITY,
            // Far beyond any joint's limit: the sim refuses it rather than saturate it.
            Corruption::OutOfRange => self.torque_nm[2] = 1.0e6,
        }
    }
}

/// A square patch of terrain heights around the trunk: the planner's "perception" for the
/// terrain complexity index. Service [`ServiceNames::terrain_patch`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::TerrainPatch"))]
pub struct TerrainPatch {
    pub header: Header,
    /// World x, y of the patch centre, m.
    pub center_m: [f64; 2],
    /// Cell size, m.
    pub cell_m: f64,
    /// Heights, row-major, row = y index, column = x index; cell (i, j) is at
    /// `center + ((j − N/2 + 0.5) cell, (i − N/2 + 0.5) cell)`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "as_sequence"))]
    pub height_m: [f64; PATCH_CELLS * PATCH_CELLS],
}

wire_type!(
    TerrainPatch,
    Some("qv::TerrainPatch"),
    [header, center_m, cell_m, height_m]
);

/// Serde writes arrays up to 32 long; longer ones as a sequence.
#[cfg(feature = "serde")]
fn as_sequence<S: serde::Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(v)
}

impl Default for TerrainPatch {
    fn default() -> Self {
        Self {
            header: Header::default(),
            center_m: [0.0; 2],
            cell_m: 0.0,
            height_m: [0.0; PATCH_CELLS * PATCH_CELLS],
        }
    }
}

sample!(TerrainPatch);

/// Life-cycle state of a process.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ProcessState {
    /// Ports created, waiting for inputs.
    #[default]
    Ready = 0,
    /// Cycling.
    Running = 1,
    /// The sim only: the scenario's last tick has been published.
    Finished = 2,
    /// Shutting down.
    Stopping = 3,
}

/// What a process is blocked on (lockstep), as its heartbeat says: the stream whose sample of
/// [`ProcessStatus::awaits_tick`] it needs before it can go on. The supervisor finds a
/// deadlock from these (every live process waits, and none of the awaited samples is on its
/// way).
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Awaits {
    /// Not blocked, or not said.
    #[default]
    Nothing = 0,
    /// `sim/sensors` (an estimator's input).
    Sensors = 1,
    /// `sim/ground_truth` (the truth-mode estimator's side input).
    GroundTruth = 2,
    /// `estimator/estimate` (the planner's and the VMC's input).
    Estimate = 3,
    /// `planner/plan` of the active planner (the VMC, before the command of a tick a plan is
    /// due at).
    Plan = 4,
    /// `vmc/command` of the active VMC (the sim, before it steps).
    Command = 5,
    /// `supervisor/lockstep`, the clock gate (the sim, before it publishes a tick).
    Release = 6,
    /// `supervisor/control` (a stage with a hot standby, before its first step: which instance
    /// is active, and from which tick, is the control's word).
    Control = 7,
}

impl Awaits {
    /// The stream a process of `kind` publishes, as a thing to wait for.
    pub fn output_of(kind: ProducerKind) -> Self {
        match kind {
            ProducerKind::Sim => Awaits::Sensors,
            ProducerKind::Estimator => Awaits::Estimate,
            ProducerKind::Planner => Awaits::Plan,
            ProducerKind::Vmc => Awaits::Command,
            ProducerKind::Supervisor => Awaits::Release,
            ProducerKind::Unknown => Awaits::Nothing,
        }
    }

    /// Who publishes the awaited stream.
    pub fn producer(self) -> Option<ProducerKind> {
        match self {
            Awaits::Nothing => None,
            Awaits::Sensors | Awaits::GroundTruth => Some(ProducerKind::Sim),
            Awaits::Estimate => Some(ProducerKind::Estimator),
            Awaits::Plan => Some(ProducerKind::Planner),
            Awaits::Command => Some(ProducerKind::Vmc),
            Awaits::Release | Awaits::Control => Some(ProducerKind::Supervisor),
        }
    }

    /// The service leaf it names (`estimator/estimate`).
    pub fn service(self) -> &'static str {
        match self {
            Awaits::Nothing => "",
            Awaits::Sensors => "sim/sensors",
            Awaits::GroundTruth => "sim/ground_truth",
            Awaits::Estimate => "estimator/estimate",
            Awaits::Plan => "planner/plan",
            Awaits::Command => "vmc/command",
            Awaits::Release => "supervisor/lockstep",
            Awaits::Control => "supervisor/control",
        }
    }
}

/// Heartbeat and counters of one process, published at readiness, a few times a second while
/// running, and at shutdown. Service [`ServiceNames::status`] (one service, many publishers).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::ProcessStatus"))]
pub struct ProcessStatus {
    pub header: Header,
    /// A [`ProcessState`] as `u32`.
    pub state: u32,
    /// Lockstep: an [`Awaits`] as `u32`, what the process is blocked on as it reports.
    pub awaits: u32,
    /// The tick of the awaited sample (with `awaits`).
    pub awaits_tick: u64,
    /// Operating-system process id.
    pub pid: u64,
    /// Cycles (samples produced) so far.
    pub cycles: u64,
    /// Input samples rejected so far (non-finite, wrong contract version, out of range).
    pub rejected_samples: u64,
    /// Input samples that arrived too late to be used.
    pub late_samples: u64,
    /// Worst compute time of one cycle so far, ns.
    pub max_compute_ns: u64,
    /// Sum of compute times, ns (mean = sum / cycles).
    pub total_compute_ns: u64,
    /// Outputs an injected fault ([`FaultOrder`]) was applied to; for a drop also the ticks of
    /// its window a realtime process skipped for a newer input (they carry nothing either).
    pub faults_applied: u64,
    /// Periods overrun (the realtime sim: a step that ended after the next step was due slips
    /// the clock by the overrun).
    pub overruns: u64,
    /// Sum and worst of the compute time of up to two stages of a cycle that a process times
    /// apart (the leg test: its VMC law and its inverse-dynamics law), ns; 0 when unused.
    pub stage_total_compute_ns: [u64; 2],
    /// The worst compute time of each of those stages, ns.
    pub stage_max_compute_ns: [u64; 2],
}

wire_type!(
    ProcessStatus,
    Some("qv::ProcessStatus"),
    [
        header,
        state,
        awaits,
        awaits_tick,
        pid,
        cycles,
        rejected_samples,
        late_samples,
        max_compute_ns,
        total_compute_ns,
        faults_applied,
        overruns,
        stage_total_compute_ns,
        stage_max_compute_ns
    ]
);

sample!(ProcessStatus);

/// What the stack as a whole is doing, decided by the supervisor from the deadlines it watches.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SystemMode {
    /// Every stage on time.
    #[default]
    Nominal = 0,
    /// The planner is late: the VMC holds the last plan (until its validity runs out).
    HoldPlan = 1,
    /// The state estimate is late beyond the launch file's limit: the VMC holds its safe stand.
    SafeStand = 2,
    /// The VMC is silent: the sim's watchdog damps the joints.
    Watchdog = 3,
}

impl SystemMode {
    pub const fn name(self) -> &'static str {
        match self {
            SystemMode::Nominal => "nominal",
            SystemMode::HoldPlan => "hold_plan",
            SystemMode::SafeStand => "safe_stand",
            SystemMode::Watchdog => "watchdog",
        }
    }
}

/// The supervisor's orders to the stack, published on every change and twice a second (a
/// process that (re)starts gets the last one from the service's history). Service
/// [`ServiceNames::control`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::Control"))]
pub struct Control {
    pub header: Header,
    /// A [`SystemMode`] as `u32`.
    pub mode: u32,
    /// The planner instance whose plans the VMC uses from tick `active_from_tick` on.
    pub active_planner: u32,
    /// Tick boundary of a planner switch (0: from the start).
    pub active_from_tick: u64,
    /// The planner instance used before `active_from_tick`.
    pub previous_planner: u32,
    /// The VMC instance whose commands drive the robot; a hot standby computes every tick
    /// but publishes only when it is named here.
    pub active_vmc: u32,
    /// The estimator instance whose estimates the planner and the VMC use; a hot standby
    /// estimates from every sensor sample but publishes only when it is named here.
    pub active_estimator: u32,
    /// The stages that are down (dead, restarting): bit `1 << k` for [`ProducerKind`] `k`
    /// ([`Control::is_down`]). In lockstep nobody waits for the output of a stage that is down.
    pub down: u32,
    /// This control applies to ticks from `from_tick` on; a consumer keeps the one before for
    /// older ticks ([`ControlLatch`]). 0: at once. In lockstep the supervisor changes the control
    /// only while the stack is held between two ticks, naming the first tick after the hold, so
    /// every consumer (a lagging standby too) applies it at the same tick.
    pub from_tick: u64,
}

wire_type!(
    Control,
    Some("qv::Control"),
    [
        header,
        mode,
        active_planner,
        active_from_tick,
        previous_planner,
        active_vmc,
        active_estimator,
        down,
        from_tick
    ]
);

impl Control {
    /// Whether the stage of `kind` is down.
    pub fn is_down(&self, kind: ProducerKind) -> bool {
        self.down & (1 << kind as u32) != 0
    }

    /// Marks the stage of `kind` down or up.
    pub fn set_down(&mut self, kind: ProducerKind, down: bool) {
        let bit = 1 << kind as u32;
        if down {
            self.down |= bit;
        } else {
            self.down &= !bit;
        }
    }

    /// The planner instance whose plan serves `tick`.
    pub fn planner_for(&self, tick: u64) -> u32 {
        if tick >= self.active_from_tick {
            self.active_planner
        } else {
            self.previous_planner
        }
    }
}

sample!(Control, |s| SystemMode::from_wire(s.mode).is_some());

/// The [`Control`] in force at each tick: the newest one received whose `from_tick` has come;
/// a newer one supersedes every older one, in force or pending.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlLatch {
    in_force: Control,
    pending: Option<Control>,
    /// Whether any control has been received.
    heard: bool,
}

impl ControlLatch {
    /// Takes in a received control.
    pub fn offer(&mut self, c: Control) {
        self.heard = true;
        self.pending = Some(c);
    }

    /// The control in force at `tick` (ticks are asked in order).
    pub fn for_tick(&mut self, tick: u64) -> Control {
        if let Some(p) = self.pending
            && p.from_tick <= tick
        {
            self.in_force = p;
            self.pending = None;
        }
        self.in_force
    }

    /// The newest control received, in force or not.
    pub fn newest(&self) -> Control {
        self.pending.unwrap_or(self.in_force)
    }

    /// Whether a control has been received at all.
    pub fn heard(&self) -> bool {
        self.heard
    }
}

/// Lockstep's clock gate: the sim publishes tick `k` only once `through_tick ≥ k`. The
/// supervisor keeps it a bounded window ahead of the samples it has taken in (so a stalled
/// supervisor loses none) and holds it where it must act between two ticks (a scheduled
/// fault, a restart, a swap). Service [`ServiceNames::lockstep`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::LockstepRelease"))]
pub struct LockstepRelease {
    pub header: Header,
    /// The last tick the sim may publish.
    pub through_tick: u64,
}

wire_type!(
    LockstepRelease,
    Some("qv::LockstepRelease"),
    [header, through_tick]
);

sample!(LockstepRelease);

/// A fault a process applies to its own output (fault injection and the deadline tests).
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FaultKind {
    /// Publish each output `delay_us` late.
    #[default]
    Delay = 0,
    /// Do not publish the output.
    Drop = 1,
    /// Publish the output with a NaN in its payload.
    Corrupt = 2,
}

/// What a corrupted output carries.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Corruption {
    #[default]
    Nan = 0,
    Inf = 1,
    /// Finite but outside the type's invariants or the consumer's limits.
    OutOfRange = 2,
}

/// An order to one process: apply `kind` to its outputs of ticks `from_tick` up to
/// `from_tick + ticks` (exclusive). Service [`ServiceNames::fault`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::FaultOrder"))]
pub struct FaultOrder {
    pub header: Header,
    /// Who applies it.
    pub target: ProducerId,
    /// A [`FaultKind`] as `u32`.
    pub kind: u32,
    /// For [`FaultKind::Corrupt`], a [`Corruption`] as `u32`.
    pub corruption: u32,
    pub from_tick: u64,
    pub ticks: u64,
    /// For [`FaultKind::Delay`], µs.
    pub delay_us: u64,
}

wire_type!(
    FaultOrder,
    Some("qv::FaultOrder"),
    [header, target, kind, corruption, from_tick, ticks, delay_us]
);

impl FaultOrder {
    /// Whether the order covers the output of `tick`.
    pub fn covers(&self, tick: u64) -> bool {
        tick >= self.from_tick && tick - self.from_tick < self.ticks
    }
}

sample!(FaultOrder);

/// What the planner does once an [`OperatorCommand`]'s deadman has run out.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OperatorAfter {
    /// Back to the scenario's commands (or its path).
    #[default]
    Resume = 0,
    /// Stand until the next operator command.
    Stand = 1,
}

/// An operator's velocity command (`supervisor ctl drive`, `supervisor ctl teleop`), the
/// supervisor → the planner. From tick `header.tick` on and while the sim time is below
/// `header.sim_time_s + valid_for_s` (the deadman), the planner plans it in place of the
/// scenario's commands; then it does as `after` says. Only the supervisor publishes it, so a
/// launch file decides whether a run takes operator commands; in lockstep it names the first
/// tick after a hold, so it lands at the same tick in every run of the same records. Service
/// [`ServiceNames::operator`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::OperatorCommand"))]
pub struct OperatorCommand {
    /// `tick` and `sim_time_s`: the tick the command holds from (the supervisor's stamp).
    pub header: Header,
    /// A [`Gait`] as `u32`: `Stand` stands still whatever the velocities say.
    pub gait: u32,
    /// An [`OperatorAfter`] as `u32`.
    pub after: u32,
    /// Forward velocity in the heading frame, m/s (the planner's speed limits apply).
    pub forward_mps: f64,
    /// Lateral velocity in the heading frame, m/s.
    pub lateral_mps: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
    /// The deadman: how long after its sim time the command holds, s.
    pub valid_for_s: f64,
}

wire_type!(
    OperatorCommand,
    Some("qv::OperatorCommand"),
    [
        header,
        gait,
        after,
        forward_mps,
        lateral_mps,
        yaw_rate_rad_s,
        valid_for_s
    ]
);

sample!(OperatorCommand, |s| Gait::from_wire(s.gait).is_some()
    && OperatorAfter::from_wire(s.after).is_some()
    && s.valid_for_s > 0.0);

impl OperatorCommand {
    /// Whether the command holds at `tick` of sim time `sim_time_s` (its deadman not run out).
    pub fn holds_at(&self, tick: u64, sim_time_s: f64) -> bool {
        tick >= self.header.tick && sim_time_s < self.header.sim_time_s + self.valid_for_s
    }
}

/// Bytes of a text field of the control protocol.
pub const CTL_TEXT_BYTES: usize = 4096;
/// Bytes of a name or path field of the control protocol.
pub const CTL_ARG_BYTES: usize = 512;

/// What `supervisor ctl` asks.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CtlCommand {
    /// The run's state as JSON.
    #[default]
    Status = 0,
    /// Hot swap of `process` to the config `path` (and the program `program`, if given).
    Swap = 1,
    /// Ends the run (as SIGTERM does).
    Stop = 2,
    /// Injects the fault described (as RON) in `path`.
    Inject = 3,
    /// Drives the robot with `drive` (its header and `after` are the supervisor's to set).
    Drive = 4,
}

/// A request to the running supervisor. Service [`ServiceNames::ctl`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::CtlRequest"))]
pub struct CtlRequest {
    pub contract_version: u32,
    /// A [`CtlCommand`] as `u32`.
    pub command: u32,
    /// Process name, NUL-padded UTF-8.
    pub process: [u8; CTL_ARG_BYTES],
    /// Config file (absolute), or the fault as RON, NUL-padded UTF-8.
    pub path: [u8; CTL_ARG_BYTES],
    /// Program to run instead of the project's own binary, NUL-padded UTF-8 (empty: default).
    pub program: [u8; CTL_ARG_BYTES],
    /// For [`CtlCommand::Drive`], the operator's command.
    pub drive: OperatorCommand,
}

wire_type!(
    CtlRequest,
    Some("qv::CtlRequest"),
    [contract_version, command, process, path, program, drive]
);

/// The supervisor's answer.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("qv::CtlResponse"))]
pub struct CtlResponse {
    /// 1: done; 0: refused or failed (the reason is in `text`).
    pub ok: u32,
    pub _pad: u32,
    /// JSON for `status`, a message otherwise; NUL-padded UTF-8.
    pub text: [u8; CTL_TEXT_BYTES],
}

wire_type!(CtlResponse, Some("qv::CtlResponse"), [ok, _pad, text]);

/// Writes `s` into a NUL-padded fixed field; `None` when it does not fit.
pub fn put_text<const N: usize>(s: &str) -> Option<[u8; N]> {
    let bytes = s.as_bytes();
    if bytes.len() > N || bytes.contains(&0) {
        return None;
    }
    let mut out = [0u8; N];
    out[..bytes.len()].copy_from_slice(bytes);
    Some(out)
}

/// Reads a NUL-padded fixed field; `None` when it is not UTF-8.
pub fn get_text(field: &[u8]) -> Option<&str> {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    core::str::from_utf8(&field[..end]).ok()
}

/// The names of every service of one stack, under its domain. The single place service names
/// are spelled.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    domain: String,
}

impl ServiceNames {
    /// Names for the stack of `domain` (e.g. the run's unique id).
    pub fn new(domain: &str) -> Self {
        Self {
            domain: domain.to_owned(),
        }
    }

    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// The service `leaf` of this domain (`qv/<domain>/<leaf>`).
    pub fn service(&self, leaf: &str) -> String {
        format!("qv/{}/{}", self.domain, leaf)
    }

    /// [`SensorSample`], sim → estimator.
    pub fn sensors(&self) -> String {
        self.service("sim/sensors")
    }
    /// [`GroundTruth`], sim → evaluation (supervisor) and the estimator's truth mode.
    pub fn ground_truth(&self) -> String {
        self.service("sim/ground_truth")
    }
    /// [`TerrainPatch`], sim → planner.
    pub fn terrain_patch(&self) -> String {
        self.service("sim/terrain_patch")
    }
    /// [`StateEstimate`], estimator → planner, vmc.
    pub fn estimate(&self) -> String {
        self.service("estimator/estimate")
    }
    /// [`PlanSample`], planner → vmc.
    pub fn plan(&self) -> String {
        self.service("planner/plan")
    }
    /// [`JointCommand`], vmc → sim.
    pub fn command(&self) -> String {
        self.service("vmc/command")
    }
    /// [`ProcessStatus`], every process → supervisor.
    pub fn status(&self) -> String {
        self.service("status")
    }
    /// [`Control`], supervisor → every process: the system mode and the active planner.
    pub fn control(&self) -> String {
        self.service("supervisor/control")
    }
    /// [`FaultOrder`], supervisor → the process it targets.
    pub fn fault(&self) -> String {
        self.service("supervisor/fault")
    }
    /// [`LockstepRelease`], supervisor → sim (lockstep runs only).
    pub fn lockstep(&self) -> String {
        self.service("supervisor/lockstep")
    }
    /// [`OperatorCommand`], supervisor → planner (runs whose launch file takes them).
    pub fn operator(&self) -> String {
        self.service("supervisor/operator")
    }
    /// Request-response [`CtlRequest`] → [`CtlResponse`]: `supervisor ctl` → the supervisor.
    pub fn ctl(&self) -> String {
        self.service("supervisor/ctl")
    }

    /// The service whose samples wake a process of `kind`, and the kind that publishes them: the
    /// contract's graph (sim → estimator → planner, vmc → sim).
    pub fn input_of(&self, kind: ProducerKind) -> (String, ProducerKind) {
        let from = Self::input_producer(kind);
        let service = match from {
            ProducerKind::Sim => self.sensors(),
            ProducerKind::Estimator => self.estimate(),
            ProducerKind::Vmc => self.command(),
            _ => self.status(),
        };
        (service, from)
    }

    /// Who publishes the samples that wake a process of `kind` ([`ServiceNames::input_of`]).
    pub fn input_producer(kind: ProducerKind) -> ProducerKind {
        match kind {
            ProducerKind::Estimator => ProducerKind::Sim,
            ProducerKind::Planner | ProducerKind::Vmc => ProducerKind::Estimator,
            ProducerKind::Sim => ProducerKind::Vmc,
            ProducerKind::Supervisor | ProducerKind::Unknown => ProducerKind::Unknown,
        }
    }

    /// The service a process of `kind` publishes its output on.
    pub fn output_of(&self, kind: ProducerKind) -> String {
        match kind {
            ProducerKind::Sim => self.sensors(),
            ProducerKind::Estimator => self.estimate(),
            ProducerKind::Planner => self.plan(),
            ProducerKind::Vmc => self.command(),
            ProducerKind::Supervisor | ProducerKind::Unknown => self.control(),
        }
    }

    /// Prefix of every iceoryx2 file of this domain, in /dev/shm and iceoryx2's root folder.
    /// It contains `iox2` so that leak checks that look for iceoryx2 files see ours too.
    pub fn file_prefix(&self) -> String {
        format!("iox2_qv_{}_", self.domain)
    }

    /// Node name of a process of this domain.
    pub fn node_name(&self, process: &str) -> String {
        // Nodes are named like services, so a process and its ports read alike in iceoryx2's tools.
        self.service(process)
    }
}

/// CLOCK_MONOTONIC now, ns: the clock of every stamp in the contract.
pub fn monotonic_ns() -> u64 {
    // std's Instant is CLOCK_MONOTONIC on Linux but opaque; read the clock directly so stamps
    // are comparable across processes.
    let mut ts = Timespec::default();
    // SAFETY: clock_gettime writes a timespec into the valid pointer we pass.
    unsafe { clock_gettime(CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[repr(C)]
#[derive(Default)]
struct Timespec {
    tv_sec: i64,
    tv_nsec: i64,
}

const CLOCK_MONOTONIC: i32 = 1;

unsafe extern "C" {
    fn clock_gettime(clk_id: i32, tp: *mut Timespec) -> i32;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leg_and_joint_order_is_the_papers() {
        assert_eq!(Leg::ALL.map(Leg::name), ["RF", "LF", "RH", "LH"]);
        assert_eq!(joint_index(Leg::RH, 2), 8);
        assert_eq!(Leg::RF.side_sign(), -1.0);
        assert_eq!(Leg::LH.fore_aft_sign(), -1.0);
    }

    #[test]
    fn services_of_two_domains_differ() {
        let a = ServiceNames::new("a");
        let b = ServiceNames::new("b");
        for (x, y) in [
            (a.sensors(), b.sensors()),
            (a.command(), b.command()),
            (a.status(), b.status()),
            (a.file_prefix(), b.file_prefix()),
        ] {
            assert_ne!(x, y);
        }
    }

    #[test]
    fn non_finite_payload_is_detected() {
        let mut c = JointCommand::default();
        assert!(c.is_finite());
        c.torque_nm[5] = f64::NAN;
        assert!(!c.is_finite());
        let mut s = SensorSample::default();
        s.imu.angular_velocity_rad_s[1] = f64::INFINITY;
        assert!(!s.is_finite());
    }

    #[test]
    fn every_float_of_every_sample_is_checked_the_headers_time_included() {
        fn header_time_is_checked<T: Sample>() {
            let mut v = T::default();
            assert!(v.is_finite(), "{v:?}");
            v.header_mut().sim_time_s = f64::NAN;
            assert!(!v.is_finite(), "{}", core::any::type_name::<T>());
        }
        header_time_is_checked::<SensorSample>();
        header_time_is_checked::<GroundTruth>();
        header_time_is_checked::<StateEstimate>();
        header_time_is_checked::<PlanSample>();
        header_time_is_checked::<JointCommand>();
        header_time_is_checked::<TerrainPatch>();
        header_time_is_checked::<ProcessStatus>();
        header_time_is_checked::<Control>();
        header_time_is_checked::<LockstepRelease>();
        header_time_is_checked::<FaultOrder>();
        // A nested array of arrays (the feet's positions) and a scalar (the terrain's cell).
        let mut t = GroundTruth::default();
        t.foot_normal_force_n[3][1] = f64::NEG_INFINITY;
        assert!(!t.is_finite());
        let p = TerrainPatch {
            cell_m: f64::NAN,
            ..Default::default()
        };
        assert!(!p.is_finite());
    }

    #[test]
    fn every_corruption_of_every_output_fails_its_own_check() {
        fn refused<T: Sample + Corrupt>(valid: T) {
            assert!(valid.is_finite() && valid.is_consistent(), "{valid:?}");
            for how in Corruption::ALL {
                let mut bad = valid;
                bad.corrupt(*how);
                let caught = !bad.is_finite() || !bad.is_consistent();
                // Out of range for a command is the sim's torque limit, not the type's.
                let judged_by_consumer = *how == Corruption::OutOfRange
                    && core::any::type_name::<T>().ends_with("JointCommand");
                assert!(caught || judged_by_consumer, "{how:?} of {bad:?}");
            }
        }
        refused(StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        });
        let plan = PlanSample {
            header: Header::new(10, 0.01, ProducerId::default(), Provenance::default()),
            height_m: 0.3,
            stance_s: 0.2,
            swing_s: 0.2,
            valid_for_s: 0.1,
            ..Default::default()
        };
        refused(plan);
        // A plan must say when the next comes: the VMC would otherwise wait for it every tick.
        let mut silent = plan;
        silent.header.next_tick = 10;
        assert!(!silent.is_consistent());
        refused(JointCommand::default());
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}

/// Enums travel as `u32` (an out-of-range value from a faulty or rogue publisher must be a
/// rejected sample, not undefined behaviour); this converts them back.
pub trait WireEnum: Sized + Copy + 'static {
    const ALL: &'static [Self];
    fn to_wire(self) -> u32;
    fn from_wire(raw: u32) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.to_wire() == raw)
    }
}

macro_rules! wire_enum {
    ($t:ty, [$($v:expr),* $(,)?]) => {
        impl WireEnum for $t {
            const ALL: &'static [Self] = &[$($v),*];
            fn to_wire(self) -> u32 {
                self as u32
            }
        }
    };
}

wire_enum!(
    ProducerKind,
    [
        ProducerKind::Unknown,
        ProducerKind::Sim,
        ProducerKind::Estimator,
        ProducerKind::Planner,
        ProducerKind::Vmc,
        ProducerKind::Supervisor
    ]
);
wire_enum!(Gait, [Gait::Stand, Gait::Trot]);
wire_enum!(OperatorAfter, [OperatorAfter::Resume, OperatorAfter::Stand]);
wire_enum!(
    Awaits,
    [
        Awaits::Nothing,
        Awaits::Sensors,
        Awaits::GroundTruth,
        Awaits::Estimate,
        Awaits::Plan,
        Awaits::Command,
        Awaits::Release,
        Awaits::Control
    ]
);
wire_enum!(
    SystemMode,
    [
        SystemMode::Nominal,
        SystemMode::HoldPlan,
        SystemMode::SafeStand,
        SystemMode::Watchdog
    ]
);
wire_enum!(
    FaultKind,
    [FaultKind::Delay, FaultKind::Drop, FaultKind::Corrupt]
);
wire_enum!(
    Corruption,
    [Corruption::Nan, Corruption::Inf, Corruption::OutOfRange]
);
wire_enum!(
    CtlCommand,
    [
        CtlCommand::Status,
        CtlCommand::Swap,
        CtlCommand::Stop,
        CtlCommand::Inject,
        CtlCommand::Drive
    ]
);
wire_enum!(
    ControlMode,
    [ControlMode::PdStand, ControlMode::Damping, ControlMode::Vmc]
);
wire_enum!(
    ProcessState,
    [
        ProcessState::Ready,
        ProcessState::Running,
        ProcessState::Finished,
        ProcessState::Stopping
    ]
);

impl ProducerId {
    pub fn new(kind: ProducerKind, instance: u32) -> Self {
        Self {
            kind: kind.to_wire(),
            instance,
        }
    }
}

/// Roll, pitch, yaw (rad, ZYX Tait–Bryan: yaw about world z, then pitch, then roll) of a
/// contract quaternion `[w, x, y, z]`.
pub fn roll_pitch_yaw(q: &[f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = *q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// Forward and lateral components (m/s) of a world-frame velocity in the heading frame of
/// `yaw_rad` (x along the heading, y to its left).
pub fn heading_frame(v_world: &[f64; 3], yaw_rad: f64) -> [f64; 2] {
    let (s, c) = yaw_rad.sin_cos();
    [
        c * v_world[0] + s * v_world[1],
        -s * v_world[0] + c * v_world[1],
    ]
}

#[cfg(test)]
mod euler_tests {
    #[test]
    fn roll_pitch_yaw_of_elementary_rotations() {
        let (s, c) = (0.3f64 / 2.0).sin_cos();
        let r = super::roll_pitch_yaw(&[c, s, 0.0, 0.0]);
        assert!((r[0] - 0.3).abs() < 1e-12 && r[1].abs() < 1e-12);
        let p = super::roll_pitch_yaw(&[c, 0.0, s, 0.0]);
        assert!((p[1] - 0.3).abs() < 1e-12);
        let y = super::roll_pitch_yaw(&[c, 0.0, 0.0, s]);
        assert!((y[2] - 0.3).abs() < 1e-12);
    }
}
