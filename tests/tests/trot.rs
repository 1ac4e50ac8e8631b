//! The VMC trot of the paper's §III, full stack, lockstep: figures from summary.json.

use crate::common::*;

/// Runs `launch` and checks what every trot must show: completed, no fall, nothing left behind.
fn trot(launch: &'static str, label: &str) -> Summary {
    trotted(&run_as_it_stands(launch, label), launch)
}

/// What every trot must show, of a `run` of `launch`.
fn trotted(run: &Run, launch: &str) -> Summary {
    let s = completed_upright(run, launch);
    // The simulator's joints hold together: the feet where the joint angles put them (at the
    // default 8 substeps, over every trot: the A1 p95 ≤ 0.011 mm, at most 0.11; the Go1 0.019
    // and 0.16. At 2 substeps the Go1's came 1.8 mm apart, 5.8–20.3 mm in an earlier Go1 file).
    let gap = s.sim.joint_error_mm.expect("sim.joint_error_mm");
    assert!(
        gap.p95 <= 0.05 && gap.max <= 0.5,
        "{launch}: joint error {gap:?} mm"
    );
    assert_clean(run);
    s
}

fn attitude_within(s: &Summary, limit: f64) {
    let a = &locomotion(s).attitude_rad;
    for (key, r) in [("roll", a.roll), ("pitch", a.pitch)] {
        assert!(
            r[0] >= -limit && r[1] <= limit,
            "{key} range {r:?} beyond ±{limit}"
        );
    }
}

fn forward(launch: &'static str, command: f64) {
    let s = trot(launch, "fwd");
    let l = locomotion(&s);
    let v = l.velocity.mean_forward_mps;
    assert!((l.velocity.command_mps - command).abs() < 1e-9);
    // Within the planner's speed limit: nothing clamped.
    assert_eq!(l.velocity.clamped_to_mps, None, "{launch}");
    assert!(
        (v - command).abs() <= 0.1 * command,
        "{launch}: mean forward {v} m/s for {command} m/s"
    );
    attitude_within(&s, 0.1);
    let yaw = l.yaw_drift_rad;
    assert!(yaw <= 0.05, "{launch}: yaw drift {yaw} rad");
    assert!(l.cot.is_some_and(|c| c > 0.0) && l.dynamic_stability.is_some_and(|d| d > 0.0));
}

#[test]
fn marking_time_stays_within_ten_centimetres() {
    let s = trot("configs/launch/trot_in_place.ron", "mark");
    let drift = locomotion(&s).max_excursion_m;
    assert!(drift <= 0.1, "drifted {drift} m while marking time");
    attitude_within(&s, 0.1);
}

#[test]
fn forward_trot_at_0_1() {
    forward("configs/launch/trot_forward_0_1.ron", 0.1);
}

#[test]
fn forward_trot_at_0_3() {
    forward("configs/launch/trot_forward_0_3.ron", 0.3);
}

#[test]
fn forward_trot_at_0_5() {
    forward("configs/launch/trot_forward_0_5.ron", 0.5);
}

#[test]
fn forward_trot_at_1_0() {
    // The planner's gait timing by speed trots it (with 0.25 s at every speed it fell at
    // 7.1 s).
    forward("configs/launch/trot_forward_1_0.ron", 1.0);
}

#[test]
fn forward_trot_at_1_5() {
    // The planner's top speed: a swing longer than the stance, the VMC's roll integral (without
    // it |roll| reached 0.201 rad in 1 of 6 noise seeds) and the gait read on the low-passed
    // speed. Measured (8 substeps): 1.500 m/s, roll −0.065…0.079.
    forward("configs/launch/trot_forward_1_5.ron", 1.5);
}

#[test]
fn a_trot_forward_while_turning_keeps_both_commands() {
    let s = trot("configs/launch/trot_combined.ron", "combined");
    let v = &locomotion(&s).velocity;
    assert!(
        (v.mean_forward_mps - 0.6).abs() <= 0.06,
        "mean forward {} m/s",
        v.mean_forward_mps
    );
    assert!(
        (v.mean_yaw_rate_rad_s - 0.6).abs() <= 0.06,
        "mean yaw rate {} rad/s",
        v.mean_yaw_rate_rad_s
    );
    // Measured at 2 substeps: roll −0.090…0.085 rad (over 6 noise seeds |roll| up to 0.091);
    // on the faithful default (8 substeps) −0.105…0.103, so ±0.15 as for the ramp. With the
    // gait read on the unfiltered speed estimate it rolled to ±0.2.
    attitude_within(&s, 0.15);
}

#[test]
fn a_ramp_up_to_the_speed_limit_and_back_down_to_a_stand_stays_upright() {
    let launch = "configs/launch/speed_ramp.ron";
    let run = run_launch(launch, "ramp", &[]);
    let s = trotted(&run, launch);
    // Measured at 2 substeps: roll −0.090…0.062 through the whole ramp (over 6 noise seeds
    // |roll| 0.080–0.114: it is weakest on the way through 0.8 m/s); on the faithful default
    // (8 substeps) −0.139…0.096. Held to ±0.15 rad, the bound every robot and simulator is held
    // to (issue 29): the controller was tuned on the unfaithful sim and is not retuned to this one.
    attitude_within(&s, 0.15);
    // It went through the range: up to 1.5 m/s (the trunk's speed every 10 ms), and down to
    // a stand at the end.
    let rows = series(&run);
    let top = rows.iter().map(|r| r.forward_mps).fold(f64::MIN, f64::max);
    assert!(top >= 1.45, "top speed {top} m/s");
    let end: Vec<f64> = rows
        .iter()
        .filter(|r| r.sim_time_s >= 16.0)
        .map(|r| r.forward_mps.abs())
        .collect();
    assert!(
        !end.is_empty() && end.iter().all(|v| *v < 0.05),
        "still moving: {end:?}"
    );
    // The stop (the stand command at 13 s) without a wobble.
    stops_within(&rows, 13.0, 0.05);
}

/// One row of series.csv (every 10 ms of the run).
#[derive(Debug)]
struct SeriesRow {
    sim_time_s: f64,
    forward_mps: f64,
    roll_rad: f64,
    pitch_rad: f64,
}

fn series(run: &Run) -> Vec<SeriesRow> {
    let text = std::fs::read_to_string(run.out.join("series.csv")).expect("series.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("series.csv has no {name}"))
    };
    let (t, v, r, p) = (
        col("sim_time_s"),
        col("forward_mps"),
        col("roll_rad"),
        col("pitch_rad"),
    );
    lines
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse().expect("a number")).collect();
            SeriesRow {
                sim_time_s: c[t],
                forward_mps: c[v],
                roll_rad: c[r],
                pitch_rad: c[p],
            }
        })
        .collect()
}

/// From the stand command at `stop_s` to the end, roll and pitch stay within ±`limit` rad.
fn stops_within(rows: &[SeriesRow], stop_s: f64, limit: f64) {
    let after: Vec<&SeriesRow> = rows.iter().filter(|r| r.sim_time_s >= stop_s).collect();
    assert!(
        after.len() > 100,
        "the run ends {} rows after the stop",
        after.len()
    );
    for r in after {
        assert!(
            r.roll_rad.abs() <= limit && r.pitch_rad.abs() <= limit,
            "wobbled at the stop: {r:?}"
        );
    }
}

/// A lateral trot at `command` m/s: the mean within 10 %, upright, on its heading.
fn lateral(launch: &'static str, command: f64) {
    let s = trot(launch, "lat");
    let v = locomotion(&s).velocity.mean_lateral_mps;
    assert!(
        (v - command).abs() <= 0.1 * command,
        "{launch}: mean lateral {v} m/s"
    );
    // Walking sideways the trunk leans into the motion (measured: roll down to about −0.11 rad
    // on the leading side); the issue's ±0.1 rad is for the forward trots.
    attitude_within(&s, 0.15);
    assert!(locomotion(&s).yaw_drift_rad <= 0.05);
}

#[test]
fn lateral_trot_at_0_2() {
    lateral("configs/launch/trot_lateral_0_2.ron", 0.2);
}

#[test]
fn lateral_trot_at_0_5() {
    lateral("configs/launch/trot_lateral_0_5.ron", 0.5);
}

#[test]
fn turn_at_1_0_rad_s() {
    let s = trot("configs/launch/trot_turn_1_0.ron", "turn10");
    let w = locomotion(&s).velocity.mean_yaw_rate_rad_s;
    assert!((w - 1.0).abs() <= 0.1, "mean yaw rate {w} rad/s");
    attitude_within(&s, 0.1);
}

#[test]
fn turn_at_0_5_rad_s() {
    let s = trot("configs/launch/trot_turn_0_5.ron", "turn");
    let w = locomotion(&s).velocity.mean_yaw_rate_rad_s;
    assert!((w - 0.5).abs() <= 0.05, "mean yaw rate {w} rad/s");
    attitude_within(&s, 0.1);
    // Turning does not slide the stance feet: the estimate stays on the trunk (25 mm off after
    // these 22 s when the sim's trunk frame was off its centre of mass; 1.2 mm since).
    let drift = estimator(&s).position_drift_m;
    assert!(drift < 0.005, "estimator drift {drift} m over the turn");
}

#[test]
fn demo_stands_up_trots_turns_and_stops() {
    let run = shared_run("configs/launch/demo.ron");
    let s = trotted(&run, "configs/launch/demo.ron");
    // 0.3 m/s for 5 s then a 90° left turn of 3 s: well over a metre and a half travelled.
    let l = locomotion(&s);
    assert!(l.distance_m > 1.5, "{}", l.distance_m);
    let yaw = l.attitude_rad.yaw;
    assert!(yaw[1] > 1.2, "turned left: {yaw:?}");
    // The stop into the stand (commanded at 12 s) without a wobble. Measured to the end: roll
    // −0.001…0.025 rad, pitch −0.011…−0.004; before the fade of eq. (15) and the stand's roll
    // through the hip heights it rolled to 0.064 (and ±0.18 before the stand's damper acted
    // at the hips).
    stops_within(&series(&run), 12.0, 0.05);
}

// The Go1 (configs/robots/go1.ron, configs/launch/go1/): the A1's scenarios and controllers,
// none retuned, held to the A1's figures. Measured (8 substeps): every trot within 0.5 % of its
// command, |roll| ≤ 0.089 rad forward and turning, ≤ 0.103 sideways; the joints' error p95
// ≤ 0.019 mm, at most 0.154 (1.5 m/s).

#[test]
fn the_go1_marks_time_within_ten_centimetres() {
    let s = trot("configs/launch/go1/trot_in_place.ron", "go1mark");
    assert!(locomotion(&s).max_excursion_m <= 0.1);
    attitude_within(&s, 0.1);
}

#[test]
fn the_go1_trots_forward_at_0_1_0_3_and_0_5() {
    forward("configs/launch/go1/trot_forward_0_1.ron", 0.1);
    forward("configs/launch/go1/trot_forward_0_3.ron", 0.3);
    forward("configs/launch/go1/trot_forward_0_5.ron", 0.5);
}

#[test]
fn the_go1_trots_forward_at_1_0_with_its_joints_within_five_hundredths_of_a_millimetre() {
    // `trotted` holds p95 ≤ 0.05 mm and at most 0.5 (measured: 0.017, 0.117).
    forward("configs/launch/go1/trot_forward_1_0.ron", 1.0);
}

#[test]
fn the_go1_trots_forward_at_1_5() {
    forward("configs/launch/go1/trot_forward_1_5.ron", 1.5);
}

#[test]
fn the_go1_trots_sideways_at_0_2_and_0_5() {
    lateral("configs/launch/go1/trot_lateral_0_2.ron", 0.2);
    lateral("configs/launch/go1/trot_lateral_0_5.ron", 0.5);
}

#[test]
fn the_go1_turns_at_0_5_and_1_0_rad_s() {
    for (launch, rate) in [
        ("configs/launch/go1/trot_turn_0_5.ron", 0.5),
        ("configs/launch/go1/trot_turn_1_0.ron", 1.0),
    ] {
        let s = trot(launch, "go1turn");
        let w = locomotion(&s).velocity.mean_yaw_rate_rad_s;
        assert!(
            (w - rate).abs() <= 0.1 * rate,
            "{launch}: mean yaw rate {w} rad/s"
        );
        attitude_within(&s, 0.1);
    }
}

#[test]
fn the_go1_trots_forward_while_turning() {
    let s = trot("configs/launch/go1/trot_combined.ron", "go1combined");
    let v = &locomotion(&s).velocity;
    assert!(
        (v.mean_forward_mps - 0.6).abs() <= 0.06,
        "{}",
        v.mean_forward_mps
    );
    assert!(
        (v.mean_yaw_rate_rad_s - 0.6).abs() <= 0.06,
        "{}",
        v.mean_yaw_rate_rad_s
    );
    attitude_within(&s, 0.1);
}

#[test]
fn the_go1_follows_the_sine_takes_the_hits_climbs_the_slope_and_trots_on_slippery_ground() {
    // The paper's three simulations and μ 0.4: completed, upright, joints together, and the
    // estimator within 0.02 m/s (measured: RMSE 0.0017–0.0023; hits roll −0.237…0.121 rad,
    // slope pitch ±0.127, the slope's own).
    for launch in [
        "configs/launch/go1/sine.ron",
        "configs/launch/go1/hits.ron",
        "configs/launch/go1/slope.ron",
        "configs/launch/go1/slippery.ron",
    ] {
        let s = trot(launch, "go1paper");
        let rmse = estimator(&s).velocity_rmse_mps;
        assert!(rmse <= 0.02, "{launch}: estimator RMSE {rmse} m/s");
    }
}
