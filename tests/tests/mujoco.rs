//! The controllers on the second simulator: `sim_mujoco` (MuJoCo from PyPI, in `.venv`) in place
//! of `sim_process`, the same launch files otherwise (configs/launch/mujoco/). Skipped, with a
//! message, where `.venv`'s Python has no `mujoco` (`.ci/run` installs it).
//!
//! What holds on MuJoCo's soft contact (with the friction options of MuJoCo Menagerie's own A1
//! and Go1 models, `scenario::MujocoFriction`), measured: every trot of both robots at 0.3, 1.0
//! and 1.5 m/s, sideways, turning and combined, the sine, the hits, the slope, rough and slippery
//! ground complete, within 1 % of the command, roll within ±0.07 but on the hits and rough
//! ground; the estimator's velocity RMSE ≤ 0.022 m/s, its drift ≤ 0.71 % of the distance.

use crate::common::*;

/// Whether MuJoCo can run here; else says why the test is skipped.
fn mujoco_present() -> bool {
    let ok = std::process::Command::new(python())
        .args(["-c", "import mujoco"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!(
            "skipped: {} has no `mujoco` (.ci/run installs it)",
            python().display()
        );
    }
    ok
}

/// A MuJoCo run of `launch` that completed upright, with MuJoCo's exact joints (the feet where
/// the joint angles put them, to rounding: 0.0001 mm), its speeds within 10 % of the commands,
/// its roll and pitch within ±`attitude_rad`, and the estimator's velocity RMSE within
/// `rmse_mps` and its drift within 2 % of the distance walked (issue 29's bounds: a stance foot
/// that sinks or skids on the soft contact is not a trunk motion).
fn trotted_on_mujoco(launch: &str, attitude_rad: f64, rmse_mps: f64) -> Summary {
    let run = run_launch(launch, "mujoco", &[]);
    let s = completed_upright(&run, launch);
    let gap = s.sim.joint_error_mm.expect("sim.joint_error_mm");
    assert!(gap.max <= 0.001, "{launch}: joint error {gap:?} mm");
    let l = locomotion(&s);
    let v = &l.velocity;
    for (what, mean, command) in [
        ("forward", v.mean_forward_mps, v.command_mps),
        ("lateral", v.mean_lateral_mps, v.command_lateral_mps),
    ] {
        assert!(
            (mean - command).abs() <= 0.1 * command.abs().max(0.1),
            "{launch}: mean {what} {mean} m/s for {command}"
        );
    }
    for (key, r) in [
        ("roll", l.attitude_rad.roll),
        ("pitch", l.attitude_rad.pitch),
    ] {
        assert!(
            r[0] >= -attitude_rad && r[1] <= attitude_rad,
            "{launch}: {key} range {r:?} beyond ±{attitude_rad}"
        );
    }
    let e = estimator(&s);
    assert!(
        e.velocity_rmse_mps <= rmse_mps,
        "{launch}: estimator RMSE {} m/s",
        e.velocity_rmse_mps
    );
    assert!(
        e.position_drift_m <= 0.02 * l.distance_m,
        "{launch}: estimator drift {} m over {} m",
        e.position_drift_m,
        l.distance_m
    );
    assert_clean(&run);
    s
}

/// [`trotted_on_mujoco`] for each (launch, attitude bound, RMSE bound), if MuJoCo is here.
fn on_mujoco(runs: &[(&str, f64, f64)]) {
    if !mujoco_present() {
        return;
    }
    for (launch, attitude_rad, rmse_mps) in runs {
        trotted_on_mujoco(launch, *attitude_rad, *rmse_mps);
    }
}

#[test]
fn the_a1_on_mujoco_trots_at_0_3_and_1_0_m_s_and_knows_its_speed_within_2_cm_s() {
    // Measured: roll ±0.064 at 0.3 m/s, ±0.015 at 1.0; RMSE 0.0088 and 0.0179 m/s, drift
    // 0.012 m of 5.7 and 0.125 m of 17.6 (0.7 %).
    on_mujoco(&[
        ("configs/launch/mujoco/trot_forward_0_3.ron", 0.15, 0.02),
        ("configs/launch/mujoco/trot_forward_1_0.ron", 0.15, 0.02),
    ]);
}

#[test]
fn the_go1_on_mujoco_trots_at_0_3_and_1_0_m_s_and_knows_its_speed_within_2_cm_s() {
    // Measured: roll ±0.057 at 0.3 m/s (±0.42 before the estimator judged each foot by the
    // IMU alone and MuJoCo took Menagerie's friction), ±0.014 at 1.0; RMSE 0.0080 and 0.0144
    // m/s, drift 0.016 m and 0.063 m of 17.6 (0.4 %).
    on_mujoco(&[
        ("configs/launch/mujoco/go1_trot_forward_0_3.ron", 0.15, 0.02),
        ("configs/launch/mujoco/go1_trot_forward_1_0.ron", 0.15, 0.02),
    ]);
}

#[test]
fn both_robots_on_mujoco_take_the_hits() {
    // The pushes roll them (measured −0.235…0.098 the A1, −0.229…0.094 the Go1; on rapier
    // −0.26 and −0.15 at most).
    on_mujoco(&[
        ("configs/launch/mujoco/hits.ron", 0.3, 0.02),
        ("configs/launch/mujoco/go1_hits.ron", 0.3, 0.02),
    ]);
}

#[test]
fn both_robots_on_mujoco_trot_on_slippery_ground() {
    // μ 0.4. Measured: roll ±0.078 the A1, ±0.071 the Go1; RMSE 0.0097 and 0.0092 m/s. On
    // MuJoCo's default friction (pyramidal, impratio 1) the A1 fell at 4.6 s, the Go1 at 3.3 s.
    on_mujoco(&[
        ("configs/launch/mujoco/slippery.ron", 0.15, 0.02),
        ("configs/launch/mujoco/go1_slippery.ron", 0.15, 0.02),
    ]);
}

#[test]
fn the_a1_on_mujoco_climbs_the_slope() {
    // MuJoCo's slope is boxes under the profile's segments (exact: sim_process's unit test).
    // Measured: 0.100 m/s of 0.1, roll ±0.059, RMSE 0.0043 m/s.
    on_mujoco(&[("configs/launch/mujoco/slope.ron", 0.15, 0.02)]);
}
