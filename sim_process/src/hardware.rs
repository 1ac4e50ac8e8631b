//! The robot's hardware as a [`Source`] over any [`World`]: makes the ground truth, the terrain
//! patch and the sensors of tick k, takes the joint command of tick k, steps, and does it again
//! — its executor waits for the command (lockstep) or keeps a fixed wall-clock period (real
//! time, late commands held). A hardware watchdog applies joint damping when commands stop
//! coming. `sim_process` runs it on rapier ([`Simulation`]), `sim_mujoco` on MuJoCo
//! ([`crate::mujoco::MujocoWorld`]); the in-process runner drives the same source.

use std::time::Instant;

use anyhow::Result;
use node::{Command, Setup, Source, TickSamples};
use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::{
    GroundTruth, Header, ProducerId, ProducerKind, Provenance, SensorSample, TerrainPatch,
};

use crate::{Drives, Simulation, StepInput};

/// A simulated world the sim process can run: the robot of a robot file on a scenario.
pub trait World: Sized {
    /// The simulator's name in the log.
    const ENGINE: &'static str;
    fn open(robot: &RobotDescription, scenario: &Scenario) -> Result<Self>;
    fn tick(&self) -> u64;
    fn time_s(&self) -> f64;
    fn ground_truth(&self) -> GroundTruth;
    fn terrain_patch(&self) -> TerrainPatch;
    fn sensors(&mut self, truth: &GroundTruth) -> SensorSample;
    fn step(&mut self, input: StepInput, held: bool) -> Result<()>;
    fn count_late_command(&mut self);
}

impl World for Simulation {
    const ENGINE: &'static str = "rapier3d";
    fn open(robot: &RobotDescription, scenario: &Scenario) -> Result<Self> {
        Ok(Simulation::new(robot, scenario))
    }
    fn tick(&self) -> u64 {
        Simulation::tick(self)
    }
    fn time_s(&self) -> f64 {
        Simulation::time_s(self)
    }
    fn ground_truth(&self) -> GroundTruth {
        Simulation::ground_truth(self)
    }
    fn terrain_patch(&self) -> TerrainPatch {
        Simulation::terrain_patch(self)
    }
    fn sensors(&mut self, truth: &GroundTruth) -> SensorSample {
        Simulation::sensors(self, truth)
    }
    fn step(&mut self, input: StepInput, held: bool) -> Result<()> {
        Simulation::step(self, input, held);
        Ok(())
    }
    fn count_late_command(&mut self) {
        Simulation::count_late_command(self)
    }
}

/// The robot's hardware over the world `W`.
pub struct SimSource<W: World> {
    sim: W,
    drives: Drives,
    me: ProducerId,
    patch_period: u64,
    watchdog_ticks: u64,
    last_tick: u64,
    torque_limits_nm: [f64; shm_types::NUM_JOINTS],
    /// The command applied in the last step (its stamp, the step's start), and the last
    /// cycle's compute time, for the next ground truth.
    applied: (u64, u64),
    last_cycle_ns: u64,
    /// This cycle's time making its samples, ns.
    publish_ns: u64,
    /// A step the world could not take (its engine died): the next publish reports it.
    failed: Option<anyhow::Error>,
}

impl<W: World> Source for SimSource<W> {
    fn open(setup: &Setup) -> Result<Self> {
        let (robot, scenario) = (setup.robot, setup.scenario);
        let watchdog_ticks = (scenario.sim.watchdog_s / scenario.sim.dt_s).ceil() as u64;
        tracing::info!(
            "sim: {} on {:?}, {} ticks of {} s, {} ({} substeps for rapier), {}",
            scenario.name,
            scenario.terrain,
            scenario.ticks(),
            scenario.sim.dt_s,
            W::ENGINE,
            scenario.sim.substeps,
            setup.mode.as_str()
        );
        Ok(Self {
            me: ProducerId::new(ProducerKind::Sim, setup.instance),
            sim: W::open(robot, scenario)?,
            drives: Drives::new(watchdog_ticks),
            patch_period: scenario.sim.patch_period_ticks(),
            watchdog_ticks,
            last_tick: scenario.ticks(),
            torque_limits_nm: robot.joints.torque_limits_nm(),
            applied: (0, 0),
            last_cycle_ns: 0,
            publish_ns: 0,
            failed: None,
        })
    }
    fn tick(&self) -> u64 {
        self.sim.tick()
    }
    fn time_s(&self) -> f64 {
        self.sim.time_s()
    }
    fn last_tick(&self) -> u64 {
        self.last_tick
    }
    fn torque_limits_nm(&self) -> [f64; shm_types::NUM_JOINTS] {
        self.torque_limits_nm
    }
    fn hold_ticks(&self) -> u64 {
        self.watchdog_ticks
    }
    fn samples(&mut self) -> Result<TickSamples> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        let started = Instant::now();
        let (k, t) = (self.sim.tick(), self.sim.time_s());
        let header = Header::new(k, t, self.me, Provenance::default());
        let mut truth = self.sim.ground_truth();
        truth.header = header;
        truth.header.set_compute_ns(self.last_cycle_ns);
        (truth.applied_command_stamp_ns, truth.applied_at_ns) = self.applied;
        let patch = k.is_multiple_of(self.patch_period).then(|| {
            let mut patch = Box::new(self.sim.terrain_patch());
            patch.header = header;
            patch
        });
        let mut sensors = self.sim.sensors(&truth);
        sensors.header = header;
        self.publish_ns = started.elapsed().as_nanos() as u64;
        Ok(TickSamples {
            truth,
            patch,
            sensors,
        })
    }
    fn step(&mut self, c: Command) -> u64 {
        self.applied = (c.fresh.map_or(0, |(_, stamp)| stamp), c.step_at_ns);
        if c.fresh.is_none() {
            self.sim.count_late_command();
        }
        let (input, held) = self.drives.input(c.fresh.map(|(t, _)| t), c.late);
        let started = Instant::now();
        if let Err(e) = self.sim.step(input, held) {
            self.failed = Some(e);
        }
        self.last_cycle_ns = self.publish_ns + started.elapsed().as_nanos() as u64;
        self.last_cycle_ns
    }
}
