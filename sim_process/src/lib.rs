//! The simulated robot: [`Simulation`] builds a rapier3d multibody quadruped from a
//! [`robot_model::RobotDescription`] on the terrain of a [`scenario::Scenario`], steps it under
//! pure joint torques and reads its sensors and ground truth. No IPC here; `main.rs` is the
//! process around it.
//!
//! Facts of rapier 0.36 this relies on (checked in its source):
//! - `apply_impulse` is ignored on multibody links, so pushes are forces over their duration;
//! - forces and torques persist between steps, so they are reset before every step;
//! - multibody joints get a default damping of 0.1 on every DoF including the free root: it is
//!   set to zero, the drives' damping is ours to model;
//! - `num_solver_iterations` is the number of substeps;
//! - a joint torque on a multibody is exact as an equal and opposite `add_torque` pair on the two
//!   links it joins.

pub mod drives;
pub mod hardware;
pub mod mjcf;
pub mod mujoco;
mod noise;
mod robot;
pub mod sensors;
mod world;

pub use drives::{Drives, Torques};
pub use robot::RobotBodies;
pub use world::{Simulation, StepInput, terrain_patch};
