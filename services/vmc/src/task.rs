//! The VMC as a stage of the stack ([`node::Task`]): on every estimate, the command of the plan
//! the supervisor's control names for that tick ([`VmcNode`]); in lockstep once the plan due at
//! it is in. With `--leg-test`, the paper's one-leg comparison instead ([`LegTestTask`]). No
//! transport.

use std::path::Path;

use anyhow::Result;
use node::{ConfigFacts, Due, Received, Setup, SideInput, SideSample, Task};
use shm_types::{
    Awaits, Control, ControlMode, JointCommand, ProducerKind, StateEstimate, WireEnum,
};

use crate::leg_test::{LegTestConfig, LegTestNode};
use crate::{VmcConfig, VmcNode};

/// The bottom controller stage.
pub struct VmcTask {
    node: VmcNode,
    lockstep: bool,
}

impl Task for VmcTask {
    type Config = VmcConfig;
    type Input = StateEstimate;
    type Output = JointCommand;
    const KIND: ProducerKind = ProducerKind::Vmc;
    const ACTIVE_OF: Option<fn(&Control) -> u32> = Some(|c| c.active_vmc);

    fn load(path: &Path) -> Result<VmcConfig> {
        Ok(VmcConfig::load(path)?)
    }
    fn facts(_: &VmcConfig) -> ConfigFacts {
        ConfigFacts::default()
    }
    fn open(cfg: VmcConfig, setup: &Setup) -> Result<Self> {
        Ok(Self {
            node: VmcNode::new(cfg, setup.robot),
            lockstep: setup.lockstep(),
        })
    }
    fn wants(&self, side: SideInput, _: bool) -> bool {
        side == SideInput::Plans
    }
    fn offer(&mut self, side: SideSample<'_>) {
        match side {
            SideSample::Plan(Received::Valid(p)) => self.node.offer_plan(*p),
            SideSample::Plan(Received::Withheld(h) | Received::Rejected(Some(h)))
                if self.lockstep =>
            {
                self.node.offer_plan_done(h);
            }
            _ => {}
        }
    }
    /// Lockstep: the plan due at this tick must be the one used, for determinism; it comes for
    /// as long as its planner is up.
    fn awaits(&mut self, tick: u64, control: &Control) -> Option<Awaits> {
        self.node.awaits_plan(control, tick).then_some(Awaits::Plan)
    }
    fn step(&mut self, estimate: &StateEstimate, due: Due) -> Option<JointCommand> {
        Some(self.node.step(estimate, &due.control))
    }
    fn late(&self) -> u64 {
        self.node.stale_plans()
    }
}

/// The leg test as a stage: on every estimate, the VMC leg's and the ID leg's torques.
pub struct LegTestTask(LegTestNode);

impl Task for LegTestTask {
    type Config = LegTestConfig;
    type Input = StateEstimate;
    type Output = JointCommand;
    const KIND: ProducerKind = ProducerKind::Vmc;

    fn load(path: &Path) -> Result<LegTestConfig> {
        Ok(LegTestConfig::load(path)?)
    }
    /// The gait and legs the supervisor measures the tracking against.
    fn facts(cfg: &LegTestConfig) -> ConfigFacts {
        ConfigFacts {
            leg_test: Some(node::facts::LegTestFacts {
                gait: cfg.gait,
                vmc_leg: cfg.vmc_leg.name().to_owned(),
                id_leg: cfg.id_leg.name().to_owned(),
            }),
            ..Default::default()
        }
    }
    fn open(cfg: LegTestConfig, setup: &Setup) -> Result<Self> {
        if !setup.scenario.initial.trunk_held {
            anyhow::bail!(
                "{}: the leg test needs `initial: (trunk_held: true)` (the trunk on a test stand)",
                setup.scenario_path.display()
            );
        }
        Ok(Self(LegTestNode::new(cfg, setup.robot)))
    }
    fn step(&mut self, e: &StateEstimate, _: Due) -> Option<JointCommand> {
        let torque_nm = self.0.torques(
            &e.joints.position_rad,
            &e.joints.velocity_rad_s,
            e.header.sim_time_s,
        );
        Some(JointCommand {
            header: shm_types::Header::from_estimate(e),
            mode: ControlMode::Vmc.to_wire(),
            _pad: 0,
            torque_nm,
        })
    }
    fn stage_ns(&self) -> Option<[u64; 2]> {
        Some(self.0.stage_ns())
    }
}
