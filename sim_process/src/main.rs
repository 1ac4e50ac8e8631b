//! `sim_process`: the robot's hardware, on the runtime's source loop ([`runtime::source`]):
//! publishes the ground truth, the terrain patch and the sensors of tick k, takes the joint
//! command of tick k, steps, and does it again — in lockstep (waits for the command) or in
//! real time (a fixed wall-clock period, late commands held). A hardware watchdog applies
//! joint damping when commands stop coming.

use std::time::Instant;

use anyhow::Result;
use robot_model::RobotDescription;
use runtime::Outbox;
use runtime::ports::Qos;
use runtime::source::{Command, Source, SourceSetup};
use shm_types::{GroundTruth, Provenance, SensorSample, TerrainPatch};
use sim::{Drives, Simulation};

struct Sim {
    sim: Simulation,
    drives: Drives,
    truth: Outbox<GroundTruth>,
    patch: Outbox<TerrainPatch>,
    sensors: Outbox<SensorSample>,
    patch_period: u64,
    watchdog_ticks: u64,
    last_tick: u64,
    torque_limits_nm: [f64; shm_types::NUM_JOINTS],
    /// The command applied in the last step (its stamp, the step's start), and the last
    /// cycle's compute time, for the next ground truth.
    applied: (u64, u64),
    last_cycle_ns: u64,
    /// This cycle's publishing time, ns.
    publish_ns: u64,
}

impl Source for Sim {
    fn open(setup: &SourceSetup) -> Result<Self> {
        let robot = RobotDescription::load(&setup.args.robot)?;
        let scenario = setup.scenario;
        let (node, names, me) = (setup.node, setup.names, setup.me);
        let watchdog_ticks = (scenario.sim.watchdog_s / scenario.sim.dt_s).ceil() as u64;
        tracing::info!(
            "sim: {} on {:?}, {} ticks of {} s, {} substeps, {}",
            scenario.name,
            scenario.terrain,
            scenario.ticks(),
            scenario.sim.dt_s,
            scenario.sim.substeps,
            setup.args.mode.as_str()
        );
        Ok(Self {
            truth: Outbox::new(node, &names.ground_truth(), Qos::RECORDED, me)?,
            patch: Outbox::new(node, &names.terrain_patch(), Qos::CONTROL, me)?,
            sensors: Outbox::new(node, &names.sensors(), Qos::SENSORS, me)?,
            sim: Simulation::new(&robot, scenario),
            drives: Drives::new(watchdog_ticks),
            patch_period: scenario.sim.patch_period_ticks(),
            watchdog_ticks,
            last_tick: scenario.ticks(),
            torque_limits_nm: robot.joints.torque_limits_nm(),
            applied: (0, 0),
            last_cycle_ns: 0,
            publish_ns: 0,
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
    fn publish(&mut self) -> Result<()> {
        let started = Instant::now();
        let (k, t) = (self.sim.tick(), self.sim.time_s());
        let mut truth = self.sim.ground_truth();
        truth.header = self.truth.header(k, t, Provenance::default());
        truth.header.set_compute_ns(self.last_cycle_ns);
        (truth.applied_command_stamp_ns, truth.applied_at_ns) = self.applied;
        self.truth.publish(truth)?;
        if k.is_multiple_of(self.patch_period) {
            let mut patch = self.sim.terrain_patch();
            patch.header = self.patch.header(k, t, Provenance::default());
            self.patch.publish(patch)?;
        }
        let mut sensors = self.sim.sensors(&truth);
        sensors.header = self.sensors.header(k, t, Provenance::default());
        self.sensors.publish(sensors)?;
        self.publish_ns = started.elapsed().as_nanos() as u64;
        Ok(())
    }
    fn step(&mut self, c: Command) -> u64 {
        self.applied = (c.fresh.map_or(0, |(_, stamp)| stamp), c.step_at_ns);
        if c.fresh.is_none() {
            self.sim.count_late_command();
        }
        let (input, held) = self.drives.input(c.fresh.map(|(t, _)| t), c.late);
        let started = Instant::now();
        self.sim.step(input, held);
        self.last_cycle_ns = self.publish_ns + started.elapsed().as_nanos() as u64;
        self.last_cycle_ns
    }
}

fn main() -> std::process::ExitCode {
    runtime::source::main::<Sim>()
}
