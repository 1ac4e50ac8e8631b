//! The robot walks on its own estimate: the Kalman filter (default) and the paper's kinematic
//! back-calculation against the simulator's ground truth, forward trot at 0.3 m/s for 20 s with
//! the default sensor noise.

use crate::common::*;
use serde_json::Value;

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path:?} in {v}"))
}

fn run(launch: &str, label: &str, mode: &str) -> Value {
    let run = run_launch(launch, label, &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s["outcome"], "completed");
    assert_eq!(s["fell"], false);
    assert_eq!(s["estimator"]["mode"], mode);
    assert!(f(&s, &["estimator", "compared"]) > 1000.0);
    assert_clean(&run);
    s
}

#[test]
fn kalman_estimate_tracks_the_truth_while_trotting() {
    let s = run("configs/launch/trot_forward_0_3.ron", "kal", "kalman");
    let rmse = f(&s, &["estimator", "velocity_rmse_mps"]);
    assert!(rmse <= 0.05, "velocity RMSE {rmse} m/s");
    let drift = f(&s, &["estimator", "position_drift_m"]);
    let walked = f(&s, &["distance_m"]);
    assert!(drift <= 0.02 * walked, "drift {drift} m over {walked} m");
    // The VMC's trot checks on this estimate.
    let v = f(&s, &["velocity", "mean_forward_mps"]);
    assert!((v - 0.3).abs() <= 0.03, "mean forward {v}");
    for k in ["roll", "pitch"] {
        let r = &s["attitude_rad"][k];
        assert!(
            r[0].as_f64().unwrap() >= -0.1 && r[1].as_f64().unwrap() <= 0.1,
            "{k} {r}"
        );
    }
    assert!(f(&s, &["yaw_drift_rad"]) <= 0.05);
}

#[test]
fn kinematic_back_calculation_is_reported_beside_it() {
    let s = run(
        "configs/launch/trot_forward_0_3_kinematic.ron",
        "kin",
        "kinematic",
    );
    // Reported, and sane: it carries the trot.
    let rmse = f(&s, &["estimator", "velocity_rmse_mps"]);
    assert!(rmse.is_finite() && rmse < 0.1, "velocity RMSE {rmse} m/s");
    assert!(f(&s, &["distance_m"]) > 4.0);
}
