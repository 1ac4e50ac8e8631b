//! The robot walks on its own estimate: the Kalman filter (default) and the paper's kinematic
//! back-calculation against the simulator's ground truth, forward trot at 0.3 m/s for 20 s with
//! the default sensor noise.

use crate::common::*;

fn run(launch: &'static str, label: &str, mode: &str) -> Summary {
    let run = run_as_it_stands(launch, label);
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

#[test]
fn on_slippery_ground_the_estimate_holds_while_stance_feet_slide() {
    let run = run_launch("configs/launch/slippery.ron", "slippery", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    // The ground is slippery indeed: stance feet slide about a centimetre (an independent
    // reader of run.mcap's ground truth).
    let slip = python_json(&[
        &fixture("foot_slip.py"),
        &run.out.join("run.mcap").display().to_string(),
        "4.5",
    ]);
    let mean = slip["mean_m"].as_f64().expect("a mean slide");
    assert!(slip["stances"].as_u64() > Some(100), "{slip}");
    assert!(
        (0.005..=0.02).contains(&mean),
        "mean slide {mean} m per stance: {slip}"
    );
    // Issue 19's targets for the estimate.
    let e = estimator(&s);
    let distance = locomotion(&s).distance_m;
    assert!(
        e.velocity_rmse_mps <= 0.01,
        "velocity RMSE {}",
        e.velocity_rmse_mps
    );
    assert!(
        e.position_drift_m <= 0.02 * distance,
        "drift {} m over {distance} m",
        e.position_drift_m
    );
    assert!(
        e.height_drift_m <= 0.01,
        "height drift {} m",
        e.height_drift_m
    );
    // The estimator saw feet slip and weighed them down (measured: in 5.9 % of its estimates
    // here, 4.1 % on the 0.3 m/s trot's firm ground; without the detection the RMSE was
    // 0.005 m/s and the drift 4 mm, now 0.003 and 1 mm).
    assert!(
        e.slipping_fraction > 0.0 && e.slipping_fraction < 0.5,
        "slipping fraction {}",
        e.slipping_fraction
    );
    assert_clean(&run);
}
