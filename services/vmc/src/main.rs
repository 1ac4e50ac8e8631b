//! `vmc`: on every state estimate, joint torques from the bottom controller, with the latched
//! plan of the planner. With `--leg-test`, the paper's one-leg comparison instead (§VII-D,
//! `vmc::leg_test`): a leg under VMC beside a leg under inverse dynamics, the trunk held fixed.

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;
use robot_model::RobotDescription;
use runtime::{ClockMode, Due, ProcessArgs, Received, Setup, Side, Task};
use shm_types::{
    Awaits, Control, ControlMode, JointCommand, PlanSample, ProducerKind, StateEstimate, WireEnum,
};
use vmc::{VmcConfig, VmcNode};

#[derive(Parser, Debug)]
#[command(about = "The bottom controller: joint torques from the state estimate and the plan.")]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Controller settings (RON): `vmc.ron`, or with `--leg-test` `leg_vmc_vs_id.ron`.
    #[arg(long)]
    config: std::path::PathBuf,
    /// The VMC-against-inverse-dynamics leg test (the scenario holds the trunk fixed).
    #[arg(long)]
    leg_test: bool,
    /// Start as a hot standby: compute every tick, publish only once a `Control` names this
    /// instance the active VMC.
    #[arg(long)]
    standby: bool,
}

fn main() -> ExitCode {
    runtime::check::main_with_check("vmc", check, || {
        let cli = Cli::parse();
        if cli.leg_test {
            let cfg = LegTest::load(&cli.config)?;
            runtime::task::run::<LegTest>(&cli.common, cfg, false)
        } else {
            runtime::task::run::<Vmc>(&cli.common, Vmc::load(&cli.config)?, cli.standby)
        }
    })
}

/// `vmc --check-config FILE [--leg-test]`: a VMC config, or the leg test's.
fn check(config: &std::path::Path, args: &[String]) -> Result<runtime::ConfigFacts> {
    if args.iter().any(|a| a == "--leg-test") {
        Ok(LegTest::facts(&LegTest::load(config)?))
    } else {
        Ok(Vmc::facts(&Vmc::load(config)?))
    }
}

/// The bottom controller as the runtime's task: on every estimate, the command of the plan the
/// supervisor's control names for that tick; in lockstep, once the plan due at it is in.
struct Vmc {
    node: VmcNode,
    plans: Side<PlanSample>,
    lockstep: bool,
}

impl Task for Vmc {
    type Config = VmcConfig;
    type Input = StateEstimate;
    type Output = JointCommand;
    const KIND: ProducerKind = ProducerKind::Vmc;
    const ACTIVE_OF: Option<fn(&Control) -> u32> = Some(|c| c.active_vmc);

    fn load(path: &std::path::Path) -> Result<VmcConfig> {
        Ok(VmcConfig::load(path)?)
    }
    fn facts(_: &VmcConfig) -> runtime::ConfigFacts {
        runtime::ConfigFacts::default()
    }
    fn open(cfg: VmcConfig, setup: &Setup) -> Result<Self> {
        let robot = RobotDescription::load(&setup.args.robot)?;
        Ok(Self {
            node: VmcNode::new(cfg, &robot),
            plans: setup.side(&setup.names().plan(), ProducerKind::Planner)?,
            lockstep: setup.args.mode == ClockMode::Lockstep,
        })
    }
    fn poll(&mut self) -> Result<()> {
        while let Some(r) = self.plans.receive()? {
            match r {
                Received::Valid(p) => self.node.offer_plan(p),
                Received::Withheld(h) | Received::Rejected(Some(h)) if self.lockstep => {
                    self.node.offer_plan_done(&h);
                }
                _ => {}
            }
        }
        Ok(())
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

/// The leg test as the runtime's task: on every estimate, the VMC leg's and the ID leg's
/// torques ([`vmc::leg_test::LegTestNode`]).
struct LegTest(vmc::leg_test::LegTestNode);

impl Task for LegTest {
    type Config = vmc::leg_test::LegTestConfig;
    type Input = StateEstimate;
    type Output = JointCommand;
    const KIND: ProducerKind = ProducerKind::Vmc;

    fn load(path: &std::path::Path) -> Result<Self::Config> {
        Ok(vmc::leg_test::LegTestConfig::load(path)?)
    }
    /// The gait and legs the supervisor measures the tracking against.
    fn facts(cfg: &Self::Config) -> runtime::ConfigFacts {
        runtime::ConfigFacts {
            leg_test: Some(runtime::check::LegTestFacts {
                gait: cfg.gait,
                vmc_leg: cfg.vmc_leg.name().to_owned(),
                id_leg: cfg.id_leg.name().to_owned(),
            }),
            ..Default::default()
        }
    }
    fn open(cfg: Self::Config, setup: &Setup) -> Result<Self> {
        if !setup.scenario.initial.trunk_held {
            anyhow::bail!(
                "{}: the leg test needs `initial: (trunk_held: true)` (the trunk on a test stand)",
                setup.args.scenario.display()
            );
        }
        let robot = RobotDescription::load(&setup.args.robot)?;
        Ok(Self(vmc::leg_test::LegTestNode::new(cfg, &robot)))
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
