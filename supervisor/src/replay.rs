//! `DIR/replay.html`: a self-contained page that replays the run in 3-D — the trunk and legs
//! from the ground truth, the terrain, the footholds and the commanded path — with play/pause
//! and a time slider. The page (`replay.html` beside this file) draws on a 2-D canvas with its
//! own projection, so it needs no library and no network; the run's data is inlined as JSON.

use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use robot_model::{Kinematics, RobotDescription};
use scenario::{Scenario, TerrainMap};
use serde::Serialize;
use shm_types::{GroundTruth, JOINTS_PER_LEG, Leg, NUM_LEGS, joint_index};

pub const FILE: &str = "replay.html";
const TEMPLATE: &str = include_str!("replay.html");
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
    /// Per frame: t, trunk x y z, quaternion w x y z, then per leg hip, knee, foot (world).
    frames: Vec<Vec<f32>>,
    /// Trunk half extents, m.
    trunk_half_m: [f64; 3],
    /// Where feet touched down: x, y, z, t.
    footholds: Vec<[f32; 4]>,
    /// The commanded path (x, y), when the scenario has one.
    path: Vec<[f32; 2]>,
    /// Terrain heights on a grid: origin, cell size, counts, heights row by row.
    terrain: Terrain,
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
    kin: Kinematics,
    robot: RobotDescription,
    scenario: Scenario,
    frames: Vec<Vec<f32>>,
    footholds: Vec<[f32; 4]>,
    contact: [bool; NUM_LEGS],
    bounds: [f64; 4],
}

impl ReplayRecorder {
    pub fn new(name: &str, robot: &RobotDescription, scenario: &Scenario) -> Self {
        Self {
            name: name.to_owned(),
            kin: Kinematics::new(robot),
            robot: robot.clone(),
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
        let p = Vector3::from(s.trunk_position_m);
        let [w, x, y, z] = s.trunk_orientation_wxyz;
        let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        self.bounds = [
            self.bounds[0].min(p.x),
            self.bounds[1].min(p.y),
            self.bounds[2].max(p.x),
            self.bounds[3].max(p.y),
        ];
        let mut frame: Vec<f32> = vec![t as f32];
        frame.extend(p.iter().map(|v| *v as f32));
        frame.extend([w, x, y, z].map(|v| v as f32));
        let g = &self.robot.legs;
        for leg in Leg::ALL {
            let k = self.kin.leg(leg);
            let q: [f64; JOINTS_PER_LEG] =
                std::array::from_fn(|j| s.joints.position_rad[joint_index(leg, j)]);
            let roll = Rotation3::from_axis_angle(&Vector3::x_axis(), q[0]);
            let pitch_joint = k.hip_m + roll * Vector3::new(0.0, k.offset_m, 0.0);
            let knee = pitch_joint
                + roll
                    * Rotation3::from_axis_angle(&Vector3::y_axis(), q[1])
                    * Vector3::new(0.0, 0.0, -g.thigh_length_m);
            for point in [k.hip_m, knee, k.foot(&q)] {
                let world = p + rot * point;
                frame.extend(world.iter().map(|v| *v as f32));
            }
        }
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

    /// Writes `replay.html` into `dir`; returns the number of frames.
    pub fn write(&self, dir: &Path) -> Result<usize> {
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
            trunk_half_m: self.robot.trunk.half_extents_m,
            footholds: self.footholds.clone(),
            path,
            terrain: self.terrain(),
        };
        // `</` cannot end the script element early: JSON has no other way to hold it.
        let json = serde_json::to_string(&data)?.replace("</", "<\\/");
        let html = TEMPLATE.replace("/*REPLAY_DATA*/null", &json);
        let out = dir.join(FILE);
        std::fs::write(&out, html).with_context(|| format!("writing {}", out.display()))?;
        Ok(self.frames.len())
    }
}
