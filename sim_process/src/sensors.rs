//! What the robot's sensors read, from the ground truth of the tick: the same model whatever
//! simulates the world (rapier here, MuJoCo in `sim_mujoco`). Encoders, an IMU at the trunk
//! frame's origin (orientation, angular velocity and specific force in the trunk frame) and foot
//! force sensors, each with the scenario's Gaussian noise and biases, drawn from one seeded
//! stream in a fixed order.

use scenario::Scenario;
use shm_types::{GRAVITY_MPS2, GroundTruth, Imu, NUM_JOINTS, SensorSample};

use crate::noise::Noise;

/// The sensors of one run.
pub struct SensorModel {
    noise: Noise,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    /// Trunk reference-point velocity at the previous tick, world frame (for the accelerometer).
    prev_velocity: [f64; 3],
    acceleration: [f64; 3],
}

/// `v` rotated by the unit quaternion `q` (w, x, y, z).
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    // v + 2 w (u × v) + 2 u × (u × v)
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    std::array::from_fn(|i| v[i] + w * t[i] + ut[i])
}

/// The inverse rotation of `q`.
pub fn conjugate(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// The product `a b` of two quaternions (w, x, y, z).
fn multiply(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The rotation by the angle |e| about e (a rotation vector, rad).
fn from_rotation_vector(e: [f64; 3]) -> [f64; 4] {
    let angle = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    if angle == 0.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let s = (angle / 2.0).sin() / angle;
    [(angle / 2.0).cos(), e[0] * s, e[1] * s, e[2] * s]
}

impl SensorModel {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            noise: Noise::new(scenario.seed),
            gyro_bias: scenario.sensors.gyro_bias_rad_s,
            accel_bias: scenario.sensors.accel_bias_mps2,
            prev_velocity: [0.0; 3],
            acceleration: [0.0; 3],
        }
    }

    /// After a step of `dt_s`: the trunk's new reference-point velocity, world frame, m/s.
    pub fn stepped(&mut self, velocity_mps: [f64; 3], dt_s: f64) {
        self.acceleration =
            std::array::from_fn(|i| (velocity_mps[i] - self.prev_velocity[i]) / dt_s);
        self.prev_velocity = velocity_mps;
    }

    /// What the sensors read at the tick of `truth`, with `scenario`'s noise.
    pub fn read(&mut self, truth: &GroundTruth, scenario: &Scenario) -> SensorSample {
        let n = &scenario.sensors;
        let rot = truth.trunk_orientation_wxyz;
        let inv = conjugate(rot);
        let w_body = rotate(inv, truth.trunk_angular_velocity_rad_s);
        let a = self.acceleration;
        let a_body = rotate(inv, [a[0], a[1], a[2] + GRAVITY_MPS2]);
        let noisy_rot = if n.orientation_std_rad > 0.0 {
            let e = [
                self.noise.gauss(n.orientation_std_rad),
                self.noise.gauss(n.orientation_std_rad),
                self.noise.gauss(n.orientation_std_rad),
            ];
            multiply(rot, from_rotation_vector(e))
        } else {
            rot
        };
        let mut s = SensorSample {
            joints: truth.joints,
            imu: Imu {
                orientation_wxyz: noisy_rot,
                angular_velocity_rad_s: std::array::from_fn(|i| {
                    w_body[i] + self.gyro_bias[i] + self.noise.gauss(n.gyro_std_rad_s)
                }),
                linear_acceleration_mps2: std::array::from_fn(|i| {
                    a_body[i] + self.accel_bias[i] + self.noise.gauss(n.accel_std_mps2)
                }),
            },
            foot_force_n: std::array::from_fn(|i| {
                let f = truth.foot_normal_force_n[i];
                let normal = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
                (normal + self.noise.gauss(n.foot_force_std_n)).max(0.0)
            }),
            ..Default::default()
        };
        for k in 0..NUM_JOINTS {
            s.joints.position_rad[k] += self.noise.gauss(n.joint_position_std_rad);
            s.joints.velocity_rad_s[k] += self.noise.gauss(n.joint_velocity_std_rad_s);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quarter_turn_about_z_takes_x_to_y_and_its_conjugate_takes_it_back() {
        let h = std::f64::consts::FRAC_PI_4;
        let q = [h.cos(), 0.0, 0.0, h.sin()];
        let y = rotate(q, [1.0, 0.0, 0.0]);
        assert!((y[0]).abs() < 1e-12 && (y[1] - 1.0).abs() < 1e-12);
        let x = rotate(conjugate(q), y);
        assert!((x[0] - 1.0).abs() < 1e-12 && x[1].abs() < 1e-12);
        let qq = multiply(q, q);
        let minus_x = rotate(qq, [1.0, 0.0, 0.0]);
        assert!((minus_x[0] + 1.0).abs() < 1e-12);
        let r = from_rotation_vector([0.0, 0.0, 2.0 * h]);
        assert!((r[0] - q[0]).abs() < 1e-12 && (r[3] - q[3]).abs() < 1e-12);
    }
}
