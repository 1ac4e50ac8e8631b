//! The whole-body VMC of §VI (Fig. 11): the state machine switches the legs between the stance
//! VMC with attitude control (eq. 20) and the swing VMC following the velocity control's cycloid
//! (eq. 8–9, 22–23); a four-leg stand VMC starts and stops the trot; the safe modes stay below.
//!
//! Frames: the stance and swing laws are written in the **heading frame** — world axes turned by
//! the trunk's yaw — relative to each leg's hip roll joint; forces are turned into the body frame
//! for τ = ±Jᵀ F, the leg Jacobian being in the body frame.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use robot_model::{Kinematics, RobotDescription};
use shm_types::{
    ControlMode, Gait, Leg, NUM_JOINTS, NUM_LEGS, PlanSample, StateEstimate, WireEnum,
};

use crate::config::{Gravity, VmcConfig};
use crate::gait::{MainState, StateMachine};
use crate::trajectory::{cycloid, raibert};

use shm_types::GRAVITY_MPS2;
/// Longest step of the controller's clock (a gap in estimates is not integrated as one step), s.
const MAX_DT_S: f64 = 0.01;

/// What the controller is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// Four-leg stand VMC (start-up squat/stand, and after a stop command).
    Stand,
    /// Trot under the state machine.
    Trot,
    /// Safe joint PD stand (fallback).
    SafeStand,
    /// Damping only (after a tilt beyond the limit).
    Damping,
}

/// The leg quantities of one cycle, in the heading frame relative to the hip roll joint.
#[derive(Clone, Copy, Debug)]
struct LegState {
    /// Foot relative to the hip, heading frame, m.
    foot: Vector3<f64>,
    /// Foot velocity relative to the hip, heading frame, m/s.
    foot_velocity: Vector3<f64>,
    /// Hip in the heading frame relative to the trunk origin, m.
    hip: Vector3<f64>,
    jacobian: Matrix3<f64>,
}

/// Trunk quantities of one cycle.
#[derive(Clone, Copy, Debug)]
struct Trunk {
    /// Body → world.
    body: UnitQuaternion<f64>,
    /// Heading (yaw only) → world.
    heading: Rotation3<f64>,
    roll: f64,
    pitch: f64,
    yaw: f64,
    /// Body angular velocity, rad/s.
    omega_body: Vector3<f64>,
    /// Yaw rate (world z), rad/s.
    yaw_rate: f64,
    /// Trunk velocity in the heading frame, m/s.
    velocity: Vector3<f64>,
    /// Trunk position, world, m.
    position: Vector3<f64>,
}

/// How a stance leg carries the trunk.
#[derive(Clone, Copy, Debug)]
struct Support {
    /// The commanded trunk height above the foot centres (the plan's height less the foot
    /// radius), m, before eq. (12)'s attitude terms.
    height_m: f64,
    /// The number of legs the trunk's weight is divided among (eq. 12–13, 24).
    share: f64,
    /// (k_Fx, k_Fy) of the virtual force adjustment, eq. (30).
    slope_ff: [f64; 2],
    /// The vertical damper acts on the hip's own vertical velocity, the roll rate's share ω_x y
    /// included (the four-leg stand, whose roll only the legs' heights hold: on the trunk's
    /// vertical velocity alone, the demo's stop rolled ±0.18 rad at 4 Hz and took 4 s to
    /// settle).
    roll_at_hips: bool,
}

/// The bottom controller.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: VmcConfig,
    kin: Kinematics,
    mass_kg: f64,
    /// The robot's centre of mass in the trunk frame, horizontal (x, y), m.
    com_xy_m: [f64; 2],
    foot_radius_m: f64,
    /// Each joint's torque limit (the robot's), N·m: the output saturates there, so no command
    /// is ever refused by the drives' gate.
    torque_limit_nm: [f64; NUM_JOINTS],
    home: [f64; NUM_JOINTS],
    phase: Phase,
    machine: StateMachine,
    /// Swing start (foot relative to hip, heading frame) of each leg.
    liftoff: [Vector3<f64>; NUM_LEGS],
    /// Where (world) a swing foot touched down early (eq. 27), until the pairs switch.
    touchdown: [Option<Vector3<f64>>; NUM_LEGS],
    /// Whether each swing foot has left the ground in this swing.
    lifted: [bool; NUM_LEGS],
    last_t: Option<f64>,
    /// Ramped commands: forward, lateral velocity (heading frame), yaw rate.
    v_cmd: [f64; 2],
    yaw_rate_cmd: f64,
    yaw_desired: f64,
    /// Reference position (world x, y): ∫ of the commanded velocity since the trot began.
    position_ref: [f64; 2],
    /// The current step's swing time T_sw, s: the plan's at its lift-off, kept to its end (a
    /// plan that shortens the swing mid-step would cut the cycloid short).
    step_swing_s: f64,
    /// The roll integral's torque per stance leg (eq. 15's Δτ1, ours), N·m, and the low-passed
    /// roll error it integrates, rad.
    roll_integral_nm: f64,
    roll_error_filtered_rad: f64,
    /// Stand after a trot: the legs that carried the trunk at the stop, whose eq. (15) fades.
    stand_roll_legs: [bool; NUM_LEGS],
    /// Stand: start height, start time.
    stand_from_m: f64,
    stand_t0: f64,
    /// Safe PD stand ramp start.
    pd_start: Option<([f64; NUM_JOINTS], f64)>,
    /// Filtered foot forces for eq. (25), N.
    foot_force_filtered: [f64; NUM_LEGS],
    /// Whether the start-up stand has begun.
    started: bool,
    /// Switches of the state machine by timeout (counted for the summary).
    pub timeouts: u64,
    /// Switches by touchdown.
    pub touchdowns: u64,
}

fn leg_q(q: &[f64; NUM_JOINTS], leg: Leg) -> [f64; 3] {
    let i = 3 * leg.index();
    [q[i], q[i + 1], q[i + 2]]
}

fn approach(current: f64, target: f64, max_step: f64) -> f64 {
    current + (target - current).clamp(-max_step, max_step)
}

impl Controller {
    pub fn new(cfg: VmcConfig, robot: &RobotDescription) -> Self {
        Self {
            kin: Kinematics::new(robot),
            mass_kg: robot.total_mass_kg(),
            com_xy_m: {
                let [x, y, _] = robot.centre_of_mass_m();
                [x, y]
            },
            foot_radius_m: robot.legs.foot_radius_m,
            torque_limit_nm: robot.joints.torque_limits_nm(),
            home: std::array::from_fn(|k| robot.home.q_rad[k % 3]),
            cfg,
            phase: Phase::Stand,
            machine: StateMachine::new(MainState::S2),
            liftoff: [Vector3::zeros(); NUM_LEGS],
            touchdown: [None; NUM_LEGS],
            lifted: [false; NUM_LEGS],
            last_t: None,
            v_cmd: [0.0; 2],
            yaw_rate_cmd: 0.0,
            yaw_desired: 0.0,
            position_ref: [0.0; 2],
            step_swing_s: 0.0,
            roll_integral_nm: 0.0,
            roll_error_filtered_rad: 0.0,
            stand_roll_legs: [false; NUM_LEGS],
            stand_from_m: 0.0,
            stand_t0: 0.0,
            pd_start: None,
            foot_force_filtered: [0.0; NUM_LEGS],
            started: false,
            timeouts: 0,
            touchdowns: 0,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The roll integral's torque per stance leg, N·m: built in a trot, held while a stand
    /// after it fades eq. (15) out, restarted from 0 by the next trot.
    pub fn roll_integral_nm(&self) -> f64 {
        self.roll_integral_nm
    }

    /// Main state of the trot's state machine.
    pub fn main_state(&self) -> MainState {
        self.machine.state
    }

    /// Switches to the safe joint PD stand (e.g. when the estimate is stale).
    pub fn enter_safe_stand(&mut self) {
        if self.phase != Phase::Damping && self.phase != Phase::SafeStand {
            self.phase = Phase::SafeStand;
            self.pd_start = None;
        }
    }

    /// Leaves the safe stand for the four-leg stand VMC (which stands up from where the legs are
    /// and trots again when the plan asks for it). Damping after a tilt is never left.
    pub fn leave_safe_stand(&mut self) {
        if self.phase == Phase::SafeStand {
            self.started = false;
            self.phase = Phase::Stand;
        }
    }

    fn trunk(estimate: &StateEstimate) -> Trunk {
        let [w, x, y, z] = estimate.orientation_wxyz;
        let body = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let [roll, pitch, yaw] = shm_types::roll_pitch_yaw(&estimate.orientation_wxyz);
        let heading = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let omega_body = Vector3::from(estimate.angular_velocity_rad_s);
        let omega_world = body * omega_body;
        Trunk {
            body,
            heading,
            roll,
            pitch,
            yaw,
            omega_body,
            yaw_rate: omega_world.z,
            velocity: heading.inverse() * Vector3::from(estimate.linear_velocity_mps),
            position: Vector3::from(estimate.position_m),
        }
    }

    fn legs(&self, estimate: &StateEstimate, trunk: &Trunk) -> [LegState; NUM_LEGS] {
        let to_heading = trunk.heading.inverse() * trunk.body;
        Leg::ALL.map(|leg| {
            let k = self.kin.leg(leg);
            let q = leg_q(&estimate.joints.position_rad, leg);
            let qd = Vector3::from(leg_q(&estimate.joints.velocity_rad_s, leg));
            let jacobian = k.jacobian(&q);
            LegState {
                foot: to_heading * k.foot_from_hip(&q),
                foot_velocity: to_heading * (jacobian * qd),
                hip: to_heading * k.hip_m,
                jacobian,
            }
        })
    }

    /// Joint torques for one estimate and the latched plan.
    pub fn update(
        &mut self,
        estimate: &StateEstimate,
        plan: Option<&PlanSample>,
    ) -> (ControlMode, [f64; NUM_JOINTS]) {
        let t = estimate.header.sim_time_s;
        let dt = self.last_t.map_or(0.0, |l| (t - l).clamp(0.0, MAX_DT_S));
        self.last_t = Some(t);
        let trunk = Self::trunk(estimate);
        if trunk.roll.abs() > self.cfg.tilt_limit_rad || trunk.pitch.abs() > self.cfg.tilt_limit_rad
        {
            self.phase = Phase::Damping;
        }
        match self.phase {
            Phase::Damping => {
                return (
                    ControlMode::Damping,
                    self.damping(&estimate.joints.velocity_rad_s),
                );
            }
            Phase::SafeStand => return (ControlMode::PdStand, self.pd_stand(estimate)),
            _ => {}
        }
        let Some(plan) = plan else {
            // No plan yet: hold the posture safely.
            return (ControlMode::PdStand, self.pd_stand(estimate));
        };
        self.filter_foot_forces(&estimate.foot_force_n, dt);
        let legs = self.legs(estimate, &trunk);
        let contact = estimate.contact.map(|c| c != 0);
        let z_leg = plan.height_m - self.foot_radius_m;
        let want_trot = Gait::from_wire(plan.gait) == Some(Gait::Trot);

        if !self.started {
            self.started = true;
            let foot_x_m = legs.map(|l| l.foot.x);
            match joined_trot(want_trot, &contact, &foot_x_m) {
                // Started (or restarted) under a robot that is trotting: join its gait with the
                // diagonal that is in the air as the swing pair, rather than stand on two legs.
                Some(state) => {
                    self.v_cmd = [trunk.velocity.x, trunk.velocity.y];
                    self.begin_trot(&trunk, &legs);
                    self.machine = StateMachine::new(state);
                    for leg in state.swing_legs() {
                        self.liftoff[leg.index()] = legs[leg.index()].foot;
                    }
                }
                None => self.begin_stand(&trunk, &legs, t),
            }
        }
        // Commands ramp towards the plan (in stand, towards zero).
        let (vx, vy, wz) = if self.phase == Phase::Trot && want_trot {
            (plan.forward_mps, plan.lateral_mps, plan.yaw_rate_rad_s)
        } else {
            (0.0, 0.0, 0.0)
        };
        let a = self.cfg.accel_limit_mps2 * dt;
        self.v_cmd = [
            approach(self.v_cmd[0], vx, a),
            approach(self.v_cmd[1], vy, a),
        ];
        self.yaw_rate_cmd = approach(self.yaw_rate_cmd, wz, self.cfg.yaw_accel_limit_rad_s2 * dt);
        if self.phase == Phase::Trot && plan.yaw_absolute == 1 {
            // Path following: the planner gives the heading (γ_td = γ_tp, eq. 33); a jump in it
            // (a path starting at an angle) is caught up at a bounded rate.
            let step = (self.yaw_rate_cmd.abs() + self.cfg.yaw_catch_up_rad_s) * dt;
            self.yaw_desired += wrap(plan.yaw_rad - self.yaw_desired).clamp(-step, step);
        } else {
            self.yaw_desired += self.yaw_rate_cmd * dt;
        }
        let (s_yaw, c_yaw) = self.yaw_desired.sin_cos();
        self.position_ref[0] += (c_yaw * self.v_cmd[0] - s_yaw * self.v_cmd[1]) * dt;
        self.position_ref[1] += (s_yaw * self.v_cmd[0] + c_yaw * self.v_cmd[1]) * dt;
        // Anti-windup: the reference waits for a robot that cannot follow.
        let limit = self.cfg.stance.position_error_limit_m;
        for (r, p) in self
            .position_ref
            .iter_mut()
            .zip([trunk.position.x, trunk.position.y])
        {
            *r = p + (*r - p).clamp(-limit, limit);
        }

        match self.phase {
            Phase::Stand => {
                let ramp_done = t - self.stand_t0 >= self.cfg.stand_ramp_s;
                if want_trot && ramp_done {
                    self.begin_trot(&trunk, &legs);
                } else {
                    let s = if self.cfg.stand_ramp_s > 0.0 {
                        ((t - self.stand_t0) / self.cfg.stand_ramp_s).clamp(0.0, 1.0)
                    } else {
                        1.0
                    };
                    let z_d = self.stand_from_m + s * (z_leg - self.stand_from_m);
                    return (ControlMode::Vmc, self.stand_torques(&trunk, &legs, z_d, t));
                }
            }
            Phase::Trot => {}
            Phase::SafeStand | Phase::Damping => unreachable!("returned above"),
        }

        // Trot.
        let r = &self.cfg.roll;
        let alpha = low_pass_weight(r.integral_cutoff_hz, dt);
        self.roll_error_filtered_rad += alpha * ((0.0 - trunk.roll) - self.roll_error_filtered_rad);
        let k_i = r.k_i_at(self.v_cmd[0].hypot(self.v_cmd[1]));
        self.roll_integral_nm = (self.roll_integral_nm + k_i * self.roll_error_filtered_rad * dt)
            .clamp(-r.integral_limit_nm, r.integral_limit_nm);
        if self.step_swing_s <= 0.0 {
            self.step_swing_s = plan.swing_s;
        }
        if let Some(switch) = self.machine.advance(
            dt,
            &contact,
            self.step_swing_s,
            self.cfg.touchdown_min_fraction,
            self.cfg.touchdown_timeout_s,
        ) {
            match switch {
                crate::gait::Switch::Touchdown => self.touchdowns += 1,
                crate::gait::Switch::Timeout => self.timeouts += 1,
            }
            if !want_trot && self.v_cmd == [0.0, 0.0] {
                // The pair that carried the trunk is the new state's swing pair.
                let carried = self.machine.state.swing_legs();
                self.begin_stand(&trunk, &legs, t);
                self.stand_roll_legs = Leg::ALL.map(|l| carried.contains(&l));
                self.stand_from_m = z_leg;
                return (
                    ControlMode::Vmc,
                    self.stand_torques(&trunk, &legs, z_leg, t),
                );
            }
            for leg in self.machine.state.swing_legs() {
                self.liftoff[leg.index()] = legs[leg.index()].foot;
            }
            self.step_swing_s = plan.swing_s;
            self.touchdown = [None; NUM_LEGS];
            self.lifted = [false; NUM_LEGS];
        }
        let mut tau = [0.0; NUM_JOINTS];
        for leg in Leg::ALL {
            let l = &legs[leg.index()];
            let t_leg = if self.machine.state.is_stance(leg) {
                let support = Support {
                    height_m: z_leg,
                    share: 2.0,
                    slope_ff: [plan.k_fx, plan.k_fy],
                    roll_at_hips: false,
                };
                self.stance_leg(leg, l, &trunk, support)
            } else {
                // Exploratory gait, eq. (27): a swing foot that touches down early stays there.
                let i = leg.index();
                let early =
                    self.machine.phase_s >= self.cfg.touchdown_min_fraction * self.step_swing_s;
                // Only a foot that has left the ground can touch down.
                self.lifted[i] |= !contact[i];
                if plan.exploratory == 1
                    && contact[i]
                    && early
                    && self.lifted[i]
                    && self.touchdown[i].is_none()
                {
                    // Remember the landing point in the world.
                    self.touchdown[i] = Some(trunk.position + trunk.heading * (l.hip + l.foot));
                }
                self.swing_leg(leg, l, &trunk, plan)
            };
            for (j, t) in t_leg.iter().enumerate() {
                let k = 3 * leg.index() + j;
                tau[k] = self.saturate(k, *t);
            }
        }
        (ControlMode::Vmc, tau)
    }

    fn begin_stand(&mut self, trunk: &Trunk, legs: &[LegState; NUM_LEGS], t: f64) {
        self.phase = Phase::Stand;
        self.position_ref = [trunk.position.x, trunk.position.y];
        self.stand_from_m = legs.iter().map(|l| -l.foot.z).sum::<f64>() / NUM_LEGS as f64;
        self.stand_t0 = t;
        self.yaw_desired = trunk.yaw;
        // No fade of eq. (15) unless the caller, stopping a trot, names the legs that carried
        // the trunk; the roll integral is kept for that fade and restarts with the next trot.
        self.stand_roll_legs = [false; NUM_LEGS];
    }

    fn begin_trot(&mut self, trunk: &Trunk, legs: &[LegState; NUM_LEGS]) {
        self.phase = Phase::Trot;
        // Taken from the next plan seen.
        self.step_swing_s = 0.0;
        self.roll_integral_nm = 0.0;
        self.roll_error_filtered_rad = 0.0;
        self.position_ref = [trunk.position.x, trunk.position.y];
        self.machine = StateMachine::new(MainState::S2);
        self.yaw_desired = trunk.yaw;
        for leg in self.machine.state.swing_legs() {
            self.liftoff[leg.index()] = legs[leg.index()].foot;
        }
    }

    /// A hip's velocity and desired velocity in the heading frame: the trunk's plus ω × r, so a
    /// yaw rate is followed by the legs too.
    fn hip_velocities(&self, l: &LegState, trunk: &Trunk) -> (Vector3<f64>, Vector3<f64>) {
        let hip_v =
            trunk.velocity + Vector3::new(-trunk.yaw_rate * l.hip.y, trunk.yaw_rate * l.hip.x, 0.0);
        let hip_v_d = Vector3::new(
            self.v_cmd[0] - self.yaw_rate_cmd * l.hip.y,
            self.v_cmd[1] + self.yaw_rate_cmd * l.hip.x,
            0.0,
        );
        (hip_v, hip_v_d)
    }

    /// Stance-phase VMC of one leg with attitude control, eq. (20): returns τ = −Jᵀ F − Δτ1,
    /// the leg carrying the trunk as `support` says.
    fn stance_force(
        &self,
        leg: Leg,
        l: &LegState,
        trunk: &Trunk,
        support: Support,
    ) -> Vector3<f64> {
        let Support {
            height_m: z_leg,
            share,
            slope_ff,
            roll_at_hips,
        } = support;
        let c = &self.cfg;
        let s = &c.stance;
        // Pitch through the hip heights, eq. (16): front hips up when the nose dips (β > 0).
        let beta_err = 0.0 - trunk.pitch;
        let beta_rate_err = 0.0 - trunk.omega_body.y;
        let dz = c.pitch.k_beta_m * beta_err.sin() + c.pitch.d_beta_m_s * beta_rate_err;
        let mut z_d = z_leg - leg.fore_aft_sign() * dz;
        if roll_at_hips {
            // The four-leg stand's roll through the hip heights, as eq. (16) does the pitch
            // (ours): left hips down when the left side is up (α > 0).
            z_d -= leg.side_sign() * c.stand_roll_m * trunk.roll.sin();
        }
        let z = -l.foot.z;
        // Yaw through opposite forward forces, eq. (18)–(19): right legs push forward for +yaw.
        let mu = -leg.side_sign();
        let yaw_term = c.yaw.k_gamma_n_rad * wrap(self.yaw_desired - trunk.yaw)
            + c.yaw.d_gamma_ns_rad * (self.yaw_rate_cmd - trunk.yaw_rate);

        let (hip_v, hip_v_d) = self.hip_velocities(l, trunk);
        // Position along the commanded motion, heading frame (k_x^sp, k_y^sp of eq. 20).
        let e = trunk.heading.inverse()
            * Vector3::new(
                self.position_ref[0] - trunk.position.x,
                self.position_ref[1] - trunk.position.y,
                0.0,
            );
        let gravity = match c.gravity {
            Gravity::MassShare => self.mass_kg * GRAVITY_MPS2 / share,
            Gravity::FootForce { .. } => self.foot_force_filtered[leg.index()],
        };
        // Virtual force adjustment, eq. (30): −k_Fx m g sin β and +k_Fy m g sin α, shared by
        // the stance legs.
        let weight = self.mass_kg * GRAVITY_MPS2 / share;
        let fx_slope = -slope_ff[0] * weight * trunk.pitch.sin();
        let fy_slope = slope_ff[1] * weight * trunk.roll.sin();
        let hip_vz = if roll_at_hips {
            trunk.velocity.z + trunk.omega_body.x * l.hip.y
        } else {
            trunk.velocity.z
        };
        Vector3::new(
            s.k_x_n_m * e.x + s.d_x_ns_m * (hip_v_d.x - hip_v.x) + mu * yaw_term + fx_slope,
            s.k_y_n_m * e.y + s.d_y_ns_m * (hip_v_d.y - hip_v.y) + fy_slope,
            s.k_z_n_m * (z_d - z) + s.d_z_ns_m * (0.0 - hip_vz) + gravity,
        )
    }

    /// τ = −Jᵀ F (eq. 11) plus the roll control of eq. (15) on the hip roll joint, weighted by
    /// `roll_weight` (1 in the trot's stance, fading to 0 in a stand after it).
    fn stance_torques(
        &self,
        l: &LegState,
        trunk: &Trunk,
        force_heading: Vector3<f64>,
        roll_weight: f64,
    ) -> [f64; 3] {
        let force_body = trunk.body.inverse() * (trunk.heading * force_heading);
        let tau = -(l.jacobian.transpose() * force_body);
        if roll_weight <= 0.0 {
            return [tau.x, tau.y, tau.z];
        }
        // −Δτ1 with Δτ1 = k_α (α_d − α) + d_α (α̇_d − α̇), plus the bounded integral (ours).
        let c = &self.cfg.roll;
        let d_tau1 = c.k_alpha_nm_rad * (0.0 - trunk.roll)
            + c.d_alpha_nms_rad * (0.0 - trunk.omega_body.x)
            + self.roll_integral_nm;
        [tau.x - roll_weight * d_tau1, tau.y, tau.z]
    }

    fn stance_leg(&self, leg: Leg, l: &LegState, trunk: &Trunk, support: Support) -> [f64; 3] {
        let f = self.stance_force(leg, l, trunk, support);
        self.stance_torques(l, trunk, f, 1.0)
    }

    /// Four-leg stand: every leg in stance VMC sharing the weight by four; x, y held at the
    /// reference by the k_x^sp, k_y^sp springs. After a trot, eq. (15) on the two legs that
    /// carried the trunk fades out over `stand_roll_fade_s` from the stop (`t_s`).
    fn stand_torques(
        &self,
        trunk: &Trunk,
        legs: &[LegState; NUM_LEGS],
        z_leg: f64,
        t_s: f64,
    ) -> [f64; NUM_JOINTS] {
        let fade = if self.cfg.stand_roll_fade_s > 0.0 {
            (1.0 - (t_s - self.stand_t0) / self.cfg.stand_roll_fade_s).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let roll_weight = self
            .stand_roll_legs
            .map(|carried| if carried { fade } else { 0.0 });
        let mut tau = [0.0; NUM_JOINTS];
        for leg in Leg::ALL {
            let l = &legs[leg.index()];
            let support = Support {
                height_m: z_leg,
                share: NUM_LEGS as f64,
                slope_ff: [0.0; 2],
                roll_at_hips: true,
            };
            let f = self.stance_force(leg, l, trunk, support);
            // Four legs on the ground hold the roll through their heights; the hip-roll torque
            // of eq. (15) is for the two-leg stance of the trot (with four legs it pushes all
            // feet sideways together and drives the trunk over).
            let t = self.stance_torques(l, trunk, f, roll_weight[leg.index()]);
            for (j, t) in t.iter().enumerate() {
                let k = 3 * leg.index() + j;
                tau[k] = self.saturate(k, *t);
            }
        }
        tau
    }

    /// Swing-phase VMC of one leg, eq. (8)–(9), along the cycloid (23) to the Raibert foothold (22).
    fn swing_leg(&self, leg: Leg, l: &LegState, trunk: &Trunk, plan: &PlanSample) -> [f64; 3] {
        let c = &self.cfg;
        let (hip_v, hip_v_d) = self.hip_velocities(l, trunk);
        let offset = self.kin.leg(leg).offset_m;
        // Raibert foothold, eq. (22), with the attitude adjustment of eq. (29), shifted by the
        // robot's centre of mass (ours): the support lines of a trot are the diagonals, and a
        // centre of mass beside them tips the trunk about them, which the stance legs cannot
        // resist (measured: the A1's 0.8 mm lateral offset leaned it by −0.012 rad in a trot in
        // place, and drifted it 11 mm sideways in 18 s).
        let end = [
            raibert(hip_v.x, hip_v_d.x, plan.stance_s, c.foothold.k_vx_s)
                + plan.foothold_offset_m[0]
                + self.com_xy_m[0],
            offset
                + raibert(hip_v.y, hip_v_d.y, plan.stance_s, c.foothold.k_vy_s)
                + plan.foothold_offset_m[1]
                + self.com_xy_m[1],
            -(plan.height_m - self.foot_radius_m),
        ];
        let start = self.liftoff[leg.index()];
        if let Some(at_world) = self.touchdown[leg.index()] {
            // Eq. (27): the swing ended on an early touchdown. The rest of the trajectory is not
            // executed: the foot is held where it landed, in the world, until the switch.
            let target = trunk.heading.inverse() * (at_world - trunk.position) - l.hip;
            let k = &c.swing.k_n_m;
            let d = &c.swing.d_ns_m;
            let f = Vector3::new(
                k[0] * (target.x - l.foot.x) + d[0] * (-hip_v.x - l.foot_velocity.x),
                k[1] * (target.y - l.foot.y) + d[1] * (-hip_v.y - l.foot_velocity.y),
                k[2] * (target.z - l.foot.z) - c.swing.touchdown_press_n,
            );
            let force_body = trunk.body.inverse() * (trunk.heading * f);
            let tau = l.jacobian.transpose() * force_body;
            return [tau.x, tau.y, tau.z];
        }
        let p = cycloid(
            [start.x, start.y, start.z],
            end,
            plan.step_height_m,
            self.step_swing_s,
            self.machine.phase_s,
            plan.k_sw_mps,
        );
        let k = &c.swing.k_n_m;
        let d = &c.swing.d_ns_m;
        let f = Vector3::new(
            k[0] * (p.position[0] - l.foot.x) + d[0] * (p.velocity[0] - l.foot_velocity.x),
            k[1] * (p.position[1] - l.foot.y) + d[1] * (p.velocity[1] - l.foot_velocity.y),
            k[2] * (p.position[2] - l.foot.z)
                + d[2] * (p.velocity[2] - l.foot_velocity.z)
                + c.swing.weight_ff_n,
        );
        let force_body = trunk.body.inverse() * (trunk.heading * f);
        let tau = l.jacobian.transpose() * force_body;
        [tau.x, tau.y, tau.z]
    }

    fn filter_foot_forces(&mut self, force: &[f64; NUM_LEGS], dt: f64) {
        if let Gravity::FootForce { cutoff_hz } = self.cfg.gravity {
            let alpha = low_pass_weight(cutoff_hz, dt);
            for (f, m) in self.foot_force_filtered.iter_mut().zip(force) {
                *f += alpha * (m - *f);
            }
        }
    }

    /// Safe joint PD stand towards the home posture, ramped from where it started.
    fn pd_stand(&mut self, estimate: &StateEstimate) -> [f64; NUM_JOINTS] {
        let q = estimate.joints.position_rad;
        let qd = estimate.joints.velocity_rad_s;
        let t = estimate.header.sim_time_s;
        let (q0, t0) = *self.pd_start.get_or_insert((q, t));
        let s = if self.cfg.stand_pd_ramp_s > 0.0 {
            ((t - t0) / self.cfg.stand_pd_ramp_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let g = &self.cfg.safe_stand;
        std::array::from_fn(|k| {
            let target = q0[k] + s * (self.home[k] - q0[k]);
            self.saturate(k, g.kp_nm_rad * (target - q[k]) - g.kd_nms_rad * qd[k])
        })
    }

    /// Damping only: τ = −kd q̇.
    pub fn damping(&self, qd: &[f64; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|k| self.saturate(k, -self.cfg.damping.kd_nms_rad * qd[k]))
    }

    /// Torque saturation of joint `k` at its limit; a non-finite value becomes 0.
    fn saturate(&self, k: usize, tau: f64) -> f64 {
        if tau.is_finite() {
            let limit = self.torque_limit_nm[k];
            tau.clamp(-limit, limit)
        } else {
            0.0
        }
    }
}

/// The weight of a new sample in a first-order low-pass at `cutoff_hz` over a step of `dt_s`.
fn low_pass_weight(cutoff_hz: f64, dt_s: f64) -> f64 {
    1.0 - (-std::f64::consts::TAU * cutoff_hz * dt_s).exp()
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The trot state to join when the controller starts under a trotting robot (the plan asks for
/// a trot): the diagonal in the air is the swing pair; in double support, the diagonal whose feet
/// are further behind their hips (`foot_x_m`, heading frame) — the pair the trot lifts next. None:
/// start from the four-leg stand (a stand planned, or fewer feet down than a diagonal). Standing
/// up in double support instead made a lockstep kill-and-restart run fall in 2 of 9 runs (a
/// four-leg stand entered at 0.3 m/s rolls the robot over); the realtime fault run that once fell
/// after joining in double support had the estimator's prediction bug (ARCHITECTURE.md).
pub fn joined_trot(
    want_trot: bool,
    contact: &[bool; NUM_LEGS],
    foot_x_m: &[f64; NUM_LEGS],
) -> Option<MainState> {
    if !want_trot {
        return None;
    }
    // This state's swing pair is (partly) in the air while its stance pair carries the robot.
    let fits = |state: MainState| {
        let swing = state.swing_legs();
        let stance = state.other().swing_legs();
        swing.iter().any(|l| !contact[l.index()]) && stance.iter().all(|l| contact[l.index()])
    };
    let states = [MainState::S2, MainState::S2Prime];
    if let Some(s) = states.into_iter().find(|s| fits(*s)) {
        return Some(s);
    }
    if !contact.iter().all(|c| *c) {
        return None;
    }
    let behind = |s: MainState| {
        s.swing_legs()
            .iter()
            .map(|l| foot_x_m[l.index()])
            .sum::<f64>()
    };
    states
        .into_iter()
        .min_by(|a, b| behind(*a).total_cmp(&behind(*b)))
}

#[cfg(test)]
mod join_tests {
    use super::*;

    #[test]
    fn a_restarted_controller_joins_the_diagonal_in_the_air() {
        // LF and RH in the air: S2 (LF, RH swing).
        let x = [0.0; 4];
        assert_eq!(
            joined_trot(true, &[true, false, false, true], &x),
            Some(MainState::S2)
        );
        assert_eq!(
            joined_trot(true, &[false, true, true, true], &x),
            Some(MainState::S2Prime)
        );
        // Four feet down: the pair further behind (RF, LH here) lifts next.
        let x = [-0.05, 0.04, 0.05, -0.04];
        assert_eq!(joined_trot(true, &[true; 4], &x), Some(MainState::S2Prime));
        // A stand planned, or fewer feet down than a diagonal: the four-leg stand.
        assert_eq!(joined_trot(false, &[true, false, false, true], &x), None);
        assert_eq!(joined_trot(true, &[true, false, false, false], &x), None);
    }
}
