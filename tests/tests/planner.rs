//! The upper planner and anti-disturbance control: the paper's three simulations and rough
//! ground, full stack, lockstep, Kalman estimator.

use crate::common::*;
use serde_json::{Value, json};

/// The paper's three simulations (and the slope without k_F), run once for all the tests of
/// this binary, side by side.
const PAPER_RUNS: [&str; 4] = [
    "configs/launch/slope.ron",
    "configs/launch/slope_no_kf.ron",
    "configs/launch/hits.ron",
    "configs/launch/sine.ron",
];

fn run(launch: &'static str, label: &str) -> (Held, Summary) {
    let run = match PAPER_RUNS.iter().position(|l| *l == launch) {
        Some(k) => {
            let runs = shared_runs(PAPER_RUNS);
            Held::Shared(runs.into_iter().nth(k).expect("one of the paper runs"))
        }
        None => run_as_it_stands(launch, label),
    };
    let s = checked(launch, &run);
    (run, s)
}

/// The summary of a paper run that completed without a fall, on the Kalman estimator, and left
/// nothing behind.
fn checked(launch: &str, run: &Run) -> Summary {
    assert!(run.output.status.success(), "{launch}: {}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell, "{launch} fell at {:?} s", s.fell_at_s);
    assert_eq!(estimator(&s).mode, "kalman");
    assert_clean(run);
    s
}

#[test]
fn the_report_holds_the_paper_table_and_figures() {
    let paper = shared_runs(PAPER_RUNS);
    let leg = run_launch("configs/launch/leg_vmc_vs_id.ron", "reportleg", &[]);
    assert!(leg.output.status.success(), "{}", leg.stderr());
    let mut dirs: Vec<&std::path::Path> = paper.iter().map(|r| r.out.as_path()).collect();
    dirs.push(&leg.out);
    let out = std::env::temp_dir().join(format!("qv-test-{}", unique("report")));
    let o = std::process::Command::new(supervisor())
        .arg("report")
        .args(&dirs)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("supervisor report");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 5);
    // The table's numbers are the runs' summaries'.
    for (row, dir) in rows.iter().zip(&dirs) {
        let s = Summary::read(dir).expect("the run's summary");
        let l = s.locomotion.as_ref();
        assert_eq!(row["cot"], json!(l.and_then(|l| l.cot)), "{}", row["run"]);
        assert_eq!(
            row["walking_speed_mps"],
            json!(l.map(|l| l.velocity.mean_forward_mps))
        );
        assert_eq!(
            row["dynamic_stability"],
            json!(l.and_then(|l| l.dynamic_stability))
        );
        assert_eq!(row["lateral_deviation_m"], json!(s.lateral_deviation_m));
        assert_eq!(row["roll_rad"], json!(l.map(|l| l.attitude_rad.roll)));
        assert_eq!(row["fell"], json!(s.fell));
        assert_eq!(
            row["path_lateral_steady_m"],
            json!(s.path_tracking.as_ref().map(|p| p.lateral_steady_m))
        );
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for run in ["slope", "slope_no_kf", "hits", "sine", "leg_vmc_vs_id"] {
        assert!(md.contains(&format!("| {run} |")), "{run} in\n{md}");
    }
    assert_eq!(
        rows[4]["leg_foot_rmse_m"][0],
        json!(leg.summary().leg_test.expect("leg_test").vmc.foot_rmse_m)
    );
    for png in [
        "slope_motion.png",
        "slope_no_kf_motion.png",
        "hits_motion.png",
        "sine_motion.png",
        "slope_with_and_without_kf.png",
        "leg_vmc_vs_id_tracking.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        // A figure, and one small enough to put in a note or a page (they were 660-860 KB).
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 20_000 && bytes.len() <= 250_000,
            "{png}: {} bytes",
            bytes.len()
        );
    }
    assert_clean(&leg);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn slope_up_and_down_at_a_tenth_of_a_metre_per_second() {
    let (_, s) = run("configs/launch/slope.ron", "slope");
    let segments = s.segments.as_ref().expect("segments");
    let names: Vec<&str> = segments.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["flat_before", "up", "top", "down", "flat_after"]);
    for g in segments {
        let v = g.mean_forward_mps;
        assert!(g.samples > 1000, "{g:?}");
        assert!((v - 0.1).abs() <= 0.02, "segment {}: {v} m/s", g.name);
    }
    assert!(locomotion(&s).cot.is_some_and(|c| c > 0.0));
}

#[test]
fn slope_without_the_virtual_force_adjustment_is_reported() {
    let (_, s) = run("configs/launch/slope_no_kf.ron", "slopenokf");
    let segments = s.segments.as_ref().expect("segments");
    assert_eq!(segments.len(), 5);
    assert!(segments.iter().all(|g| g.mean_forward_mps > 0.0));
}

#[test]
fn with_the_papers_velocity_only_stance_k_f_holds_the_uphill_speed() {
    // Eq. (20) as the paper has it (no stance position springs): without k_F the robot slows
    // uphill (paper Fig. 14); k_F lifts the uphill speed (measured: beyond the flat speed, as
    // k_F = 1 over-compensates without the springs).
    let runs = [
        ("configs/launch/slope_velocity_only.ron", "slopevo"),
        (
            "configs/launch/slope_no_kf_velocity_only.ron",
            "slopenokfvo",
        ),
    ]
    .map(|(launch, label)| std::thread::spawn(move || (launch, run_launch(launch, label, &[]))));
    let speeds = runs.map(|h| {
        let (launch, run) = h.join().expect("the run's thread");
        let s = checked(launch, &run);
        let segment = |name: &str| {
            let g = s
                .segments
                .iter()
                .flatten()
                .find(|g| g.name == name)
                .unwrap_or_else(|| panic!("{name} in {:?}", s.segments));
            g.mean_forward_mps
        };
        (segment("flat_before"), segment("up"))
    });
    let [(_, up_kf), (flat_no_kf, up_no_kf)] = speeds;
    assert!(
        up_no_kf < 0.95 * flat_no_kf,
        "without k_F: uphill {up_no_kf} m/s, flat {flat_no_kf} m/s"
    );
    assert!(
        up_kf > 1.1 * up_no_kf,
        "uphill {up_kf} m/s with k_F, {up_no_kf} m/s without"
    );
}

/// Roll and lateral velocity from truth.csv between `from` and `to` s.
fn settled(run: &Run, from: f64, to: f64) -> (f64, f64) {
    let text = String::from_utf8(run.truth()).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (t, qw, qx, qy, qz, vy) = (
        col("sim_time_s"),
        col("qw"),
        col("qx"),
        col("qy"),
        col("qz"),
        col("vy_mps"),
    );
    let (mut roll_max, mut vy_max) = (0.0f64, 0.0f64);
    for line in lines {
        let c: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        if c[t] < from || c[t] > to {
            continue;
        }
        let roll = (2.0 * (c[qw] * c[qx] + c[qy] * c[qz]))
            .atan2(1.0 - 2.0 * (c[qx] * c[qx] + c[qy] * c[qy]));
        roll_max = roll_max.max(roll.abs());
        vy_max = vy_max.max(c[vy].abs());
    }
    (roll_max, vy_max)
}

#[test]
fn hits_are_shrugged_off() {
    let (run, s) = run("configs/launch/hits.ron", "hits");
    let run: &Run = &run;
    // Steady trot again within 2 s of each hit: roll back within 1.5× the undisturbed trot's,
    // sideways speed within 2×.
    let (roll_before, vy_before) = settled(run, 6.0, 13.0);
    let hits: [f64; 3] = [13.2, 16.4, 19.0];
    // Each push is in events.jsonl once, at the sim time it begins (the figures mark them).
    let pushes: Vec<(f64, f64)> = run
        .events()
        .iter()
        .filter_map(|e| match &e.event {
            results::Event::Push { at_s, .. } => Some((*at_s, e.sim_time_s)),
            _ => None,
        })
        .collect();
    assert_eq!(pushes.len(), hits.len(), "{pushes:?}");
    for ((at_s, logged_s), hit) in pushes.iter().zip(hits) {
        assert_eq!(*at_s, hit);
        assert!(
            (logged_s - hit).abs() <= 0.0015,
            "push at {hit} s logged at {logged_s} s"
        );
    }
    for (k, hit) in hits.iter().enumerate() {
        // From 2 s after this hit until the next one (at most 1 s).
        let until = hits.get(k + 1).copied().unwrap_or(hit + 3.0).min(hit + 3.0);
        let (roll, vy) = settled(run, hit + 2.0, until);
        let roll_limit = 1.5 * roll_before.max(0.1);
        // The robot also walks back to its line after a hit (the stance position springs): the
        // sideways speed of that return is allowed on top of the undisturbed sway.
        let vy_limit = 2.0 * vy_before.max(0.15);
        assert!(
            roll <= roll_limit,
            "roll {roll} rad 2 s after the hit at {hit} s (before {roll_before})"
        );
        assert!(
            vy <= vy_limit,
            "lateral speed {vy} m/s 2 s after the hit at {hit} s (before {vy_before})"
        );
    }
    assert!(s.lateral_deviation_m > 0.0);
    assert!(locomotion(&s).cot.is_some_and(|c| c > 0.0));
}

#[test]
fn sine_path_is_tracked() {
    // The paper's figures (Fig. 18, Table 3) are the limits: this run must be at least as good.
    let (_, s) = run("configs/launch/sine.ron", "sine");
    let t = s.path_tracking.as_ref().expect("path_tracking");
    let lateral = t.lateral_steady_m;
    let forward = t.forward_steady_m;
    assert!(
        lateral <= 0.02,
        "steady lateral error {lateral} m (paper 0.02)"
    );
    assert!(
        forward <= 0.003,
        "steady forward error {forward} m (paper 0.003)"
    );
    assert!(t.max_m <= 0.2);
    for (k, r, limit) in [
        ("roll_error_rad", t.roll_error_rad, 0.1),
        ("pitch_error_rad", t.pitch_error_rad, 0.05),
        ("yaw_error_rad", t.yaw_error_rad, 0.04),
    ] {
        assert!(
            r[0] >= -limit && r[1] <= limit,
            "{k} {r:?} (paper ±{limit})"
        );
    }
}

#[test]
fn rough_ground_slows_the_plan_and_is_crossed() {
    let (_, s) = run("configs/launch/rough.ron", "rough");
    let crossed = locomotion(&s).displacement_m;
    assert!(crossed >= 5.0, "crossed {crossed} m");
    let p = s.planner.as_ref().expect("planner figures");
    assert!(p.s_tci_mean_m > 0.0);
    assert!(
        p.planned_speed_mean_mps < 0.3,
        "the requested 0.3 m/s is lowered: {p:?}"
    );
}

#[test]
fn a_command_beyond_the_planners_speed_limit_is_clamped_and_said_so() {
    // 2.0 m/s asked of a planner whose v_max_mps is 1.5 (configs/controllers/planner.ron).
    let text = std::fs::read_to_string(root().join("configs/scenarios/trot_forward_0_5.ron"))
        .expect("the scenario")
        .replace("forward_mps: 0.5", "forward_mps: 2.0")
        .replace("duration_s: 22.0", "duration_s: 8.0");
    let scenario = temp_file("trot_forward_2_0_capped.ron", &text);
    let launch = stack_launch("trot_capped", &scenario.display().to_string(), "", "");
    let run = run_launch(&launch.display().to_string(), "capped", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let v = &locomotion(&s).velocity;
    assert_eq!(v.command_mps, 2.0);
    assert_eq!(v.clamped_to_mps, Some(1.5));
    assert!((v.mean_forward_mps - 1.5).abs() < 0.15, "{v:?}");
    // Said before the run: a warning event of the planner, and on stderr.
    let warned = run.events().into_iter().any(|e| {
        matches!(&e.event, Event::Warning { message } if message.contains("2.000 m/s")
            && message.contains("1.500 m/s"))
            && e.process == "planner"
    });
    assert!(warned, "no warning event");
    assert!(
        run.stderr().contains("speed limit is 1.500 m/s"),
        "{}",
        run.stderr()
    );
    assert_clean(&run);
}
