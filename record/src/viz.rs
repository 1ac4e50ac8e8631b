//! The run drawn in Foxglove's well-known schemas: the robot's frame tree (`FrameTransforms`,
//! from the ground truth, and the estimate's trunk beside it) and a `SceneUpdate` of the
//! trunk, legs, feet, foot forces, footholds, the commanded path and the terrain under the
//! robot; and the run's motion for plots ([`Motion`], JSON): speed against the command,
//! attitude against the estimate's. Pure functions of samples and the robot: the record and the
//! live server log what they return.
//!
//! Frames (the URDF's link names, `supervisor urdf`): `world` → `trunk` → `{LEG}_hip` (hip
//! roll about x) → `{LEG}_thigh` (hip pitch about y) → `{LEG}_calf` (knee about y) →
//! `{LEG}_foot`; and `world` → `trunk_estimate`.

use std::collections::VecDeque;

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp,
    TriangleListPrimitive, Vector3,
};
use nalgebra::{UnitQuaternion, Vector3 as V3};
use robot_model::{Kinematics, RobotDescription};
use shm_types::{
    GroundTruth, JOINTS_PER_LEG, Leg, PATCH_CELLS, PlanSample, StateEstimate, TerrainPatch,
    heading_frame, joint_index, roll_pitch_yaw,
};

pub use supervisor::launch::{MAX_FOOTHOLDS, VizSettings};

/// Frame names, shared with the URDF (`supervisor urdf`).
pub use robot_model::urdf::frame;

/// The transform of each link of `leg` from its parent, at joint angles `q`: the chain of
/// [`robot_model::LegKinematics`] (eq. (1)) as rigid transforms.
pub fn leg_chain(
    kin: &Kinematics,
    leg: Leg,
    q: &[f64; JOINTS_PER_LEG],
) -> [(V3<f64>, UnitQuaternion<f64>); 4] {
    let k = kin.leg(leg);
    let x = V3::x_axis();
    let y = V3::y_axis();
    [
        (k.hip_m, UnitQuaternion::from_axis_angle(&x, q[0])),
        (
            V3::new(0.0, k.offset_m, 0.0),
            UnitQuaternion::from_axis_angle(&y, q[1]),
        ),
        (
            V3::new(0.0, 0.0, -k.thigh_m),
            UnitQuaternion::from_axis_angle(&y, q[2]),
        ),
        (V3::new(0.0, 0.0, -k.calf_m), UnitQuaternion::identity()),
    ]
}

fn stamp(sim_time_s: f64) -> Option<Timestamp> {
    Some(Timestamp::saturating_from_epoch_secs_f64(
        sim_time_s.max(0.0),
    ))
}

fn vector(v: &V3<f64>) -> Option<Vector3> {
    Some(Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    })
}

fn quaternion(q: &UnitQuaternion<f64>) -> Option<Quaternion> {
    Some(Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    })
}

fn wxyz(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn pose(at: V3<f64>, q: UnitQuaternion<f64>) -> Option<Pose> {
    Some(Pose {
        position: vector(&at),
        orientation: quaternion(&q),
    })
}

fn point(p: &[f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn transform(
    t: f64,
    parent: &str,
    child: &str,
    at: V3<f64>,
    q: UnitQuaternion<f64>,
) -> FrameTransform {
    FrameTransform {
        timestamp: stamp(t),
        parent_frame_id: parent.to_owned(),
        child_frame_id: child.to_owned(),
        translation: vector(&at),
        rotation: quaternion(&q),
    }
}

/// A drawing's rate in sim time: due at the first sample, then at the first sample on or after
/// each period of a grid from it. The rate is exact however the samples fall: a period counted
/// from the drawing's own sample moved every drawing to the next tick, 29.4 Hz for 30 (25 with
/// a sample every 10 ticks).
#[derive(Clone, Copy, Debug)]
struct Every {
    period_s: f64,
    next_s: f64,
}

impl Every {
    fn hz(rate_hz: f64) -> Self {
        Self {
            period_s: 1.0 / rate_hz,
            next_s: f64::NEG_INFINITY,
        }
    }

    /// Whether a drawing is due at sim time `now_s` (a tick's rounding is forgiven).
    fn due(&mut self, now_s: f64) -> bool {
        if now_s + 1e-9 < self.next_s {
            return false;
        }
        self.next_s = if self.next_s.is_finite() {
            self.next_s + self.period_s
        } else {
            now_s + self.period_s
        };
        // After a gap in the samples, one drawing, not a burst to catch up.
        while self.next_s <= now_s + 1e-9 {
            self.next_s += self.period_s;
        }
        true
    }
}

/// Points of the commanded path's line.
const PATH_POINTS: usize = 20;

/// Draws the run at the settings' rate.
pub struct Viz {
    settings: VizSettings,
    kin: Kinematics,
    /// How the robot is drawn (trunk shell, hip motors).
    visual: robot_model::Visual,
    hips_m: [[f64; 3]; 4],
    foot_radius_m: f64,
    draw: Every,
    draw_estimate: Every,
    draw_terrain: Every,
    footholds: VecDeque<[f64; 3]>,
    in_contact: [bool; 4],
    plan: Option<PlanSample>,
    /// The newest estimate's trunk: forward and lateral speed in its heading frame (m/s), roll
    /// and pitch (rad), height (m).
    estimated: Option<[f64; 5]>,
}

/// The run's motion at the drawing rate, for plots (`/viz/motion`, JSON): the trunk's velocity
/// in its heading frame against the newest plan's command, its attitude and height against the
/// newest estimate's. The contract's channels have it all, but as world-frame vectors and
/// quaternions that a plot cannot turn.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, PartialEq)]
pub struct Motion {
    pub sim_time_s: f64,
    pub forward_mps: f64,
    pub lateral_mps: f64,
    pub yaw_rate_rad_s: f64,
    pub command_forward_mps: f64,
    pub command_lateral_mps: f64,
    pub command_yaw_rate_rad_s: f64,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Trunk above the terrain under it, m.
    pub height_m: f64,
    pub estimate_forward_mps: f64,
    pub estimate_lateral_mps: f64,
    pub estimate_roll_rad: f64,
    pub estimate_pitch_rad: f64,
    /// The estimate's trunk height in the world, m (it knows no terrain).
    pub estimate_z_m: f64,
}

impl Motion {
    /// Its JSON Schema: every field a number (the field list is the struct's, through serde).
    pub fn json_schema() -> String {
        let fields = serde_json::to_value(Motion::default()).unwrap_or_default();
        let properties: serde_json::Map<String, serde_json::Value> = fields
            .as_object()
            .into_iter()
            .flatten()
            .map(|(k, _)| (k.clone(), serde_json::json!({ "type": "number" })))
            .collect();
        serde_json::json!({
            "title": "qv.Motion",
            "type": "object",
            "properties": properties,
        })
        .to_string()
    }
}

/// A sample's drawing: what to log on which well-known channel.
#[derive(Debug, Default)]
pub struct Drawn {
    /// The ground truth's frame tree.
    pub transforms: Option<FrameTransforms>,
    /// The estimate's trunk frame.
    pub estimate: Option<FrameTransforms>,
    pub scene: Option<SceneUpdate>,
    pub terrain: Option<SceneUpdate>,
    pub motion: Option<Motion>,
}

impl Viz {
    pub fn new(settings: VizSettings, robot: &RobotDescription) -> Self {
        Self {
            draw: Every::hz(settings.rate_hz),
            draw_estimate: Every::hz(settings.rate_hz),
            draw_terrain: Every::hz(settings.terrain_rate_hz),
            settings,
            kin: Kinematics::new(robot),
            visual: robot.visual(),
            hips_m: Leg::ALL.map(|leg| robot.hip_position_m(leg)),
            foot_radius_m: robot.legs.foot_radius_m,
            footholds: VecDeque::new(),
            in_contact: [false; 4],
            plan: None,
            estimated: None,
        }
    }

    /// The ground truth: the robot's frames and its scene, at the rate.
    pub fn truth(&mut self, t: &GroundTruth) -> Drawn {
        let now = t.header.sim_time_s;
        if !self.draw.due(now) {
            return Drawn::default();
        }
        Drawn {
            transforms: Some(self.frames(t)),
            scene: Some(self.scene(t)),
            motion: Some(self.motion(t)),
            ..Drawn::default()
        }
    }

    /// The run's motion at the truth `t`, beside the newest plan and estimate.
    pub fn motion(&self, t: &GroundTruth) -> Motion {
        let [roll, pitch, yaw] = roll_pitch_yaw(&t.trunk_orientation_wxyz);
        let [forward, lateral] = heading_frame(&t.trunk_linear_velocity_mps, yaw);
        let command = self.plan.map_or([0.0; 3], |p| {
            [p.forward_mps, p.lateral_mps, p.yaw_rate_rad_s]
        });
        let e = self.estimated.unwrap_or([f64::NAN; 5]);
        Motion {
            sim_time_s: t.header.sim_time_s,
            forward_mps: forward,
            lateral_mps: lateral,
            yaw_rate_rad_s: t.trunk_angular_velocity_rad_s[2],
            command_forward_mps: command[0],
            command_lateral_mps: command[1],
            command_yaw_rate_rad_s: command[2],
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rad: yaw,
            height_m: t.trunk_position_m[2] - t.terrain_height_m,
            estimate_forward_mps: e[0],
            estimate_lateral_mps: e[1],
            estimate_roll_rad: e[2],
            estimate_pitch_rad: e[3],
            estimate_z_m: e[4],
        }
    }

    /// The frame tree of the ground truth.
    pub fn frames(&self, t: &GroundTruth) -> FrameTransforms {
        let now = t.header.sim_time_s;
        let mut transforms = vec![transform(
            now,
            frame::WORLD,
            frame::TRUNK,
            V3::from(t.trunk_position_m),
            wxyz(&t.trunk_orientation_wxyz),
        )];
        for leg in Leg::ALL {
            let q = std::array::from_fn(|j| t.joints.position_rad[joint_index(leg, j)]);
            let links = frame::leg_links(leg);
            let mut parent = frame::TRUNK.to_owned();
            for (link, (at, rot)) in links.iter().zip(leg_chain(&self.kin, leg, &q)) {
                transforms.push(transform(now, &parent, link, at, rot));
                parent = link.clone();
            }
        }
        FrameTransforms { transforms }
    }

    /// The estimate: its trunk frame at the rate, and a foothold at each touchdown.
    pub fn estimate(&mut self, e: &StateEstimate) -> Drawn {
        for (i, leg) in Leg::ALL.iter().enumerate() {
            let contact = e.contact[leg.index()] != 0;
            if contact && !self.in_contact[i] {
                if self.footholds.len() == self.settings.footholds {
                    self.footholds.pop_front();
                }
                if self.settings.footholds > 0 {
                    self.footholds
                        .push_back(e.foot_position_world_m[leg.index()]);
                }
            }
            self.in_contact[i] = contact;
        }
        let [roll, pitch, yaw] = roll_pitch_yaw(&e.orientation_wxyz);
        let [forward, lateral] = heading_frame(&e.linear_velocity_mps, yaw);
        self.estimated = Some([forward, lateral, roll, pitch, e.position_m[2]]);
        let now = e.header.sim_time_s;
        if !self.draw_estimate.due(now) {
            return Drawn::default();
        }
        Drawn {
            estimate: Some(FrameTransforms {
                transforms: vec![transform(
                    now,
                    frame::WORLD,
                    frame::TRUNK_ESTIMATE,
                    V3::from(e.position_m),
                    wxyz(&e.orientation_wxyz),
                )],
            }),
            ..Drawn::default()
        }
    }

    pub fn plan(&mut self, p: &PlanSample) {
        self.plan = Some(*p);
    }

    /// The terrain under the robot as a triangle mesh of the patch, at `terrain_rate_hz`.
    pub fn terrain(&mut self, p: &TerrainPatch) -> Drawn {
        let now = p.header.sim_time_s;
        if !self.draw_terrain.due(now) {
            return Drawn::default();
        }
        let n = PATCH_CELLS;
        let half = n as f64 / 2.0;
        let points = (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                point(&[
                    p.center_m[0] + (j as f64 - half + 0.5) * p.cell_m,
                    p.center_m[1] + (i as f64 - half + 0.5) * p.cell_m,
                    p.height_m[k],
                ])
            })
            .collect();
        let mut indices = Vec::with_capacity((n - 1) * (n - 1) * 6);
        for i in 0..n - 1 {
            for j in 0..n - 1 {
                let a = (i * n + j) as u32;
                let (b, c, d) = (a + 1, a + n as u32, a + n as u32 + 1);
                indices.extend([a, b, d, a, d, c]);
            }
        }
        let entity = SceneEntity {
            timestamp: stamp(now),
            frame_id: frame::WORLD.to_owned(),
            id: "terrain".to_owned(),
            triangles: vec![TriangleListPrimitive {
                pose: pose(V3::zeros(), UnitQuaternion::identity()),
                points,
                color: color(0.55, 0.6, 0.5, 1.0),
                indices,
                ..Default::default()
            }],
            ..Default::default()
        };
        Drawn {
            terrain: Some(SceneUpdate {
                entities: vec![entity],
                ..Default::default()
            }),
            ..Drawn::default()
        }
    }

    /// The robot (attached to its frames), foot forces, footholds and the commanded path.
    pub fn scene(&self, t: &GroundTruth) -> SceneUpdate {
        let now = t.header.sim_time_s;
        let link = color(0.85, 0.45, 0.1, 1.0);
        let mut entities = Vec::new();
        let [lx, ly, lz] = self.visual.trunk_size_m;
        let shell = color(0.2, 0.22, 0.25, 1.0);
        let along_x = UnitQuaternion::from_axis_angle(&V3::y_axis(), std::f64::consts::FRAC_PI_2);
        let (mr, ml) = (
            self.visual.hip_motor_radius_m,
            self.visual.hip_motor_length_m,
        );
        entities.push(SceneEntity {
            timestamp: stamp(now),
            frame_id: frame::TRUNK.to_owned(),
            id: "trunk".to_owned(),
            frame_locked: true,
            cubes: vec![CubePrimitive {
                pose: pose(V3::zeros(), UnitQuaternion::identity()),
                size: vector(&V3::new(lx, ly, lz)),
                color: shell,
            }],
            // The hip roll motors, fixed to the trunk around each hip roll axis.
            cylinders: self
                .hips_m
                .iter()
                .map(|h| CylinderPrimitive {
                    pose: pose(V3::from(*h), along_x),
                    size: vector(&V3::new(2.0 * mr, 2.0 * mr, ml)),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: shell,
                })
                .collect(),
            ..Default::default()
        });
        let r = self.foot_radius_m;
        let about_x = UnitQuaternion::from_axis_angle(&V3::x_axis(), std::f64::consts::FRAC_PI_2);
        for leg in Leg::ALL {
            let k = self.kin.leg(leg);
            let [hip, thigh, calf, foot] = frame::leg_links(leg);
            let cylinder =
                |at: V3<f64>, q: UnitQuaternion<f64>, length: f64, d: f64| CylinderPrimitive {
                    pose: pose(at, q),
                    size: vector(&V3::new(d, d, length)),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: link,
                };
            let part = |frame_id: &str, id: String, cylinders, spheres| SceneEntity {
                timestamp: stamp(now),
                frame_id: frame_id.to_owned(),
                id,
                frame_locked: true,
                cylinders,
                spheres,
                ..Default::default()
            };
            // The hip link: from the hip roll joint out to the thigh joint (y).
            entities.push(part(
                &hip,
                hip.clone(),
                vec![cylinder(
                    V3::new(0.0, k.offset_m / 2.0, 0.0),
                    about_x,
                    k.offset_m.abs(),
                    3.0 * r,
                )],
                vec![],
            ));
            entities.push(part(
                &thigh,
                thigh.clone(),
                vec![cylinder(
                    V3::new(0.0, 0.0, -k.thigh_m / 2.0),
                    UnitQuaternion::identity(),
                    k.thigh_m,
                    2.0 * r,
                )],
                vec![],
            ));
            entities.push(part(
                &calf,
                calf.clone(),
                vec![cylinder(
                    V3::new(0.0, 0.0, -k.calf_m / 2.0),
                    UnitQuaternion::identity(),
                    k.calf_m,
                    r,
                )],
                vec![],
            ));
            entities.push(part(
                &foot,
                foot.clone(),
                vec![],
                vec![SpherePrimitive {
                    pose: pose(V3::zeros(), UnitQuaternion::identity()),
                    size: vector(&V3::repeat(2.0 * r)),
                    color: color(0.1, 0.1, 0.1, 1.0),
                }],
            ));
        }
        // Foot forces: arrows from each foot along the contact force.
        let arrows = Leg::ALL
            .iter()
            .filter_map(|leg| {
                let f = V3::from(t.foot_normal_force_n[leg.index()]);
                let length = f.norm() * self.settings.force_m_per_n;
                (length > 1e-4).then(|| {
                    let dir = UnitQuaternion::rotation_between(&V3::x(), &f).unwrap_or_else(|| {
                        UnitQuaternion::from_axis_angle(&V3::y_axis(), -std::f64::consts::FRAC_PI_2)
                    });
                    let head = (0.2 * length).min(0.03);
                    ArrowPrimitive {
                        pose: pose(V3::from(t.foot_position_m[leg.index()]), dir),
                        shaft_length: length - head,
                        shaft_diameter: 0.008,
                        head_length: head,
                        head_diameter: 0.02,
                        color: color(0.9, 0.1, 0.1, 1.0),
                    }
                })
            })
            .collect();
        let world = |id: &str| SceneEntity {
            timestamp: stamp(now),
            frame_id: frame::WORLD.to_owned(),
            id: id.to_owned(),
            ..Default::default()
        };
        entities.push(SceneEntity {
            arrows,
            ..world("foot_forces")
        });
        entities.push(SceneEntity {
            spheres: self
                .footholds
                .iter()
                .map(|p| SpherePrimitive {
                    pose: pose(V3::from(*p), UnitQuaternion::identity()),
                    size: vector(&V3::new(0.03, 0.03, 0.005)),
                    color: color(0.1, 0.4, 0.9, 0.8),
                })
                .collect(),
            ..world("footholds")
        });
        entities.push(SceneEntity {
            lines: self.path(t).into_iter().collect(),
            ..world("commanded_path")
        });
        SceneUpdate {
            entities,
            ..Default::default()
        }
    }

    /// The plan's command integrated ahead of the trunk for the path horizon.
    fn path(&self, t: &GroundTruth) -> Option<LinePrimitive> {
        let p = self.plan?;
        let steps = PATH_POINTS;
        let dt = self.settings.path_horizon_s / steps as f64;
        let (roll_pitch_yaw, at) = (
            wxyz(&t.trunk_orientation_wxyz).euler_angles(),
            t.trunk_position_m,
        );
        let (mut x, mut y, mut yaw) = (at[0], at[1], roll_pitch_yaw.2);
        let mut points = vec![point(&[x, y, t.terrain_height_m + 0.01])];
        for _ in 0..steps {
            let (s, c) = yaw.sin_cos();
            x += (c * p.forward_mps - s * p.lateral_mps) * dt;
            y += (s * p.forward_mps + c * p.lateral_mps) * dt;
            yaw += p.yaw_rate_rad_s * dt;
            points.push(point(&[x, y, t.terrain_height_m + 0.01]));
        }
        Some(LinePrimitive {
            r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
            pose: pose(V3::zeros(), UnitQuaternion::identity()),
            thickness: 0.01,
            points,
            color: color(0.1, 0.7, 0.2, 1.0),
            ..Default::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> RobotDescription {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/robots/a1.ron");
        RobotDescription::load(std::path::Path::new(root)).expect("the A1")
    }

    #[test]
    fn the_frame_chain_puts_each_foot_where_the_kinematics_do() {
        let robot = robot();
        let kin = Kinematics::new(&robot);
        for q in [[0.0, 0.9, -1.8], [0.3, -0.4, -1.2], [-0.5, 1.3, -2.4]] {
            for leg in Leg::ALL {
                let (mut at, mut rot) = (V3::zeros(), UnitQuaternion::identity());
                for (t, r) in leg_chain(&kin, leg, &q) {
                    at += rot * t;
                    rot *= r;
                }
                let expected = kin.leg(leg).foot(&q);
                assert!(
                    (at - expected).norm() < 1e-12,
                    "{leg:?} {q:?}: {at} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn the_truth_is_drawn_at_the_rate_with_every_link_framed() {
        let robot = robot();
        let mut viz = Viz::new(VizSettings::default(), &robot);
        let mut t = GroundTruth {
            trunk_orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let mut drawn = 0;
        for tick in 0..1000 {
            t.header.sim_time_s = tick as f64 * 1e-3;
            let d = viz.truth(&t);
            if let Some(tf) = d.transforms {
                drawn += 1;
                // world → trunk, then 4 links per leg.
                assert_eq!(tf.transforms.len(), 1 + 4 * 4);
                let scene = d.scene.expect("a scene with the frames");
                for leg in Leg::ALL {
                    for link in frame::leg_links(leg) {
                        assert!(tf.transforms.iter().any(|f| f.child_frame_id == link));
                        assert!(scene.entities.iter().any(|e| e.frame_id == link));
                    }
                }
            }
        }
        assert_eq!(drawn, 30, "30 Hz over 1 s");
    }

    #[test]
    fn a_touchdown_leaves_a_foothold() {
        let mut viz = Viz::new(VizSettings::default(), &robot());
        let mut e = StateEstimate::default();
        e.foot_position_world_m[0] = [1.0, 2.0, 0.0];
        viz.estimate(&e);
        e.contact[0] = 1;
        viz.estimate(&e);
        viz.estimate(&e);
        assert_eq!(
            viz.footholds.iter().collect::<Vec<_>>(),
            vec![&[1.0, 2.0, 0.0]]
        );
    }

    #[test]
    fn bad_settings_are_refused_with_the_field() {
        let s = VizSettings {
            rate_hz: 0.0,
            ..VizSettings::default()
        };
        let e = s.check().expect_err("a rate of 0 Hz");
        assert_eq!(e.field, "visualization.rate_hz", "{e:?}");
    }

    #[test]
    fn a_drawing_rate_is_kept_exactly_whatever_the_sample_period() {
        for (sample_s, expected) in [(0.001_f64, 300), (0.010, 300), (0.004, 300)] {
            let mut every = Every::hz(30.0);
            let samples = (10.0 / sample_s).round() as usize;
            let draws = (0..samples)
                .filter(|i| every.due(*i as f64 * sample_s))
                .count();
            assert_eq!(draws, expected, "a sample every {sample_s} s");
        }
        // A gap of a second: one drawing after it, then the rate again.
        let mut every = Every::hz(30.0);
        assert!(every.due(0.0));
        assert!(every.due(1.0));
        assert!(!every.due(1.01));
        assert!(every.due(1.034));
    }
}
