//! Fault injection at the source, decided: the supervisor's [`FaultOrder`]s addressed to one
//! process, applied to its outputs (late, dropped or corrupted), so the faults the fault tests
//! inject travel the real transport and are found by the real detectors. No IPC: the executor
//! hands the orders in and carries the decisions out.

use std::time::Duration;

use shm_types::{Corruption, FaultKind, FaultOrder, ProducerId, WireEnum};

/// Orders kept at once (older ones that are over are dropped first).
const MAX_ORDERS: usize = 16;

/// What to do with one output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Publish,
    Drop,
    Corrupt(Corruption),
}

/// What the orders covering one output say: its action, and how long to hold it first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Applied {
    pub action: Action,
    pub delay: Duration,
}

/// The fault orders addressed to one process.
#[derive(Debug)]
pub struct FaultBook {
    me: ProducerId,
    orders: Vec<FaultOrder>,
    applied: u64,
}

impl FaultBook {
    pub fn new(me: ProducerId) -> Self {
        Self {
            me,
            orders: Vec::new(),
            applied: 0,
        }
    }

    /// Takes in an order from the supervisor (one addressed to another process, or of a kind
    /// this contract does not know, is ignored).
    pub fn offer(&mut self, o: FaultOrder) {
        if o.target == self.me && FaultKind::from_wire(o.kind).is_some() {
            if self.orders.len() == MAX_ORDERS {
                self.orders.remove(0);
            }
            self.orders.push(o);
        }
    }

    /// The orders covering the output of `tick`: the delays add up; a drop wins over a
    /// corruption, the first corruption over later ones.
    pub fn apply(&mut self, tick: u64) -> Applied {
        self.forget_before(tick);
        let mut applied = Applied {
            action: Action::Publish,
            delay: Duration::ZERO,
        };
        for o in self.orders.iter().filter(|o| o.covers(tick)) {
            self.applied += 1;
            match FaultKind::from_wire(o.kind) {
                Some(FaultKind::Delay) => applied.delay += Duration::from_micros(o.delay_us),
                Some(FaultKind::Drop) => applied.action = Action::Drop,
                Some(FaultKind::Corrupt) if applied.action == Action::Publish => {
                    applied.action =
                        Action::Corrupt(Corruption::from_wire(o.corruption).unwrap_or_default());
                }
                _ => {}
            }
        }
        applied
    }

    /// Realtime: the input of `tick` was superseded by a newer one before it was stepped, so
    /// `tick` gets no output. A drop covering it is carried out all the same and counts as
    /// applied: the supervisor finds that tick missing inside the drop's window either way,
    /// and a drop's `injected` is the ticks of its window the stream carries nothing for.
    pub fn skipped(&mut self, tick: u64) {
        self.forget_before(tick);
        let drops = self
            .orders
            .iter()
            .filter(|o| o.covers(tick) && FaultKind::from_wire(o.kind) == Some(FaultKind::Drop))
            .count();
        self.applied += drops as u64;
    }

    /// Forgets the orders over before `tick`.
    fn forget_before(&mut self, tick: u64) {
        self.orders.retain(|o| o.from_tick + o.ticks > tick);
    }

    /// Outputs a fault was applied to so far.
    pub fn applied(&self) -> u64 {
        self.applied
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::ProducerKind;

    fn order(kind: FaultKind, from_tick: u64, ticks: u64) -> FaultOrder {
        FaultOrder {
            target: ProducerId::new(ProducerKind::Planner, 0),
            kind: kind.to_wire(),
            from_tick,
            ticks,
            delay_us: 300,
            ..Default::default()
        }
    }

    #[test]
    fn an_order_covers_its_window_and_only_its_target() {
        let mut b = FaultBook::new(ProducerId::new(ProducerKind::Planner, 0));
        b.offer(order(FaultKind::Drop, 10, 2));
        let mut other = order(FaultKind::Drop, 0, 100);
        other.target = ProducerId::new(ProducerKind::Vmc, 0);
        b.offer(other);
        assert_eq!(b.apply(9).action, Action::Publish);
        assert_eq!(b.apply(10).action, Action::Drop);
        assert_eq!(b.apply(11).action, Action::Drop);
        assert_eq!(b.apply(12).action, Action::Publish);
        assert_eq!(b.applied(), 2);
    }

    #[test]
    fn delays_add_up_and_a_drop_wins_over_a_corruption() {
        let mut b = FaultBook::new(ProducerId::new(ProducerKind::Planner, 0));
        b.offer(order(FaultKind::Delay, 0, 5));
        b.offer(order(FaultKind::Delay, 0, 5));
        b.offer(order(FaultKind::Corrupt, 0, 5));
        b.offer(order(FaultKind::Drop, 0, 5));
        let a = b.apply(3);
        assert_eq!(a.delay, Duration::from_micros(600));
        assert_eq!(a.action, Action::Drop);
    }
}
