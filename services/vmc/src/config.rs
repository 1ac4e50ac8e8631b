//! `configs/controllers/vmc.ron`: every gain, named with the paper's symbol and equation.

use std::path::Path;

use config_io::{ConfigError, Invalid, Validate, check};
use serde::Deserialize;

/// Stance-phase virtual spring-damper per stance leg, eq. (10)/(20).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StanceGains {
    /// k_x^sp, N/m: spring on the forward position along the commanded motion (the paper sets
    /// it to 0; with it, velocity biases do not add up to drift).
    pub k_x_n_m: f64,
    /// k_y^sp, N/m: the same, lateral.
    pub k_y_n_m: f64,
    /// Largest position error the springs act on, m (the reference is pulled along beyond it).
    pub position_error_limit_m: f64,
    /// k_z^sp, N/m.
    pub k_z_n_m: f64,
    /// d_x^sp, N·s/m.
    pub d_x_ns_m: f64,
    /// d_y^sp, N·s/m.
    pub d_y_ns_m: f64,
    /// d_z^sp, N·s/m.
    pub d_z_ns_m: f64,
}

/// Gravity compensation of the stance legs.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum Gravity {
    /// Eq. (24): ΔF_z = m g / (number of stance legs).
    MassShare,
    /// Eq. (25): ΔF_z = the leg's measured foot force, low-pass filtered.
    FootForce { cutoff_hz: f64 },
}

/// Roll control, eq. (15), per stance leg.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RollGains {
    /// k_α, N·m/rad.
    pub k_alpha_nm_rad: f64,
    /// d_α, N·m·s/rad.
    pub d_alpha_nms_rad: f64,
    /// Integral gain on the roll error at rest (ours), N·m/(rad·s): a sustained roll moment (a
    /// lateral trot, a fast one) leaves no standing lean. The integral restarts with every gait.
    pub k_i_alpha_nm_rad_s: f64,
    /// The integral gain at a speed; between rest and it, interpolated on the commanded speed.
    pub integral_at_speed: IntegralAtSpeed,
    /// The integral's torque is held within ±this, N·m.
    pub integral_limit_nm: f64,
    /// The integral takes the roll error low-passed at this frequency, Hz: the lean, not the
    /// trot's own roll sway from one diagonal to the other.
    pub integral_cutoff_hz: f64,
}

/// The roll integral's gain at one commanded speed.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IntegralAtSpeed {
    pub speed_mps: f64,
    pub k_i_alpha_nm_rad_s: f64,
}

impl RollGains {
    /// The integral gain at the commanded horizontal speed `speed_mps`, N·m/(rad·s).
    pub fn k_i_at(&self, speed_mps: f64) -> f64 {
        let fast = &self.integral_at_speed;
        let s = (speed_mps / fast.speed_mps).clamp(0.0, 1.0);
        self.k_i_alpha_nm_rad_s + s * (fast.k_i_alpha_nm_rad_s - self.k_i_alpha_nm_rad_s)
    }
}

/// Pitch control through the stance hip heights, eq. (16).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PitchGains {
    /// k_β, m (initially L/2).
    pub k_beta_m: f64,
    /// d_β, m·s.
    pub d_beta_m_s: f64,
}

/// Yaw control, eq. (19).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct YawGains {
    /// k_γ = K_γ / W, N/rad.
    pub k_gamma_n_rad: f64,
    /// d_γ = D_γ / W, N·s/rad.
    pub d_gamma_ns_rad: f64,
}

/// Swing-phase virtual spring-damper on the foot, eq. (8).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SwingGains {
    /// (k_x^sw, k_y^sw, k_z^sw), N/m.
    pub k_n_m: [f64; 3],
    /// (d_x^sw, d_y^sw, d_z^sw), N·s/m.
    pub d_ns_m: [f64; 3],
    /// Upward feed-forward on the swing foot for the leg's own weight, N.
    pub weight_ff_n: f64,
    /// Downward press of a swing foot that touched down early (eq. 27), N.
    pub touchdown_press_n: f64,
}

/// Raibert foothold gains, eq. (22).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FootholdGains {
    /// k_vx, s.
    pub k_vx_s: f64,
    /// k_vy, s.
    pub k_vy_s: f64,
}

/// Joint PD gains.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PdGains {
    pub kp_nm_rad: f64,
    pub kd_nms_rad: f64,
}

/// Damping gain.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DampingGains {
    pub kd_nms_rad: f64,
}

/// The whole file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VmcConfig {
    pub stance: StanceGains,
    pub gravity: Gravity,
    pub roll: RollGains,
    pub pitch: PitchGains,
    pub yaw: YawGains,
    pub swing: SwingGains,
    pub foothold: FootholdGains,
    pub touchdown_min_fraction: f64,
    pub touchdown_timeout_s: f64,
    pub stand_ramp_s: f64,
    /// After a trot, eq. (15) on the two legs that carried the trunk fades out over this, s.
    pub stand_roll_fade_s: f64,
    /// The four-leg stand's roll gain through the hip heights (as k_β of eq. 16), m.
    pub stand_roll_m: f64,
    pub accel_limit_mps2: f64,
    pub yaw_accel_limit_rad_s2: f64,
    /// Rate at which a jump of the planner's desired heading is caught up, rad/s.
    pub yaw_catch_up_rad_s: f64,
    pub safe_stand: PdGains,
    /// Time over which the safe PD stand moves from its start posture to home, s.
    pub stand_pd_ramp_s: f64,
    pub damping: DampingGains,
    pub tilt_limit_rad: f64,
    /// A plan older than its validity is held this long, then the robot stops and stands, s.
    pub stale_plan_hold_s: f64,
}

impl VmcConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        config_io::load(path)
    }
}

/// The largest gain of the file in its own unit (N/m, N·s/m, N·m/rad, …): a leg's stiffness of
/// 1e6 N/m is far beyond any motor's; the A1's largest is 2 000.
pub const MAX_GAIN: f64 = 1e6;
/// The longest ramp, fade, hold or timeout, s.
pub const MAX_TIME_S: f64 = 60.0;
/// The fastest filter, Hz (the sim's tick rate).
pub const MAX_RATE_HZ: f64 = 1_000.0;
/// The largest force of a feed-forward or press, N.
pub const MAX_FORCE_N: f64 = 1e4;

impl Validate for VmcConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let gain = |f: &str, v: f64| check::within(f, v, 0.0, MAX_GAIN);
        let time = |f: &str, v: f64| check::within(f, v, 0.0, MAX_TIME_S);
        let s = &self.stance;
        gain("stance.k_x_n_m", s.k_x_n_m)?;
        gain("stance.k_y_n_m", s.k_y_n_m)?;
        check::up_to(
            "stance.position_error_limit_m",
            s.position_error_limit_m,
            10.0,
        )?;
        gain("stance.k_z_n_m", s.k_z_n_m)?;
        gain("stance.d_x_ns_m", s.d_x_ns_m)?;
        gain("stance.d_y_ns_m", s.d_y_ns_m)?;
        gain("stance.d_z_ns_m", s.d_z_ns_m)?;
        if let Gravity::FootForce { cutoff_hz } = self.gravity {
            check::up_to("gravity.cutoff_hz", cutoff_hz, MAX_RATE_HZ)?;
        }
        gain("roll.k_alpha_nm_rad", self.roll.k_alpha_nm_rad)?;
        gain("roll.d_alpha_nms_rad", self.roll.d_alpha_nms_rad)?;
        gain("roll.k_i_alpha_nm_rad_s", self.roll.k_i_alpha_nm_rad_s)?;
        let fast = &self.roll.integral_at_speed;
        check::up_to("roll.integral_at_speed.speed_mps", fast.speed_mps, 20.0)?;
        gain(
            "roll.integral_at_speed.k_i_alpha_nm_rad_s",
            fast.k_i_alpha_nm_rad_s,
        )?;
        check::within(
            "roll.integral_limit_nm",
            self.roll.integral_limit_nm,
            0.0,
            MAX_FORCE_N,
        )?;
        check::up_to(
            "roll.integral_cutoff_hz",
            self.roll.integral_cutoff_hz,
            MAX_RATE_HZ,
        )?;
        gain("pitch.k_beta_m", self.pitch.k_beta_m)?;
        gain("pitch.d_beta_m_s", self.pitch.d_beta_m_s)?;
        gain("yaw.k_gamma_n_rad", self.yaw.k_gamma_n_rad)?;
        gain("yaw.d_gamma_ns_rad", self.yaw.d_gamma_ns_rad)?;
        for i in 0..3 {
            gain(&format!("swing.k_n_m[{i}]"), self.swing.k_n_m[i])?;
            gain(&format!("swing.d_ns_m[{i}]"), self.swing.d_ns_m[i])?;
        }
        check::within(
            "swing.weight_ff_n",
            self.swing.weight_ff_n,
            -MAX_FORCE_N,
            MAX_FORCE_N,
        )?;
        check::within(
            "swing.touchdown_press_n",
            self.swing.touchdown_press_n,
            0.0,
            MAX_FORCE_N,
        )?;
        check::within("foothold.k_vx_s", self.foothold.k_vx_s, -10.0, 10.0)?;
        check::within("foothold.k_vy_s", self.foothold.k_vy_s, -10.0, 10.0)?;
        check::within(
            "touchdown_min_fraction",
            self.touchdown_min_fraction,
            0.0,
            1.0,
        )?;
        check::up_to("touchdown_timeout_s", self.touchdown_timeout_s, MAX_TIME_S)?;
        time("stand_ramp_s", self.stand_ramp_s)?;
        time("stand_roll_fade_s", self.stand_roll_fade_s)?;
        gain("stand_roll_m", self.stand_roll_m)?;
        check::up_to("accel_limit_mps2", self.accel_limit_mps2, 1e3)?;
        check::up_to("yaw_accel_limit_rad_s2", self.yaw_accel_limit_rad_s2, 1e3)?;
        check::up_to("yaw_catch_up_rad_s", self.yaw_catch_up_rad_s, 1e3)?;
        check::up_to("safe_stand.kp_nm_rad", self.safe_stand.kp_nm_rad, MAX_GAIN)?;
        gain("safe_stand.kd_nms_rad", self.safe_stand.kd_nms_rad)?;
        time("stand_pd_ramp_s", self.stand_pd_ramp_s)?;
        gain("damping.kd_nms_rad", self.damping.kd_nms_rad)?;
        time("stale_plan_hold_s", self.stale_plan_hold_s)?;
        check::up_to("tilt_limit_rad", self.tilt_limit_rad, std::f64::consts::PI)
    }
}
