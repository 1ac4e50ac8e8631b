//! The paper's comparison of VMC with inverse dynamics (§VII-D): one leg tracks the cycloid gait
//! of eq. (23) (step length S, step height H, swing T_sw, stance T_sp) with the trunk held fixed;
//! one leg under the swing VMC of eq. (8)–(9), another under a computed-torque (inverse
//! dynamics) law, side by side in one run. The other legs hold their home posture.
//!
//! With the trunk fixed the "stance" half of the cycle is the foot's way back along the ground
//! line; it follows the same cycloid time law as the swing (at rest at both ends) without lift.

use std::path::{Path, PathBuf};

use config_io::{ConfigError, Invalid, Validate, check};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use robot_model::{LegKinematics, RobotDescription};
use serde::Deserialize;
use shm_types::{JOINTS_PER_LEG, Leg};

use crate::VmcConfig;
pub use robot_model::leg_gait::{FootTarget, LegGait, gait_target, joint_target};

/// Inverse-dynamics tracking gains: the joint error obeys ë + 2ζω ė + ω² e = 0.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IdGains {
    pub omega_rad_s: f64,
    pub zeta: f64,
}

/// Joint PD that holds the legs not under test at home.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HoldGains {
    pub kp_nm_rad: f64,
    pub kd_nms_rad: f64,
}

/// `configs/controllers/leg_vmc_vs_id.ron`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename = "LegTest")]
pub struct LegTestFile {
    /// The VMC settings whose swing gains (eq. 8–9) the VMC leg uses; relative to this file.
    pub vmc_config: PathBuf,
    /// Step length S, m (forward).
    pub step_length_m: f64,
    /// Step height H, m.
    pub step_height_m: f64,
    /// T_sw, s.
    pub swing_s: f64,
    /// T_sp, s.
    pub stance_s: f64,
    /// The gait starts at this sim time (before it the feet hold their home position), s.
    pub start_s: f64,
    /// Legs by their paper names ("RF", "LF", "RH", "LH").
    pub vmc_leg: String,
    pub id_leg: String,
    pub id: IdGains,
    pub hold: HoldGains,
}

fn leg_named(name: &str) -> Option<Leg> {
    Leg::ALL.into_iter().find(|l| l.name() == name)
}

impl Validate for LegTestFile {
    fn validate(&self) -> Result<(), Invalid> {
        check::up_to("step_length_m", self.step_length_m, 2.0)?;
        check::up_to("step_height_m", self.step_height_m, 2.0)?;
        check::up_to("swing_s", self.swing_s, 10.0)?;
        check::up_to("stance_s", self.stance_s, 10.0)?;
        check::within("start_s", self.start_s, 0.0, 3600.0)?;
        check::up_to("id.omega_rad_s", self.id.omega_rad_s, 1e4)?;
        check::up_to("id.zeta", self.id.zeta, 100.0)?;
        check::within(
            "hold.kp_nm_rad",
            self.hold.kp_nm_rad,
            0.0,
            crate::config::MAX_GAIN,
        )?;
        check::within(
            "hold.kd_nms_rad",
            self.hold.kd_nms_rad,
            0.0,
            crate::config::MAX_GAIN,
        )?;
        for (field, name) in [("vmc_leg", &self.vmc_leg), ("id_leg", &self.id_leg)] {
            if leg_named(name).is_none() {
                return Err(Invalid::new(
                    field,
                    format!("`{name}` is not a leg (RF, LF, RH, LH)"),
                ));
            }
        }
        if self.vmc_leg == self.id_leg {
            return Err(Invalid::new("id_leg", "must differ from vmc_leg"));
        }
        Ok(())
    }
}

impl LegTestFile {
    pub fn gait(&self) -> LegGait {
        LegGait {
            step_length_m: self.step_length_m,
            step_height_m: self.step_height_m,
            swing_s: self.swing_s,
            stance_s: self.stance_s,
            start_s: self.start_s,
        }
    }
}

/// The leg test's settings, with the VMC's.
#[derive(Clone, Debug)]
pub struct LegTestConfig {
    pub file: LegTestFile,
    /// The file's gait.
    pub gait: LegGait,
    pub vmc: VmcConfig,
    pub vmc_leg: Leg,
    pub id_leg: Leg,
}

impl LegTestConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file: LegTestFile = config_io::load(path)?;
        let vmc_path = path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&file.vmc_config);
        let vmc = VmcConfig::load(&vmc_path)?;
        // Validated above: both name legs.
        let (Some(vmc_leg), Some(id_leg)) = (leg_named(&file.vmc_leg), leg_named(&file.id_leg))
        else {
            unreachable!("validated leg names")
        };
        Ok(Self {
            gait: file.gait(),
            file,
            vmc,
            vmc_leg,
            id_leg,
        })
    }
}

/// Swing-phase VMC of one leg, eq. (8)–(9), with the trunk fixed and upright:
/// F = K (p_d − p) + D (ṗ_d − ṗ) + the leg's weight feed-forward, τ = Jᵀ F.
pub fn vmc_torques(
    vmc: &VmcConfig,
    kin: &LegKinematics,
    target: &FootTarget,
    q: &[f64; JOINTS_PER_LEG],
    qd: &[f64; JOINTS_PER_LEG],
) -> [f64; JOINTS_PER_LEG] {
    let j = kin.jacobian(q);
    let p = kin.foot_from_hip(q);
    let v = j * Vector3::from(*qd);
    let (k, d) = (&vmc.swing.k_n_m, &vmc.swing.d_ns_m);
    let e = target.position - p;
    let ed = target.velocity - v;
    let f = Vector3::new(
        k[0] * e.x + d[0] * ed.x,
        k[1] * e.y + d[1] * ed.y,
        k[2] * e.z + d[2] * ed.z + vmc.swing.weight_ff_n,
    );
    (j.transpose() * f).into()
}

/// One link of a leg for the dynamics: the joint's anchor in the parent's frame and its axis,
/// and the child's mass properties in its own frame (the joint frame).
#[derive(Clone, Debug, PartialEq)]
struct Link {
    anchor_m: Vector3<f64>,
    axis: Unit<Vector3<f64>>,
    mass_kg: f64,
    com_m: Vector3<f64>,
    inertia_kgm2: Matrix3<f64>,
}

/// Rigid-body dynamics of one leg on a fixed trunk (recursive Newton–Euler).
#[derive(Clone, Debug, PartialEq)]
pub struct LegDynamics {
    links: [Link; JOINTS_PER_LEG],
}

impl LegDynamics {
    /// The leg as the simulator builds it (the same anchors, axes and mass properties).
    pub fn new(robot: &RobotDescription, leg: Leg) -> Self {
        let g = &robot.legs;
        let anchors = [
            Vector3::from(robot.hip_position_m(leg)),
            Vector3::new(0.0, g.thigh_offset_m * leg.side_sign(), 0.0),
            Vector3::new(0.0, 0.0, -g.thigh_length_m),
        ];
        let axes = [Vector3::x_axis(), Vector3::y_axis(), Vector3::y_axis()];
        let inertias = [&robot.hip, &robot.thigh, &robot.calf];
        let links = std::array::from_fn(|j| Link {
            anchor_m: anchors[j],
            axis: axes[j],
            mass_kg: inertias[j].mass_kg,
            com_m: Vector3::from(RobotDescription::mirrored_com_m(inertias[j], leg)),
            inertia_kgm2: Matrix3::from_diagonal(&Vector3::from(inertias[j].inertia_diag_kgm2)),
        });
        Self { links }
    }

    /// Joint torques for accelerations `qdd` at (q, q̇) under `gravity_mps2` (trunk frame):
    /// τ = M(q) q̈ + C(q, q̇) q̇ + g(q).
    pub fn inverse_dynamics(
        &self,
        q: &[f64; JOINTS_PER_LEG],
        qd: &[f64; JOINTS_PER_LEG],
        qdd: &[f64; JOINTS_PER_LEG],
        gravity_mps2: Vector3<f64>,
    ) -> [f64; JOINTS_PER_LEG] {
        struct Frame {
            rot: Matrix3<f64>,
            origin: Vector3<f64>,
            axis: Vector3<f64>,
            w: Vector3<f64>,
            wd: Vector3<f64>,
            a: Vector3<f64>,
        }
        let (mut rot, mut origin) = (Matrix3::identity(), Vector3::zeros());
        let (mut w, mut wd) = (Vector3::zeros(), Vector3::zeros());
        // Gravity as an upward acceleration of the fixed base.
        let mut a = -gravity_mps2;
        let frames: [Frame; JOINTS_PER_LEG] = std::array::from_fn(|i| {
            let l = &self.links[i];
            let o = origin + rot * l.anchor_m;
            let r = o - origin;
            a += wd.cross(&r) + w.cross(&w.cross(&r));
            let axis = rot * l.axis.into_inner();
            rot *= Rotation3::from_axis_angle(&l.axis, q[i]).matrix();
            wd += axis * qdd[i] + w.cross(&(axis * qd[i]));
            w += axis * qd[i];
            origin = o;
            Frame {
                rot,
                origin: o,
                axis,
                w,
                wd,
                a,
            }
        });
        let mut tau = [0.0; JOINTS_PER_LEG];
        let (mut f_next, mut n_next, mut origin_next) =
            (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
        for i in (0..JOINTS_PER_LEG).rev() {
            let (l, fr) = (&self.links[i], &frames[i]);
            let c = fr.rot * l.com_m;
            let a_com = fr.a + fr.wd.cross(&c) + fr.w.cross(&fr.w.cross(&c));
            let force = a_com * l.mass_kg;
            let inertia = fr.rot * l.inertia_kgm2 * fr.rot.transpose();
            let moment = inertia * fr.wd + fr.w.cross(&(inertia * fr.w));
            let lever = if i + 1 < JOINTS_PER_LEG {
                origin_next - fr.origin
            } else {
                Vector3::zeros()
            };
            // Moment about this joint's origin of everything it carries.
            let n = moment + c.cross(&force) + n_next + lever.cross(&f_next);
            f_next += force;
            n_next = n;
            origin_next = fr.origin;
            tau[i] = fr.axis.dot(&n);
        }
        tau
    }
}

/// Computed-torque (inverse dynamics) tracking of the foot target: the joint trajectory from
/// the inverse kinematics (q_d, q̇_d = J⁻¹ ṗ_d, q̈_d = J⁻¹ (p̈_d − J̇ q̇_d)), then
/// τ = M(q) (q̈_d + 2ζω ė + ω² e) + C q̇ + g. `None` when the target has no joint solution.
pub fn id_torques(
    gains: &IdGains,
    kin: &LegKinematics,
    dynamics: &LegDynamics,
    target: &FootTarget,
    q: &[f64; JOINTS_PER_LEG],
    qd: &[f64; JOINTS_PER_LEG],
    gravity_mps2: Vector3<f64>,
) -> Option<[f64; JOINTS_PER_LEG]> {
    let (q_d, qd_d, qdd_d) = joint_target(kin, target)?;
    let (w, z) = (gains.omega_rad_s, gains.zeta);
    let qdd_ref: [f64; JOINTS_PER_LEG] = std::array::from_fn(|i| {
        qdd_d[i] + 2.0 * z * w * (qd_d[i] - qd[i]) + w * w * (q_d[i] - q[i])
    });
    Some(dynamics.inverse_dynamics(q, qd, &qdd_ref, gravity_mps2))
}

/// Joint PD towards `q_ref`.
pub fn hold_torques(
    gains: &HoldGains,
    q_ref: &[f64; JOINTS_PER_LEG],
    q: &[f64; JOINTS_PER_LEG],
    qd: &[f64; JOINTS_PER_LEG],
) -> [f64; JOINTS_PER_LEG] {
    std::array::from_fn(|i| gains.kp_nm_rad * (q_ref[i] - q[i]) - gains.kd_nms_rad * qd[i])
}

/// The leg test's controller, one estimate at a time: the VMC leg's and the ID leg's torques,
/// each law timed as its own stage, the other legs held at home. No IPC.
pub struct LegTestNode {
    cfg: LegTestConfig,
    kin: robot_model::Kinematics,
    id_dynamics: LegDynamics,
    /// Every leg's home joint angles, rad.
    home_q: [f64; JOINTS_PER_LEG],
    torque_limit_nm: [f64; shm_types::NUM_JOINTS],
    /// The compute time of the two laws of the last step, ns.
    stage_ns: [u64; 2],
}

fn leg_slice(x: &[f64; shm_types::NUM_JOINTS], leg: Leg) -> [f64; JOINTS_PER_LEG] {
    std::array::from_fn(|j| x[shm_types::joint_index(leg, j)])
}

impl LegTestNode {
    pub fn new(cfg: LegTestConfig, robot: &RobotDescription) -> Self {
        Self {
            kin: robot_model::Kinematics::new(robot),
            id_dynamics: LegDynamics::new(robot, cfg.id_leg),
            home_q: robot.home.q_rad,
            torque_limit_nm: robot.joints.torque_limits_nm(),
            cfg,
            stage_ns: [0; 2],
        }
    }

    /// The torques for the joint state `q`, `qd` at sim time `t_s`, contract joint order.
    pub fn torques(
        &mut self,
        q: &[f64; shm_types::NUM_JOINTS],
        qd: &[f64; shm_types::NUM_JOINTS],
        t_s: f64,
    ) -> [f64; shm_types::NUM_JOINTS] {
        let cfg = &self.cfg;
        let gravity = Vector3::new(0.0, 0.0, -shm_types::GRAVITY_MPS2);
        let mut torque_nm = [0.0; shm_types::NUM_JOINTS];
        for leg in Leg::ALL {
            let tau = hold_torques(
                &cfg.file.hold,
                &self.home_q,
                &leg_slice(q, leg),
                &leg_slice(qd, leg),
            );
            for j in 0..JOINTS_PER_LEG {
                torque_nm[shm_types::joint_index(leg, j)] = tau[j];
            }
        }
        let home_foot = |leg: Leg| self.kin.leg(leg).foot_from_hip(&self.home_q);
        let (vmc_leg, id_leg) = (cfg.vmc_leg, cfg.id_leg);
        let started = std::time::Instant::now();
        let target = gait_target(&cfg.gait, home_foot(vmc_leg), t_s);
        let tau_vmc = vmc_torques(
            &cfg.vmc,
            self.kin.leg(vmc_leg),
            &target,
            &leg_slice(q, vmc_leg),
            &leg_slice(qd, vmc_leg),
        );
        let vmc_ns = started.elapsed().as_nanos() as u64;
        let started = std::time::Instant::now();
        let target = gait_target(&cfg.gait, home_foot(id_leg), t_s);
        // A target without a joint solution: the leg holds home.
        let tau_id = id_torques(
            &cfg.file.id,
            self.kin.leg(id_leg),
            &self.id_dynamics,
            &target,
            &leg_slice(q, id_leg),
            &leg_slice(qd, id_leg),
            gravity,
        );
        self.stage_ns = [vmc_ns, started.elapsed().as_nanos() as u64];
        let limit = self.torque_limit_nm;
        for j in 0..JOINTS_PER_LEG {
            let k = shm_types::joint_index(vmc_leg, j);
            torque_nm[k] = tau_vmc[j].clamp(-limit[k], limit[k]);
            if let Some(tau) = tau_id {
                let k = shm_types::joint_index(id_leg, j);
                torque_nm[k] = tau[j].clamp(-limit[k], limit[k]);
            }
        }
        torque_nm
    }

    /// The compute time of the VMC law and of the ID law in the last step, ns.
    pub fn stage_ns(&self) -> [u64; 2] {
        self.stage_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type JointVector = [f64; JOINTS_PER_LEG];

    const G: Vector3<f64> = Vector3::new(0.0, 0.0, -shm_types::GRAVITY_MPS2);

    fn robot() -> RobotDescription {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/robots/a1.ron");
        RobotDescription::load(Path::new(path)).unwrap()
    }

    fn config() -> LegTestConfig {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/controllers/leg_vmc_vs_id.ron"
        );
        LegTestConfig::load(Path::new(path)).unwrap()
    }

    /// Potential energy of the leg's links at q under gravity (trunk frame origin at 0).
    fn potential(dynamics: &LegDynamics, q: &JointVector) -> f64 {
        let (mut rot, mut origin) = (Matrix3::identity(), Vector3::zeros());
        let mut v = 0.0;
        for (i, l) in dynamics.links.iter().enumerate() {
            origin += rot * l.anchor_m;
            rot *= Rotation3::from_axis_angle(&l.axis, q[i]).matrix();
            v -= l.mass_kg * G.dot(&(origin + rot * l.com_m));
        }
        v
    }

    #[test]
    fn static_torques_are_the_gradient_of_the_potential_energy() {
        let robot = robot();
        for leg in Leg::ALL {
            let d = LegDynamics::new(&robot, leg);
            let q = [0.2, 0.7, -1.6];
            let tau = d.inverse_dynamics(&q, &[0.0; 3], &[0.0; 3], G);
            for i in 0..3 {
                let (mut lo, mut hi) = (q, q);
                lo[i] -= 1e-6;
                hi[i] += 1e-6;
                let grad = (potential(&d, &hi) - potential(&d, &lo)) / 2e-6;
                assert!(
                    (tau[i] - grad).abs() < 1e-6,
                    "{leg:?} joint {i}: {tau:?} vs {grad}"
                );
            }
        }
    }

    #[test]
    fn the_mass_matrix_is_symmetric_and_positive_definite() {
        let d = LegDynamics::new(&robot(), Leg::LF);
        let q = [0.1, 0.9, -1.8];
        let zero = Vector3::zeros();
        let m = Matrix3::from_fn(|r, c| {
            let mut e = [0.0; 3];
            e[c] = 1.0;
            d.inverse_dynamics(&q, &[0.0; 3], &e, zero)[r]
        });
        assert!((m - m.transpose()).abs().max() < 1e-12, "{m}");
        assert!(m.cholesky().is_some(), "{m}");
    }

    #[test]
    fn power_balance_holds_along_a_motion() {
        // d/dt (kinetic energy) = q̇ · (τ − g) for τ from inverse dynamics, no gravity.
        let d = LegDynamics::new(&robot(), Leg::RH);
        let zero = Vector3::zeros();
        let kinetic = |q: &JointVector, qd: &JointVector| {
            let m = Matrix3::from_fn(|r, c| {
                let mut e = [0.0; 3];
                e[c] = 1.0;
                d.inverse_dynamics(q, &[0.0; 3], &e, zero)[r]
            });
            let v = Vector3::from(*qd);
            0.5 * v.dot(&(m * v))
        };
        let (q, qd, qdd) = ([0.1, 0.8, -1.7], [1.0, -2.0, 3.0], [0.5, 4.0, -6.0]);
        let tau = d.inverse_dynamics(&q, &qd, &qdd, zero);
        let h = 1e-6;
        let step = |s: f64| {
            let q1: JointVector = std::array::from_fn(|i| q[i] + s * qd[i] + 0.5 * s * s * qdd[i]);
            let qd1: JointVector = std::array::from_fn(|i| qd[i] + s * qdd[i]);
            kinetic(&q1, &qd1)
        };
        let de = (step(h) - step(-h)) / (2.0 * h);
        let power: f64 = (0..3).map(|i| tau[i] * qd[i]).sum();
        assert!((de - power).abs() < 1e-5, "dE/dt {de}, power {power}");
    }

    #[test]
    fn the_gait_is_continuous_and_its_derivatives_match() {
        let cfg = config();
        let home = Vector3::new(0.0, 0.08, -0.25);
        let (f, g) = (&cfg.file, &cfg.gait);
        let end = f.start_s + 2.0 * (f.swing_s + f.stance_s);
        let mut t = f.start_s - 0.1;
        while t < end {
            let (a, b) = (
                gait_target(g, home, t - 1e-6),
                gait_target(g, home, t + 1e-6),
            );
            let mid = gait_target(g, home, t);
            assert!((b.position - a.position).norm() < 1e-5, "jump at {t}");
            let v = (b.position - a.position) / 2e-6;
            assert!((v - mid.velocity).norm() < 1e-4, "velocity at {t}");
            let acc = (b.velocity - a.velocity) / 2e-6;
            // The lift's acceleration jumps at lift-off and touchdown.
            if (acc - mid.acceleration).norm() > 1e-2 {
                let phase = (t - f.start_s) % (f.swing_s + f.stance_s);
                assert!(
                    phase.min(f.swing_s - phase).abs() < 1e-3 || phase < 1e-3,
                    "at {t}"
                );
            }
            t += 0.0137;
        }
        let top = gait_target(g, home, f.start_s + f.swing_s / 2.0);
        assert!((top.position.z - (home.z + f.step_height_m)).abs() < 1e-12);
        assert!((top.position.x - (home.x + f.step_length_m / 2.0)).abs() < 1e-12);
    }

    #[test]
    fn the_joint_target_is_consistent_with_the_kinematics() {
        let cfg = config();
        let kin = LegKinematics::new(&robot(), Leg::RF);
        let home = kin.foot_from_hip(&robot().home.q_rad);
        let t = cfg.file.start_s + 0.3;
        let target = gait_target(&cfg.gait, home, t);
        let (q, qd, qdd) = joint_target(&kin, &target).unwrap();
        assert!((kin.foot_from_hip(&q) - target.position).norm() < 1e-9);
        assert!((kin.jacobian(&q) * Vector3::from(qd) - target.velocity).norm() < 1e-9);
        // p̈ = J q̈ + J̇ q̇, checked along the trajectory.
        let h = 1e-5;
        let ahead = joint_target(&kin, &gait_target(&cfg.gait, home, t + h)).unwrap();
        let behind = joint_target(&kin, &gait_target(&cfg.gait, home, t - h)).unwrap();
        for (i, a) in qdd.iter().enumerate() {
            assert!(((ahead.1[i] - behind.1[i]) / (2.0 * h) - a).abs() < 1e-3);
        }
    }

    #[test]
    fn the_legs_not_under_test_hold_home_and_every_torque_is_within_the_limit() {
        let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
        let cfg = LegTestConfig::load(&root.join("configs/controllers/leg_vmc_vs_id.ron")).unwrap();
        let robot = robot();
        let (vmc_leg, id_leg) = (cfg.vmc_leg, cfg.id_leg);
        let mut node = LegTestNode::new(cfg, &robot);
        let q = std::array::from_fn(|i| robot.home.q_rad[i % JOINTS_PER_LEG]);
        let tau = node.torques(&q, &[0.0; shm_types::NUM_JOINTS], 0.3);
        for leg in Leg::ALL
            .into_iter()
            .filter(|l| *l != vmc_leg && *l != id_leg)
        {
            for j in 0..JOINTS_PER_LEG {
                assert_eq!(tau[shm_types::joint_index(leg, j)], 0.0, "{leg:?} at home");
            }
        }
        let limit = robot.joints.torque_limits_nm();
        assert!(
            tau.iter().zip(&limit).all(|(t, l)| t.abs() <= *l),
            "{tau:?}"
        );
        assert!(tau.iter().any(|t| *t != 0.0), "the legs under test act");
    }
}
