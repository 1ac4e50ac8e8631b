//! The operator's seat: `supervisor ctl drive` takes the scenario's place while its command
//! holds, and a lockstep run is a function of its launch file and its recorded operator
//! commands (`supervisor run --operator-from`). The realtime drive and the teleop are in
//! `realtime.rs` (they are on the wall clock).

use crate::common::*;

#[test]
fn ctl_drive_changes_the_trots_speed_and_the_run_replays_from_its_recorded_commands() {
    let launch = stack_launch(
        "drive",
        "trot_forward_0_3.ron",
        "",
        "operator: Some(Resume),",
    );
    let launch = launch.to_str().unwrap();
    // Paced, so the test can drive it while it goes on (the trace does not depend on it).
    let mut bg = Background::start_with(launch, "drive", &["--pace", "3"]);
    bg.wait_for_sim_time(4.0);
    let (ok, answer) = bg.ctl(&["drive", "--forward", "0.6", "--for", "8"]);
    assert!(ok, "{answer}");
    assert!(
        answer.starts_with(&format!("run {} (", bg.domain)),
        "names its run: {answer}"
    );
    let from_s = driven_from_s(&answer);
    let run = bg.finish();
    assert_eq!(run.output.status.code(), Some(0), "{}", run.stderr());
    assert!(from_s < 9.0, "the drive came late for the test: {from_s} s");
    let driven = mean_forward_mps(&run, from_s + 3.0, from_s + 8.0);
    assert!(
        (driven - 0.6).abs() <= 0.06,
        "driven at 0.6 m/s from {from_s} s: {driven} m/s"
    );
    // Then the scenario's 0.3 again.
    let after = mean_forward_mps(&run, from_s + 11.0, 22.0);
    println!("lockstep drive: {driven:.3} m/s for 0.6 from {from_s} s, then {after:.3} for 0.3");
    assert!((after - 0.3).abs() <= 0.03, "after the drive: {after} m/s");
    let said: Vec<_> = run
        .events()
        .into_iter()
        .filter(|e| e.event.kind() == "operator_command")
        .collect();
    assert_eq!(said.len(), 1, "{said:?}");
    // The end-of-run lines give the operator's stretch, asked against done.
    let lines = String::from_utf8_lossy(&run.output.stdout).into_owned();
    let stretch = lines
        .lines()
        .find(|l| l.contains("operator: trot 0.60 m/s fwd"))
        .unwrap_or_else(|| panic!("no operator stretch in:\n{lines}"));
    assert!(
        stretch.contains("→ did 0.5") || stretch.contains("→ did 0.6"),
        "{stretch}"
    );

    // The recorded commands drive a second run, unpaced, to the same trace.
    let out = run.out.display().to_string();
    let again = run_launch(launch, "driveagain", &["--operator-from", &out]);
    assert!(again.output.status.success(), "{}", again.stderr());
    assert!(
        again.truth() == run.truth(),
        "truth.csv differs from the driven run's"
    );
    assert_clean(&run);
    assert_clean(&again);
}

#[test]
fn a_launch_file_without_operator_refuses_a_drive_and_operator_records() {
    let mut bg = Background::start_with("configs/launch/stand.ron", "nodrive", &["--pace", "2"]);
    bg.wait_for_sim_time(0.5);
    let (ok, text) = bg.ctl(&["drive", "--forward", "0.3", "--for", "1"]);
    assert!(!ok && text.contains("takes no operator commands"), "{text}");
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert_clean(&run);
    // `--operator-from` on it is refused before anything starts.
    let (mut cmd, _, _) = run_command("configs/launch/stand.ron", "nodrivefrom");
    let o = cmd
        .args(["--operator-from", &run.out.display().to_string()])
        .output()
        .expect("supervisor runs");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--operator-from") && err.contains("takes no operator commands"),
        "{err}"
    );
}

#[test]
fn ctl_lists_the_runs_echoes_and_times_a_service_and_draws_the_graph() {
    let mut bg = Background::start_with("configs/launch/trot_ctl.ron", "inspect", &["--pace", "1"]);
    bg.wait_for_sim_time(1.0);
    let ctl = |args: &[&str]| {
        let (code, out, err) = ctl_output(args);
        assert_eq!(code, Some(0), "{args:?}: {err}");
        out
    };
    let list = ctl(&["list"]);
    let line = list
        .lines()
        .find(|l| l.starts_with(&bg.domain))
        .unwrap_or_else(|| panic!("{} not listed:\n{list}", bg.domain));
    assert!(
        line.contains("lockstep") && line.ends_with("configs/launch/trot_ctl.ron"),
        "{line}"
    );
    let d = bg.domain.clone();
    let echoed = ctl(&[
        "echo",
        "/estimator/estimate",
        "--count",
        "3",
        "--domain",
        &d,
    ]);
    let samples: Vec<serde_json::Value> = echoed
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert_eq!(samples.len(), 3, "{echoed}");
    for s in &samples {
        assert_eq!(s["header"]["contract_version"], shm_types::CONTRACT_VERSION);
        assert_eq!(
            s["orientation_wxyz"].as_array().map(Vec::len),
            Some(4),
            "{s}"
        );
    }
    let hz = ctl(&[
        "hz",
        "sim/sensors",
        "--count",
        "1",
        "--window",
        "0.5",
        "--domain",
        &d,
    ]);
    let rate: f64 = hz
        .split(": ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|r| r.parse().ok())
        .unwrap_or_else(|| panic!("no rate in `{hz}`"));
    // Paced at real time, at most 1 kHz of sensor samples (a timing figure: only its sense).
    assert!(rate > 0.0 && rate < 1100.0, "{hz}");
    let graph = ctl(&["graph", "--domain", &d]);
    let after = |node: &str| {
        graph
            .split(&format!("  {node}\n"))
            .nth(1)
            .unwrap_or_else(|| panic!("no {node} in:\n{graph}"))
            .lines()
            .take(2)
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert!(after("sim").contains("publishes: sim/sensors"), "{graph}");
    assert!(after("planner0").contains("supervisor/operator"), "{graph}");
    assert!(
        after("vmc0").contains("reads:     estimator/estimate, planner/plan"),
        "{graph}"
    );
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert_clean(&run);
}
