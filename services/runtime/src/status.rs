//! The heartbeat every process publishes: life-cycle state and counters.

use std::time::{Duration, Instant};

use anyhow::Result;
use iceoryx2::prelude::*;
use shm_types::{Awaits, ProcessState, ProcessStatus, ProducerId, Provenance, WireEnum};

use crate::ports::{Outbox, Qos};

/// How often a running process reports.
pub const REPORT_PERIOD: Duration = Duration::from_millis(100);

/// Counts a process's cycles and publishes its [`ProcessStatus`].
pub struct StatusReporter {
    outbox: Outbox<ProcessStatus>,
    status: ProcessStatus,
    last_report: Instant,
    /// Report every cycle (a lockstep standby: the supervisor paces the sim on its progress).
    every_cycle: bool,
}

impl StatusReporter {
    pub fn new(
        node: &Node<ipc::Service>,
        names: &shm_types::ServiceNames,
        producer: ProducerId,
    ) -> Result<Self> {
        let outbox = Outbox::new(node, &names.status(), Qos::STATUS, producer)?;
        let status = ProcessStatus {
            header: outbox.header(0, 0.0, Provenance::default()),
            pid: u64::from(std::process::id()),
            ..Default::default()
        };
        Ok(Self {
            outbox,
            status,
            last_report: Instant::now(),
            every_cycle: false,
        })
    }

    /// Announces a state change at once.
    pub fn set_state(&mut self, state: ProcessState) -> Result<()> {
        self.status.state = state.to_wire();
        self.publish()
    }

    /// Records one cycle that took `compute_ns` at `tick`; reports when due.
    pub fn cycle(&mut self, tick: u64, sim_time_s: f64, compute_ns: u64) -> Result<()> {
        let s = &mut self.status;
        s.cycles += 1;
        s.total_compute_ns += compute_ns;
        s.max_compute_ns = s.max_compute_ns.max(compute_ns);
        s.header.tick = tick;
        s.header.sim_time_s = sim_time_s;
        if s.state == ProcessState::Ready.to_wire() {
            return self.set_state(ProcessState::Running);
        }
        if self.every_cycle || self.last_report.elapsed() >= REPORT_PERIOD {
            self.publish()?;
        }
        Ok(())
    }

    /// Whether to report every cycle (a lockstep standby, whose outputs nobody sees: the
    /// supervisor paces the sim on its heartbeat) or every [`REPORT_PERIOD`].
    pub fn report_every_cycle(&mut self, on: bool) {
        self.every_cycle = on;
    }

    /// Reports, when due, a process that is alive but has nothing to compute (in lockstep the
    /// sim waits for a restarting process, and everyone else waits with it): a heartbeat only
    /// from cycles would call it unresponsive.
    pub fn idle(&mut self) -> Result<()> {
        if self.status.state == ProcessState::Running.to_wire()
            && self.last_report.elapsed() >= REPORT_PERIOD
        {
            self.publish()?;
        }
        Ok(())
    }

    /// Records the compute time of stage `stage` (0 or 1) of this cycle; see
    /// [`ProcessStatus::stage_total_compute_ns`].
    pub fn stage(&mut self, stage: usize, compute_ns: u64) {
        let s = &mut self.status;
        if let (Some(total), Some(max)) = (
            s.stage_total_compute_ns.get_mut(stage),
            s.stage_max_compute_ns.get_mut(stage),
        ) {
            *total += compute_ns;
            *max = (*max).max(compute_ns);
        }
    }

    /// Lockstep: what the process is blocked on from now (the sample of `tick` of `awaits`),
    /// said in every heartbeat until it changes ([`Awaits::Nothing`] once it goes on).
    pub fn set_awaits(&mut self, awaits: Awaits, tick: u64) {
        self.status.awaits = awaits.to_wire();
        self.status.awaits_tick = tick;
    }

    /// Sets the rejected and late input counters.
    pub fn set_input_counters(&mut self, rejected: u64, late: u64) {
        self.status.rejected_samples = rejected;
        self.status.late_samples = late;
    }

    /// Sets the count of outputs an injected fault was applied to.
    pub fn set_faults_applied(&mut self, applied: u64) {
        self.status.faults_applied = applied;
    }

    /// Sets the count of overrun periods.
    pub fn set_overruns(&mut self, overruns: u64) {
        self.status.overruns = overruns;
    }

    fn publish(&mut self) -> Result<()> {
        self.last_report = Instant::now();
        self.outbox.publish(self.status)?;
        Ok(())
    }
}

impl Drop for StatusReporter {
    fn drop(&mut self) {
        self.status.state = ProcessState::Stopping.to_wire();
        let _ = self.outbox.publish(self.status);
    }
}
