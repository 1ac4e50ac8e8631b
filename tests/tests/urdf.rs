//! The robot as URDF (`supervisor urdf`), read by an independent parser (the `urdf-rs`
//! crate): its joint chain puts every foot where the project's own kinematics do.

use std::process::Command;

use nalgebra::{Rotation3, Vector3};
use robot_model::{Kinematics, RobotDescription};
use shm_types::Leg;

use crate::common::*;

/// A joint's rigid transform from its parent link at angle `q` (URDF: origin, then rotation
/// about the axis).
fn joint_transform(j: &urdf_rs::Joint, q: f64) -> (Vector3<f64>, Rotation3<f64>) {
    let o = &j.origin;
    let rpy = Rotation3::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]);
    let at = Vector3::new(o.xyz[0], o.xyz[1], o.xyz[2]);
    let turn = match j.joint_type {
        urdf_rs::JointType::Revolute => {
            let a = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), q)
        }
        _ => Rotation3::identity(),
    };
    (at, rpy * turn)
}

#[test]
fn the_urdf_puts_every_foot_where_the_kinematics_do_at_three_postures() {
    let file = temp_file("a1.urdf", "");
    let out = Command::new(supervisor())
        .current_dir(root())
        .args(["urdf", "configs/robots/a1.ron", "--out"])
        .arg(&*file)
        .output()
        .expect("supervisor urdf runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let model = urdf_rs::read_file(&*file).expect("urdf-rs parses it");
    let robot = RobotDescription::load(&root().join("configs/robots/a1.ron")).expect("the A1");
    let kin = Kinematics::new(&robot);
    assert_eq!(model.links.len(), 1 + 4 * 4);
    let joint_to = |child: &str| {
        model
            .joints
            .iter()
            .find(|j| j.child.link == child)
            .unwrap_or_else(|| panic!("no joint to {child}"))
    };
    let postures = [[0.0, 0.9, -1.8], [0.35, -0.5, -1.1], [-0.6, 1.4, -2.5]];
    let mut worst_m: f64 = 0.0;
    for q in postures {
        for leg in Leg::ALL {
            // Walk from the foot up to the trunk, then compose root first.
            let mut chain = Vec::new();
            let mut link = format!("{}_foot", leg.name());
            while link != "trunk" {
                let j = joint_to(&link);
                chain.push(j);
                link = j.parent.link.clone();
            }
            chain.reverse();
            let (mut at, mut rot) = (Vector3::zeros(), Rotation3::identity());
            let mut k = 0;
            for j in chain {
                let angle = match j.joint_type {
                    urdf_rs::JointType::Revolute => {
                        k += 1;
                        q[k - 1]
                    }
                    _ => 0.0,
                };
                let (t, r) = joint_transform(j, angle);
                at += rot * t;
                rot *= r;
            }
            assert_eq!(k, 3, "{leg:?}: three revolute joints");
            let expected = kin.leg(leg).foot(&q);
            worst_m = worst_m.max((at - expected).norm());
            assert!(
                (at - expected).norm() < 1e-6,
                "{leg:?} at {q:?}: URDF {at}, kinematics {expected}"
            );
        }
    }
    eprintln!("URDF vs kinematics, worst foot error over 3 postures × 4 legs: {worst_m:e} m");
    // The limits are the description's.
    let roll = model
        .joints
        .iter()
        .find(|j| j.name == "LF_hip_roll")
        .expect("LF_hip_roll");
    assert_eq!(roll.limit.effort, robot.joints.hip_roll.torque_nm);
    assert_eq!(roll.limit.velocity, robot.joints.hip_roll.speed_rad_s);
}
