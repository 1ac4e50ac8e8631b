//! What the drives apply at each tick: the tick's command when it came, else the last one held
//! until the hardware watchdog's time is up, then joint damping. The same rules for the sim
//! process and the in-process runner, so their runs are the same.

use shm_types::NUM_JOINTS;

use robot_model::RobotDescription;
use scenario::Scenario;
use shm_types::{GroundTruth, truth_flags};

use crate::StepInput;

/// The torques the drives apply for `input` at joint rates `qd`, N·m, and the ground truth's
/// flags for them: a command is clamped to each joint's torque limit (not finite: 0), and a
/// motor at its speed limit cannot push further in that direction; the watchdog applies the
/// scenario's joint damping. `held` marks a command held from an earlier tick.
pub fn drive_torques(
    input: StepInput,
    held: bool,
    qd: &[f64; NUM_JOINTS],
    robot: &RobotDescription,
    scenario: &Scenario,
) -> (Torques, u32) {
    let limit = robot.joints.torque_limits_nm();
    let speed_limit = robot.joints.speed_limits_rad_s();
    let mut tau = [0.0; NUM_JOINTS];
    let mut flags = if held { truth_flags::COMMAND_HELD } else { 0 };
    match input {
        StepInput::Torques(t) => {
            for k in 0..NUM_JOINTS {
                let mut v = if t[k].is_finite() {
                    t[k].clamp(-limit[k], limit[k])
                } else {
                    0.0
                };
                if qd[k].abs() >= speed_limit[k] && v * qd[k] > 0.0 {
                    v = 0.0;
                }
                tau[k] = v;
            }
        }
        StepInput::Watchdog => {
            flags |= truth_flags::WATCHDOG;
            let c = scenario.sim.watchdog_damping_nms_rad;
            for k in 0..NUM_JOINTS {
                tau[k] = (-c * qd[k]).clamp(-limit[k], limit[k]);
            }
        }
    }
    (tau, flags)
}

/// What the drives did, as the ground truth reports it: the torques of the last step and its
/// flags, and the counts of late commands and of watchdog ticks. The same for every simulator.
#[derive(Clone, Debug, Default)]
pub struct DriveRecord {
    applied_torque_nm: Torques,
    flags: u32,
    late_commands: u64,
    watchdog_ticks: u64,
}

impl DriveRecord {
    /// The torques of this step for `input` at joint rates `qd` ([`drive_torques`]), recorded.
    pub fn apply(
        &mut self,
        input: StepInput,
        held: bool,
        qd: &[f64; NUM_JOINTS],
        robot: &RobotDescription,
        scenario: &Scenario,
    ) -> Torques {
        let (tau, flags) = drive_torques(input, held, qd, robot, scenario);
        self.flags = flags;
        if matches!(input, StepInput::Watchdog) {
            self.watchdog_ticks += 1;
        }
        self.applied_torque_nm = tau;
        tau
    }

    /// Counts a tick whose command did not arrive in time.
    pub fn count_late_command(&mut self) {
        self.late_commands += 1;
    }

    /// The ground truth's fields of the drives: applied torques, flags, counters.
    pub fn fill(&self, truth: &mut GroundTruth) {
        truth.joints.torque_nm = self.applied_torque_nm;
        truth.flags = self.flags;
        truth.late_commands = self.late_commands;
        truth.watchdog_ticks = self.watchdog_ticks;
    }
}

/// Joint torques of one command, N·m, contract order.
pub type Torques = [f64; NUM_JOINTS];

/// The drives' memory of the commands.
#[derive(Clone, Debug)]
pub struct Drives {
    last: Option<Torques>,
    ticks_without_command: u64,
    watchdog_ticks: u64,
}

impl Drives {
    /// Drives whose watchdog damps the joints after `watchdog_ticks` ticks without a command.
    pub fn new(watchdog_ticks: u64) -> Self {
        Self {
            last: None,
            ticks_without_command: 0,
            watchdog_ticks,
        }
    }

    /// The input of this tick's step, and whether it is held from an earlier tick. `fresh` is
    /// this tick's command; without it, `late` is a command that came after its own tick (a
    /// live controller, realtime only), applied and held.
    pub fn input(&mut self, fresh: Option<Torques>, late: Option<Torques>) -> (StepInput, bool) {
        if let Some(t) = fresh {
            self.ticks_without_command = 0;
            self.last = Some(t);
            return (StepInput::Torques(t), false);
        }
        if let Some(t) = late {
            self.ticks_without_command = 0;
            self.last = Some(t);
        } else {
            self.ticks_without_command += 1;
        }
        match self.last {
            Some(t) if self.ticks_without_command < self.watchdog_ticks => {
                (StepInput::Torques(t), true)
            }
            _ => (StepInput::Watchdog, true),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_command_is_held_until_the_watchdog_damps() {
        let mut d = Drives::new(3);
        let t = [1.0; NUM_JOINTS];
        assert!(matches!(
            d.input(Some(t), None),
            (StepInput::Torques(_), false)
        ));
        for _ in 0..2 {
            assert!(matches!(d.input(None, None), (StepInput::Torques(x), true) if x == t));
        }
        assert!(matches!(d.input(None, None), (StepInput::Watchdog, true)));
        // A late command is a live controller: held again from it.
        let late = [2.0; NUM_JOINTS];
        assert!(matches!(d.input(None, Some(late)), (StepInput::Torques(x), true) if x == late));
    }

    #[test]
    fn without_any_command_the_watchdog_damps_at_once() {
        let mut d = Drives::new(50);
        assert!(matches!(d.input(None, None), (StepInput::Watchdog, true)));
    }
}
