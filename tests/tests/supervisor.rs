//! The supervisor under change and failure, full stack, lockstep: hot swaps of the planner
//! (completed and rolled back), killed processes restarted, `supervisor ctl`.

use crate::common::*;
use serde_json::Value;

fn events_of<'a>(events: &'a [EventLine], kind: &str) -> Vec<&'a EventLine> {
    events.iter().filter(|e| e.event.kind() == kind).collect()
}

#[test]
fn a_hot_swap_changes_the_velocity_and_no_tick_lacks_a_plan() {
    let launch = "configs/launch/hot_swap.ron";
    let (run, again) = std::thread::scope(|s| {
        let again = s.spawn(|| run_launch(launch, "swap", &[]));
        (shared_run(launch), again.join().expect("the second run"))
    });
    assert!(run.output.status.success(), "{}", run.stderr());
    assert!(again.output.status.success(), "{}", again.stderr());
    // In lockstep the swap lands at the same tick in every run, however the two share the
    // machine: the candidate starts while the stack is held, the switch is a hold too.
    assert!(
        run.truth() == again.truth(),
        "two runs of hot_swap.ron differ"
    );
    let s = run.summary();
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let swaps = &s.supervisor.swaps;
    assert_eq!(swaps.len(), 1, "{swaps:?}");
    let sw = &swaps[0];
    assert_eq!(sw.outcome, SwapOutcome::Completed, "{sw:?}");
    assert_eq!(sw.from_instance, 0);
    assert_eq!(sw.to_instance, 1);
    let switch_s = sw.switch_tick.expect("switch tick") as f64 * 0.001;
    // At the first plan boundary after the warm-up (0.2 s) from the swap at 10 s.
    assert!(
        (10.2..10.25).contains(&switch_s),
        "switched at {switch_s} s"
    );
    // Every command had a valid plan, before, during and after the switch; the supervisor saw
    // every command.
    assert_eq!(s.supervisor.ticks_without_valid_plan, 0);
    assert_eq!(s.supervisor.commands_seen, s.ticks + 1);
    // The velocity follows the new planner's cap.
    let before = mean_forward_mps(&run, 5.0, 10.0);
    let after = mean_forward_mps(&run, switch_s + 4.0, 30.0);
    assert!((before - 0.3).abs() < 0.03, "before the swap: {before} m/s");
    assert!((after - 0.15).abs() < 0.03, "after the swap: {after} m/s");
    // The old planner was stopped once the VMC used the new one, and it is gone.
    let ev = events(&run);
    let stopped: Vec<_> = events_of(&ev, "stopped")
        .into_iter()
        .filter(|e| e.process == "planner" && matches!(e.event, Event::Stopped { instance: 0, .. }))
        .collect();
    assert_eq!(stopped.len(), 1, "{ev:?}");
    // Its stop is requested at the swap's commit (within 2 s of sim time of the switch); its
    // exit is seen after a wall-clock wait for the process, while the lockstep sim runs on, so
    // the exit's sim time depends on the machine's load (it once came later than 2 s).
    let ended = events_of(&ev, "swap_ended")
        .into_iter()
        .find(|e| e.process == "planner")
        .unwrap_or_else(|| panic!("no swap_ended: {ev:?}"));
    assert!(
        ended.sim_time_s < switch_s + 2.0,
        "stop requested at {} s",
        ended.sim_time_s
    );
    assert!(stopped[0].sim_time_s >= ended.sim_time_s);
    // The new planner planned at 200 Hz from its start to the end of the run.
    let expected = (30.0 - switch_s) * 200.0;
    let cycles = s.process_counters["planner1"].cycles as f64;
    assert!(
        cycles > 0.9 * expected,
        "{cycles} plans, {expected} expected"
    );
    assert_eq!(s.supervisor.restarts["planner"], 0);
    assert_clean(&run);
    assert_clean(&again);
}

#[test]
fn a_swap_to_a_planner_that_never_becomes_ready_is_rolled_back() {
    let mut bg = Background::start_with(
        "configs/launch/trot_ctl.ron",
        "rollback",
        &["--pace", "max"],
    );
    bg.wait_for_sim_time(4.0);
    let (ok, text) = bg.ctl(&[
        "swap",
        "planner",
        "--config",
        "configs/controllers/planner_slow.ron",
        "--command",
        "tests/fixtures/never_ready.sh",
    ]);
    assert!(!ok, "the swap should fail: {text}");
    assert!(text.contains("rolled back"), "{text}");
    // A swap with a config that does not parse is refused before anything starts.
    let bad = temp_file("planner_bad.ron", "PlannerConfig(rate_hz: -1.0)");
    let (ok, text) = bg.ctl(&["swap", "planner", "--config", bad.to_str().unwrap()]);
    assert!(!ok && text.contains("refused"), "{text}");
    // A third-party candidate checks its own config (`--check-config`): it refuses this one,
    // and the swap is refused before anything starts, with the checker's message.
    let picky = executable_file(
        "picky_planner.sh",
        "#!/bin/sh\nif [ \"$1\" = --check-config ]; then\n  echo \"$2:1:1: cruise_mps: must be at most 1.5\" >&2\n  exit 2\nfi\nexec sleep 600\n",
    );
    let (ok, text) = bg.ctl(&[
        "swap",
        "planner",
        "--config",
        "configs/controllers/planner_slow.ron",
        "--command",
        picky.to_str().unwrap(),
    ]);
    assert!(
        !ok && text.contains("cruise_mps: must be at most 1.5"),
        "{text}"
    );
    // The old planner goes on: the status lists it, and only it.
    let status = bg.status().expect("status");
    let planners: Vec<&Value> = status["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["name"] == "planner")
        .collect();
    assert_eq!(planners.len(), 1, "{status}");
    assert_eq!(planners[0]["instance"], 0);
    assert_eq!(status["active_planner"], 0);
    let t_stop = bg.wait_for_sim_time(14.0)["sim_time_s"].as_f64().unwrap();
    assert!(
        t_stop < 55.0,
        "the run nearly ended before the stop: {t_stop} s"
    );
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Stopped, "{}", run.stderr());
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let sw = &s.supervisor.swaps[0];
    assert_eq!(sw.outcome, SwapOutcome::RolledBack, "{sw:?}");
    assert!(sw.reason.contains("did not become ready"), "{sw:?}");
    assert_eq!(s.supervisor.ticks_without_valid_plan, 0);
    let checker_said = run.events().into_iter().any(|e| {
        matches!(&e.event, Event::SwapRefused { reason } if reason.contains("cruise_mps: must be at most 1.5"))
    });
    assert!(
        checker_said,
        "no swap_refused event with the checker's message"
    );
    // The trot went on at its speed through the attempt (the scenario turns from 20 s on).
    let v = mean_forward_mps(&run, 5.0, t_stop.min(20.0));
    assert!((v - 0.3).abs() < 0.03, "{v} m/s");
    assert_clean(&run);
}

#[test]
fn killed_processes_are_detected_restarted_and_the_trot_resumes() {
    let (run, again) = run_twice("configs/launch/kill_and_restart.ron", "kill");
    assert!(run.output.status.success(), "{}", run.stderr());
    assert!(again.output.status.success(), "{}", again.stderr());
    // In lockstep a kill lands between two ticks and the restart a backoff (sim time) later:
    // every run is the same.
    assert!(
        run.truth() == again.truth(),
        "two runs of kill_and_restart.ron differ"
    );
    let s = run.summary();
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let incidents = &s.supervisor.incidents;
    let names: Vec<&str> = incidents.iter().map(|i| i.process.as_str()).collect();
    assert_eq!(names, ["vmc", "estimator", "planner"]);
    for (i, at) in incidents.iter().zip([6.0, 12.0, 18.0]) {
        assert!(i.cause.contains("SIGKILL"), "{i:?}");
        assert!(i.restarted, "{i:?}");
        let detected = i.detected_at_s;
        assert!((at..at + 0.05).contains(&detected), "{i:?}");
        // Timed from the kill the supervisor sent; its figures go in the closing note.
        assert!(i.detection_ms.expect("detection_ms") >= 0.0, "{i:?}");
        let recovered = i.recovered_at_s.expect("recovered");
        assert!(recovered >= detected && recovered < detected + 0.5, "{i:?}");
    }
    for p in ["vmc", "estimator", "planner"] {
        assert_eq!(s.supervisor.restarts[p], 1, "{p}");
    }
    // The trot resumed after the last restart.
    let v = mean_forward_mps(&run, 22.0, 30.0);
    assert!((v - 0.3).abs() < 0.03, "{v} m/s after the restarts");
    let ev = events(&run);
    assert_eq!(events_of(&ev, "process_exited").len(), 3);
    assert_eq!(events_of(&ev, "restarted").len(), 3);
    assert_clean(&run);
    assert_clean(&again);
}

#[test]
fn a_killed_sim_ends_the_run_cleanly_and_says_why() {
    let path = stack_launch(
        "sim_killed",
        "trot_30s.ron",
        "",
        r#"faults: [(at_s: 3.0, process: "sim", fault: Kill())],"#,
    );
    let run = run_launch(path.to_str().unwrap(), "simkill", &[]);
    assert_eq!(run.output.status.code(), Some(1), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Failed);
    let reason = &s.reason;
    assert!(
        reason.contains("the sim exited") && reason.contains("SIGKILL"),
        "{reason}"
    );
    assert!(run.stderr().contains("the sim exited"), "{}", run.stderr());
    // Killed at the hold between ticks 2999 and 3000: its last ground truth is tick 2999.
    assert_eq!(s.ticks, 2999, "ended at {} s", s.sim_time_s);
    assert_eq!(
        s.supervisor.faults[0].detected_by,
        Some(results::Detection::Exit)
    );
    assert_clean(&run);
}

#[test]
fn a_recording_whose_writes_fail_mid_run_is_reported_and_the_run_goes_on() {
    // From 3 s of sim time on, the supervisor's files may not grow beyond 1 MiB (RLIMIT_FSIZE,
    // set from outside as a full disk would come): truth.csv is past it by then, run.mcap gets
    // there later, and their writes fail (EFBIG).
    let mut bg = Background::start("configs/launch/trot_forward_0_1.ron", "fsize");
    bg.wait_for_sim_time(3.0);
    let limit = libc::rlimit {
        rlim_cur: 1 << 20,
        rlim_max: 1 << 20,
    };
    // SAFETY: prlimit(2) on this test's own child, with a valid rlimit and no old-limit output.
    let set = unsafe {
        libc::prlimit(
            bg.pid() as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &limit,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(set, 0, "prlimit: {}", std::io::Error::last_os_error());
    let run = bg.finish();
    assert!(run.output.status.success(), "{}", run.stderr());
    // The run went to its end on the sim's clock, and its figures come from the samples.
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    assert_eq!(s.ticks, 22_000);
    assert_eq!(s.supervisor.commands_seen, s.ticks + 1);
    let v = locomotion(&s).velocity.mean_forward_mps;
    assert!((v - 0.1).abs() <= 0.01, "{v} m/s");
    // The error is in the summary, in events.jsonl and on stderr.
    let failed = &s.recording.first_errors;
    assert!(failed.contains_key("truth.csv"), "{:?}", s.recording);
    assert!(failed.contains_key("run.mcap"), "{:?}", s.recording);
    // Said once, not once per message (the SDK logs a sink's every failed message).
    let said = run.stderr().matches("error logging message").count();
    assert!(said <= 1, "{said} lines of the MCAP sink's errors");
    assert!(s.recording.errors >= 1);
    let reported = run.events().into_iter().any(|e| {
        matches!(&e.event, Event::RecordingError { file, .. } if file == "truth.csv")
            && e.sim_time_s >= 3.0
    });
    assert!(reported, "no recording_error event for truth.csv");
    assert!(
        run.stderr().contains("writing truth.csv failed"),
        "{}",
        run.stderr()
    );
    // truth.csv was abandoned at its first failed write: it ends early (a hole at its end),
    // while the summary's figures cover every tick.
    let lines = String::from_utf8_lossy(&run.truth()).lines().count() as u64;
    assert!(
        lines < s.ticks / 2,
        "{lines} lines of truth.csv for {} ticks",
        s.ticks
    );
    assert_clean(&run);
}

#[test]
fn a_wrapper_script_that_forks_its_process_is_seen_ready() {
    // The planner's `command:` is a shell script that starts the planner as its child (a fork,
    // not an exec) and passes a SIGTERM on: the status comes from the child's pid, not the
    // script's. Readiness goes by the identity on the bus (planner, instance 0).
    let planner = bin_dir().join("planner");
    let script = executable_file(
        "forking_planner.sh",
        &format!(
            "#!/bin/sh\n\"{}\" \"$@\" &\nchild=$!\ntrap 'kill -TERM $child' TERM INT\nwait $child\nwait $child\n",
            planner.display()
        ),
    );
    let command = format!("command: Some(\"{}\")", script.display());
    let path = stack_launch(
        "forking_planner",
        "stand.ron",
        &command,
        "ready_timeout_s: 10.0,",
    );
    let run = run_launch(path.to_str().unwrap(), "fork", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell);
    assert!(
        s.process_counters["planner"].cycles > 0,
        "the planner planned"
    );
    // Ready, under the script's pid (the supervisor's child).
    let ready = run.events().into_iter().find_map(|e| match e.event {
        Event::Ready { pid, .. } if e.process == "planner" => Some(pid),
        _ => None,
    });
    assert!(ready.is_some(), "no ready event for the planner");
    assert_clean(&run);
}

#[test]
fn a_run_whose_robot_falls_exits_with_the_fall_code() {
    let (_scenario, launch) = shoved_stand();
    let run = run_launch(launch.to_str().unwrap(), "fall", &[]);
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed, "{}", run.stderr());
    assert!(s.fell, "the shove did not fell the robot: {}", run.stderr());
    assert_eq!(run.output.status.code(), Some(3), "{}", run.stderr());
    assert!(
        run.stderr().contains("the robot fell at"),
        "{}",
        run.stderr()
    );
    assert_clean(&run);
}

#[test]
fn ctl_never_changes_a_run_it_was_not_pointed_at_and_names_the_run_it_answers_from() {
    let mut bg =
        Background::start_with("configs/launch/trot_ctl.ron", "ctlaim", &["--pace", "max"]);
    bg.wait_for_sim_time(2.0);
    let ctl = ctl_output;
    // A command that changes a run, without --domain: refused, whatever runs are going on.
    for change in [
        &["stop"][..],
        &["inject", "planner", "Drop(ticks: 5)"],
        &["drive", "--forward", "0.3", "--for", "1"],
    ] {
        let (code, _, err) = ctl(change);
        assert_eq!(code, Some(2), "{change:?}: {err}");
        assert!(err.contains("needs --domain"), "{err}");
    }
    // --domain anywhere on the line; the answer names its run.
    let (code, out, err) = ctl(&["status", "--domain", &bg.domain, "--timeout-s", "5"]);
    assert_eq!(code, Some(0), "{err}");
    let status: Value = serde_json::from_str(&out).expect("status is JSON");
    assert_eq!(status["domain"], bg.domain.as_str(), "{status}");
    assert!(
        status["launch"]
            .as_str()
            .unwrap_or("")
            .ends_with("trot_ctl.ron"),
        "{status}"
    );
    // A bare --command is found as a launch file's is: beside the supervisor.
    let (ok, text) = bg.ctl(&[
        "swap",
        "planner",
        "--command",
        "cruise_planner",
        "--config",
        "examples/cruise_planner/cruise.ron",
    ]);
    assert!(ok, "{text}");
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert_eq!(
        run.output.status.code(),
        Some(4),
        "stopped: {}",
        run.stderr()
    );
    assert!(
        run.stderr()
            .contains(&format!("supervisor ctl --domain {} status", run.domain)),
        "the run prints its ctl line: {}",
        run.stderr()
    );
    assert_clean(&run);
}
