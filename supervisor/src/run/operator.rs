//! The operator's commands (`supervisor ctl drive`, `ctl teleop`, `run --operator-from`): the
//! supervisor is their only publisher, so the launch file decides whether a run takes them; it
//! stamps each with the tick it holds from and records it. In lockstep that tick is the first
//! after a hold, and the command goes out before the hold is lifted: the plan of that tick has
//! it in every run of the same records ([`node::SideInput::after_inputs`]).

use super::*;
use shm_types::{OperatorAfter, OperatorCommand};

/// What the supervisor keeps of the operator's commands.
#[derive(Default)]
pub(super) struct Operator {
    /// A recorded run's commands (`--operator-from`), to be held for at their ticks.
    pub(super) recorded: Vec<OperatorCommand>,
    /// The commands published.
    pub(super) sent: u64,
    /// The newest published: a repeat of it (a teleop's deadman kept alive) is no event.
    last: Option<OperatorCommand>,
}

impl Supervisor<'_> {
    /// A `ctl drive` request: refused where the launch file takes no operator commands; in
    /// lockstep published at the next hold, in realtime at once.
    pub(super) fn drive(&mut self, command: OperatorCommand, answer: Pending) {
        self.drive_from(command, Some(answer));
    }

    /// An operator command from `ctl drive` (answered) or a live client's teleop (not).
    fn drive_from(&mut self, mut command: OperatorCommand, answer: Option<Pending>) {
        let Some(after) = self.launch.file.operator else {
            if let Some(answer) = answer {
                ctl::answer(
                    answer,
                    false,
                    &format!(
                        "refused: {} takes no operator commands (set its `operator`: Some(Resume) or Some(Stand))",
                        self.launch.path.display()
                    ),
                );
            }
            return;
        };
        command.after = OperatorAfter::from(after).to_wire();
        if self.lockstep.gate.is_some() {
            let at = self.next_free_hold();
            self.at_hold(at, Action::Drive { command, answer });
        } else {
            // The newest tick seen: the planner applies it from its next plan.
            let tick = self.clock.tick;
            let result = self.publish_operator(command, tick);
            match answer {
                Some(answer) => self.answer_drive(answer, result, tick),
                None => {
                    if let Err(e) = result {
                        self.log.log(
                            "supervisor",
                            Event::Warning {
                                message: format!("a live client's teleop command: {e:#}"),
                            },
                        );
                    }
                }
            }
        }
    }

    /// The velocities live clients asked for (Foxglove's Teleop panel on
    /// [`crate::recorder::TELEOP_TOPIC`]): each a trot command held for the teleop's deadman,
    /// as `ctl teleop` sends them; a zero twist (no key held) asks nothing, so the command runs
    /// out and the launch file's `operator` policy follows, as when `ctl teleop` is released.
    pub(super) fn take_teleop(&mut self) {
        for twist in self.recorder.take_teleop() {
            let ask = crate::teleop::Ask {
                trot: true,
                forward_mps: twist.forward_mps,
                lateral_mps: twist.lateral_mps,
                yaw_rate_rad_s: twist.yaw_rate_rad_s,
            };
            if ask.forward_mps == 0.0 && ask.lateral_mps == 0.0 && ask.yaw_rate_rad_s == 0.0 {
                continue;
            }
            self.drive_from(ask.command(crate::teleop::DEADMAN_S), None);
        }
    }

    /// Lockstep: a hold at each recorded command's tick.
    pub(super) fn schedule_operator(&mut self) {
        for command in std::mem::take(&mut self.operator.recorded) {
            self.at_hold(
                command.header.tick,
                Action::Drive {
                    command,
                    answer: None,
                },
            );
        }
    }

    /// Publishes `command` to hold from `tick` and records it; a change (not a repeat that
    /// keeps its deadman alive) is an event.
    pub(super) fn publish_operator(
        &mut self,
        mut command: OperatorCommand,
        tick: u64,
    ) -> Result<()> {
        let t_s = tick as f64 * self.launch.scenario.sim.dt_s;
        command.header = self.ports.operator.header(tick, t_s, Default::default());
        self.ports.operator.publish(command)?;
        self.recorder.operator(&command);
        self.operator.sent += 1;
        let changed = self.operator.last.is_none_or(|l| {
            (l.gait, l.forward_mps, l.lateral_mps, l.yaw_rate_rad_s)
                != (
                    command.gait,
                    command.forward_mps,
                    command.lateral_mps,
                    command.yaw_rate_rad_s,
                )
        });
        self.operator.last = Some(command);
        if changed {
            self.log.log(
                "supervisor",
                Event::OperatorCommand {
                    at_tick: tick,
                    gait: shm_types::Gait::from_wire(command.gait)
                        .map_or("?", shm_types::Gait::name)
                        .to_owned(),
                    forward_mps: command.forward_mps,
                    lateral_mps: command.lateral_mps,
                    yaw_rate_rad_s: command.yaw_rate_rad_s,
                    valid_for_s: command.valid_for_s,
                },
            );
        }
        Ok(())
    }

    pub(super) fn answer_drive(&self, answer: Pending, result: Result<()>, tick: u64) {
        match result {
            Ok(()) => ctl::answer(
                answer,
                true,
                &format!(
                    "driving from tick {tick} (sim {:.3} s)",
                    tick as f64 * self.launch.scenario.sim.dt_s
                ),
            ),
            Err(e) => ctl::answer(answer, false, &format!("{e:#}")),
        }
    }
}
