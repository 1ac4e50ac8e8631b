//! The robot as MuJoCo's MJCF, built from the same [`RobotDescription`] as the rapier world: the
//! reference the simulator's speed is measured against (`cargo bench -p benches --bench
//! sim_vs_mujoco`). The same bodies, inertias, joints, limits and colliders (the trunk box and the
//! foot spheres touch the ground; the legs' capsules are drawn only, as the rapier legs have no
//! colliders), on a plane, at the scenario's time step, torque-driven.

use std::fmt::Write;

use robot_model::RobotDescription;
use scenario::{MujocoFriction, TerrainMap};
use shm_types::Leg;

/// How the joints are driven.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Drive {
    /// Torque motors (`ctrl` is the torque, N·m, within the limit).
    Torque,
    /// A joint PD inside the step, τ = kp (q* − q) − kd q̇ within the torque limit (`ctrl` is
    /// q*): what the speed benchmark runs, so the robot stands without a Python loop.
    Pd { kp: f64, kd: f64 },
}

/// MJCF text of `robot` on flat ground, stepping at `dt_s`.
pub fn robot_on_flat_ground(
    robot: &RobotDescription,
    dt_s: f64,
    friction: f64,
    options: MujocoFriction,
    drive: Drive,
) -> String {
    robot_on_terrain(robot, &TerrainMap::Flat, dt_s, friction, options, drive)
}

/// The terrain's bodies as MJCF: its assets and its world geoms. Slopes are boxes whose top
/// faces are the profile's segments (a MuJoCo mesh collides as its convex hull, so not the
/// rapier world's triangle mesh), rough ground a height field on the map's own grid (MuJoCo
/// triangulates its cells as rapier's mesh does not always: the diagonal may differ), steps
/// boxes; beyond them the flat ground at the map's base height, as on rapier.
fn terrain(map: &TerrainMap, friction: f64) -> (String, String) {
    let (mut assets, mut geoms) = (String::new(), String::new());
    let ground = |z: f64| {
        format!(
            r#"    <geom type="plane" size="0 0 1" pos="0 0 {z}" contype="1" conaffinity="1" friction="{friction}"/>
"#
        )
    };
    geoms.push_str(&ground(map.base_height_m()));
    if let Some(xs) = map.profile_with_margins() {
        const THICKNESS_M: f64 = 0.1;
        for w in xs.windows(2) {
            let ((x0, z0), (x1, z1)) = (w[0], w[1]);
            let (dx, dz) = (x1 - x0, z1 - z0);
            let (len, angle) = ((dx * dx + dz * dz).sqrt(), dz.atan2(dx));
            // The box's centre: under the segment's midpoint by half its thickness, along
            // the segment's upward normal (−sin, cos).
            let cx = (x0 + x1) / 2.0 + angle.sin() * THICKNESS_M / 2.0;
            let cz = (z0 + z1) / 2.0 - angle.cos() * THICKNESS_M / 2.0;
            let _ = writeln!(
                geoms,
                r#"    <geom type="box" size="{} {} {}" pos="{cx} 0 {cz}" euler="0 {} 0" contype="1" conaffinity="1" friction="{friction}"/>"#,
                len / 2.0,
                scenario::SLOPE_HALF_WIDTH_M,
                THICKNESS_M / 2.0,
                -angle,
            );
        }
    }
    if let TerrainMap::Grid {
        n, half_m, heights, ..
    } = map
    {
        let lo = heights.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = heights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // MuJoCo scales the elevations to [0, 1] of the field's height; its first row is +y.
        let span = (hi - lo).max(1e-6);
        let mut elevation = String::new();
        for i in (0..*n).rev() {
            for j in 0..*n {
                let _ = write!(elevation, "{} ", heights[i * n + j] - lo);
            }
        }
        let _ = writeln!(
            assets,
            r#"    <hfield name="rough" nrow="{n}" ncol="{n}" size="{half_m} {half_m} {span} 0.1" elevation="{}"/>"#,
            elevation.trim_end()
        );
        let _ = writeln!(
            geoms,
            r#"    <geom type="hfield" hfield="rough" pos="0 0 {lo}" contype="1" conaffinity="1" friction="{friction}"/>"#
        );
    }
    if let TerrainMap::Boxes(boxes) = map {
        for b in boxes {
            let _ = writeln!(
                geoms,
                r#"    <geom type="box" size="{} {} {}" pos="{} {} {}" contype="1" conaffinity="1" friction="{friction}"/>"#,
                b.size_m[0] / 2.0,
                b.size_m[1] / 2.0,
                b.height_m / 2.0,
                b.center_m[0],
                b.center_m[1],
                b.height_m / 2.0,
            );
        }
    }
    (assets, geoms)
}

/// MJCF text of `robot` on the terrain `map`, stepping at `dt_s`, with the friction `options`.
pub fn robot_on_terrain(
    robot: &RobotDescription,
    map: &TerrainMap,
    dt_s: f64,
    friction: f64,
    options: MujocoFriction,
    drive: Drive,
) -> String {
    let v = |a: [f64; 3]| format!("{} {} {}", a[0], a[1], a[2]);
    let t = &robot.trunk;
    let g = &robot.legs;
    let j = &robot.joints;
    let mut body = String::new();
    let _ = writeln!(
        body,
        r#"    <body name="trunk" pos="0 0 {z}">
      <freejoint/>
      <inertial pos="{com}" mass="{m}" diaginertia="{i}"/>
      <geom type="box" size="{half}" contype="1" conaffinity="1"/>"#,
        z = robot.home.trunk_height_m,
        com = v(t.com_m),
        m = t.mass_kg,
        i = v(t.inertia_diag_kgm2),
        half = v(t.half_extents_m),
    );
    let names = ["hip", "thigh", "calf"];
    let links = [&robot.hip, &robot.thigh, &robot.calf];
    for leg in Leg::ALL {
        let anchors = [
            robot.hip_position_m(leg),
            [0.0, g.thigh_offset_m * leg.side_sign(), 0.0],
            [0.0, 0.0, -g.thigh_length_m],
        ];
        let axes = ["1 0 0", "0 1 0", "0 1 0"];
        for k in 0..3 {
            let (lo, hi) = j.range(k);
            let l = links[k];
            let _ = writeln!(
                body,
                r#"{pad}<body name="{leg}_{name}" pos="{pos}">
{pad}  <joint name="{leg}_{name}_joint" type="hinge" axis="{axis}" range="{lo} {hi}" limited="true"/>
{pad}  <inertial pos="{com}" mass="{m}" diaginertia="{i}"/>"#,
                pad = "  ".repeat(3 + k),
                leg = leg.name(),
                name = names[k],
                pos = v(anchors[k]),
                axis = axes[k],
                com = v(RobotDescription::mirrored_com_m(l, leg)),
                m = l.mass_kg,
                i = v(l.inertia_diag_kgm2),
            );
        }
        let pad = "  ".repeat(6);
        let _ = writeln!(
            body,
            r#"{pad}<geom type="capsule" fromto="0 0 0 0 0 {calf}" size="0.01" contype="0" conaffinity="0" mass="0"/>
{pad}<geom name="{leg}_foot" type="sphere" pos="0 0 {calf}" size="{r}" contype="1" conaffinity="1" friction="{friction}" mass="0"/>"#,
            leg = leg.name(),
            calf = -g.calf_length_m,
            r = g.foot_radius_m,
        );
        for k in (0..3).rev() {
            let _ = writeln!(body, "{}</body>", "  ".repeat(3 + k));
        }
    }
    let _ = writeln!(body, "    </body>");
    let mut motors = String::new();
    for leg in Leg::ALL {
        for (k, name) in names.iter().enumerate() {
            let joint = format!("{}_{name}_joint", leg.name());
            let lim = j.of(k).torque_nm;
            let _ = match drive {
                Drive::Torque => writeln!(
                    motors,
                    r#"    <motor joint="{joint}" ctrllimited="true" ctrlrange="{} {lim}"/>"#,
                    -lim
                ),
                Drive::Pd { kp, kd } => writeln!(
                    motors,
                    r#"    <position joint="{joint}" kp="{kp}" kv="{kd}" forcelimited="true" forcerange="{} {lim}"/>"#,
                    -lim
                ),
            };
        }
    }
    let (assets, geoms) = terrain(map, friction);
    format!(
        r#"<mujoco model="{name}">
  <compiler angle="radian"/>
  <option timestep="{dt_s}" gravity="0 0 -{gravity}" cone="{cone}" impratio="{impratio}"/>
  <asset>
{assets}  </asset>
  <worldbody>
{geoms}{body}  </worldbody>
  <actuator>
{motors}  </actuator>
</mujoco>
"#,
        name = robot.name,
        gravity = shm_types::GRAVITY_MPS2,
        cone = options.cone.mjcf(),
        impratio = options.impratio,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_joint_has_a_motor_and_every_body_closes() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/robots/a1.ron");
        let robot = RobotDescription::load(std::path::Path::new(path)).unwrap();
        let x = robot_on_flat_ground(&robot, 0.001, 0.8, MujocoFriction::default(), Drive::Torque);
        assert_eq!(x.matches("<motor ").count(), shm_types::NUM_JOINTS);
        assert_eq!(x.matches("<body ").count(), 1 + shm_types::NUM_JOINTS);
        assert_eq!(x.matches("</body>").count(), 1 + shm_types::NUM_JOINTS);
        assert!(x.contains(r#"name="RH_calf_joint""#));
    }
}
