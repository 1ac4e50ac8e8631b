//! The paper's VMC-against-inverse-dynamics comparison (§VII-D): the trunk held fixed, one leg
//! tracks the cycloid gait under VMC and one under computed torque, in one run of the real
//! processes.

use crate::common::*;

#[test]
fn vmc_and_inverse_dynamics_both_track_the_gait_and_id_tracks_closer() {
    let run = run_launch("configs/launch/leg_vmc_vs_id.ron", "legtest", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let l = s.leg_test.as_ref().expect("leg_test figures");
    assert_eq!(
        (l.step_length_m, l.step_height_m),
        (0.1, 0.1),
        "the paper's gait"
    );
    // Five cycles of 2 s measured.
    assert!(l.window_s[1] - l.window_s[0] >= 9.9, "{l:?}");
    for (law, leg) in [("vmc", &l.vmc), ("id", &l.id)] {
        // Tracking a 0.1 m step: each law within 2 cm RMS, no error beyond 4 cm.
        assert!(leg.foot_rmse_m < 0.02, "{law}: {leg:?}");
        assert!(leg.foot_max_error_m < 0.04, "{law}: {leg:?}");
        assert!(leg.foot_rmse_m > 0.0, "{law}: {leg:?}");
        for j in 0..3 {
            assert!(leg.joint_rmse_rad[j] < 0.1, "{law}: {leg:?}");
        }
        assert!(leg.mean_compute_us > 0.0, "{law}: {leg:?}");
    }
    // The paper's finding: ID tracks better than VMC (its model is the plant's).
    assert!(l.id.foot_rmse_m < l.vmc.foot_rmse_m, "{l:?}");
    // The trunk stayed on its stand.
    assert!(!s.fell, "{s:?}");
    let h = s.trunk_height_m.expect("trunk height");
    assert!(h.max - h.min < 1e-6, "{h:?}");
    assert_clean(&run);
}
