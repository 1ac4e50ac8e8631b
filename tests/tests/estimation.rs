//! The robot walks on its own estimate: the Kalman filter (default) and the paper's kinematic
//! back-calculation against the simulator's ground truth, forward trot at 0.3 m/s for 20 s with
//! the default sensor noise.

use crate::common::*;

fn run(launch: &str, label: &str, mode: &str) -> Summary {
    let run = run_launch(launch, label, &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell);
    assert_eq!(estimator(&s).mode, mode);
    assert!(estimator(&s).compared > 1000);
    assert_clean(&run);
    s
}

#[test]
fn kalman_estimate_tracks_the_truth_while_trotting() {
    let s = run("configs/launch/trot_forward_0_3.ron", "kal", "kalman");
    let (e, l) = (estimator(&s), locomotion(&s));
    let rmse = e.velocity_rmse_mps;
    assert!(rmse <= 0.05, "velocity RMSE {rmse} m/s");
    let drift = e.position_drift_m;
    let walked = l.distance_m;
    assert!(drift <= 0.02 * walked, "drift {drift} m over {walked} m");
    // The VMC's trot checks on this estimate.
    let v = l.velocity.mean_forward_mps;
    assert!((v - 0.3).abs() <= 0.03, "mean forward {v}");
    for (k, r) in [
        ("roll", l.attitude_rad.roll),
        ("pitch", l.attitude_rad.pitch),
    ] {
        assert!(r[0] >= -0.1 && r[1] <= 0.1, "{k} {r:?}");
    }
    assert!(l.yaw_drift_rad <= 0.05);
}

#[test]
fn kinematic_back_calculation_is_reported_beside_it() {
    let s = run(
        "configs/launch/trot_forward_0_3_kinematic.ron",
        "kin",
        "kinematic",
    );
    // Reported, and sane: it carries the trot.
    let rmse = estimator(&s).velocity_rmse_mps;
    assert!(rmse.is_finite() && rmse < 0.1, "velocity RMSE {rmse} m/s");
    assert!(locomotion(&s).distance_m > 4.0);
}
