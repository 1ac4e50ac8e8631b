//! The simulator against the robot model: feet where the kinematics put them, joints that answer
//! torques as rigid-body dynamics says, feet that carry the robot's weight, and determinism.

use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot_model::{Kinematics, RobotDescription};
use scenario::Scenario;
use shm_types::{JOINTS_PER_LEG, Leg, NUM_JOINTS, joint_index};
use sim::{Simulation, StepInput};

fn robot() -> RobotDescription {
    RobotDescription::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/robots/a1.ron"
    )))
    .unwrap()
}

fn flat() -> Scenario {
    config_io_parse(
        "Scenario(name: \"t\", duration_s: 1.0, seed: 5, sim: (dt_s: 0.001, substeps: 4), terrain: Flat)",
    )
}

fn config_io_parse(text: &str) -> Scenario {
    config_io::parse(Path::new("inline.ron"), text).unwrap()
}

#[test]
fn feet_are_where_the_kinematics_put_them() {
    let r = robot();
    let kin = Kinematics::new(&r);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..20 {
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|k| {
            let (lo, hi) = r.joints.range(k % JOINTS_PER_LEG);
            rng.random_range(lo..hi)
        });
        let sim = Simulation::with_joint_angles(&r, &flat(), &q);
        let truth = sim.ground_truth();
        let (p, rot) = sim.trunk_pose();
        for leg in Leg::ALL {
            let i = leg.index();
            let ql = [q[3 * i], q[3 * i + 1], q[3 * i + 2]];
            let body = kin.leg(leg).foot(&ql);
            let world = sim::sensors::rotate(rot, [body.x, body.y, body.z]);
            for c in 0..3 {
                let err = (p[c] + world[c] - truth.foot_position_m[i][c]).abs();
                assert!(err < 1e-5, "{leg:?} q={ql:?} axis {c}: error {err} m");
            }
            // The simulator reads back the joint angles it was built with.
            for j in 0..3 {
                let k = joint_index(leg, j);
                assert!((truth.joints.position_rad[k] - q[k]).abs() < 1e-5);
            }
        }
    }
}

#[test]
fn a_known_torque_moves_the_lifted_knee_as_expected() {
    let r = robot();
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| r.home.q_rad[k % 3]);
    let mut sim = Simulation::with_joint_angles(&r, &flat(), &home);
    sim.set_gravity_mps2([0.0; 3]);
    sim.lift_trunk(0.5);
    sim.set_trunk_fixed(true);
    let knee = joint_index(Leg::LF, 2);
    // The calf alone turns about the knee axis while a stiff rig clamp (joint PD) holds every
    // other joint: I = I_yy + m·(x² + z²) of the calf about the knee.
    let calf = &r.calf;
    let inertia = calf.inertia_diag_kgm2[1]
        + calf.mass_kg * (calf.com_m[0] * calf.com_m[0] + calf.com_m[2] * calf.com_m[2]);
    let tau_nm = 0.2;
    let steps = 100;
    for _ in 0..steps {
        let s = sim.ground_truth().joints;
        let mut tau: [f64; NUM_JOINTS] = std::array::from_fn(|k| {
            300.0 * (home[k] - s.position_rad[k]) - 3.0 * s.velocity_rad_s[k]
        });
        tau[knee] = tau_nm;
        sim.step(StepInput::Torques(tau), false);
    }
    let t = steps as f64 * 0.001;
    let expected = 0.5 * tau_nm / inertia * t * t;
    let q = sim.ground_truth().joints.position_rad;
    let moved = q[knee] - home[knee];
    assert!(
        moved > 0.0,
        "positive torque must turn the knee positively, moved {moved}"
    );
    assert!(
        (moved - expected).abs() < 0.03 * expected,
        "moved {moved:.5} rad, expected {expected:.5} rad (I = {inertia:.6} kg·m²)"
    );
    let thigh = joint_index(Leg::LF, 1);
    assert!(
        (q[thigh] - home[thigh]).abs() < 0.01,
        "the clamp held the thigh"
    );
}

#[test]
fn standing_feet_carry_the_robots_weight() {
    let r = robot();
    let mut sim = Simulation::new(&r, &flat());
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| r.home.q_rad[k % 3]);
    // A stiff joint PD holds the home posture while the robot settles.
    for _ in 0..1500 {
        let s = sim.ground_truth();
        let tau = std::array::from_fn(|k| {
            80.0 * (home[k] - s.joints.position_rad[k]) - 2.0 * s.joints.velocity_rad_s[k]
        });
        sim.step(StepInput::Torques(tau), false);
    }
    let truth = sim.ground_truth();
    let total: f64 = truth.foot_normal_force_n.iter().map(|f| f[2]).sum();
    let weight = r.total_mass_kg() * 9.81;
    assert!(
        (total - weight).abs() < 0.05 * weight,
        "feet carry {total:.1} N, the robot weighs {weight:.1} N"
    );
    let height = truth.trunk_position_m[2];
    assert!(
        (height - r.home.trunk_height_m).abs() < 0.02,
        "trunk at {height}"
    );
}

#[test]
fn same_scenario_same_trace() {
    let r = robot();
    let run = || {
        let mut sim = Simulation::new(&r, &flat());
        let mut trace = Vec::new();
        for k in 0..300 {
            let tau = std::array::from_fn(|j| ((k + j) as f64 * 0.37).sin() * 3.0);
            sim.step(StepInput::Torques(tau), false);
            trace.push(sim.ground_truth());
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn the_watchdog_applies_joint_damping_only_and_says_so() {
    let r = robot();
    let mut sim = Simulation::new(&r, &flat());
    for _ in 0..20 {
        sim.step(StepInput::Watchdog, true);
    }
    let t = sim.ground_truth();
    assert_eq!(t.watchdog_ticks, 20);
    assert_ne!(t.flags & shm_types::truth_flags::WATCHDOG, 0);
    // The applied torques are damping of the joint rates of the step, well inside the limits.
    let c = flat().sim.watchdog_damping_nms_rad;
    let speed = r.joints.speed_limits_rad_s();
    assert!(
        t.joints
            .torque_nm
            .iter()
            .zip(&speed)
            .all(|(tau, v)| tau.abs() <= c * v)
    );
    assert!(
        t.joints.torque_nm.iter().any(|tau| *tau != 0.0),
        "the falling legs are damped"
    );
}

#[test]
fn a_lateral_push_moves_the_trunk_sideways() {
    let r = robot();
    let base = "Scenario(name: \"push\", duration_s: 1.0, seed: 5, sim: (dt_s: 0.001, substeps: 4), terrain: Flat";
    let pushed = format!(
        "{base}, disturbances: [(at_s: 0.5, duration_s: 0.1, force_n: (0.0, 60.0, 0.0), point_m: (0.0, 0.0, 0.0))])"
    );
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| r.home.q_rad[k % 3]);
    let lateral_after = |text: &str| {
        let mut sim = Simulation::new(&r, &config_io_parse(text));
        for _ in 0..700 {
            let s = sim.ground_truth().joints;
            let tau = std::array::from_fn(|j| {
                180.0 * (home[j] - s.position_rad[j]) - 3.0 * s.velocity_rad_s[j]
            });
            sim.step(StepInput::Torques(tau), false);
        }
        sim.ground_truth().trunk_position_m[1]
    };
    // 6 N·s on 12.45 kg: the push moves the trunk left (+y) against the standing posture.
    let moved = lateral_after(&pushed) - lateral_after(&format!("{base})"));
    assert!(moved > 0.005, "the push moved the trunk {moved} m");
}

#[test]
fn the_trunk_velocity_is_the_rate_of_its_position() {
    // A spinning trunk, free in the air: its reported velocity is its reported position's rate
    // (the IMU's acceleration is this velocity's), not a point off by ω × com.
    let r = robot();
    let spin = "Scenario(name: \"spin\", duration_s: 1.0, seed: 5, sim: (dt_s: 0.001, substeps: 4), terrain: Flat, \
                disturbances: [(at_s: 0.0, duration_s: 0.05, force_n: (0.0, 60.0, 0.0), point_m: (0.2, 0.0, 0.0))])";
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| r.home.q_rad[k % 3]);
    let mut sim = Simulation::with_joint_angles(&r, &config_io_parse(spin), &home);
    sim.set_gravity_mps2([0.0; 3]);
    sim.lift_trunk(0.5);
    let mut trace = Vec::new();
    for _ in 0..200 {
        let s = sim.ground_truth().joints;
        let tau = std::array::from_fn(|j| {
            180.0 * (home[j] - s.position_rad[j]) - 3.0 * s.velocity_rad_s[j]
        });
        sim.step(StepInput::Torques(tau), false);
        trace.push(sim.ground_truth());
    }
    let dt = 0.001;
    let yaw_rate = trace[100].trunk_angular_velocity_rad_s[2];
    let com_offset_mps = yaw_rate.abs() * r.trunk.com_m[0].hypot(r.trunk.com_m[1]);
    assert!(
        com_offset_mps > 0.01,
        "the push spun the trunk: {yaw_rate} rad/s"
    );
    for k in 60..199 {
        for c in 0..3 {
            let rate =
                (trace[k + 1].trunk_position_m[c] - trace[k - 1].trunk_position_m[c]) / (2.0 * dt);
            let v = trace[k].trunk_linear_velocity_mps[c];
            assert!(
                (rate - v).abs() < 0.1 * com_offset_mps,
                "tick {k} axis {c}: velocity {v} m/s, position rate {rate} m/s (ω × com {com_offset_mps} m/s)"
            );
        }
    }
}

/// Largest distance between where the leg kinematics put a foot (from the joint angles the
/// sim reports) and where the foot is, over `ticks` of a PD stand that shifts its weight.
fn kinematic_gap_m(sim: &mut Simulation, r: &RobotDescription, ticks: usize) -> f64 {
    let kin = Kinematics::new(r);
    let home: [f64; NUM_JOINTS] = std::array::from_fn(|k| r.home.q_rad[k % 3]);
    let mut worst: f64 = 0.0;
    for n in 0..ticks {
        let s = sim.ground_truth();
        // The hips sway the trunk from side to side (a load moving over the feet).
        let sway = 0.15 * (n as f64 * 0.006).sin();
        let tau = std::array::from_fn(|k| {
            let target = home[k] + if k % 3 == 0 { sway } else { 0.0 };
            180.0 * (target - s.joints.position_rad[k]) - 3.0 * s.joints.velocity_rad_s[k]
        });
        sim.step(StepInput::Torques(tau), false);
        let truth = sim.ground_truth();
        let (p, rot) = sim.trunk_pose();
        for leg in Leg::ALL {
            let i = leg.index();
            let q = &truth.joints.position_rad;
            let body = kin.leg(leg).foot(&[q[3 * i], q[3 * i + 1], q[3 * i + 2]]);
            let world = sim::sensors::rotate(rot, [body.x, body.y, body.z]);
            let gap = (0..3)
                .map(|c| (p[c] + world[c] - truth.foot_position_m[i][c]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(gap);
        }
    }
    worst
}

#[test]
fn the_joints_do_not_open_under_the_robots_weight() {
    let r = robot();
    // Measured: 5 µm for the multibody, 53 µm for impulse joints.
    for joints in ["Multibody", "Impulse"] {
        let sc = config_io_parse(&format!(
            "Scenario(name: \"t\", duration_s: 1.0, seed: 5, sim: (dt_s: 0.001, substeps: 4, joints: {joints}), terrain: Flat)"
        ));
        let mut sim = Simulation::new(&r, &sc);
        let gap = kinematic_gap_m(&mut sim, &r, 3000);
        assert!(
            gap < 0.2e-3,
            "{joints}: a foot is {gap} m from where its joint angles put it"
        );
    }
}
