//! The run's command stretches (summary.json `commands`, the end-of-run lines): each stretch
//! under one ask — the scenario's command or path, or an operator's command while it holds —
//! against the velocities the robot had (the ground truth's, in the heading frame).

use planner::operator::Takeover;
use planner::{Asked, Steer};
use results::CommandSegment;
use scenario::Scenario;
use shm_types::{GroundTruth, OperatorCommand, roll_pitch_yaw};

/// How long after a command's start its stretch is measured from: the trot's speed follows a
/// step of the command within about a second (the gait's cycles, the planner's low-pass).
pub const SETTLE_S: f64 = 1.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Source {
    Scenario,
    Operator,
}

/// One stretch being measured.
struct Open {
    from_s: f64,
    last_s: f64,
    source: Source,
    asked: Asked,
    /// Sums of forward, lateral and yaw rate from the settling time on, and their count.
    sums: [f64; 3],
    n: u64,
}

pub struct CommandMeter {
    scenario: Scenario,
    operator: Takeover,
    open: Option<Open>,
    done: Vec<CommandSegment>,
}

impl CommandMeter {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            scenario: scenario.clone(),
            operator: Takeover::default(),
            open: None,
            done: Vec::new(),
        }
    }

    /// An operator command as published (it holds from its tick).
    pub fn add_operator(&mut self, c: &OperatorCommand) {
        self.operator.offer(c);
    }

    pub fn add_truth(&mut self, t: &GroundTruth) {
        let (tick, t_s) = (t.header.tick, t.header.sim_time_s);
        let (source, asked) = match self.operator.at(tick, t_s) {
            Some(s) => (Source::Operator, Asked::Steer(s)),
            None => (Source::Scenario, planner::asked_at(&self.scenario, t_s)),
        };
        if self
            .open
            .as_ref()
            .is_none_or(|o| (o.source, o.asked) != (source, asked))
        {
            self.close(t_s);
            self.open = Some(Open {
                from_s: t_s,
                last_s: t_s,
                source,
                asked,
                sums: [0.0; 3],
                n: 0,
            });
        }
        let Some(o) = self.open.as_mut() else {
            return;
        };
        o.last_s = t_s;
        if t_s - o.from_s >= SETTLE_S {
            let yaw = roll_pitch_yaw(&t.trunk_orientation_wxyz)[2];
            let [forward, lateral] = shm_types::heading_frame(&t.trunk_linear_velocity_mps, yaw);
            o.sums[0] += forward;
            o.sums[1] += lateral;
            o.sums[2] += t.trunk_angular_velocity_rad_s[2];
            o.n += 1;
        }
    }

    fn close(&mut self, to_s: f64) {
        let Some(o) = self.open.take() else {
            return;
        };
        let (gait, asked) = match o.asked {
            Asked::Path => ("path", None),
            Asked::Steer(Steer {
                gait,
                forward_mps,
                lateral_mps,
                yaw_rate_rad_s,
            }) => (
                gait.name(),
                Some([forward_mps, lateral_mps, yaw_rate_rad_s]),
            ),
        };
        let n = o.n as f64;
        self.done.push(CommandSegment {
            from_s: o.from_s,
            to_s: to_s.max(o.last_s),
            source: match (o.source, o.asked) {
                (Source::Operator, _) => "operator",
                (Source::Scenario, Asked::Path) => "path",
                (Source::Scenario, _) => "scenario",
            }
            .to_owned(),
            gait: gait.to_owned(),
            asked,
            measured_from_s: o.from_s + SETTLE_S,
            did: (o.n > 0).then(|| [o.sums[0] / n, o.sums[1] / n, o.sums[2] / n]),
        });
    }

    /// The stretches, the last one closed at the last sample.
    pub fn finish(mut self) -> Vec<CommandSegment> {
        let end = self.open.as_ref().map_or(0.0, |o| o.last_s);
        self.close(end);
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{Gait, WireEnum};

    fn scenario() -> Scenario {
        let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
        Scenario::load(&root.join("configs/scenarios/trot_forward_0_3.ron")).unwrap()
    }

    fn truth(tick: u64, forward_mps: f64) -> GroundTruth {
        let mut t = GroundTruth {
            trunk_orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            trunk_linear_velocity_mps: [forward_mps, 0.0, 0.0],
            ..Default::default()
        };
        t.header.tick = tick;
        t.header.sim_time_s = tick as f64 * 0.001;
        t
    }

    #[test]
    fn each_command_is_a_stretch_measured_after_its_settling_time() {
        let mut m = CommandMeter::new(&scenario());
        let mut drive = OperatorCommand {
            gait: Gait::Trot.to_wire(),
            forward_mps: 0.6,
            valid_for_s: 3.0,
            ..Default::default()
        };
        drive.header.tick = 5000;
        drive.header.sim_time_s = 5.0;
        m.add_operator(&drive);
        for k in 0..=10_000 {
            let v = match k {
                0..1500 => 0.0,
                1500..5000 => 0.3,
                5000..8000 => 0.6,
                _ => 0.3,
            };
            m.add_truth(&truth(k, v));
        }
        let s = m.finish();
        let kinds: Vec<(&str, &str)> = s
            .iter()
            .map(|c| (c.source.as_str(), c.gait.as_str()))
            .collect();
        assert_eq!(
            kinds,
            [
                ("scenario", "stand"),
                ("scenario", "trot"),
                ("operator", "trot"),
                ("scenario", "trot")
            ]
        );
        assert_eq!((s[2].from_s, s[2].to_s), (5.0, 8.0));
        assert_eq!(s[2].asked, Some([0.6, 0.0, 0.0]));
        assert!((s[2].did.unwrap()[0] - 0.6).abs() < 1e-12);
        assert!((s[1].did.unwrap()[0] - 0.3).abs() < 1e-12);
        assert_eq!(s[3].to_s, 10.0);
    }
}
