//! Building the quadruped in rapier: trunk, and per leg hip (roll about x), thigh (pitch about
//! y), calf (knee about y) with a foot sphere at the calf's end, joined by impulse joints or as
//! one multibody (trunk as its free root), [`JointModel`].

use rapier3d::prelude::*;
use robot_model::{LinkInertia, RobotDescription};
use scenario::JointModel;
use shm_types::{JOINTS_PER_LEG, Leg, NUM_JOINTS, NUM_LEGS};

/// Collision group of the robot's colliders; they collide with the ground only.
const ROBOT_GROUP: Group = Group::GROUP_1;
/// Collision group of the terrain.
pub(crate) const GROUND_GROUP: Group = Group::GROUP_2;

/// Handles of the robot's parts in the physics world.
#[derive(Clone, Debug)]
pub struct RobotBodies {
    pub trunk: RigidBodyHandle,
    /// The child body of each joint, contract joint order.
    pub joint_child: [RigidBodyHandle; NUM_JOINTS],
    /// The parent body of each joint.
    pub joint_parent: [RigidBodyHandle; NUM_JOINTS],
    /// Joint axis in the parent body's frame.
    pub joint_axis: [Vector; NUM_JOINTS],
    /// How the joints are simulated.
    pub joints: Joints,
    pub feet: [ColliderHandle; NUM_LEGS],
    /// Foot centre in its calf's frame.
    pub foot_offset: Vector,
    /// The trunk's centre of mass in the trunk frame, m: the trunk's rigid body has its frame
    /// there (see [`build`]), the trunk frame's origin is `-trunk_com` in it.
    pub trunk_com: Vector,
}

/// The joints in the physics world.
#[derive(Clone, Debug)]
pub enum Joints {
    /// Impulse joints: a joint's angle is its two bodies' relative rotation about its axis.
    Impulse,
    /// One multibody, and the link id of each joint's child body.
    Multibody {
        handle: MultibodyJointHandle,
        links: [usize; NUM_JOINTS],
    },
}

fn v(a: [f64; 3]) -> Vector {
    Vector::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

fn mass_props(l: &LinkInertia, leg: Leg) -> MassProperties {
    MassProperties::new(
        v(RobotDescription::mirrored_com_m(l, leg)),
        l.mass_kg as f32,
        v(l.inertia_diag_kgm2),
    )
}

/// Inserts the robot into `world` with its trunk at `trunk_pose` and joint angles `q`, its
/// joints as `model`; a `held` trunk is fixed there.
pub fn build(
    world: &mut PhysicsWorld,
    robot: &RobotDescription,
    trunk_pose: Pose,
    q: &[f64; NUM_JOINTS],
    held: bool,
    model: JointModel,
) -> RobotBodies {
    let robot_groups = InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And);
    let t = &robot.trunk;
    let trunk_body = if held {
        RigidBodyBuilder::fixed()
    } else {
        RigidBodyBuilder::dynamic()
    };
    // The trunk's body frame sits at its centre of mass. With the two apart, rapier (0.36)
    // gives the multibody's root the velocity of its frame origin as `linvel`, and every turn
    // of the trunk slid the stance feet by (R − I)·com, which no estimator can see (measured:
    // a 22 s trot turning at 0.5 rad/s, the estimate off by 25 mm; 1.2 mm with the frame here).
    let com = v(t.com_m);
    let trunk = world.insert_body(
        trunk_body
            .pose(Pose::from_parts(
                trunk_pose.translation + trunk_pose.rotation * com,
                trunk_pose.rotation,
            ))
            .additional_mass_properties(MassProperties::new(
                Vector::ZERO,
                t.mass_kg as f32,
                v(t.inertia_diag_kgm2),
            ))
            .can_sleep(false),
    );
    world.insert_collider(
        ColliderBuilder::cuboid(
            t.half_extents_m[0] as f32,
            t.half_extents_m[1] as f32,
            t.half_extents_m[2] as f32,
        )
        .translation(-com)
        .density(0.0)
        .collision_groups(robot_groups),
        Some(trunk),
    );

    let g = &robot.legs;
    let foot_offset = Vector::new(0.0, 0.0, -(g.calf_length_m as f32));
    let mut joint_child = [trunk; NUM_JOINTS];
    let mut joint_parent = [trunk; NUM_JOINTS];
    let mut joint_axis = [Vector::X; NUM_JOINTS];
    let mut feet = Vec::with_capacity(NUM_LEGS);
    let mut multibody = None;
    for leg in Leg::ALL {
        // Joint anchors in the parent's frame, and axes.
        let anchors = [
            v(robot.hip_position_m(leg)) - com,
            Vector::new(0.0, (g.thigh_offset_m * leg.side_sign()) as f32, 0.0),
            Vector::new(0.0, 0.0, -(g.thigh_length_m as f32)),
        ];
        let axes = [Vector::X, Vector::Y, Vector::Y];
        let links = [&robot.hip, &robot.thigh, &robot.calf];
        let mut parent = trunk;
        let mut parent_pose = *world.bodies[trunk].position();
        for j in 0..JOINTS_PER_LEG {
            let k = shm_types::joint_index(leg, j);
            // Impulse joints start where the joint angles put the links; the multibody places
            // them itself from its joint coordinates.
            let pose = match model {
                JointModel::Impulse => {
                    parent_pose
                        * Pose::from_parts(
                            anchors[j],
                            Rotation::from_axis_angle(axes[j], q[k] as f32),
                        )
                }
                JointModel::Multibody => trunk_pose,
            };
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(pose)
                    .additional_mass_properties(mass_props(links[j], leg))
                    .can_sleep(false),
            );
            let (lo, hi) = robot.joints.range(j);
            let joint = RevoluteJointBuilder::new(axes[j])
                .local_anchor1(anchors[j])
                .local_anchor2(Vector::ZERO)
                .limits([lo as f32, hi as f32])
                .contacts_enabled(false);
            match model {
                JointModel::Impulse => {
                    world.insert_impulse_joint(parent, body, joint);
                }
                JointModel::Multibody => {
                    let handle = world
                        .insert_multibody_joint(parent, body, joint)
                        .expect("a tree of new bodies is a valid multibody");
                    multibody.get_or_insert(handle);
                }
            }
            parent_pose = pose;
            joint_child[k] = body;
            joint_parent[k] = parent;
            joint_axis[k] = axes[j];
            parent = body;
        }
        feet.push(
            world.insert_collider(
                ColliderBuilder::ball(g.foot_radius_m as f32)
                    .translation(foot_offset)
                    .density(0.0)
                    .friction(robot.foot_friction as f32)
                    .collision_groups(robot_groups),
                Some(parent),
            ),
        );
    }
    let joints = match multibody {
        Some(handle) => finish_multibody(world, handle, &joint_child, q),
        None => Joints::Impulse,
    };
    RobotBodies {
        trunk,
        joint_child,
        joint_parent,
        joint_axis,
        joints,
        feet: feet.try_into().expect("four feet"),
        foot_offset,
        trunk_com: com,
    }
}

/// The multibody's settings, and its joints at the angles `q`.
fn finish_multibody(
    world: &mut PhysicsWorld,
    multibody: MultibodyJointHandle,
    joint_child: &[RigidBodyHandle; NUM_JOINTS],
    q: &[f64; NUM_JOINTS],
) -> Joints {
    let (mb, _) = world
        .multibody_joints
        .get_mut(multibody)
        .expect("the multibody just built");
    mb.set_self_contacts_enabled(false);
    // No hidden damping: the drives' behaviour is modelled explicitly.
    mb.damping_mut().fill(0.0);
    let mut joint_link = [0; NUM_JOINTS];
    let mut displacement = vec![0.0; mb.ndofs()];
    for (k, child) in joint_child.iter().enumerate() {
        let link_id = world
            .multibody_joints
            .rigid_body_link(*child)
            .expect("every leg body is a multibody link")
            .id;
        joint_link[k] = link_id;
    }
    let (mb, _) = world
        .multibody_joints
        .get_mut(multibody)
        .expect("the multibody just built");
    for (k, link_id) in joint_link.iter().enumerate() {
        let link = mb.link(*link_id).expect("link of a joint");
        displacement[link.assembly_id()] = q[k] as f32;
    }
    mb.apply_displacements(&displacement);
    mb.forward_kinematics(&world.bodies, true);
    mb.update_rigid_bodies(&mut world.bodies, true);

    Joints::Multibody {
        handle: multibody,
        links: joint_link,
    }
}
