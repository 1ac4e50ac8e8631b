//! The fault injector: scheduled and ctl faults, as orders to a process or as signals, each
//! entered in the fault book.

use super::*;
use crate::role::Role;

/// The fault injector's state.
#[derive(Default)]
pub(super) struct Injector {
    /// Every injected fault: its record and its book-keeping.
    pub(super) book: FaultBook,
    /// The launch file's faults still to come, by time.
    pub(super) scheduled: Vec<crate::launch::ScheduledFault>,
    /// Stalled children: (index, when to continue, fault record).
    pub(super) stalled: Vec<(usize, Instant, usize)>,
    /// Rogue publishers, kept a while so their samples are read before the port goes.
    /// Rogue ports kept open a while, with their service's name.
    pub(super) rogues: Vec<(Instant, String, Box<dyn std::any::Any>)>,
    /// Kills the supervisor sent: (child index, when), for the detection time.
    pub(super) kills: Vec<(usize, Instant)>,
}

impl Supervisor<'_> {
    /// Realtime: scheduled faults and swaps whose sim time has come (lockstep gives them holds,
    /// [`Supervisor::schedule_lockstep`]).
    pub(super) fn scheduled(&mut self) -> Result<()> {
        if self.mode == ClockMode::Lockstep {
            return Ok(());
        }
        while self
            .inject
            .scheduled
            .first()
            .is_some_and(|f| f.at_s <= self.clock.time_s)
        {
            let f = self.inject.scheduled.remove(0);
            if let Err(e) = self.inject(&f.process, f.fault, f.standby) {
                self.log.log(
                    &f.process,
                    Event::FaultRefused {
                        reason: format!("{e:#}"),
                    },
                );
            }
        }
        while self
            .swaps
            .scheduled
            .first()
            .is_some_and(|s| s.at_s <= self.clock.time_s)
        {
            let s = self.swaps.scheduled.remove(0);
            if let Err(e) = self.begin_swap(&s.process, s.target.clone(), None) {
                self.log.log(
                    &s.process,
                    Event::SwapRefused {
                        reason: format!("{e:#}"),
                    },
                );
            }
        }
        Ok(())
    }

    /// Injects `fault` into the current process `process` (`standby`: into its hot standby).
    pub(super) fn inject(&mut self, process: &str, fault: Fault, standby: bool) -> Result<()> {
        let named = self.launch.names.display(process).to_owned();
        let index = match standby {
            false => self
                .in_use(process)
                .with_context(|| format!("no running process `{named}`"))?,
            true => {
                let active = self.active_instance(process);
                self.children
                    .list
                    .iter()
                    .rposition(|c| c.name == process && c.instance != active && self.is_up(c))
                    .with_context(|| format!("no hot standby of `{named}` is up"))?
            }
        };
        if self.children.list[index].spec.role == crate::role::Role::Sim && fault.on_outputs() {
            bail!("the sim takes Kill, Stall and Rogue faults only");
        }
        let instance = self.children.list[index].instance;
        let pid = self.children.list[index].pid;
        // Faults on outputs start a few ticks ahead, so the order is there before its tick; in
        // lockstep at the hold's tick (the stack waits between two ticks).
        let hold = self.lockstep.gate.as_ref().and_then(Gate::reached);
        let from_tick =
            hold.unwrap_or(self.clock.tick + 2 * self.health.planner_period_ticks.max(5));
        let role = self.children.list[index].spec.role;
        let order = |kind: FaultKind, ticks: u64, delay_us: u64| FaultOrder {
            target: ProducerId::new(role.kind(), instance),
            kind: kind.to_wire(),
            from_tick,
            ticks,
            delay_us,
            ..Default::default()
        };
        let now_tick = hold.unwrap_or(self.clock.tick);
        let (o, window) = match fault {
            Fault::Kill { sigterm } => {
                let sig = if sigterm {
                    libc::SIGTERM
                } else {
                    libc::SIGKILL
                };
                if !self.children.signal(index, sig) {
                    bail!("`{named}` is not running");
                }
                self.inject.kills.push((index, Instant::now()));
                if hold.is_some() {
                    self.lockstep.busy.push(Busy::Exit(index));
                }
                (None, (now_tick, now_tick))
            }
            Fault::Stall { duration_ms } => {
                if !self.children.signal(index, libc::SIGSTOP) {
                    bail!("`{named}` is not running");
                }
                let until = Instant::now() + Duration::from_secs_f64(duration_ms / 1000.0);
                self.inject
                    .stalled
                    .push((index, until, self.inject.book.records.len()));
                (None, (now_tick, u64::MAX))
            }
            Fault::Rogue { samples } => {
                self.rogue(process, samples)?;
                (None, (now_tick, now_tick))
            }
            Fault::Delay { delay_ms, ticks } => (
                Some(order(FaultKind::Delay, ticks, (delay_ms * 1e3) as u64)),
                (from_tick, from_tick + ticks),
            ),
            Fault::Drop { ticks } => (
                Some(order(FaultKind::Drop, ticks, 0)),
                (from_tick, from_tick + ticks),
            ),
            Fault::Corrupt { ticks, value } => {
                let mut o = order(FaultKind::Corrupt, ticks, 0);
                o.corruption = shm_types::Corruption::from(value).to_wire();
                (Some(o), (from_tick, from_tick + ticks))
            }
        };
        if let Some(mut o) = o {
            o.header =
                self.ports
                    .fault
                    .header(self.clock.tick, self.clock.time_s, Provenance::default());
            o.header.stamp_ns = self.ports.fault.publish(o)?;
            self.recorder.fault(o);
        }
        let applied = self
            .tallies
            .get(process)
            .map_or(0, |f| f.counters.faults_applied);
        let mut record = faults::Entry::new(fault.kind(), role, self.clock.time_s, window, applied);
        if standby {
            record = record.into_standby();
        }
        if window.1 > window.0 && window.1 != u64::MAX {
            record.start_s = window.0 as f64 * self.launch.scenario.sim.dt_s;
        }
        // A delay of an output beyond the heartbeat's timeout silences the process: that
        // silence is how the fault is detected where no deadline is set.
        if let Fault::Delay { delay_ms, ticks } = fault {
            let delays = Duration::from_secs_f64(delay_ms * ticks as f64 / 1000.0);
            record.silences_until =
                Some(Instant::now() + delays + 2 * crate::health::HEARTBEAT_TIMEOUT);
        }
        self.inject.book.add(record);
        self.log.log(
            process,
            Event::FaultInjected {
                fault: format!("{fault:?}"),
                pid,
                from_tick: window.0,
            },
        );
        Ok(())
    }

    /// Keeps the rogue port of `service` open a while (its samples stay readable).
    pub(super) fn keep_rogue<T: 'static>(&mut self, service: String, port: T) {
        self.inject
            .rogues
            .push((Instant::now() + ROGUE_KEEP, service, Box::new(port)));
    }

    /// The rogue port of `service`: the one still kept from an earlier burst (the service's
    /// publishers are capped at what the graph needs, one rogue included), else a new one.
    fn rogue_port<T: shm_types::Sample + 'static>(
        &mut self,
        service: &str,
        qos: Qos,
    ) -> Result<Outbox<T>> {
        if let Some(i) = self.inject.rogues.iter().position(|(_, s, _)| s == service) {
            let (_, _, port) = self.inject.rogues.swap_remove(i);
            if let Ok(out) = port.downcast::<Outbox<T>>() {
                return Ok(*out);
            }
        }
        let me = ProducerId::new(ProducerKind::Unknown, 666);
        Outbox::<T>::new(self.node, service, qos, me)
    }

    /// A rogue publisher on `process`'s output service: plausible samples from a producer that
    /// is not `process`, which every consumer must refuse.
    pub(super) fn rogue(&mut self, process: &str, samples: u32) -> Result<()> {
        let names = self.domain.names();
        match Role::from_name(process) {
            Some(Role::Estimator) => {
                let service = names.estimate();
                let out = self.rogue_port::<StateEstimate>(&service, Qos::CONTROL)?;
                let mut e = self.seen.last_estimate.unwrap_or_default();
                e.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
                e.position_m[0] += 1.0;
                for _ in 0..samples {
                    out.publish(e)?;
                }
                self.keep_rogue(service, out);
            }
            Some(Role::Planner) => {
                let service = names.plan();
                let out = self.rogue_port::<PlanSample>(&service, Qos::CONTROL)?;
                let mut p = self.seen.last_plan.unwrap_or_default();
                p.forward_mps = 1.0;
                for _ in 0..samples {
                    out.publish(p)?;
                }
                self.keep_rogue(service, out);
            }
            Some(Role::Vmc) => {
                let service = names.command();
                let out = self.rogue_port::<JointCommand>(&service, Qos::CONTROL)?;
                let mut c = JointCommand::default();
                c.header.tick = self.clock.tick + 1;
                for _ in 0..samples {
                    out.publish(c)?;
                }
                self.keep_rogue(service, out);
            }
            Some(Role::Sim) | None => {
                let service = names.sensors();
                let out = self.rogue_port::<shm_types::SensorSample>(&service, Qos::SENSORS)?;
                let mut s = shm_types::SensorSample::default();
                s.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
                for _ in 0..samples {
                    out.publish(s)?;
                }
                self.keep_rogue(service, out);
            }
        }
        Ok(())
    }
}
