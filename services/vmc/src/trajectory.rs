//! Velocity control of the swing leg: the Raibert foothold, eq. (22), and the cycloid swing
//! trajectory, eq. (23), with the late-touchdown descent of eq. (27).

use std::f64::consts::TAU;

/// Foothold offset along one axis, eq. (22): `½ v T_sp − k_v (v_d − v)`, m.
pub fn raibert(v_mps: f64, v_desired_mps: f64, stance_s: f64, k_v_s: f64) -> f64 {
    0.5 * v_mps * stance_s - k_v_s * (v_desired_mps - v_mps)
}

/// Position and velocity on the swing trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwingPoint {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
}

/// The cycloid of eq. (23) from `start` to `end` with lift `height_m` over `swing_s`, at time
/// `t_s` into the swing. Past the end the foot holds x, y and keeps descending at `k_sw_mps`
/// (eq. 27) until it touches down.
pub fn cycloid(
    start: [f64; 3],
    end: [f64; 3],
    height_m: f64,
    swing_s: f64,
    t_s: f64,
    k_sw_mps: f64,
) -> SwingPoint {
    if t_s >= swing_s {
        let late = t_s - swing_s;
        return SwingPoint {
            position: [end[0], end[1], end[2] - k_sw_mps * late],
            velocity: [0.0, 0.0, -k_sw_mps],
        };
    }
    let phi = TAU * t_s.max(0.0) / swing_s;
    let s = (phi - phi.sin()) / TAU;
    let ds = (1.0 - phi.cos()) / swing_s;
    let lift = height_m * (1.0 - phi.cos()) / 2.0;
    let dlift = height_m * std::f64::consts::PI * phi.sin() / swing_s;
    let mut p = [0.0; 3];
    let mut v = [0.0; 3];
    for i in 0..3 {
        p[i] = start[i] + (end[i] - start[i]) * s;
        v[i] = (end[i] - start[i]) * ds;
    }
    p[2] += lift;
    v[2] += dlift;
    SwingPoint {
        position: p,
        velocity: v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycloid_starts_and_ends_at_rest_and_peaks_at_the_lift_height() {
        let (a, b) = ([0.0, 0.1, -0.25], [0.08, 0.1, -0.25]);
        let p0 = cycloid(a, b, 0.06, 0.25, 0.0, 0.3);
        assert_eq!(p0.position, a);
        assert!(p0.velocity.iter().all(|v| v.abs() < 1e-12));
        let mid = cycloid(a, b, 0.06, 0.25, 0.125, 0.3);
        assert!((mid.position[2] - (-0.25 + 0.06)).abs() < 1e-12);
        assert!((mid.position[0] - 0.04).abs() < 1e-12);
        let end = cycloid(a, b, 0.06, 0.25, 0.25 - 1e-9, 0.3);
        assert!((end.position[0] - 0.08).abs() < 1e-6 && (end.position[2] + 0.25).abs() < 1e-6);
        // Eq. (27): past the end, keep going down.
        let late = cycloid(a, b, 0.06, 0.25, 0.35, 0.3);
        assert!((late.position[2] - (-0.25 - 0.03)).abs() < 1e-12);
    }

    #[test]
    fn cycloid_velocity_is_the_derivative_of_its_position() {
        let (a, b) = ([0.0, 0.0, -0.25], [0.1, -0.02, -0.24]);
        for k in 1..24 {
            let t = k as f64 * 0.01;
            let h = 1e-6;
            let p1 = cycloid(a, b, 0.06, 0.25, t + h, 0.3).position;
            let p0 = cycloid(a, b, 0.06, 0.25, t - h, 0.3).position;
            let v = cycloid(a, b, 0.06, 0.25, t, 0.3).velocity;
            for i in 0..3 {
                assert!(((p1[i] - p0[i]) / (2.0 * h) - v[i]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn raibert_shortens_the_step_when_slower_than_desired() {
        // At the desired speed the foot lands half a stance stride ahead.
        assert!((raibert(0.3, 0.3, 0.25, 0.05) - 0.0375).abs() < 1e-12);
        // Slower than desired: a shorter step lets the trunk tip forward and speed up.
        assert!(raibert(0.2, 0.3, 0.25, 0.05) < 0.5 * 0.2 * 0.25);
    }
}
