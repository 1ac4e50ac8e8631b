//! Bring your own process: planners written outside the project (in Rust on the runtime's
//! `Task`, in Python on the `quadvmc` package), with configs of their own, hot-swapped into a
//! running trot. Lockstep, real processes.

use crate::common::*;

/// A third-party planner the tests swap in.
struct Candidate {
    /// Launch file that swaps it in at 10 s, and its name there for the planner.
    launch: &'static str,
    entry: &'static str,
    /// Its program, for `ctl swap --command` (from the workspace root).
    command: String,
    config: &'static str,
    /// The speed its config commands, m/s.
    cruise_mps: f64,
    /// A config its own check refuses, and the message it must give.
    bad_config: &'static str,
    refusal: &'static str,
}

fn rust_planner() -> Candidate {
    Candidate {
        launch: "configs/launch/swap_rust_planner.ron",
        entry: "planner",
        command: bin_dir().join("cruise_planner").display().to_string(),
        config: "examples/cruise_planner/cruise.ron",
        cruise_mps: 0.2,
        bad_config: "CruiseConfig(forward_mps: 2.0, yaw_rate_rad_s: 0.0, rate_hz: 100.0, \
                     height_m: 0.27, step_height_m: 0.06, stance_s: 0.25, swing_s: 0.25)",
        refusal: "field `forward_mps`: must be in [0, 1] m/s",
    }
}

/// The run's one swap completed without a fall and without a tick lacking a valid plan; its
/// switch time, s.
fn one_completed_swap(s: &Summary) -> f64 {
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let sw = &s.supervisor.swaps;
    assert_eq!(sw.len(), 1, "one swap started: {sw:?}");
    assert_eq!(sw[0].outcome, SwapOutcome::Completed, "{sw:?}");
    assert_eq!(s.supervisor.ticks_without_valid_plan, 0);
    sw[0].switch_tick.expect("switch tick") as f64 * 0.001
}

/// The launch file's swap completes at a plan boundary, no command lacks a valid plan, and the
/// trot follows the new planner's command within 10 %. Two runs at once are the same: however
/// slow the candidate, the sim waits for it while it warms up.
fn swapped_in_by_its_launch_file(c: &Candidate, label: &str) {
    let (run, again) = run_twice(c.launch, label);
    assert!(run.output.status.success(), "{}", run.stderr());
    assert!(again.output.status.success(), "{}", again.stderr());
    assert!(
        run.truth() == again.truth(),
        "two runs of {} differ",
        c.launch
    );
    let s = run.summary();
    let switch_s = one_completed_swap(&s);
    assert_eq!(s.supervisor.commands_seen, s.ticks + 1);
    // The summary and the events name the planner as the launch file does.
    assert_eq!(s.supervisor.swaps[0].process, c.entry);
    assert_eq!(s.supervisor.restarts[c.entry], 0);
    let named = run
        .events()
        .into_iter()
        .any(|e| e.process == c.entry && matches!(e.event, Event::SwapStarted { .. }));
    assert!(named, "no swap_started event of `{}`", c.entry);
    assert_clean(&again);
    let before = mean_forward_mps(&run, 5.0, 10.0);
    let after = mean_forward_mps(&run, switch_s + 4.0, 30.0);
    assert!((before - 0.3).abs() < 0.03, "before the swap: {before} m/s");
    assert!(
        (after - c.cruise_mps).abs() < 0.1 * c.cruise_mps,
        "after the swap: {after} m/s, commanded {} m/s",
        c.cruise_mps
    );
    assert_clean(&run);
}

/// Swapped by `ctl swap --command --config`: a config its own `--check-config` refuses is
/// refused before anything starts, with the checker's message in events.jsonl; its good
/// config then swaps in and the trot follows it.
fn refused_by_its_own_check_then_swapped_by_ctl(c: &Candidate, label: &str) {
    let bad = temp_file(&format!("{label}_bad.ron"), c.bad_config);
    let mut bg = Background::start_with("configs/launch/trot_ctl.ron", label, &["--pace", "max"]);
    bg.wait_for_sim_time(3.0);
    let swap = |config: &str| {
        bg.ctl(&[
            "swap",
            "planner",
            "--command",
            &c.command,
            "--config",
            config,
        ])
    };
    let (ok, text) = swap(bad.to_str().expect("utf-8 path"));
    assert!(!ok && text.contains(c.refusal), "{text}");
    let (ok, text) = swap(c.config);
    assert!(ok, "{text}");
    // Answered once the swap completed: however long the candidate took to start (sim time
    // runs on at `--pace max`), 9 s of trot after it.
    let swapped_s = bg.wait_for_sim_time(0.0)["sim_time_s"]
        .as_f64()
        .expect("sim time");
    bg.wait_for_sim_time(swapped_s + 9.0);
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Stopped, "{}", run.stderr());
    // Only the good config started.
    let switch_s = one_completed_swap(&s);
    let refused = run
        .events()
        .into_iter()
        .any(|e| matches!(&e.event, Event::SwapRefused { reason } if reason.contains(c.refusal)));
    assert!(refused, "no swap_refused event with the checker's message");
    let after = mean_forward_mps(&run, switch_s + 4.0, s.sim_time_s.min(switch_s + 12.0));
    assert!(
        (after - c.cruise_mps).abs() < 0.1 * c.cruise_mps,
        "after the swap: {after} m/s, commanded {} m/s",
        c.cruise_mps
    );
    assert_clean(&run);
}

fn python_planner() -> Candidate {
    Candidate {
        launch: "configs/launch/swap_python_planner.ron",
        entry: "upper",
        command: root()
            .join("examples/python_planner/python_planner")
            .display()
            .to_string(),
        config: "examples/python_planner/cruise.toml",
        cruise_mps: 0.15,
        bad_config: "forward_mps = 0.15\nyaw_rate_rad_s = 0.0\nrate_hz = 100.0\nheight_m = 0.27\n\
                     step_height_m = 0.06\nstance_s = 0.25\nswing_s = 0.25\ncruise = true\n",
        refusal: "field `cruise`: unknown",
    }
}

#[test]
fn a_rust_planner_of_its_own_is_swapped_in_and_the_trot_follows_it() {
    swapped_in_by_its_launch_file(&rust_planner(), "rustswap");
}

#[test]
fn a_rust_planner_refusing_its_config_is_not_started_and_its_good_config_swaps_in() {
    refused_by_its_own_check_then_swapped_by_ctl(&rust_planner(), "rustctl");
}

#[test]
fn a_python_planner_of_its_own_is_swapped_in_and_the_trot_follows_it() {
    python(); // a clear message when the venv is missing
    swapped_in_by_its_launch_file(&python_planner(), "pyswap");
}

#[test]
fn a_python_planner_refusing_its_config_is_not_started_and_its_good_config_swaps_in() {
    python();
    refused_by_its_own_check_then_swapped_by_ctl(&python_planner(), "pyctl");
}

/// The compiler's layout of every wire type now, as JSON in field order.
fn rust_layout_json() -> String {
    let types: Vec<String> = shm_types::spec::layouts()
        .iter()
        .map(|t| {
            let fields: Vec<String> = t
                .fields
                .iter()
                .map(|f| format!("\"{}\": [{}, {}]", f.name, f.offset, f.size))
                .collect();
            format!(
                "\"{}\": [{}, {}, {{{}}}]",
                t.name,
                t.size,
                t.align,
                fields.join(", ")
            )
        })
        .collect();
    format!("{{{}}}", types.join(", "))
}

#[test]
fn every_python_struct_has_the_layout_rust_compiles() {
    use std::io::Write;
    // The package's source in this tree, not the copy pip installed.
    let mut child = std::process::Command::new(python())
        .env("PYTHONPATH", root().join("python"))
        .arg(root().join("python/tests/test_layout.py"))
        .arg("--rust-layout-on-stdin")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(rust_layout_json().as_bytes())
        .expect("layout written");
    let out = child.wait_with_output().expect("python ends");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("every size, alignment and offset is Rust's"),
        "{text}"
    );
}

/// The spec is enough: `tests/fixtures/doc_planner.py` imports nothing of the project (no
/// quadvmc, no Rust); it builds its wire types, services and QoS from docs/contract.md's tables
/// at start-up and follows its prose. Swapped into the trot, it drives it.
#[test]
fn a_planner_written_from_the_contract_doc_alone_is_swapped_in_and_drives_the_trot() {
    let wrapper = executable_file(
        "doc_planner.sh",
        &format!(
            "#!/bin/sh\nexec \"{}\" \"{}\" \"$@\"\n",
            python().display(),
            root().join("tests/fixtures/doc_planner.py").display()
        ),
    );
    let config = temp_file(
        "doc_planner.json",
        r#"{"forward_mps": 0.25, "rate_hz": 50}"#,
    );
    let swaps = format!(
        r#"swaps: [(at_s: 10.0, process: "planner", command: Some("{}"), config: "{}")],"#,
        wrapper.display(),
        config.display()
    );
    let launch = stack_launch("doc_planner", "trot_30s.ron", "", &swaps);
    let run = run_launch(launch.to_str().expect("utf-8 path"), "docplanner", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let switch_s = one_completed_swap(&run.summary());
    let after = mean_forward_mps(&run, switch_s + 4.0, 30.0);
    assert!((after - 0.25).abs() < 0.025, "after the swap: {after} m/s");
    assert_clean(&run);
}
