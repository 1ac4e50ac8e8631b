//! `DIR/replay.html`: a self-contained page that replays the run in 3-D — the robot posed from
//! the ground truth's trunk pose and joint angles (a tree of joints as in the URDF), its foot
//! forces, the terrain, the footholds and the commanded path — with shading and shadows, a
//! camera that follows the trunk, play/pause and a time slider. It tells what happened: a HUD
//! of sim time, speed against the command and the system mode; marks on the slider for pushes,
//! faults, swaps, mode changes and the fall, each labelled; a push drawn as an arrow where it
//! acts, the fall said on screen, a ground that extends with the robot. The page (`replay.html` beside
//! this file) draws with three.js, inlined at build time (`supervisor/assets/three`), so it
//! needs no network; the run's data is inlined as JSON.

use std::path::Path;

use anyhow::{Context, Result};
use robot_model::RobotDescription;
use scenario::{Scenario, TerrainMap};
use serde::Serialize;
use shm_types::{
    GroundTruth, Leg, NUM_JOINTS, NUM_LEGS, PlanSample, heading_frame, roll_pitch_yaw,
};

pub const FILE: &str = "replay.html";
const TEMPLATE: &str = include_str!("replay.html");
/// three.js r149 (MIT), the page's 3-D library.
const THREE_JS: &str = include_str!("../assets/three/three.min.js");
/// Sim time between two frames, s (50 frames per second of sim time).
const FRAME_PERIOD_S: f64 = 0.02;
/// A foot is on the ground above this normal force, N.
const CONTACT_N: f64 = 5.0;
/// The terrain drawn: a grid around the trunk's way, at most this many cells a side.
const TERRAIN_CELLS: usize = 60;
const TERRAIN_MARGIN_M: f64 = 0.8;

/// The data the page replays.
#[derive(Serialize)]
struct Data {
    name: String,
    frame_period_s: f64,
    /// Per frame: t, trunk x y z, quaternion w x y z, the 12 joint angles (leg by leg: hip
    /// roll, hip pitch, knee), each foot's contact force x y z (world, N), then the trunk's
    /// forward and lateral speed in the heading frame (m/s) and yaw rate (rad/s), and the
    /// active plan's (the command the robot was given).
    frames: Vec<Vec<f32>>,
    /// What happened, in time order: pushes, faults, swaps, mode changes, the fall.
    marks: Vec<Mark>,
    /// The scenario's pushes, drawn while they act.
    pushes: Vec<Push>,
    /// When the robot fell, s (summary.json's `fell_at_s`).
    fell_at_s: Option<f64>,
    robot: Robot,
    /// Foot-force arrow length per newton, m/N (the launch file's `visualization`).
    force_m_per_n: f64,
    /// Where feet touched down: x, y, z, t.
    footholds: Vec<[f32; 4]>,
    /// The commanded path (x, y), when the scenario has one.
    path: Vec<[f32; 2]>,
    /// Terrain heights on a grid: origin, cell size, counts, heights row by row.
    terrain: Terrain,
}

/// The robot's geometry as the page builds it: the joint tree of `robot_model::urdf`.
#[derive(Serialize)]
struct Robot {
    /// Trunk size as drawn (length, width, height), m.
    trunk_size_m: [f64; 3],
    /// Hip roll joints in the trunk frame, per leg (RF, LF, RH, LH), m.
    hip_m: [[f64; 3]; NUM_LEGS],
    /// Signed lateral offset hip roll → hip pitch, per leg, m.
    offset_m: [f64; NUM_LEGS],
    thigh_m: f64,
    calf_m: f64,
    foot_radius_m: f64,
    /// The hip roll motors, fixed to the trunk at each hip joint, m.
    motor_radius_m: f64,
    motor_length_m: f64,
}

impl Robot {
    fn of(r: &RobotDescription) -> Self {
        let visual = r.visual();
        Self {
            trunk_size_m: visual.trunk_size_m,
            hip_m: Leg::ALL.map(|leg| r.hip_position_m(leg)),
            offset_m: Leg::ALL.map(|leg| r.legs.thigh_offset_m * leg.side_sign()),
            thigh_m: r.legs.thigh_length_m,
            calf_m: r.legs.calf_length_m,
            foot_radius_m: r.legs.foot_radius_m,
            motor_radius_m: visual.hip_motor_radius_m,
            motor_length_m: visual.hip_motor_length_m,
        }
    }
}

/// A push as the page draws it: a world-frame force at a point of the trunk (trunk frame, m).
#[derive(Serialize)]
struct Push {
    at_s: f64,
    duration_s: f64,
    force_n: [f64; 3],
    point_m: [f64; 3],
}

/// One thing that happened, on the time slider.
#[derive(Serialize)]
struct Mark {
    t_s: f64,
    kind: MarkKind,
    label: String,
}

#[derive(Serialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum MarkKind {
    Push,
    Fault,
    Swap,
    Mode,
    Fall,
}

#[derive(Serialize)]
struct Terrain {
    x0_m: f64,
    y0_m: f64,
    cell_m: f64,
    nx: usize,
    ny: usize,
    heights_m: Vec<f32>,
}

pub struct ReplayRecorder {
    name: String,
    robot: RobotDescription,
    force_m_per_n: f64,
    scenario: Scenario,
    frames: Vec<Vec<f32>>,
    footholds: Vec<[f32; 4]>,
    contact: [bool; NUM_LEGS],
    bounds: [f64; 4],
    /// The newest active plan's forward, lateral (m/s) and yaw rate (rad/s).
    command: [f64; 3],
}

impl ReplayRecorder {
    /// `force_m_per_n`: foot-force arrows' length per newton.
    pub fn new(
        name: &str,
        robot: &RobotDescription,
        scenario: &Scenario,
        force_m_per_n: f64,
    ) -> Self {
        Self {
            name: name.to_owned(),
            robot: robot.clone(),
            force_m_per_n,
            scenario: scenario.clone(),
            frames: Vec::new(),
            footholds: Vec::new(),
            contact: [false; NUM_LEGS],
            bounds: [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            command: [0.0; 3],
        }
    }

    /// A plan; `active`: of the planner instance the VMC uses.
    pub fn add_plan(&mut self, p: &PlanSample, active: bool) {
        if active {
            self.command = [p.forward_mps, p.lateral_mps, p.yaw_rate_rad_s];
        }
    }

    pub fn add(&mut self, s: &GroundTruth) {
        let t = s.header.sim_time_s;
        for leg in Leg::ALL {
            let i = leg.index();
            let down = s.foot_normal_force_n[i][2] > CONTACT_N;
            if down && !self.contact[i] {
                let p = s.foot_position_m[i];
                self.footholds
                    .push([p[0] as f32, p[1] as f32, p[2] as f32, t as f32]);
            }
            self.contact[i] = down;
        }
        let due = self
            .frames
            .last()
            .is_none_or(|f| t - f64::from(f[0]) >= FRAME_PERIOD_S - 1e-6);
        if !due {
            return;
        }
        let p = s.trunk_position_m;
        self.bounds = [
            self.bounds[0].min(p[0]),
            self.bounds[1].min(p[1]),
            self.bounds[2].max(p[0]),
            self.bounds[3].max(p[1]),
        ];
        let mut frame: Vec<f32> = Vec::with_capacity(14 + NUM_JOINTS + 3 * NUM_LEGS);
        frame.push(t as f32);
        frame.extend(p.map(|v| v as f32));
        frame.extend(s.trunk_orientation_wxyz.map(|v| v as f32));
        frame.extend(s.joints.position_rad.map(|v| v as f32));
        frame.extend(s.foot_normal_force_n.iter().flatten().map(|v| *v as f32));
        let [_, _, yaw] = roll_pitch_yaw(&s.trunk_orientation_wxyz);
        let [forward, lateral] = heading_frame(&s.trunk_linear_velocity_mps, yaw);
        frame.extend([forward, lateral, s.trunk_angular_velocity_rad_s[2]].map(|v| v as f32));
        frame.extend(self.command.map(|v| v as f32));
        self.frames.push(frame);
    }

    fn terrain(&self) -> Terrain {
        let map = TerrainMap::new(&self.scenario.terrain, self.scenario.seed);
        let [x0, y0, x1, y1] = if self.bounds[0].is_finite() {
            self.bounds
        } else {
            [0.0; 4]
        };
        let (x0, y0) = (x0 - TERRAIN_MARGIN_M, y0 - TERRAIN_MARGIN_M);
        let span = (x1 + TERRAIN_MARGIN_M - x0).max(y1 + TERRAIN_MARGIN_M - y0);
        let cell = (span / TERRAIN_CELLS as f64).max(0.05);
        let nx = ((x1 + TERRAIN_MARGIN_M - x0) / cell).ceil() as usize + 1;
        let ny = ((y1 + TERRAIN_MARGIN_M - y0) / cell).ceil() as usize + 1;
        let mut heights = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (x0 + i as f64 * cell, y0 + j as f64 * cell);
                heights.push(map.height_at(x, y) as f32);
            }
        }
        Terrain {
            x0_m: x0,
            y0_m: y0,
            cell_m: cell,
            nx,
            ny,
            heights_m: heights,
        }
    }

    /// What happened: the scenario's pushes, the run's faults, swaps and mode changes (its
    /// events.jsonl in `dir`, as far as it was written), and the fall.
    fn marks(&self, dir: &Path, fell_at_s: Option<f64>) -> Vec<Mark> {
        let mut marks: Vec<Mark> = self
            .scenario
            .disturbances
            .iter()
            .map(|p| {
                let n = p.force_n.iter().map(|f| f * f).sum::<f64>().sqrt();
                Mark {
                    t_s: p.at_s,
                    kind: MarkKind::Push,
                    label: format!("push {n:.0} N for {:.2} s", p.duration_s),
                }
            })
            .collect();
        for e in results::read_events(dir).unwrap_or_default() {
            let (kind, label) = match &e.event {
                results::Event::FaultInjected { fault, .. } => {
                    let name = fault.split('(').next().unwrap_or(fault);
                    (MarkKind::Fault, format!("{name} of {}", e.process))
                }
                results::Event::SwapEnded { outcome, .. } => (
                    MarkKind::Swap,
                    format!("swap of {}: {outcome:?}", e.process),
                ),
                results::Event::ModeChange { to, .. } => (MarkKind::Mode, to.clone()),
                _ => continue,
            };
            marks.push(Mark {
                t_s: e.sim_time_s,
                kind,
                label,
            });
        }
        if let Some(t) = fell_at_s {
            marks.push(Mark {
                t_s: t,
                kind: MarkKind::Fall,
                label: format!("fell at {t:.2} s"),
            });
        }
        marks.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        marks
    }

    /// Writes `replay.html` into `dir` (after events.jsonl, whose faults, swaps and mode
    /// changes it marks); returns the number of frames.
    pub fn write(&self, dir: &Path, fell_at_s: Option<f64>) -> Result<usize> {
        let path = self
            .scenario
            .path
            .as_ref()
            .map(|spec| {
                let p = scenario::Path::new(spec);
                let n = 200;
                (0..=n)
                    .map(|i| {
                        let pt = p.at(p.length_m() * i as f64 / n as f64).position_m;
                        [pt[0] as f32, pt[1] as f32]
                    })
                    .collect()
            })
            .unwrap_or_default();
        let data = Data {
            name: self.name.clone(),
            frame_period_s: FRAME_PERIOD_S,
            frames: self.frames.clone(),
            robot: Robot::of(&self.robot),
            force_m_per_n: self.force_m_per_n,
            footholds: self.footholds.clone(),
            path,
            terrain: self.terrain(),
            marks: self.marks(dir, fell_at_s),
            pushes: self
                .scenario
                .disturbances
                .iter()
                .map(|p| Push {
                    at_s: p.at_s,
                    duration_s: p.duration_s,
                    force_n: p.force_n,
                    point_m: p.point_m,
                })
                .collect(),
            fell_at_s,
        };
        // `</` cannot end the script element early: JSON has no other way to hold it.
        let json = serde_json::to_string(&data)?.replace("</", "<\\/");
        let html = TEMPLATE
            .replace("/*THREE_JS*/", THREE_JS)
            .replace("/*REPLAY_DATA*/null", &json);
        let out = dir.join(FILE);
        std::fs::write(&out, html).with_context(|| format!("writing {}", out.display()))?;
        Ok(self.frames.len())
    }
}
