//! Fault injection at the source: a process applies the supervisor's [`FaultOrder`]s addressed to
//! it to its own outputs (late, dropped or corrupted samples), so the faults the fault tests
//! inject travel the real shared memory and are found by the real detectors.

use std::time::Duration;

use anyhow::Result;
use iceoryx2::prelude::*;
use shm_types::{Corruption, FaultKind, FaultOrder, ProducerId, ServiceNames, WireEnum};

use crate::ports::{Inbox, Qos};

/// Orders kept at once (older ones that are over are dropped first).
const MAX_ORDERS: usize = 16;

/// What to do with one output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Publish,
    Drop,
    Corrupt(Corruption),
}

/// The fault orders addressed to one process.
pub struct Faults {
    inbox: Inbox<FaultOrder>,
    me: ProducerId,
    /// In lockstep a dropped output is a withheld marker: its consumers, which wait for every
    /// tick, learn that nothing comes (in real time their deadline tells them).
    lockstep: bool,
    orders: Vec<FaultOrder>,
    applied: u64,
}

impl Faults {
    pub fn new(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        me: ProducerId,
        mode: crate::ClockMode,
    ) -> Result<Self> {
        Ok(Self {
            inbox: Inbox::new(node, &names.fault(), Qos::CONTROL)?
                .only_from(shm_types::ProducerKind::Supervisor),
            me,
            lockstep: mode == crate::ClockMode::Lockstep,
            orders: Vec::new(),
            applied: 0,
        })
    }

    /// Applies the orders covering the output of `tick`: sleeps out a delay, and says whether to
    /// publish, drop or corrupt it.
    pub fn apply(&mut self, tick: u64) -> Result<Action> {
        self.take_orders(tick)?;
        let mut action = Action::Publish;
        for o in self.orders.iter().filter(|o| o.covers(tick)) {
            self.applied += 1;
            match FaultKind::from_wire(o.kind) {
                Some(FaultKind::Delay) => std::thread::sleep(Duration::from_micros(o.delay_us)),
                Some(FaultKind::Drop) => action = Action::Drop,
                Some(FaultKind::Corrupt) if action == Action::Publish => {
                    action =
                        Action::Corrupt(Corruption::from_wire(o.corruption).unwrap_or_default());
                }
                _ => {}
            }
        }
        Ok(action)
    }

    /// Realtime: the input of `tick` was superseded by a newer one before it was stepped, so
    /// `tick` gets no output. A drop covering it is carried out all the same and counts as
    /// applied: the supervisor finds that tick missing inside the drop's window either way,
    /// and a drop's `injected` is the ticks of its window the stream carries nothing for.
    pub fn skipped(&mut self, tick: u64) -> Result<()> {
        self.take_orders(tick)?;
        let drops = self
            .orders
            .iter()
            .filter(|o| o.covers(tick) && FaultKind::from_wire(o.kind) == Some(FaultKind::Drop))
            .count();
        self.applied += drops as u64;
        Ok(())
    }

    /// Takes the new orders addressed to this process; forgets those over before `tick`.
    fn take_orders(&mut self, tick: u64) -> Result<()> {
        while let Some(crate::Received::Valid(o)) = self.inbox.receive()? {
            if o.target == self.me && FaultKind::from_wire(o.kind).is_some() {
                if self.orders.len() == MAX_ORDERS {
                    self.orders.remove(0);
                }
                self.orders.push(o);
            }
        }
        self.orders.retain(|o| o.from_tick + o.ticks > tick);
        Ok(())
    }

    /// Publishes the output of `tick` through the orders covering it: late, not at all (in
    /// lockstep: withheld), or corrupted as its type defines ([`shm_types::Corrupt`]).
    pub fn publish<T: shm_types::Sample + shm_types::Corrupt>(
        &mut self,
        tick: u64,
        outbox: &crate::Outbox<T>,
        mut sample: T,
    ) -> Result<()> {
        match self.apply(tick)? {
            Action::Drop if self.lockstep => {
                outbox.publish_withheld(*sample.header())?;
                return Ok(());
            }
            Action::Drop => return Ok(()),
            Action::Corrupt(c) => sample.corrupt(c),
            Action::Publish => {}
        }
        outbox.publish(sample)?;
        Ok(())
    }

    /// Publishes one tick's output: a sample through the orders ([`Faults::publish`]), or a
    /// withheld marker.
    pub fn publish_output<T: shm_types::Sample + shm_types::Corrupt>(
        &mut self,
        outbox: &crate::Outbox<T>,
        out: crate::Output<T>,
    ) -> Result<()> {
        match out {
            crate::Output::Sample(s) => self.publish(s.header().tick, outbox, s),
            crate::Output::Withheld(h) => outbox.publish_withheld(h).map(|_| ()),
        }
    }

    /// Outputs a fault was applied to so far.
    pub fn applied(&self) -> u64 {
        self.applied
    }
}
