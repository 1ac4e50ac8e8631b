//! The controllers on the second simulator: `sim_mujoco` (MuJoCo from PyPI, in `.venv`) in place
//! of `sim_process`, the same launch files otherwise (configs/launch/mujoco/). Skipped, with a
//! message, where `.venv`'s Python has no `mujoco` (`.ci/run` installs it).
//!
//! What holds on MuJoCo's soft contact, measured: every trot of the A1 at 0.3, 1.0 and 1.5 m/s,
//! sideways, turning and combined, the sine, the hits, the slope and rough ground complete; the Go1's too, but its
//! 0.3 m/s rolls to ±0.42 rad. Both fall on slippery ground (μ 0.4: the A1 at 4.6 s, the Go1 at
//! 3.3 s), and the estimator's velocity RMSE is 0.015–0.13 m/s (0.002–0.008 on rapier): its legs
//! assume a rigid contact. Those are issue 29's item 5, not held here.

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
/// and its roll and pitch within ±`attitude_rad`.
fn trotted_on_mujoco(launch: &str, attitude_rad: f64) -> Summary {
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
    // The estimator on soft contact: measured 0.035–0.070 m/s in these runs (the goal, 0.02,
    // is not held yet); a bound against its getting worse.
    let rmse = estimator(&s).velocity_rmse_mps;
    assert!(rmse <= 0.08, "{launch}: estimator RMSE {rmse} m/s");
    assert_clean(&run);
    s
}

#[test]
fn the_a1_on_mujoco_trots_at_0_3_and_1_0_m_s() {
    if !mujoco_present() {
        return;
    }
    // Measured: roll ±0.143 at 0.3 m/s (±0.065 on rapier), −0.020…0.068 at 1.0.
    trotted_on_mujoco("configs/launch/mujoco/trot_forward_0_3.ron", 0.15);
    trotted_on_mujoco("configs/launch/mujoco/trot_forward_1_0.ron", 0.15);
}

#[test]
fn the_a1_on_mujoco_takes_the_hits() {
    if !mujoco_present() {
        return;
    }
    // The pushes roll it (measured −0.254…0.241 rad; rapier −0.252…0.108).
    trotted_on_mujoco("configs/launch/mujoco/hits.ron", 0.3);
}

#[test]
fn the_go1_on_mujoco_trots_at_1_0_m_s_and_takes_the_hits() {
    if !mujoco_present() {
        return;
    }
    // Measured: 1.0 m/s roll −0.019…0.035; hits −0.191…0.200.
    trotted_on_mujoco("configs/launch/mujoco/go1_trot_forward_1_0.ron", 0.15);
    trotted_on_mujoco("configs/launch/mujoco/go1_hits.ron", 0.3);
}

#[test]
fn the_a1_on_mujoco_climbs_the_slope() {
    if !mujoco_present() {
        return;
    }
    // MuJoCo's slope is boxes under the profile's segments (exact: sim_process's unit test).
    // Measured: 0.099 m/s of 0.1, pitch ±0.124 (the slope's), roll −0.086…0.090.
    trotted_on_mujoco("configs/launch/mujoco/slope.ron", 0.15);
}
