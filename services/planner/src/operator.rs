//! The operator's commands in place of the scenario's (`supervisor ctl drive`, `ctl teleop`):
//! which one holds at a tick, decided from the commands taken in and the tick alone.

use std::collections::VecDeque;

use shm_types::{Gait, OperatorAfter, OperatorCommand, WireEnum};

/// Operator commands kept before their tick. The supervisor names the first tick after a hold,
/// a few ticks ahead of the planner, so a teleop's ten a second never pile up; beyond this the
/// oldest goes (counted).
const MAX_PENDING: usize = 64;

/// A velocity command planned in place of the scenario's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steer {
    pub gait: Gait,
    /// Heading frame, m/s.
    pub forward_mps: f64,
    pub lateral_mps: f64,
    pub yaw_rate_rad_s: f64,
}

impl Steer {
    pub const STAND: Steer = Steer {
        gait: Gait::Stand,
        forward_mps: 0.0,
        lateral_mps: 0.0,
        yaw_rate_rad_s: 0.0,
    };

    fn of(c: &OperatorCommand) -> Steer {
        match Gait::from_wire(c.gait) {
            Some(Gait::Trot) => Steer {
                gait: Gait::Trot,
                forward_mps: c.forward_mps,
                lateral_mps: c.lateral_mps,
                yaw_rate_rad_s: c.yaw_rate_rad_s,
            },
            _ => Steer::STAND,
        }
    }
}

/// The operator's hold on the planner.
#[derive(Debug, Default)]
pub struct Takeover {
    /// Taken in, their tick not reached yet (in tick order).
    pending: VecDeque<OperatorCommand>,
    /// The newest whose tick is reached.
    current: Option<OperatorCommand>,
    /// Pending commands dropped for room.
    pub dropped: u64,
}

impl Takeover {
    /// Takes in a (valid) command; one for a tick before a pending one replaces those after it
    /// (the supervisor's order is the truth).
    pub fn offer(&mut self, c: &OperatorCommand) {
        while self
            .pending
            .back()
            .is_some_and(|p| p.header.tick > c.header.tick)
        {
            self.pending.pop_back();
            self.dropped += 1;
        }
        if self.pending.len() == MAX_PENDING {
            self.pending.pop_front();
            self.dropped += 1;
        }
        self.pending.push_back(*c);
    }

    /// What the operator asks at `tick` (sim time `t_s`): a steer while a command holds, a
    /// stand after one that says so, else `None` (the scenario's commands).
    pub fn at(&mut self, tick: u64, t_s: f64) -> Option<Steer> {
        while self.pending.front().is_some_and(|p| p.header.tick <= tick) {
            self.current = self.pending.pop_front();
        }
        let c = self.current.as_ref()?;
        if c.holds_at(tick, t_s) {
            Some(Steer::of(c))
        } else if OperatorAfter::from_wire(c.after) == Some(OperatorAfter::Stand) {
            Some(Steer::STAND)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f64 = 0.001;

    fn drive(
        tick: u64,
        forward_mps: f64,
        valid_for_s: f64,
        after: OperatorAfter,
    ) -> OperatorCommand {
        let mut c = OperatorCommand {
            gait: Gait::Trot.to_wire(),
            after: after.to_wire(),
            forward_mps,
            valid_for_s,
            ..Default::default()
        };
        c.header.tick = tick;
        c.header.sim_time_s = tick as f64 * DT_S;
        c
    }

    fn at(t: &mut Takeover, tick: u64) -> Option<Steer> {
        t.at(tick, tick as f64 * DT_S)
    }

    #[test]
    fn a_command_holds_from_its_tick_until_its_deadman_runs_out_then_the_scenario_resumes() {
        let mut t = Takeover::default();
        t.offer(&drive(100, 0.4, 0.5, OperatorAfter::Resume));
        assert_eq!(at(&mut t, 99), None, "not before its tick");
        assert_eq!(at(&mut t, 100).map(|s| s.forward_mps), Some(0.4));
        assert_eq!(at(&mut t, 599).map(|s| s.gait), Some(Gait::Trot));
        assert_eq!(at(&mut t, 600), None, "0.5 s after its tick");
    }

    #[test]
    fn after_stand_the_robot_stands_until_the_next_command() {
        let mut t = Takeover::default();
        t.offer(&drive(10, 0.4, 0.1, OperatorAfter::Stand));
        assert_eq!(at(&mut t, 200), Some(Steer::STAND));
        t.offer(&drive(300, 0.2, 0.1, OperatorAfter::Stand));
        assert_eq!(at(&mut t, 299), Some(Steer::STAND));
        assert_eq!(at(&mut t, 300).map(|s| s.forward_mps), Some(0.2));
    }

    #[test]
    fn the_newest_command_whose_tick_is_reached_wins_and_a_stand_gait_stands_still() {
        let mut t = Takeover::default();
        t.offer(&drive(10, 0.4, 5.0, OperatorAfter::Resume));
        let mut stand = drive(20, 0.9, 5.0, OperatorAfter::Resume);
        stand.gait = Gait::Stand.to_wire();
        t.offer(&stand);
        assert_eq!(at(&mut t, 15).map(|s| s.forward_mps), Some(0.4));
        assert_eq!(
            at(&mut t, 25),
            Some(Steer::STAND),
            "its speeds are not planned"
        );
        // Both reached at once: the later one.
        let mut u = Takeover::default();
        u.offer(&drive(10, 0.4, 5.0, OperatorAfter::Resume));
        u.offer(&drive(20, 0.6, 5.0, OperatorAfter::Resume));
        assert_eq!(at(&mut u, 30).map(|s| s.forward_mps), Some(0.6));
    }

    #[test]
    fn pending_commands_are_bounded_and_the_dropped_counted() {
        let mut t = Takeover::default();
        for k in 0..(MAX_PENDING as u64 + 3) {
            t.offer(&drive(1000 + k, 0.1, 1.0, OperatorAfter::Resume));
        }
        assert_eq!(t.dropped, 3);
        // One for an earlier tick than those pending replaces them.
        t.offer(&drive(500, 0.3, 1.0, OperatorAfter::Resume));
        assert_eq!(t.dropped, 3 + MAX_PENDING as u64);
        assert_eq!(at(&mut t, 600).map(|s| s.forward_mps), Some(0.3));
    }
}
