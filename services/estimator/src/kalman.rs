//! The linear Kalman filter of the trunk position and velocity, the standard of quadruped
//! stacks: state = trunk position, trunk velocity (world) and the four foot positions (world);
//! prediction from the IMU's acceleration; the stance feet's kinematics are the measurements —
//! the paper's "back-calculation of foot position" (§III-B-4) fused with the IMU.

use nalgebra::{SMatrix, SVector, Vector3};
use shm_types::NUM_LEGS;

/// State size: position 3, velocity 3, feet 4 × 3.
pub const N: usize = 18;
/// Measurement size: per leg, foot relative position 3 and foot velocity 3.
pub const M: usize = 24;

type StateVec = SVector<f64, N>;
type StateMat = SMatrix<f64, N, N>;

/// Noise settings (standard deviations).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanNoise {
    /// Accelerometer noise driving the velocity, m/s².
    pub accel_std_mps2: f64,
    /// Position process noise, m/√s.
    pub position_std_m: f64,
    /// Stance foot slip, m/√s.
    pub foot_stance_std_m: f64,
    /// Swing foot motion, m/√s (large: a swing foot goes anywhere).
    pub foot_swing_std_m: f64,
    /// Foot position from the leg kinematics, m.
    pub kinematics_std_m: f64,
    /// Stance foot velocity from the leg kinematics, m/s.
    pub foot_velocity_std_mps: f64,
    /// After a touchdown the leg's measurement noise starts this many times higher and falls
    /// back linearly over `touchdown_blend_s`.
    pub touchdown_inflation: f64,
    pub touchdown_blend_s: f64,
    /// A stance foot slips when the trunk velocity its kinematics give is further than this,
    /// horizontally, from the IMU's prediction, m/s.
    pub slip_threshold_mps: f64,
    /// A slipping foot's measurement noise is this many times higher, and its position moves
    /// as a swing foot's may (it counts for little until it grips again).
    pub slip_inflation: f64,
}

/// One leg's kinematic measurement, in the world frame relative to the trunk.
#[derive(Clone, Copy, Debug)]
pub struct LegMeasurement {
    /// Foot minus trunk position, world frame, m.
    pub foot_relative_m: Vector3<f64>,
    /// Foot velocity relative to the trunk, world frame (trunk rotation included), m/s.
    pub foot_relative_velocity_mps: Vector3<f64>,
    /// World velocity of the foot centre when its sphere rolls on the ground (ω_calf × r n), m/s:
    /// a stance foot does not stand still, it rolls.
    pub rolling_velocity_mps: Vector3<f64>,
    /// Weight of the measurement: 1 in firm stance, 0 in swing, between just after touchdown.
    pub trust: f64,
}

/// The filter.
#[derive(Clone, Debug)]
pub struct Kalman {
    pub x: StateVec,
    pub p: StateMat,
    noise: KalmanNoise,
    /// Which stance feet the last update found slipping.
    slipping: [bool; NUM_LEGS],
    /// Leg measurements weighed down for a slip, since the start.
    pub slip_detections: u64,
}

impl Kalman {
    /// A filter at `position`, at rest, with the feet at `feet` (world).
    pub fn new(noise: KalmanNoise, position: Vector3<f64>, feet: [Vector3<f64>; NUM_LEGS]) -> Self {
        let mut x = StateVec::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&position);
        for (i, f) in feet.iter().enumerate() {
            x.fixed_rows_mut::<3>(6 + 3 * i).copy_from(f);
        }
        let mut p = StateMat::identity() * 1e-4;
        for i in 3..6 {
            p[(i, i)] = 1e-2;
        }
        Self {
            x,
            p,
            noise,
            slipping: [false; NUM_LEGS],
            slip_detections: 0,
        }
    }

    /// Which stance feet the last update found slipping.
    pub fn slipping(&self) -> [bool; NUM_LEGS] {
        self.slipping
    }

    /// The same filter with the trunk moving at `velocity` (a hand-over from a running one).
    pub fn moving_at(mut self, velocity: Vector3<f64>) -> Self {
        self.x.fixed_rows_mut::<3>(3).copy_from(&velocity);
        self
    }

    pub fn position(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(0).into()
    }

    pub fn velocity(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(3).into()
    }

    pub fn foot(&self, i: usize) -> Vector3<f64> {
        self.x.fixed_rows::<3>(6 + 3 * i).into()
    }

    /// Prediction over `dt_s` with the world acceleration `accel_world` (gravity removed);
    /// `stance[i]` selects the foot process noise; stance feet move at their rolling velocity.
    ///
    /// The transition is the identity but for position += dt · velocity, so P ← F P Fᵀ + Q
    /// touches rows and columns 0–2 only: 108 multiply-adds instead of two 18 × 18 products.
    pub fn predict(
        &mut self,
        dt_s: f64,
        accel_world: &Vector3<f64>,
        stance: &[bool; NUM_LEGS],
        rolling: &[Vector3<f64>; NUM_LEGS],
    ) {
        for i in 0..3 {
            self.x[i] += dt_s * self.x[3 + i] + 0.5 * dt_s * dt_s * accel_world[i];
            self.x[3 + i] += dt_s * accel_world[i];
        }
        for (leg, s) in stance.iter().enumerate() {
            if *s {
                for (k, r) in rolling[leg].iter().enumerate() {
                    self.x[6 + 3 * leg + k] += r * dt_s;
                }
            }
        }
        let p = &mut self.p;
        // (F P): row i += dt · row 3+i; then (F P) Fᵀ: column j += dt · column 3+j.
        for i in 0..3 {
            for j in 0..N {
                p[(i, j)] += dt_s * p[(3 + i, j)];
            }
        }
        for j in 0..3 {
            for i in 0..N {
                p[(i, j)] += dt_s * p[(i, 3 + j)];
            }
        }
        let n = &self.noise;
        for i in 0..3 {
            p[(i, i)] += n.position_std_m.powi(2) * dt_s;
            p[(3 + i, 3 + i)] += n.accel_std_mps2.powi(2) * dt_s;
        }
        for (leg, s) in stance.iter().enumerate() {
            let std = if *s && !self.slipping[leg] {
                n.foot_stance_std_m
            } else {
                n.foot_swing_std_m
            };
            for k in 0..3 {
                let j = 6 + 3 * leg + k;
                p[(j, j)] += std * std * dt_s;
            }
        }
    }

    /// Update with the legs' kinematics. Each measurement: foot − trunk = measured relative
    /// position; −trunk velocity = measured relative velocity of a stance foot (its world velocity
    /// is zero).
    ///
    /// The 24 measurements have independent noise (R is diagonal), so they are taken one at a
    /// time: the same estimate as the batch update with its 24 × 24 inverse (to rounding; unit
    /// test), and each row of H has one or two entries, so a measurement costs one rank-one
    /// update of P (28 µs → ~2 µs in criterion).
    pub fn update(&mut self, legs: &[LegMeasurement; NUM_LEGS]) {
        self.slipping = slipping_feet(legs, &self.velocity(), self.noise.slip_threshold_mps);
        for (i, l) in legs.iter().enumerate() {
            // A leg in the air says nothing of the trunk (its foot goes anywhere): no
            // measurement, where a 100 m noise gave the same estimate at twice the cost.
            if l.trust <= 0.0 {
                continue;
            }
            let (mut position_var, mut velocity_var) = measurement_variances(&self.noise, l.trust);
            if self.slipping[i] {
                self.slip_detections += 1;
                let scale = self.noise.slip_inflation.powi(2);
                position_var *= scale;
                velocity_var *= scale;
            }
            for k in 0..3 {
                // Foot minus trunk.
                self.scalar_update(
                    [(6 + 3 * i + k, 1.0), (k, -1.0)],
                    l.foot_relative_m[k],
                    position_var,
                );
                // Foot velocity = trunk velocity + relative velocity = rolling velocity.
                self.scalar_update(
                    [(3 + k, -1.0), (3 + k, 0.0)],
                    l.foot_relative_velocity_mps[k] - l.rolling_velocity_mps[k],
                    velocity_var,
                );
            }
        }
    }

    /// One scalar measurement y = h·x + noise of variance `r`, with h given by its (at most two)
    /// entries.
    fn scalar_update(&mut self, h: [(usize, f64); 2], y: f64, r: f64) {
        let [(a, ha), (b, hb)] = h;
        let p = self.p.as_mut_slice();
        // P is symmetric: P h is a sum of two of its columns (column-major, contiguous).
        let mut ph = [0.0; N];
        for (j, v) in ph.iter_mut().enumerate() {
            *v = ha * p[a * N + j] + hb * p[b * N + j];
        }
        let s = ha * ph[a] + hb * ph[b] + r;
        // R is positive, so is S; a NaN would only spread.
        if s.is_nan() || s <= 0.0 {
            return;
        }
        let inv_s = 1.0 / s;
        let innovation = y - (ha * self.x[a] + hb * self.x[b]);
        let gain = innovation * inv_s;
        for (x, ph) in self.x.iter_mut().zip(&ph) {
            *x += ph * gain;
        }
        // P ← P − (P h)(P h)ᵀ / S, column by column; (P h)ᵢ(P h)ⱼ is the same product both
        // ways round, so P stays exactly symmetric.
        for (c, column) in p.chunks_exact_mut(N).enumerate() {
            let phc = ph[c];
            for (v, phr) in column.iter_mut().zip(&ph) {
                *v -= (phr * phc) * inv_s;
            }
        }
    }
}

/// The stance feet (trust > 0) that slip: the trunk velocity a foot's kinematics give (its
/// rolling velocity minus its velocity relative to the trunk) is, horizontally, further than
/// `gate_mps` from `predicted` (the IMU's).
///
/// The prediction alone is the judge, not the other feet: on a compliant contact every foot of
/// a trot's switch moves at once, the landing pair skidding on forward and the lifting pair
/// dragged while still loaded (MuJoCo, A1 at 1.0 m/s: 0.73 and 0.41 m/s in their first and last
/// 5 ms), so the feet agree with each other and not with the trunk. Asking the others as well
/// kept them all (estimator RMSE 0.055 m/s there; 0.018 without). A prediction gone wrong is
/// not trapped: a slipping foot counts less, not nothing, and its pull brings the prediction
/// back within the gate (unit test: from 0.8 m/s off in 0.16 s).
pub fn slipping_feet(
    legs: &[LegMeasurement; NUM_LEGS],
    predicted: &Vector3<f64>,
    gate_mps: f64,
) -> [bool; NUM_LEGS] {
    std::array::from_fn(|i| {
        let l = &legs[i];
        let implied = l.rolling_velocity_mps - l.foot_relative_velocity_mps;
        let off = implied - predicted;
        l.trust > 0.0 && off.x.hypot(off.y) > gate_mps
    })
}

/// The variances of a stance leg's foot-position and foot-velocity measurements at `trust`
/// (1 in firm stance, less just after a touchdown: the noise is inflated then).
fn measurement_variances(n: &KalmanNoise, trust: f64) -> (f64, f64) {
    let trust = trust.clamp(0.0, 1.0);
    let scale = 1.0 + (n.touchdown_inflation - 1.0) * (1.0 - trust);
    (
        (n.kinematics_std_m * scale).powi(2),
        (n.foot_velocity_std_mps * scale).powi(2),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise() -> KalmanNoise {
        KalmanNoise {
            accel_std_mps2: 0.5,
            position_std_m: 0.002,
            foot_stance_std_m: 0.002,
            foot_swing_std_m: 2.0,
            kinematics_std_m: 0.005,
            foot_velocity_std_mps: 0.05,
            touchdown_inflation: 10.0,
            touchdown_blend_s: 0.03,
            slip_threshold_mps: 0.1,
            slip_inflation: 30.0,
        }
    }

    const DT: f64 = 0.001;

    /// Feet on the ground under the hips of a trunk at the origin, 0.27 m high.
    fn feet() -> [Vector3<f64>; NUM_LEGS] {
        [(0.18, -0.13), (0.18, 0.13), (-0.18, -0.13), (-0.18, 0.13)]
            .map(|(x, y)| Vector3::new(x, y, 0.0))
    }

    /// Synthetic trot: the trunk moves at `v`; the feet of the stance pair stand still; the
    /// swing pair is carried along; pairs alternate every 0.25 s. The accelerometer reads
    /// `accel_bias`.
    fn run(
        v: Vector3<f64>,
        accel_bias: Vector3<f64>,
        seconds: f64,
        each: impl FnMut(f64, &Kalman, Vector3<f64>),
    ) {
        run_slipping(noise(), v, accel_bias, Vector3::zeros(), seconds, each);
    }

    /// [`run`], with the RF foot sliding at `slip` (world) through every stance of it.
    fn run_slipping(
        noise: KalmanNoise,
        v: Vector3<f64>,
        accel_bias: Vector3<f64>,
        slip: Vector3<f64>,
        seconds: f64,
        mut each: impl FnMut(f64, &Kalman, Vector3<f64>),
    ) {
        let p0 = Vector3::new(0.0, 0.0, 0.27);
        let mut feet = feet();
        let mut kf = Kalman::new(noise, p0, feet);
        let steps = (seconds / DT) as usize;
        let mut since = [1.0; NUM_LEGS];
        for k in 1..=steps {
            let t = k as f64 * DT;
            let p = p0 + v * t;
            let pair = ((t / 0.25) as usize) % 2;
            let stance: [bool; NUM_LEGS] =
                std::array::from_fn(|i| (i == 0 || i == 3) == (pair == 0));
            for i in 0..NUM_LEGS {
                if stance[i] {
                    since[i] += DT;
                    if i == 0 {
                        feet[i] += slip * DT;
                    }
                } else {
                    // Swing feet land ahead of where they lifted.
                    feet[i] += v * DT * 2.0;
                    since[i] = 0.0;
                }
            }
            kf.predict(DT, &accel_bias, &stance, &[Vector3::zeros(); NUM_LEGS]);
            let legs = std::array::from_fn(|i| LegMeasurement {
                foot_relative_m: feet[i] - p,
                foot_relative_velocity_mps: match (stance[i], i) {
                    (true, 0) => slip - v,
                    (true, _) => -v,
                    (false, _) => v,
                },
                rolling_velocity_mps: Vector3::zeros(),
                trust: if stance[i] {
                    (since[i] / 0.03).clamp(1e-3, 1.0)
                } else {
                    0.0
                },
            });
            kf.update(&legs);
            each(t, &kf, p);
        }
    }

    /// The textbook filter (dense F P Fᵀ, the batch update with the 24 × 24 inverse and the
    /// Joseph form) the structured one must equal.
    fn reference_step(
        kf: &mut Kalman,
        dt: f64,
        accel: &Vector3<f64>,
        stance: &[bool; NUM_LEGS],
        legs: &[LegMeasurement; NUM_LEGS],
    ) {
        let mut f = StateMat::identity();
        for i in 0..3 {
            f[(i, 3 + i)] = dt;
        }
        let mut x = f * kf.x;
        for i in 0..3 {
            x[i] += 0.5 * dt * dt * accel[i];
            x[3 + i] += dt * accel[i];
        }
        kf.x = x;
        let n = kf.noise.clone();
        let mut q = StateMat::zeros();
        for i in 0..3 {
            q[(i, i)] = n.position_std_m.powi(2) * dt;
            q[(3 + i, 3 + i)] = n.accel_std_mps2.powi(2) * dt;
        }
        for (leg, s) in stance.iter().enumerate() {
            let std = if *s {
                n.foot_stance_std_m
            } else {
                n.foot_swing_std_m
            };
            for k in 0..3 {
                q[(6 + 3 * leg + k, 6 + 3 * leg + k)] = std * std * dt;
            }
        }
        kf.p = f * kf.p * f.transpose() + q;
        let mut h = SMatrix::<f64, M, N>::zeros();
        let mut y = SVector::<f64, M>::zeros();
        let mut r = SMatrix::<f64, M, M>::zeros();
        for (i, l) in legs.iter().enumerate() {
            let (pv, vv) = if l.trust <= 0.0 {
                // Swing: a measurement with an infinite noise (no information).
                (1e30, 1e30)
            } else {
                measurement_variances(&n, l.trust)
            };
            for k in 0..3 {
                let row = 6 * i + k;
                h[(row, 6 + 3 * i + k)] = 1.0;
                h[(row, k)] = -1.0;
                y[row] = l.foot_relative_m[k];
                r[(row, row)] = pv;
                let vrow = 6 * i + 3 + k;
                h[(vrow, 3 + k)] = -1.0;
                y[vrow] = l.foot_relative_velocity_mps[k] - l.rolling_velocity_mps[k];
                r[(vrow, vrow)] = vv;
            }
        }
        let innovation = y - h * kf.x;
        let s = h * kf.p * h.transpose() + r;
        let k = s.cholesky().unwrap().solve(&(h * kf.p)).transpose();
        kf.x += k * innovation;
        let i_kh = StateMat::identity() - k * h;
        kf.p = i_kh * kf.p * i_kh.transpose() + k * r * k.transpose();
    }

    #[test]
    fn one_measurement_at_a_time_equals_the_batch_update() {
        let v = Vector3::new(0.3, -0.1, 0.02);
        // Started at the trunk's velocity, so no foot is found slipping (the reference knows
        // nothing of slips).
        let mut fast = Kalman::new(noise(), Vector3::new(0.0, 0.0, 0.27), feet()).moving_at(v);
        let mut slow = fast.clone();
        for k in 0..500 {
            let t = k as f64 * DT;
            let stance: [bool; NUM_LEGS] =
                std::array::from_fn(|i| (i == 0 || i == 3) == ((k / 100) % 2 == 0));
            let legs = std::array::from_fn(|i| LegMeasurement {
                foot_relative_m: feet()[i] - Vector3::new(0.0, 0.0, 0.27) - v * t,
                foot_relative_velocity_mps: -v,
                rolling_velocity_mps: Vector3::new(0.001, 0.0, 0.0),
                trust: if stance[i] {
                    ((k % 100) as f64 / 30.0).clamp(1e-3, 1.0)
                } else {
                    0.0
                },
            });
            let accel = Vector3::new(0.05, -0.02, 0.1);
            fast.predict(
                DT,
                &accel,
                &stance,
                &[Vector3::new(0.001, 0.0, 0.0); NUM_LEGS],
            );
            fast.update(&legs);
            // The reference has no rolling feet in its prediction: add them as `fast` does.
            for (leg, s) in stance.iter().enumerate() {
                if *s {
                    slow.x[6 + 3 * leg] += 0.001 * DT;
                }
            }
            reference_step(&mut slow, DT, &accel, &stance, &legs);
            let dx = (fast.x - slow.x).amax();
            let dp = (fast.p - slow.p).amax() / slow.p.amax();
            assert!(dx < 1e-9, "tick {k}: state differs by {dx}");
            assert!(dp < 1e-6, "tick {k}: covariance differs by {dp} (relative)");
        }
    }

    #[test]
    fn known_motion_converges() {
        let v = Vector3::new(0.3, -0.1, 0.0);
        let mut last = (f64::INFINITY, f64::INFINITY);
        run(v, Vector3::zeros(), 3.0, |t, kf, p| {
            if t > 2.0 {
                last = ((kf.velocity() - v).norm(), (kf.position() - p).norm());
            }
        });
        assert!(last.0 < 0.005, "velocity error {} m/s", last.0);
        assert!(last.1 < 0.01, "position error {} m", last.1);
    }

    #[test]
    fn a_biased_accelerometer_gives_a_bounded_error() {
        let v = Vector3::new(0.3, 0.0, 0.0);
        let mut worst: f64 = 0.0;
        run(v, Vector3::new(0.3, -0.2, 0.1), 5.0, |t, kf, p| {
            if t > 1.0 {
                worst = worst.max((kf.velocity() - v).norm());
                assert!((kf.position() - p).norm() < 0.05, "position error grows");
            }
        });
        assert!(
            worst < 0.03,
            "velocity error up to {worst} m/s with a 0.3 m/s² bias"
        );
    }

    #[test]
    fn a_contact_switch_does_not_make_the_estimate_jump() {
        let v = Vector3::new(0.3, 0.0, 0.0);
        let mut previous: Option<Vector3<f64>> = None;
        let mut largest: f64 = 0.0;
        run(v, Vector3::zeros(), 2.0, |t, kf, _| {
            if let Some(prev) = previous
                && t > 0.5
            {
                largest = largest.max((kf.position() - prev).norm());
            }
            previous = Some(kf.position());
        });
        // One tick at 0.3 m/s moves 0.3 mm; across every switch the estimate moves at most 1 mm.
        assert!(
            largest < 0.001,
            "the estimate jumped {largest} m in one tick"
        );
    }

    fn stance(implied_trunk_velocity: Vector3<f64>) -> LegMeasurement {
        LegMeasurement {
            foot_relative_m: Vector3::zeros(),
            foot_relative_velocity_mps: -implied_trunk_velocity,
            rolling_velocity_mps: Vector3::zeros(),
            trust: 1.0,
        }
    }

    #[test]
    fn a_foot_slips_when_it_disagrees_with_the_prediction_whatever_the_other_feet_say() {
        let v = Vector3::new(0.3, 0.0, 0.0);
        let swing = LegMeasurement {
            trust: 0.0,
            ..stance(Vector3::new(5.0, 0.0, 0.0))
        };
        let slide = Vector3::new(0.0, 0.2, 0.0);
        // RF says the trunk moves 0.2 m/s sideways; LH, the prediction: RF slips.
        let legs = [stance(v + slide), swing, swing, stance(v)];
        assert_eq!(slipping_feet(&legs, &v, 0.1), [true, false, false, false]);
        // Within the gate: no slip (and a swing foot never slips).
        let legs = [stance(v + 0.5 * slide), swing, swing, stance(v)];
        assert_eq!(slipping_feet(&legs, &v, 0.1), [false; 4]);
        // Both feet move together on a compliant ground (a trot's switch): both slip.
        let legs = [stance(v + slide), swing, swing, stance(v + slide)];
        assert_eq!(slipping_feet(&legs, &v, 0.1), [true, false, false, true]);
        // A wider gate keeps them.
        assert_eq!(slipping_feet(&legs, &v, 0.25), [false; 4]);
    }

    #[test]
    fn a_filter_started_far_from_the_trunks_velocity_takes_its_feet_back() {
        // The filter starts at rest under a trunk already trotting: every foot disagrees with
        // the prediction by more than the gate, and slips, at first.
        for speed in [0.8, 2.0] {
            let v = Vector3::new(speed, 0.0, 0.0);
            let mut off_until = 0.0;
            run(v, Vector3::zeros(), 2.0, |t, kf, _| {
                if (kf.velocity() - v).norm() > 0.01 {
                    off_until = t;
                }
            });
            assert!(
                off_until < 0.25,
                "{speed} m/s: off by more than 1 cm/s until {off_until} s"
            );
        }
    }

    #[test]
    fn a_slipping_stance_foot_is_weighed_down() {
        let v = Vector3::new(0.3, 0.0, 0.0);
        // RF slides 0.3 m/s backwards through its stances (7.5 cm per stance).
        let slip = Vector3::new(-0.3, 0.0, 0.0);
        let errors = |n: KalmanNoise| {
            let (mut sum, mut count, mut detections) = (0.0, 0, 0);
            run_slipping(n, v, Vector3::zeros(), slip, 4.0, |t, kf, _| {
                if t > 1.0 {
                    sum += (kf.velocity() - v).norm_squared();
                    count += 1;
                }
                detections = kf.slip_detections;
            });
            ((sum / count as f64).sqrt(), detections)
        };
        let (blind, none) = errors(KalmanNoise {
            slip_threshold_mps: f64::INFINITY,
            ..noise()
        });
        let (weighed, detections) = errors(noise());
        assert_eq!(none, 0);
        assert!(detections > 1000, "{detections} slipping measurements seen");
        assert!(
            weighed < 0.3 * blind,
            "velocity RMSE {weighed} m/s with detection, {blind} without"
        );
    }
}
