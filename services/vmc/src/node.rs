//! The VMC as a node of the stack: the estimate of a tick and the plan that serves it in, the
//! tick's joint command out. No IPC: the VMC process and the in-process runner both drive it.

use robot_model::RobotDescription;
use shm_types::{
    Control, Header, JointCommand, PlanSample, ProducerId, Provenance, StateEstimate, SystemMode,
    WireEnum,
};

use crate::plans::{self, PlanLatch, PlanUse};
use crate::{Controller, VmcConfig};

/// One VMC instance: its controller and the plans it latched.
pub struct VmcNode {
    controller: Controller,
    latch: PlanLatch,
    stale_hold_s: f64,
    stale_plans: u64,
}

impl VmcNode {
    pub fn new(cfg: VmcConfig, robot: &RobotDescription) -> Self {
        Self {
            stale_hold_s: cfg.stale_plan_hold_s,
            controller: Controller::new(cfg, robot),
            latch: PlanLatch::default(),
            stale_plans: 0,
        }
    }

    /// Takes in a plan.
    pub fn offer_plan(&mut self, plan: PlanSample) {
        self.latch.offer(plan);
    }

    /// Lockstep: the planner has done `header`'s tick without a usable plan (a withheld
    /// marker, a refused plan) and says when its next output comes.
    pub fn offer_plan_done(&mut self, header: &Header) {
        self.latch.offer_done(header);
    }

    /// Lockstep: whether the plan that serves `tick` is still to come (see
    /// [`PlanLatch::awaits_plan`]).
    pub fn awaits_plan(&self, control: &Control, tick: u64) -> bool {
        self.latch.awaits_plan(control, tick)
    }

    /// The command of `estimate`'s tick under `control` (header: tick, sim time, provenance).
    pub fn step(&mut self, estimate: &StateEstimate, control: &Control) -> JointCommand {
        let tick = estimate.header.tick;
        // The supervisor's safe stand (the estimate has been late) overrides the plan.
        match SystemMode::from_wire(control.mode) {
            Some(SystemMode::SafeStand) => self.controller.enter_safe_stand(),
            _ => self.controller.leave_safe_stand(),
        }
        let plan = self.latch.for_tick(control, tick);
        let used = plan.map(|p| {
            let (used, how) = plans::usable(&p, estimate.header.sim_time_s, self.stale_hold_s);
            if how != PlanUse::Fresh {
                self.stale_plans += 1;
            }
            used
        });
        let (mode, torque_nm) = self.controller.update(estimate, used.as_ref());
        let inputs = Provenance {
            plan_tick: plan.map_or(0, |p| p.header.tick),
            plan_stamp_ns: plan.map_or(0, |p| p.header.stamp_ns),
            plan_instance: plan.map_or(0, |p| p.header.producer.instance),
            ..Provenance::from_estimate(estimate)
        };
        JointCommand {
            header: Header::new(
                tick,
                estimate.header.sim_time_s,
                ProducerId::default(),
                inputs,
            ),
            mode: mode.to_wire(),
            _pad: 0,
            torque_nm,
        }
    }

    /// Commands computed from a stale (held or expired) plan so far.
    pub fn stale_plans(&self) -> u64 {
        self.stale_plans
    }
}
