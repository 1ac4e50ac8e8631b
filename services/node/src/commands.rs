//! Which command a source's drives apply at a tick, from the commands received: a command
//! beyond the drives' torque limit is refused (counted), not saturated — a controller saturates
//! its own output, so such a command is a faulty sample. No IPC: received samples in, the
//! tick's command out.

use shm_types::{ControlMode, JointCommand, NUM_JOINTS, WireEnum};

use crate::Received;

/// Joint torques, N·m, contract joint order.
pub type Torques = [f64; NUM_JOINTS];

/// What the commands received said about one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickCommand {
    /// The torques and the command's publish stamp.
    pub command: Option<(Torques, u64)>,
    /// The VMC has done the tick: a command, a withheld marker, or a refused command.
    pub done: bool,
}

/// The commands of one run, as they arrive.
#[derive(Debug)]
pub struct CommandPicker {
    /// Each joint's torque limit, N·m.
    limit_nm: [f64; shm_types::NUM_JOINTS],
    over_limit: u64,
    /// Commands of a VMC instance the supervisor had not named active for their tick.
    not_active: u64,
    /// The newest command that came after its own tick had passed: what a drive would apply
    /// next (the controller is alive, just late).
    late: Option<(u64, Torques)>,
}

impl CommandPicker {
    pub fn new(limit_nm: [f64; shm_types::NUM_JOINTS]) -> Self {
        Self {
            limit_nm,
            over_limit: 0,
            not_active: 0,
            late: None,
        }
    }

    /// Commands refused for a torque beyond the limit so far.
    pub fn over_limit(&self) -> u64 {
        self.over_limit
    }

    /// Commands refused so far because their VMC instance was not the active one.
    pub fn not_active(&self) -> u64 {
        self.not_active
    }

    /// The tick `k`'s command among `received` (in arrival order) from VMC instance `active`
    /// (the one the supervisor's control names for `k`), and whether it has done tick `k`. An
    /// older command is kept as the newest late one; the command for `k` supersedes it. Another
    /// instance's is refused and counted: a standby publishes only once named, so it is a fault.
    pub fn for_tick(
        &mut self,
        k: u64,
        active: u32,
        received: impl IntoIterator<Item = Received<JointCommand>>,
    ) -> TickCommand {
        let mut found = TickCommand {
            command: None,
            done: false,
        };
        for r in received {
            if r.producer().is_some_and(|p| p.instance != active) {
                self.not_active += 1;
                continue;
            }
            if r.done_tick() == Some(k) {
                found.done = true;
            }
            let Received::Valid(c) = r else {
                continue;
            };
            if !c.within(&self.limit_nm) {
                self.over_limit += 1;
                continue;
            }
            if ControlMode::from_wire(c.mode).is_none() {
                continue;
            }
            if c.header.tick < k && self.late.is_none_or(|(t, _)| c.header.tick > t) {
                self.late = Some((c.header.tick, c.torque_nm));
            }
            if c.header.tick == k {
                found.command = Some((c.torque_nm, c.header.stamp_ns));
            }
        }
        if found.command.is_some() {
            self.late = None;
        }
        found
    }

    /// The newest late command, if it is at most `max_age` ticks older than `k`.
    pub fn take_late(&mut self, k: u64, max_age: u64) -> Option<Torques> {
        self.late
            .take()
            .filter(|(t, _)| k.saturating_sub(*t) <= max_age)
            .map(|(_, torques)| torques)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::Header;

    #[test]
    fn only_the_active_instances_command_drives_the_tick() {
        let mut p = CommandPicker::new([30.0; shm_types::NUM_JOINTS]);
        let mut other = command(5, 9.0);
        if let Received::Valid(c) = &mut other {
            c.header.producer.instance = 1;
        }
        let t = p.for_tick(5, 0, [other]);
        assert_eq!(
            t,
            TickCommand {
                command: None,
                done: false
            }
        );
        assert_eq!(p.not_active(), 1);
        // From the takeover on, instance 1's is the one.
        let t = p.for_tick(5, 1, [other]);
        assert_eq!(t.command, Some(([9.0; 12], 1005)));
    }

    fn command(tick: u64, torque: f64) -> Received<JointCommand> {
        let mut c = JointCommand {
            torque_nm: [torque; shm_types::NUM_JOINTS],
            ..Default::default()
        };
        c.header.tick = tick;
        c.header.stamp_ns = 1000 + tick;
        Received::Valid(c)
    }

    #[test]
    fn the_ticks_command_is_applied_with_its_stamp() {
        let mut p = CommandPicker::new([30.0; shm_types::NUM_JOINTS]);
        let t = p.for_tick(5, 0, [command(5, 1.0)]);
        assert!(t.done);
        assert_eq!(t.command, Some(([1.0; 12], 1005)));
    }

    #[test]
    fn a_command_beyond_the_limit_is_refused_and_counted_but_the_tick_is_done() {
        let mut p = CommandPicker::new([30.0; shm_types::NUM_JOINTS]);
        let t = p.for_tick(5, 0, [command(5, 31.0)]);
        assert_eq!(t.command, None);
        assert!(t.done, "the VMC has done tick 5, badly");
        assert_eq!(p.over_limit(), 1);
    }

    #[test]
    fn each_joint_is_held_to_its_own_limit() {
        // Knees may give 35 N·m, the hips 23.7 (a Go1's drives).
        let limits = std::array::from_fn(|k| if k % 3 == 2 { 35.0 } else { 23.7 });
        let mut p = CommandPicker::new(limits);
        let mut c = JointCommand::default();
        c.header.tick = 5;
        c.torque_nm[2] = 30.0;
        let t = p.for_tick(5, 0, [Received::Valid(c)]);
        assert!(t.command.is_some(), "30 N·m at a knee is within its limit");
        c.header.tick = 6;
        c.torque_nm[1] = 30.0;
        let t = p.for_tick(6, 0, [Received::Valid(c)]);
        assert_eq!(
            (t.command, p.over_limit()),
            (None, 1),
            "30 N·m at a hip is not"
        );
    }

    #[test]
    fn a_withheld_tick_is_done_without_a_command() {
        let mut p = CommandPicker::new([30.0; shm_types::NUM_JOINTS]);
        let h = Header {
            tick: 7,
            ..Default::default()
        };
        let t = p.for_tick(7, 0, [Received::Withheld(h)]);
        assert_eq!((t.command, t.done), (None, true));
    }

    #[test]
    fn a_late_command_is_kept_until_the_ticks_own_supersedes_it() {
        let mut p = CommandPicker::new([30.0; shm_types::NUM_JOINTS]);
        // Commands of ticks 3 and 4 arrive at tick 6: the newest is what a drive would apply.
        let t = p.for_tick(6, 0, [command(3, 3.0), command(4, 4.0)]);
        assert_eq!(t.command, None);
        assert_eq!(p.take_late(6, 10), Some([4.0; 12]));
        assert_eq!(p.take_late(6, 10), None, "taken once");
        // Too old for the watchdog's window: not applied.
        p.for_tick(20, 0, [command(4, 4.0)]);
        assert_eq!(p.take_late(20, 10), None);
        // The tick's own command supersedes a late one.
        let t = p.for_tick(21, 0, [command(20, 2.0), command(21, 1.0)]);
        assert!(t.command.is_some());
        assert_eq!(p.take_late(21, 10), None);
    }
}
