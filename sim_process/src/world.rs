//! The simulation: world, robot, terrain, actuation, sensors.

use rapier3d::prelude::*;
use robot_model::{Kinematics, RobotDescription};
use scenario::{Scenario, TerrainMap};
use shm_types::{
    GroundTruth, JointState, NUM_JOINTS, NUM_LEGS, PATCH_CELLS, SensorSample, TerrainPatch,
};

use crate::drives::DriveRecord;
use crate::robot::{self, GROUND_GROUP, Joints, RobotBodies};
use crate::sensors::SensorModel;

use shm_types::GRAVITY_MPS2;

/// What drives one step.
#[derive(Clone, Copy, Debug)]
pub enum StepInput {
    /// Joint torques from the controller, N·m (clamped to the robot's limits here).
    Torques([f64; NUM_JOINTS]),
    /// The hardware watchdog: the drives apply joint damping only.
    Watchdog,
}

/// The simulated robot and its world.
pub struct Simulation {
    world: PhysicsWorld,
    bodies: RobotBodies,
    robot: RobotDescription,
    scenario: Scenario,
    terrain: TerrainMap,
    sensors: SensorModel,
    tick: u64,
    drives: DriveRecord,
}

/// The terrain's height patch of cells of `cell_m` centred on `center_m` (header left for the
/// caller).
pub fn terrain_patch(terrain: &TerrainMap, center_m: [f64; 2], cell_m: f64) -> TerrainPatch {
    let mut patch = TerrainPatch {
        center_m,
        cell_m,
        ..Default::default()
    };
    let half = PATCH_CELLS as f64 / 2.0;
    for i in 0..PATCH_CELLS {
        for j in 0..PATCH_CELLS {
            let x = center_m[0] + (j as f64 - half + 0.5) * cell_m;
            let y = center_m[1] + (i as f64 - half + 0.5) * cell_m;
            patch.height_m[i * PATCH_CELLS + j] = terrain.height_at(x, y);
        }
    }
    patch
}

/// The trunk's start height, m: its lowest foot `initial.clearance_m` above the highest ground
/// under its feet, at the joint angles `q` (contract order), above `initial.xy_m`.
pub fn start_height_m(
    robot: &RobotDescription,
    terrain: &TerrainMap,
    scenario: &Scenario,
    q: &[f64; NUM_JOINTS],
) -> f64 {
    let kin = Kinematics::new(robot);
    let leg_q = |i: usize| -> [f64; 3] { std::array::from_fn(|j| q[3 * i + j]) };
    // Lowest foot below the trunk at the start posture, with the foot's radius.
    let lowest = kin
        .legs
        .iter()
        .enumerate()
        .map(|(i, l)| l.foot(&leg_q(i)).z)
        .fold(f64::INFINITY, f64::min)
        - robot.legs.foot_radius_m;
    let [x, y] = scenario.initial.xy_m;
    let ground = kin
        .legs
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let p = l.foot(&leg_q(i));
            terrain.height_at(x + p.x, y + p.y)
        })
        .fold(f64::NEG_INFINITY, f64::max);
    ground - lowest + scenario.initial.clearance_m
}

fn to64(a: Vector) -> [f64; 3] {
    [a.x as f64, a.y as f64, a.z as f64]
}

/// A rotation as a unit quaternion `[w, x, y, z]`. Normalized here: the multibody root's
/// quaternion is integrated in f32 and its norm drifts (|q|² − 1 reached 1e-3 after ~230 s of
/// trot), and a consumer rightly refuses a non-unit orientation — the estimator then had no
/// input and the robot fell.
fn quat_wxyz(q: &Rotation) -> [f64; 4] {
    let q = [q.w as f64, q.x as f64, q.y as f64, q.z as f64];
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 {
        q.map(|v| v / n)
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

impl Simulation {
    /// Builds the world of `scenario` with `robot` in its start posture above its start point.
    pub fn new(robot: &RobotDescription, scenario: &Scenario) -> Self {
        let q_leg = scenario.initial.q_rad.unwrap_or(robot.home.q_rad);
        let q = std::array::from_fn(|k| q_leg[k % shm_types::JOINTS_PER_LEG]);
        Self::with_joint_angles(robot, scenario, &q)
    }

    /// Builds the world of `scenario` with the robot's joints at `q` (contract order).
    pub fn with_joint_angles(
        robot: &RobotDescription,
        scenario: &Scenario,
        q: &[f64; NUM_JOINTS],
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -GRAVITY_MPS2 as f32);
        world.integration_parameters.dt = scenario.sim.dt_s as f32;
        world.integration_parameters.num_solver_iterations = scenario.sim.substeps;
        world.integration_parameters.num_internal_pgs_iterations = scenario.sim.pgs_iterations;
        world.integration_parameters.warmstart_joints = scenario.sim.warmstart_joints;
        // No continuous collision detection: a foot moves at most a few mm a step against its
        // 20 mm radius, nothing can tunnel (the step: 4 % less).
        world.integration_parameters.max_ccd_substeps = 0;
        // The ground is a fixed body: its contacts take the static softness. Contacts between
        // moving bodies (none: the robot's colliders touch only the ground) keep rapier's ratio.
        let hz = scenario.sim.contact_frequency_hz as f32;
        world
            .integration_parameters
            .static_contact_softness
            .natural_frequency = hz;
        world
            .integration_parameters
            .contact_softness
            .natural_frequency = hz / 2.0;

        let terrain = TerrainMap::new(&scenario.terrain, scenario.seed);
        build_ground(&mut world, &terrain, scenario);

        let [x, y] = scenario.initial.xy_m;
        let z = start_height_m(robot, &terrain, scenario, q);
        let pose = Pose::from_parts(
            Vector::new(x as f32, y as f32, z as f32),
            Rotation::from_rotation_z(scenario.initial.yaw_rad as f32),
        );
        let bodies = robot::build(
            &mut world,
            robot,
            pose,
            q,
            scenario.initial.trunk_held,
            scenario.sim.joints,
        );

        Self {
            world,
            bodies,
            robot: robot.clone(),
            scenario: scenario.clone(),
            terrain,
            sensors: SensorModel::new(scenario),
            tick: 0,
            drives: DriveRecord::default(),
        }
    }

    /// Current tick (number of steps taken).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulated time of the current tick, s.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.scenario.sim.dt_s
    }

    pub fn terrain(&self) -> &TerrainMap {
        &self.terrain
    }

    /// Counts a tick whose command did not arrive in time (its predecessor is held).
    pub fn count_late_command(&mut self) {
        self.drives.count_late_command();
    }

    /// Advances one tick under `input`; `held` marks a command held from an earlier tick.
    pub fn step(&mut self, input: StepInput, held: bool) {
        let (_, qd) = self.joint_state();
        let tau = self
            .drives
            .apply(input, held, &qd, &self.robot, &self.scenario);

        for (_, rb) in self.world.bodies.iter_mut() {
            rb.reset_forces(false);
            rb.reset_torques(false);
        }
        let b = &self.bodies;
        for (k, t) in tau.iter().enumerate() {
            let parent = b.joint_parent[k];
            let axis = *self.world.bodies[parent].rotation() * b.joint_axis[k];
            let torque = axis * *t as f32;
            self.world.bodies[b.joint_child[k]].add_torque(torque, false);
            self.world.bodies[parent].add_torque(-torque, false);
        }
        let t = self.time_s();
        for push in &self.scenario.disturbances {
            if push.acts_at(t) {
                let com = self.bodies.trunk_com;
                let trunk = &mut self.world.bodies[self.bodies.trunk];
                let point = trunk.position().transform_point(
                    Vector::new(
                        push.point_m[0] as f32,
                        push.point_m[1] as f32,
                        push.point_m[2] as f32,
                    ) - com,
                );
                let force = Vector::new(
                    push.force_n[0] as f32,
                    push.force_n[1] as f32,
                    push.force_n[2] as f32,
                );
                trunk.add_force_at_point(force, point, false);
            }
        }

        self.world.step();
        self.tick += 1;

        let v = self.trunk_velocity();
        self.sensors.stepped(v, self.scenario.sim.dt_s);
    }

    /// Joint angles and rates, contract order.
    pub fn joint_state(&self) -> ([f64; NUM_JOINTS], [f64; NUM_JOINTS]) {
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        match &self.bodies.joints {
            Joints::Multibody { handle, links } => {
                let (mb, _) = self
                    .world
                    .multibody_joints
                    .get(*handle)
                    .expect("the robot's multibody");
                for k in 0..NUM_JOINTS {
                    let link = mb.link(links[k]).expect("joint link");
                    q[k] = link.joint().coords()[3] as f64;
                    qd[k] = mb.joint_velocity(link)[0] as f64;
                }
            }
            Joints::Impulse => {
                for k in 0..NUM_JOINTS {
                    let parent = &self.world.bodies[self.bodies.joint_parent[k]];
                    let child = &self.world.bodies[self.bodies.joint_child[k]];
                    let axis = self.bodies.joint_axis[k];
                    let inv = parent.rotation().inverse();
                    let rel = inv * *child.rotation();
                    // rel = (cos q/2, sin q/2 · axis): q in (−2π, 2π], taken within π of the
                    // middle of the joint's range (the hip pitch's spans more than π).
                    let half_sin = (rel.x * axis.x + rel.y * axis.y + rel.z * axis.z) as f64;
                    let angle = 2.0 * half_sin.atan2(rel.w as f64);
                    let (lo, hi) = self.robot.joints.range(k % shm_types::JOINTS_PER_LEG);
                    let mid = 0.5 * (lo + hi);
                    let tau = std::f64::consts::TAU;
                    q[k] = angle - tau * ((angle - mid) / tau).round();
                    qd[k] = (inv * (child.angvel() - parent.angvel())).dot(axis) as f64;
                }
            }
        }
        (q, qd)
    }

    /// Velocity of the trunk's reference point (the trunk frame's origin) in the world, m/s.
    fn trunk_velocity(&self) -> [f64; 3] {
        let trunk = &self.world.bodies[self.bodies.trunk];
        to64(trunk.velocity_at_point(self.trunk_origin()))
    }

    /// The trunk frame's origin in the world (its rigid body's frame is at its centre of mass).
    fn trunk_origin(&self) -> Vector {
        let trunk = &self.world.bodies[self.bodies.trunk];
        trunk.translation() - trunk.rotation() * self.bodies.trunk_com
    }

    /// Contact force on each foot in the world frame, N.
    fn foot_forces(&self) -> [[f64; 3]; NUM_LEGS] {
        let dt = self.scenario.sim.dt_s;
        std::array::from_fn(|i| {
            let foot = self.bodies.feet[i];
            let mut impulse = Vector::ZERO;
            for pair in self.world.narrow_phase.contact_pairs_with(foot) {
                let sign = if pair.collider1 == foot { -1.0 } else { 1.0 };
                impulse += pair.total_impulse() * sign;
            }
            to64(impulse).map(|c| c / dt)
        })
    }

    /// Foot centres in the world, m.
    fn foot_positions(&self) -> [[f64; 3]; NUM_LEGS] {
        std::array::from_fn(|i| {
            let calf = self.bodies.joint_child[shm_types::joint_index(shm_types::Leg::ALL[i], 2)];
            to64(
                self.world.bodies[calf]
                    .position()
                    .transform_point(self.bodies.foot_offset),
            )
        })
    }

    /// The ground truth of the current tick (header left for the caller).
    pub fn ground_truth(&self) -> GroundTruth {
        let trunk = &self.world.bodies[self.bodies.trunk];
        let (q, qd) = self.joint_state();
        let p = to64(self.trunk_origin());
        let mut truth = GroundTruth {
            trunk_position_m: p,
            trunk_orientation_wxyz: quat_wxyz(trunk.rotation()),
            trunk_linear_velocity_mps: self.trunk_velocity(),
            // The gyro reads the trunk's angular velocity, as a real one does. At 2 substeps the
            // impulse joints' position correction turned the solver's velocity against the
            // rotation under large joint torques (1.8 rad/s of roll rate against 0.9 of actual
            // rotation, a stance hip at its torque limit) and the rotation over the step stood in
            // for it; at the default 8 the velocity is right (hits: estimator RMSE 0.0017 m/s, 0.0021 with
            // the rotation over the step; the kinematic estimator at 0.3 m/s: 0.018, 0.112).
            trunk_angular_velocity_rad_s: to64(trunk.angvel()),
            foot_position_m: self.foot_positions(),
            foot_normal_force_n: self.foot_forces(),
            joints: JointState {
                position_rad: q,
                velocity_rad_s: qd,
                ..Default::default()
            },
            terrain_height_m: self.terrain.height_at(p[0], p[1]),
            ..Default::default()
        };
        self.drives.fill(&mut truth);
        truth
    }

    /// What the sensors read at the current tick, with the scenario's noise and biases, from
    /// its ground truth (`truth`: [`Simulation::ground_truth`] of this tick).
    pub fn sensors(&mut self, truth: &GroundTruth) -> SensorSample {
        self.sensors.read(truth, &self.scenario)
    }

    /// The terrain height patch centred under the trunk (header left for the caller).
    pub fn terrain_patch(&self) -> TerrainPatch {
        let p = to64(self.trunk_origin());
        terrain_patch(&self.terrain, [p[0], p[1]], self.scenario.sim.patch_cell_m)
    }

    /// Sets gravity, m/s² (for tests; scenarios use Earth's).
    pub fn set_gravity_mps2(&mut self, g: [f64; 3]) {
        self.world.gravity = Vector::new(g[0] as f32, g[1] as f32, g[2] as f32);
    }

    /// World pose of the child body of joint `k`: position of its joint (m), rotation.
    pub fn joint_child_pose(&self, k: usize) -> ([f64; 3], [f64; 4]) {
        let b = &self.world.bodies[self.bodies.joint_child[k]];
        (to64(b.translation()), quat_wxyz(b.rotation()))
    }

    /// Sets the trunk fixed in the world (for tests of the legs alone) or free again.
    pub fn set_trunk_fixed(&mut self, fixed: bool) {
        let body_type = if fixed {
            RigidBodyType::Fixed
        } else {
            RigidBodyType::Dynamic
        };
        self.world.bodies[self.bodies.trunk].set_body_type(body_type, true);
    }

    /// Raises the trunk by `dz_m` (for tests of the lifted robot).
    pub fn lift_trunk(&mut self, dz_m: f64) {
        let trunk = &mut self.world.bodies[self.bodies.trunk];
        let t = trunk.translation() + Vector::new(0.0, 0.0, dz_m as f32);
        trunk.set_translation(t, true);
        match &self.bodies.joints {
            Joints::Multibody { handle, .. } => {
                if let Some((mb, _)) = self.world.multibody_joints.get_mut(*handle) {
                    mb.forward_kinematics(&self.world.bodies, true);
                    mb.update_rigid_bodies(&mut self.world.bodies, true);
                }
            }
            Joints::Impulse => {
                for b in self.bodies.joint_child {
                    let body = &mut self.world.bodies[b];
                    let t = body.translation() + Vector::new(0.0, 0.0, dz_m as f32);
                    body.set_translation(t, true);
                }
            }
        }
    }

    /// Trunk pose: position (m) and orientation `[w, x, y, z]`.
    pub fn trunk_pose(&self) -> ([f64; 3], [f64; 4]) {
        let trunk = &self.world.bodies[self.bodies.trunk];
        (to64(self.trunk_origin()), quat_wxyz(trunk.rotation()))
    }
}

/// The flat ground at height `z_m`: a half-space, without an edge to walk off (a 200 m slab
/// ended a 10-minute fault campaign's trot at x = 99.8 m).
fn ground_plane(z_m: f32, friction: f32, groups: InteractionGroups) -> ColliderBuilder {
    ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z))
        .translation(Vector::new(0.0, 0.0, z_m))
        .friction(friction)
        .friction_combine_rule(CoefficientCombineRule::Min)
        .collision_groups(groups)
}

fn build_ground(world: &mut PhysicsWorld, terrain: &TerrainMap, scenario: &Scenario) {
    let groups = InteractionGroups::new(GROUND_GROUP, Group::ALL, InteractionTestMode::And);
    let friction = scenario.ground_friction as f32;
    match terrain.mesh() {
        Some(mesh) => {
            let vertices = mesh
                .vertices
                .iter()
                .map(|p| Vector::new(p[0] as f32, p[1] as f32, p[2] as f32))
                .collect();
            let collider = ColliderBuilder::trimesh(vertices, mesh.triangles)
                .expect("terrain meshes are built valid")
                .friction(friction)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(groups);
            world.insert_collider(collider, None);
            // Flat ground beyond the mesh, under its lowest point.
            world.insert_collider(
                ground_plane(terrain.base_height_m() as f32, friction, groups),
                None,
            );
        }
        None => {
            world.insert_collider(ground_plane(0.0, friction, groups), None);
            if let scenario::Terrain::Steps { boxes } = &scenario.terrain {
                for b in boxes {
                    world.insert_collider(
                        ColliderBuilder::cuboid(
                            (b.size_m[0] / 2.0) as f32,
                            (b.size_m[1] / 2.0) as f32,
                            (b.height_m / 2.0) as f32,
                        )
                        .translation(Vector::new(
                            b.center_m[0] as f32,
                            b.center_m[1] as f32,
                            (b.height_m / 2.0) as f32,
                        ))
                        .friction(friction)
                        .friction_combine_rule(CoefficientCombineRule::Min)
                        .collision_groups(groups),
                        None,
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drifted_rotation_is_reported_as_a_unit_quaternion() {
        // |q|² = 1.0012: the drift the integrated trunk rotation showed after ~230 s.
        let s = 1.0006f32;
        let q = Rotation::from_xyzw(0.1 * s, -0.05 * s, 0.2 * s, (1.0f32 - 0.0525).sqrt() * s);
        let w = quat_wxyz(&q);
        assert!(shm_types::is_unit_quaternion(&w));
        assert!((w.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
