//! The stack's integration tests, in one binary (one link instead of a dozen, and the files'
//! tests share the test threads): the real processes over real shared memory, each run in a
//! domain and a folder of its own. `realtime.rs`, which measures wall-clock behaviour, is a
//! binary of its own, so that it runs alone.

mod common;

mod bad_input;
mod bad_samples;
mod estimation;
mod foundation;
mod foxglove;
mod latency;
mod leg_test;
mod lockstep;
mod mujoco;
mod operator;
mod planner;
mod readme;
mod results;
mod supervisor;
mod third_party;
mod trot;
mod trust;
mod urdf;
mod zenoh;
