//! The robot as URDF, for the tools that read robots (Foxglove's URDF layer, RViz, MuJoCo's
//! importer): links with their inertials, the joints with their axes and limits, the trunk box
//! and foot spheres. Link names are the frame names of the run's transforms ([`frame`]), so a
//! URDF layer lines up with the live and recorded `/tf`.

use std::fmt::Write;

use shm_types::Leg;

use crate::{LinkInertia, RobotDescription};

/// Frame (link) names, shared by the URDF and the run's frame transforms.
pub mod frame {
    use shm_types::Leg;

    pub const WORLD: &str = "world";
    pub const TRUNK: &str = "trunk";
    /// The estimate's trunk (a frame of the transforms only).
    pub const TRUNK_ESTIMATE: &str = "trunk_estimate";

    /// The links of one leg, root first: hip (after the hip roll joint), thigh (after hip
    /// pitch), calf (after the knee), foot (the foot sphere's centre, fixed to the calf).
    pub fn leg_links(leg: Leg) -> [String; 4] {
        ["hip", "thigh", "calf", "foot"].map(|l| format!("{}_{l}", leg.name()))
    }

    /// The joint moving each of the first three links.
    pub fn leg_joints(leg: Leg) -> [String; 3] {
        ["hip_roll", "hip_pitch", "knee"].map(|j| format!("{}_{j}", leg.name()))
    }
}

/// The links' colours (RGBA), by material: presentation only, for viewers that show a URDF
/// (Foxglove's URDF layer drew every link white without them).
const MATERIALS: [(&str, [f64; 4]); 3] = [
    ("body", [0.22, 0.24, 0.27, 1.0]),
    ("leg", [0.68, 0.70, 0.73, 1.0]),
    ("foot", [0.08, 0.08, 0.08, 1.0]),
];

/// The foot link's mass: the foot's mass is the calf's (the sim's foot sphere is a massless
/// collider, `sim_process/src/robot.rs`). Without an inertial, MuJoCo's URDF import inferred
/// 33.5 g per foot from the sphere's volume; URDF and some importers refuse a zero mass.
const FOOT_MASS_KG: f64 = 1e-6;
const FOOT_INERTIA_KGM2: f64 = 1e-12;

fn xyz(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn inertial(s: &mut String, mass_kg: f64, com_m: [f64; 3], diag_kgm2: [f64; 3]) {
    let [ixx, iyy, izz] = diag_kgm2;
    let _ = write!(
        s,
        "    <inertial>\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      <mass value=\"{mass_kg}\"/>\n      \
         <inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy}\" iyz=\"0\" izz=\"{izz}\"/>\n    </inertial>\n",
        xyz(com_m)
    );
}

fn link_of(s: &mut String, name: &str, l: &LinkInertia, leg: Leg, shape: &str) {
    let _ = writeln!(s, "  <link name=\"{name}\">");
    inertial(
        s,
        l.mass_kg,
        RobotDescription::mirrored_com_m(l, leg),
        l.inertia_diag_kgm2,
    );
    s.push_str(shape);
    s.push_str("  </link>\n");
}

/// A cylinder of `length_m` from the link's origin along `-z` (thigh, calf) or `±y` (hip).
fn cylinder(origin_xyz: [f64; 3], rpy: &str, length_m: f64, radius_m: f64) -> String {
    format!(
        "    <visual>\n      <origin xyz=\"{}\" rpy=\"{rpy}\"/>\n      <geometry><cylinder length=\"{length_m}\" \
         radius=\"{radius_m}\"/></geometry>\n      <material name=\"leg\"/>\n    </visual>\n",
        xyz(origin_xyz)
    )
}

/// A revolute joint's axis, range (rad), effort (N·m) and speed (rad/s) limits.
type Revolute = ([f64; 3], (f64, f64), f64, f64);

fn joint(
    s: &mut String,
    name: &str,
    parent: &str,
    child: &str,
    origin_m: [f64; 3],
    axis: Option<Revolute>,
) {
    let kind = if axis.is_some() { "revolute" } else { "fixed" };
    let _ = write!(
        s,
        "  <joint name=\"{name}\" type=\"{kind}\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    \
         <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n",
        xyz(origin_m)
    );
    if let Some((a, (lo, hi), effort, velocity)) = axis {
        let _ = write!(
            s,
            "    <axis xyz=\"{}\"/>\n    <limit lower=\"{lo}\" upper=\"{hi}\" effort=\"{effort}\" velocity=\"{velocity}\"/>\n",
            xyz(a)
        );
    }
    s.push_str("  </joint>\n");
}

/// The robot as a URDF document.
pub fn urdf(robot: &RobotDescription) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<?xml version=\"1.0\"?>\n<!-- Generated from the robot description by `supervisor urdf`. -->\n<robot name=\"{}\">",
        robot.name
    );
    for (name, [r, g, b, a]) in MATERIALS {
        let _ = writeln!(
            s,
            "  <material name=\"{name}\">\n    <color rgba=\"{r} {g} {b} {a}\"/>\n  </material>"
        );
    }
    let t = &robot.trunk;
    let _ = writeln!(s, "  <link name=\"{}\">", frame::TRUNK);
    inertial(&mut s, t.mass_kg, t.com_m, t.inertia_diag_kgm2);
    let visual = robot.visual();
    let _ = writeln!(
        s,
        "    <visual>\n      <geometry><box size=\"{}\"/></geometry>\n      <material name=\"body\"/>\n    </visual>",
        xyz(visual.trunk_size_m)
    );
    // The hip roll motors, fixed to the trunk around each hip roll axis (x).
    for leg in Leg::ALL {
        let _ = writeln!(
            s,
            "    <visual>\n      <origin xyz=\"{}\" rpy=\"0 1.5707963267948966 0\"/>\n      <geometry><cylinder length=\"{}\" \
             radius=\"{}\"/></geometry>\n      <material name=\"body\"/>\n    </visual>",
            xyz(robot.hip_position_m(leg)),
            visual.hip_motor_length_m,
            visual.hip_motor_radius_m
        );
    }
    let _ = write!(
        s,
        "    <collision>\n      <geometry><box size=\"{}\"/></geometry>\n    </collision>\n  </link>\n",
        xyz(t.half_extents_m.map(|h| 2.0 * h))
    );
    let g = &robot.legs;
    let j = &robot.joints;
    let r = g.foot_radius_m;
    for leg in Leg::ALL {
        let [hip, thigh, calf, foot] = frame::leg_links(leg);
        let [roll, pitch, knee] = frame::leg_joints(leg);
        let d = g.thigh_offset_m * leg.side_sign();
        let limits = |k: usize| {
            let l = j.of(k);
            (l.range_rad, l.torque_nm, l.speed_rad_s)
        };
        let (x, y) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let (r0, r1, r2) = (limits(0), limits(1), limits(2));
        joint(
            &mut s,
            &roll,
            frame::TRUNK,
            &hip,
            robot.hip_position_m(leg),
            Some((x, r0.0, r0.1, r0.2)),
        );
        let hip_shape = cylinder(
            [0.0, d / 2.0, 0.0],
            "1.5707963267948966 0 0",
            d.abs(),
            1.5 * r,
        );
        link_of(&mut s, &hip, &robot.hip, leg, &hip_shape);
        joint(
            &mut s,
            &pitch,
            &hip,
            &thigh,
            [0.0, d, 0.0],
            Some((y, r1.0, r1.1, r1.2)),
        );
        let thigh_shape = cylinder(
            [0.0, 0.0, -g.thigh_length_m / 2.0],
            "0 0 0",
            g.thigh_length_m,
            r,
        );
        link_of(&mut s, &thigh, &robot.thigh, leg, &thigh_shape);
        joint(
            &mut s,
            &knee,
            &thigh,
            &calf,
            [0.0, 0.0, -g.thigh_length_m],
            Some((y, r2.0, r2.1, r2.2)),
        );
        let calf_shape = cylinder(
            [0.0, 0.0, -g.calf_length_m / 2.0],
            "0 0 0",
            g.calf_length_m,
            r / 2.0,
        );
        link_of(&mut s, &calf, &robot.calf, leg, &calf_shape);
        joint(
            &mut s,
            &format!("{}_foot_fixed", leg.name()),
            &calf,
            &foot,
            [0.0, 0.0, -g.calf_length_m],
            None,
        );
        let _ = writeln!(s, "  <link name=\"{foot}\">");
        inertial(&mut s, FOOT_MASS_KG, [0.0; 3], [FOOT_INERTIA_KGM2; 3]);
        let _ = write!(
            s,
            "    <visual>\n      <geometry><sphere radius=\"{r}\"/></geometry>\n      <material name=\"foot\"/>\n    </visual>\n    \
             <collision>\n      <geometry><sphere radius=\"{r}\"/></geometry>\n    </collision>\n  </link>\n"
        );
    }
    s.push_str("</robot>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_link_and_joint_is_named_once() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        let robot = RobotDescription::load(std::path::Path::new(root)).expect("the A1");
        let text = urdf(&robot);
        for leg in Leg::ALL {
            for link in frame::leg_links(leg) {
                assert_eq!(text.matches(&format!("<link name=\"{link}\">")).count(), 1);
                assert_eq!(
                    text.matches(&format!("<child link=\"{link}\"/>")).count(),
                    1
                );
            }
        }
        assert_eq!(text.matches("type=\"revolute\"").count(), 12);
        // Every link has an inertial (the feet's negligible) and every visual a material.
        assert_eq!(text.matches("<inertial>").count(), 1 + 4 * 4);
        assert_eq!(
            text.matches("<visual>").count(),
            text.matches("<material name=\"").count() - MATERIALS.len()
        );
    }
}
