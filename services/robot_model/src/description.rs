//! The robot description file.

use std::path::Path;

use config_io::{ConfigError, Invalid, Validate, check};
use serde::Deserialize;
use shm_types::{JOINTS_PER_LEG, Leg, NUM_JOINTS};

/// Mass properties of one rigid link. `com_m` is in the link's joint frame, given for the left
/// front leg; other legs mirror it.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkInertia {
    pub mass_kg: f64,
    /// Principal moments about the centre of mass, kg·m².
    pub inertia_diag_kgm2: [f64; 3],
    pub com_m: [f64; 3],
}

/// The trunk.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TrunkDescription {
    pub mass_kg: f64,
    pub inertia_diag_kgm2: [f64; 3],
    pub com_m: [f64; 3],
    /// Collision box half-extents, m.
    pub half_extents_m: [f64; 3],
}

/// How the robot is drawn (the replay, the Foxglove scene, the URDF's visuals); the physics
/// never reads it.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Visual {
    /// The trunk's shell (length, width, height), m: the A1's is wider than the box the sim
    /// collides.
    pub trunk_size_m: [f64; 3],
    /// The hip roll motors, fixed to the trunk around each hip roll axis: radius and length, m.
    pub hip_motor_radius_m: f64,
    pub hip_motor_length_m: f64,
}

/// Leg geometry, shared by all four legs (mirrored).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LegGeometry {
    /// Hip roll joint in the trunk frame for the left front leg, (|x|, |y|, z), m.
    pub hip_offset_m: [f64; 3],
    /// Lateral distance from the hip roll joint to the thigh (pitch) joint, m (l1).
    pub thigh_offset_m: f64,
    /// Thigh length, hip pitch joint → knee, m (l2).
    pub thigh_length_m: f64,
    /// Calf length, knee → foot centre, m (l3).
    pub calf_length_m: f64,
    pub foot_radius_m: f64,
}

/// One joint's actuator and range.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointLimit {
    /// The drive's torque limit, N·m: the sim saturates at it, the command gate refuses beyond
    /// it, the VMC saturates its own output at it.
    pub torque_nm: f64,
    /// The drive's speed limit, rad/s: at it the motor cannot push further that way.
    pub speed_rad_s: f64,
    /// The joint's range, rad.
    pub range_rad: (f64, f64),
}

/// Each joint's limits (every leg's joint of a kind alike).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(try_from = "JointLimitsFile")]
pub struct JointLimits {
    pub hip_roll: JointLimit,
    pub hip_pitch: JointLimit,
    pub knee: JointLimit,
}

/// `joints` as written: per joint, or the one-limit-for-all form files had before, which is
/// refused with what to write instead.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointLimitsFile {
    #[serde(default, deserialize_with = "present")]
    hip_roll: Option<JointLimit>,
    #[serde(default, deserialize_with = "present")]
    hip_pitch: Option<JointLimit>,
    #[serde(default, deserialize_with = "present")]
    knee: Option<JointLimit>,
    #[serde(default, deserialize_with = "present")]
    torque_limit_nm: Option<f64>,
    #[serde(default, deserialize_with = "present")]
    speed_limit_rad_s: Option<f64>,
    #[serde(default, deserialize_with = "present")]
    hip_roll_range_rad: Option<(f64, f64)>,
    #[serde(default, deserialize_with = "present")]
    hip_pitch_range_rad: Option<(f64, f64)>,
    #[serde(default, deserialize_with = "present")]
    knee_range_rad: Option<(f64, f64)>,
}

/// A field written as its plain value (RON would want `Some(…)` for an `Option`); absent: None.
fn present<'de, D: serde::Deserializer<'de>, T: Deserialize<'de>>(
    d: D,
) -> Result<Option<T>, D::Error> {
    T::deserialize(d).map(Some)
}

impl TryFrom<JointLimitsFile> for JointLimits {
    type Error = String;

    fn try_from(f: JointLimitsFile) -> Result<Self, String> {
        if let Some(torque) = f.torque_limit_nm {
            let speed = f.speed_limit_rad_s.unwrap_or(f64::NAN);
            let joint = |name: &str, range: Option<(f64, f64)>| {
                let (lo, hi) = range.unwrap_or((f64::NAN, f64::NAN));
                format!(
                    "{name}: (torque_nm: {torque}, speed_rad_s: {speed}, range_rad: ({lo}, {hi}))"
                )
            };
            return Err(format!(
                "`joints.torque_limit_nm`: one torque limit for every joint is no longer read; \
                 give each joint its own, e.g. for these values `joints: ({}, {}, {})`",
                joint("hip_roll", f.hip_roll_range_rad),
                joint("hip_pitch", f.hip_pitch_range_rad),
                joint("knee", f.knee_range_rad),
            ));
        }
        let missing = |name: &str| {
            format!(
                "`joints.{name}`: missing; give (torque_nm: …, speed_rad_s: …, range_rad: (…, …))"
            )
        };
        Ok(Self {
            hip_roll: f.hip_roll.ok_or_else(|| missing("hip_roll"))?,
            hip_pitch: f.hip_pitch.ok_or_else(|| missing("hip_pitch"))?,
            knee: f.knee.ok_or_else(|| missing("knee"))?,
        })
    }
}

impl JointLimits {
    /// The limits of joint `j` of a leg (0 hip roll, 1 hip pitch, 2 knee).
    pub fn of(&self, j: usize) -> &JointLimit {
        match j {
            0 => &self.hip_roll,
            1 => &self.hip_pitch,
            _ => &self.knee,
        }
    }

    /// Range of joint `j` (0 hip roll, 1 hip pitch, 2 knee).
    pub fn range(&self, j: usize) -> (f64, f64) {
        self.of(j).range_rad
    }

    /// The torque limit of every joint of the robot (index `shm_types::joint_index`), N·m.
    pub fn torque_limits_nm(&self) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|k| self.of(k % JOINTS_PER_LEG).torque_nm)
    }

    /// The speed limit of every joint of the robot, rad/s.
    pub fn speed_limits_rad_s(&self) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|k| self.of(k % JOINTS_PER_LEG).speed_rad_s)
    }
}

/// The home (stand) posture.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Home {
    /// Joint angles of every leg, (hip roll, hip pitch, knee), rad.
    pub q_rad: [f64; JOINTS_PER_LEG],
    /// Trunk height of this posture on flat ground, m.
    pub trunk_height_m: f64,
}

/// The whole robot description, `configs/robots/*.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    pub name: String,
    pub trunk: TrunkDescription,
    pub legs: LegGeometry,
    pub hip: LinkInertia,
    pub thigh: LinkInertia,
    pub calf: LinkInertia,
    pub joints: JointLimits,
    pub home: Home,
    pub foot_friction: f64,
    /// How it is drawn; without it, the collision box and motors as high as the trunk.
    #[serde(default)]
    pub visual: Option<Visual>,
}

impl RobotDescription {
    /// Loads and validates a robot description file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        config_io::load(path)
    }

    /// Total mass, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.trunk.mass_kg + 4.0 * (self.hip.mass_kg + self.thigh.mass_kg + self.calf.mass_kg)
    }

    /// The whole robot's centre of mass in the trunk frame, m, with each leg's mass at its hip:
    /// the legs' own offsets mirror from side to side and fore to aft, so in a symmetric
    /// posture they cancel, and what is left is the trunk's own offset.
    pub fn centre_of_mass_m(&self) -> [f64; 3] {
        let leg_kg = self.hip.mass_kg + self.thigh.mass_kg + self.calf.mass_kg;
        let mut c = self.trunk.com_m.map(|v| v * self.trunk.mass_kg);
        for leg in Leg::ALL {
            let h = self.hip_position_m(leg);
            for k in 0..3 {
                c[k] += leg_kg * h[k];
            }
        }
        c.map(|v| v / self.total_mass_kg())
    }

    /// How the robot is drawn: its `visual` block, or the collision box with hip motors as
    /// high as it.
    pub fn visual(&self) -> Visual {
        self.visual.clone().unwrap_or_else(|| {
            let size = self.trunk.half_extents_m.map(|h| 2.0 * h);
            Visual {
                trunk_size_m: size,
                hip_motor_radius_m: size[2] / 2.0,
                hip_motor_length_m: size[2],
            }
        })
    }

    /// Hip roll joint of `leg` in the trunk frame, m.
    pub fn hip_position_m(&self, leg: Leg) -> [f64; 3] {
        let [x, y, z] = self.legs.hip_offset_m;
        [x * leg.fore_aft_sign(), y * leg.side_sign(), z]
    }

    /// A link's centre of mass for `leg`, mirrored from the left front values.
    pub fn mirrored_com_m(link: &LinkInertia, leg: Leg) -> [f64; 3] {
        let [x, y, z] = link.com_m;
        [x * leg.fore_aft_sign(), y * leg.side_sign(), z]
    }
}

/// The physical ranges of a robot file: a legged robot from a gram-link toy to a tonne.
mod ranges {
    /// Lightest link, kg (a link of zero mass makes a singular body).
    pub const MIN_LINK_KG: f64 = 1e-3;
    pub const MAX_LINK_KG: f64 = 1e3;
    /// Smallest principal inertia, kg·m² (a 1 g point 1 cm off its axis).
    pub const MIN_INERTIA_KGM2: f64 = 1e-7;
    pub const MAX_INERTIA_KGM2: f64 = 1e3;
    /// Shortest link or body size, m.
    pub const MIN_LENGTH_M: f64 = 1e-3;
    /// Longest leg segment, body size or offset, m.
    pub const MAX_LENGTH_M: f64 = 5.0;
    pub const MAX_TORQUE_NM: f64 = 1e4;
    pub const MAX_SPEED_RAD_S: f64 = 1e3;
    /// Joint limits within one turn either way, rad.
    pub const MAX_ANGLE_RAD: f64 = std::f64::consts::TAU;
    /// Coulomb friction coefficient (rubber on concrete ~1).
    pub const MAX_FRICTION: f64 = 10.0;
}

fn link(name: &str, l: &LinkInertia) -> Result<(), Invalid> {
    use ranges::*;
    check::within(
        &format!("{name}.mass_kg"),
        l.mass_kg,
        MIN_LINK_KG,
        MAX_LINK_KG,
    )?;
    for (i, v) in l.inertia_diag_kgm2.iter().enumerate() {
        let f = format!("{name}.inertia_diag_kgm2[{i}]");
        check::within(&f, *v, MIN_INERTIA_KGM2, MAX_INERTIA_KGM2)?;
    }
    for (i, v) in l.com_m.iter().enumerate() {
        check::within(
            &format!("{name}.com_m[{i}]"),
            *v,
            -MAX_LENGTH_M,
            MAX_LENGTH_M,
        )?;
    }
    Ok(())
}

impl Validate for RobotDescription {
    fn validate(&self) -> Result<(), Invalid> {
        use ranges::*;
        let length = |f: &str, v: f64| check::within(f, v, MIN_LENGTH_M, MAX_LENGTH_M);
        let t = &self.trunk;
        link(
            "trunk",
            &LinkInertia {
                mass_kg: t.mass_kg,
                inertia_diag_kgm2: t.inertia_diag_kgm2,
                com_m: t.com_m,
            },
        )?;
        if let Some(v) = &self.visual {
            for (i, x) in v.trunk_size_m.iter().enumerate() {
                length(&format!("visual.trunk_size_m[{i}]"), *x)?;
            }
            length("visual.hip_motor_radius_m", v.hip_motor_radius_m)?;
            length("visual.hip_motor_length_m", v.hip_motor_length_m)?;
        }
        for (i, v) in t.half_extents_m.iter().enumerate() {
            length(&format!("trunk.half_extents_m[{i}]"), *v)?;
        }
        link("hip", &self.hip)?;
        link("thigh", &self.thigh)?;
        link("calf", &self.calf)?;
        let g = &self.legs;
        for (i, v) in g.hip_offset_m.iter().enumerate() {
            let f = format!("legs.hip_offset_m[{i}]");
            check::within(&f, *v, -MAX_LENGTH_M, MAX_LENGTH_M)?;
        }
        check::within("legs.thigh_offset_m", g.thigh_offset_m, 0.0, MAX_LENGTH_M)?;
        length("legs.thigh_length_m", g.thigh_length_m)?;
        length("legs.calf_length_m", g.calf_length_m)?;
        length("legs.foot_radius_m", g.foot_radius_m)?;
        let j = &self.joints;
        for (k, joint) in ["hip_roll", "hip_pitch", "knee"].iter().enumerate() {
            let l = j.of(k);
            check::up_to(
                &format!("joints.{joint}.torque_nm"),
                l.torque_nm,
                MAX_TORQUE_NM,
            )?;
            let f = format!("joints.{joint}.speed_rad_s");
            check::up_to(&f, l.speed_rad_s, MAX_SPEED_RAD_S)?;
            let name = &format!("joints.{joint}.range_rad");
            let (lo, hi) = l.range_rad;
            check::within(name, lo, -MAX_ANGLE_RAD, MAX_ANGLE_RAD)?;
            check::within(name, hi, -MAX_ANGLE_RAD, MAX_ANGLE_RAD)?;
            check::range(name, lo, hi)?;
            let q = self.home.q_rad[k];
            if !(lo..=hi).contains(&q) {
                return Err(Invalid::new(
                    format!("home.q_rad[{k}]"),
                    format!("{q} is outside {name} ({lo}, {hi})"),
                ));
            }
        }
        check::up_to(
            "home.trunk_height_m",
            self.home.trunk_height_m,
            MAX_LENGTH_M,
        )?;
        check::within("foot_friction", self.foot_friction, 0.0, MAX_FRICTION)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a1_text() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        std::fs::read_to_string(path).expect("the repository's A1 file")
    }

    #[test]
    fn the_legs_centre_of_mass_cancels_and_the_trunks_offset_is_left() {
        let r: RobotDescription = config_io::parse(Path::new("a1.ron"), &a1_text()).unwrap();
        let c = r.centre_of_mass_m();
        for k in 0..3 {
            let trunk_only = r.trunk.com_m[k] * r.trunk.mass_kg / r.total_mass_kg();
            assert!((c[k] - trunk_only).abs() < 1e-12, "axis {k}: {c:?}");
        }
        // The A1's: 4.8 mm ahead of the trunk origin and 0.8 mm to the left.
        assert!(
            (c[0] - 0.0048).abs() < 1e-4 && (c[1] - 0.00083).abs() < 1e-5,
            "{c:?}"
        );
    }

    #[test]
    fn a1_loads_with_the_documented_mass() {
        let r: RobotDescription = config_io::parse(Path::new("a1.ron"), &a1_text()).unwrap();
        assert!(
            (r.total_mass_kg() - 12.453).abs() < 0.01,
            "{}",
            r.total_mass_kg()
        );
        assert_eq!(r.hip_position_m(Leg::RH), [-0.183, -0.047, 0.0]);
    }

    #[test]
    fn a_file_with_one_torque_limit_for_all_joints_is_told_what_to_write() {
        let old = "joints: (torque_limit_nm: 33.5, speed_limit_rad_s: 21.0, \
                   hip_roll_range_rad: (-0.8, 0.8), hip_pitch_range_rad: (-1.0, 4.1), \
                   knee_range_rad: (-2.6, -0.9)),";
        let text = a1_text();
        let start = text.find("    joints: (").expect("a joints block");
        let end = start + text[start..].find("\n    ),\n").expect("its end") + "\n    ),\n".len();
        let text = format!("{}    {old}\n{}", &text[..start], &text[end..]);
        let e = config_io::parse::<RobotDescription>(Path::new("a1.ron"), &text)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a1.ron"), "{e}");
        assert!(e.contains("joints.torque_limit_nm"), "{e}");
        assert!(
            e.contains("knee: (torque_nm: 33.5, speed_rad_s: 21, range_rad: (-2.6, -0.9))"),
            "{e}"
        );
    }

    #[test]
    fn physically_invalid_values_are_refused_by_field() {
        let cases = [
            ("mass_kg: 4.713", "mass_kg: 0.0", "trunk.mass_kg"),
            (
                "thigh_length_m: 0.2",
                "thigh_length_m: -0.2",
                "legs.thigh_length_m",
            ),
            (
                "knee: (torque_nm: 33.5",
                "knee: (torque_nm: 0.0",
                "joints.knee.torque_nm",
            ),
        ];
        for (from, to, field) in cases {
            let text = a1_text().replacen(from, to, 1);
            let e = config_io::parse::<RobotDescription>(Path::new("a1.ron"), &text)
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("`{field}`")), "{e}");
        }
    }
}
