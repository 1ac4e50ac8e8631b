//! Lockstep is a function of its inputs: no stall of any process — the supervisor's too —
//! changes a lockstep run's trace, and none of the run's record is lost.

use crate::common::*;

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) on a process id of this test's own child.
    assert_eq!(
        unsafe { libc::kill(pid as libc::pid_t, sig) },
        0,
        "kill {pid} {sig}"
    );
}

#[test]
fn stalls_of_every_process_and_the_supervisor_leave_the_trace_byte_identical() {
    let (reference, stalled) = std::thread::scope(|s| {
        let reference = s.spawn(|| run_launch("configs/launch/trot_forward_0_1.ron", "ref", &[]));
        // lockstep_stalls.ron stalls the vmc (0.5 s at 3 s), the estimator (0.8 s at 6 s), the
        // planner (0.3 s at 9 s) and the sim (1 s at 12 s); the test stalls the supervisor
        // (1 s at 15 s of sim time).
        let mut run = Background::start("configs/launch/lockstep_stalls.ron", "stalls");
        run.wait_for_sim_time(15.0);
        signal(run.pid(), libc::SIGSTOP);
        // The stall's length, not a wait for anything.
        std::thread::sleep(std::time::Duration::from_secs(1));
        signal(run.pid(), libc::SIGCONT);
        (reference.join().expect("the reference run"), run.finish())
    });
    for run in [&reference, &stalled] {
        assert!(run.output.status.success(), "{}", run.stderr());
    }
    let s = stalled.summary();
    let faults = &s.supervisor.faults;
    let stalls: Vec<&str> = faults
        .iter()
        .filter(|f| f.kind == "stall")
        .map(|f| f.process.as_str())
        .collect();
    assert_eq!(stalls, ["vmc", "estimator", "planner", "sim"], "{faults:?}");
    assert_eq!(s.late_commands, 0);
    assert!(
        s.supervisor.mode_changes.is_empty(),
        "{:?}",
        s.supervisor.mode_changes
    );
    assert_eq!(s.ticks, 22_000);
    assert_eq!(s.supervisor.commands_seen, s.ticks + 1);
    for (topic, lost) in &s.mcap.lost {
        assert_eq!(*lost, 0, "{topic}");
    }
    // The stalls were seen (the heartbeat fell silent) and changed nothing.
    let silent = events(&stalled)
        .iter()
        .filter(|e| matches!(e.event, Event::Unresponsive { .. }))
        .count();
    assert!(silent >= 1, "no stall was seen");
    assert!(
        reference.truth() == stalled.truth(),
        "truth.csv differs from trot_forward_0_1's"
    );
    assert_clean(&reference);
    assert_clean(&stalled);
}

#[test]
fn the_in_process_runner_gives_the_processes_truth_byte_for_byte() {
    for launch in [
        "configs/launch/trot_forward_0_1.ron",
        "configs/launch/sine.ron",
    ] {
        let (processes, in_process) = std::thread::scope(|s| {
            let p = s.spawn(|| run_launch(launch, "mp", &[]));
            let i = run_launch(launch, "ip", &["--in-process"]);
            (p.join().expect("the multi-process run"), i)
        });
        for run in [&processes, &in_process] {
            assert!(run.output.status.success(), "{launch}: {}", run.stderr());
        }
        let (a, b) = (processes.summary(), in_process.summary());
        assert_eq!(b.outcome, Outcome::Completed);
        assert_eq!(a.ticks, b.ticks, "{launch}");
        assert_eq!(
            a.supervisor.commands_seen, b.supervisor.commands_seen,
            "{launch}"
        );
        assert!(
            processes.truth() == in_process.truth(),
            "{launch}: the in-process truth.csv differs from the processes'"
        );
        // The same run folder.
        for file in [
            "summary.json",
            "events.jsonl",
            "run.mcap",
            "replay.html",
            "series.csv",
        ] {
            assert!(in_process.out.join(file).is_file(), "{launch}: no {file}");
        }
        assert_clean(&processes);
    }
}

/// `supervisor resim RUN_DIR --process STAGE [ARGS]`: its stdout; it must succeed.
fn resim(run: &Run, stage: &str, args: &[&str]) -> String {
    let out = std::process::Command::new(supervisor())
        .current_dir(root())
        .arg("resim")
        .arg(&run.out)
        .args(["--process", stage])
        .args(args)
        .output()
        .expect("the supervisor runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "resim {stage}: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn every_stage_of_a_recorded_trot_replays_bit_for_bit_and_another_config_is_measured() {
    let launch = "configs/launch/trot_forward_0_3.ron";
    let run = shared_run(launch);
    assert!(run.output.status.success(), "{}", run.stderr());
    let ticks = run.summary().ticks + 1;
    for stage in ["sim", "estimator", "planner", "vmc"] {
        let said = resim(&run, stage, &[]);
        let identical = said
            .lines()
            .filter(|l| l.contains("identical to the record bit for bit"));
        let streams = if stage == "sim" { 3 } else { 1 };
        assert_eq!(identical.count(), streams, "{stage}: {said}");
        if stage != "planner" {
            assert!(
                said.contains(&format!("{ticks} outputs replayed, {ticks} recorded")),
                "{stage}: every tick's output: {said}"
            );
        }
    }
    // Another estimator (joint kinematics alone) on the same recorded inputs: it departs at
    // once, and its figures against the recorded truth are worse than the record's.
    let said = resim(
        &run,
        "estimator",
        &["--config", "configs/controllers/estimator_kinematic.ron"],
    );
    assert!(said.contains("departs from the record at output"), "{said}");
    let rmse: Vec<f64> = said
        .lines()
        .find(|l| l.contains("velocity RMSE against the recorded truth"))
        .unwrap_or_else(|| panic!("no RMSE: {said}"))
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .filter_map(|w| w.parse().ok())
        .collect();
    let (now, then) = (rmse[0], rmse[1]);
    assert!(
        now > then && then > 0.0,
        "kinematic {now} against the record's {then}: {said}"
    );
    assert_clean(&run);
}

#[test]
fn a_run_paced_at_real_time_takes_the_scenarios_time_and_leaves_its_trace_unchanged() {
    let launch = "configs/launch/stand.ron";
    let (paced, unpaced) = std::thread::scope(|s| {
        let p = s.spawn(|| run_launch(launch, "paced", &["--pace", "1"]));
        let u = run_launch(launch, "unpaced", &[]);
        (p.join().expect("the paced run"), u)
    });
    for run in [&paced, &unpaced] {
        assert!(run.output.status.success(), "{}", run.stderr());
    }
    assert!(
        paced.truth() == unpaced.truth(),
        "the paced truth.csv differs from the unpaced one"
    );
    // A lower bound only: pacing holds the clock back, however loaded the machine.
    let s = paced.summary();
    assert!(
        s.wall_time_s >= 0.9 * s.sim_time_s,
        "paced at 1: {} s of sim time in {} s",
        s.sim_time_s,
        s.wall_time_s
    );
    assert!(
        paced.stderr().contains("paced at 1× real time"),
        "{}",
        paced.stderr()
    );
    let refused = run_launch(launch, "pace-rt", &["--pace", "1", "--mode", "realtime"]);
    assert_eq!(
        refused.output.status.code(),
        Some(2),
        "{}",
        refused.stderr()
    );
    assert!(refused.stderr().contains("--pace"), "{}", refused.stderr());
    for run in [&paced, &unpaced, &refused] {
        assert_clean(run);
    }
}

#[test]
fn what_needs_processes_is_refused_in_process_naming_the_field() {
    let run = run_launch(
        "configs/launch/lockstep_stalls.ron",
        "ipf",
        &["--in-process"],
    );
    assert_eq!(run.output.status.code(), Some(2), "{}", run.stderr());
    let err = run.stderr();
    assert!(
        err.contains("lockstep_stalls.ron") && err.contains("faults:"),
        "{err}"
    );
}

/// A lockstep trot (trot_forward_0_1's scenario) with `faults` (launch-file syntax).
fn trot_with_faults(name: &str, faults: &str) -> TempFile {
    stack_launch(
        name,
        "trot_forward_0_1.ron",
        "",
        &format!("wall_timeout_s: Some(120.0),\n    faults: [{faults}],"),
    )
}

#[test]
fn a_dropped_window_of_plans_injected_from_ctl_completes_in_lockstep() {
    // `ctl inject planner 'Drop(ticks: 10)'` once stopped the sim for good: the VMC waited for
    // a plan between two due ticks.
    let launch = trot_with_faults("ctl_drop", "");
    let mut bg = Background::start(launch.to_str().unwrap(), "ctldrop");
    bg.wait_for_sim_time(5.0);
    let (ok, text) = bg.ctl(&["inject", "planner", "Drop(ticks: 10)"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let drop = s
        .supervisor
        .faults
        .iter()
        .find(|f| f.kind == "drop")
        .expect("the drop in the summary");
    assert_eq!(drop.process, "planner");
    assert_eq!(s.supervisor.commands_seen, s.ticks + 1);
    assert_clean(&run);
}

#[test]
fn stages_that_withhold_between_due_ticks_complete_and_twice_the_same() {
    // Windows that end between two plan ticks (the planner's period is 5 ticks): a dropped or
    // corrupted estimate at a due tick makes the next estimate due; dropped and corrupted plans
    // are held until the planner's next due tick; dropped commands are held by the sim.
    let faults = "
        (at_s: 3.0031, process: \"estimator\", fault: Drop(ticks: 3)),
        (at_s: 4.0022, process: \"estimator\", fault: Corrupt(ticks: 4, value: Nan)),
        (at_s: 5.0004, process: \"planner\", fault: Drop(ticks: 7)),
        (at_s: 6.0003, process: \"planner\", fault: Corrupt(ticks: 8, value: OutOfRange)),
        (at_s: 7.0011, process: \"vmc\", fault: Drop(ticks: 3)),
        (at_s: 8.0013, process: \"vmc\", fault: Corrupt(ticks: 2, value: Inf)),
    ";
    let launch = trot_with_faults("withheld", faults);
    let (a, b) = run_twice(launch.to_str().unwrap(), "withheld");
    for run in [&a, &b] {
        assert!(run.output.status.success(), "{}", run.stderr());
        let s = run.summary();
        assert_eq!(s.outcome, Outcome::Completed);
        assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
        assert_eq!(s.supervisor.faults.len(), 6, "{:?}", s.supervisor.faults);
        // Every tick had its command but those the faults took: a withheld one for each
        // estimate dropped or corrupted (3 + 4), the VMC's dropped (3) and corrupted (2) ones.
        assert_eq!(s.supervisor.commands_seen, s.ticks + 1 - 12);
        assert_clean(run);
    }
    assert!(
        a.truth() == b.truth(),
        "two runs with the same faults differ"
    );
}

#[test]
fn a_process_that_waits_for_what_it_never_gets_is_reported_as_a_deadlock_and_fails_the_run() {
    // A planner that stops answering at tick 3000: the VMC waits for the plan due then, the sim
    // for the VMC's command, the estimator for the sim's sensors, the planner for an estimate.
    let wrapper = executable_file(
        "silent_planner",
        &format!(
            "#!/bin/sh\nPYTHONPATH={} exec {} {} \"$@\"\n",
            root().join("python").display(),
            python().display(),
            fixture("silent_planner.py"),
        ),
    );
    let config = temp_file("silent.json", r#"{"silent_from_tick": 3000}"#);
    let launch = stack_launch(
        "deadlock",
        "trot_forward_0_1.ron",
        "",
        "wall_timeout_s: Some(120.0),",
    );
    // The planner entry: the silent planner with its config.
    let text = std::fs::read_to_string(&*launch).unwrap().replace(
        &format!(
            "config: Some(\"{}\"), ",
            root().join("configs/controllers/planner.ron").display()
        ),
        &format!(
            "config: Some(\"{}\"), command: Some(\"{}\"), ",
            config.display(),
            wrapper.display()
        ),
    );
    let launch = temp_file("deadlock.ron", &text);
    let run = run_launch(launch.to_str().unwrap(), "deadlock", &[]);
    assert_eq!(run.output.status.code(), Some(1), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Failed);
    assert!(s.reason.starts_with("deadlock:"), "{}", s.reason);
    let chain = s
        .supervisor
        .deadlock
        .as_ref()
        .expect("the chain in summary.json");
    let vmc = chain
        .iter()
        .find(|l| l.process == "vmc")
        .expect("the vmc waits");
    assert_eq!(
        (vmc.service.as_str(), vmc.from.as_str()),
        ("planner/plan", "planner")
    );
    assert_eq!(vmc.tick, 3000, "{chain:?}");
    let planner = chain
        .iter()
        .find(|l| l.process == "planner")
        .expect("the planner waits");
    assert_eq!(planner.service, "estimator/estimate");
    let sim = chain
        .iter()
        .find(|l| l.process == "sim")
        .expect("the sim waits");
    assert_eq!((sim.service.as_str(), sim.tick), ("vmc/command", 3000));
    // Said in events.jsonl, at the sim time the stack stopped.
    let events = run.events();
    let said = events
        .iter()
        .find(|e| matches!(e.event, Event::Deadlock { .. }))
        .expect("a deadlock event");
    assert!((said.sim_time_s - 3.0).abs() < 0.01, "{}", said.sim_time_s);
    assert!(s.sim_time_s < 3.01, "the sim went on to {} s", s.sim_time_s);
    assert_clean(&run);
}

#[test]
fn a_lockstep_campaign_of_every_fault_on_every_process_completes_twice_the_same() {
    // Seed 7 draws every kind (delays, drops and corruptions between due ticks, stalls of
    // every process and the sim, rogue publishers, kills of actives and of standbys) and four
    // planner swaps landing mid-fault, into a trot with hot standbys. The campaign fails on a
    // fall, a failed run or a leak, and `--twice` on two truth.csv that differ.
    let out = std::env::temp_dir().join(format!("qv-test-{}", unique("campaign")));
    let o = std::process::Command::new(supervisor())
        .current_dir(root())
        .args([
            "campaign",
            "--faults",
            "40",
            "--minutes",
            "0.5",
            "--seed",
            "7",
        ])
        .args(["--mode", "lockstep", "--twice", "--out"])
        .arg(&out)
        .output()
        .expect("the supervisor runs");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("twice: truth.csv identical"), "{text}");
    let s = Summary::read(&out.join("run")).expect("the first run's summary");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell);
    let faults = &s.supervisor.faults;
    assert_eq!(faults.len(), 40, "{faults:?}");
    let standby_killed =
        |f: &&results::FaultRecord| f.standby && matches!(f.kind.as_str(), "kill" | "terminate");
    assert!(faults.iter().any(|f| standby_killed(&f)), "{faults:?}");
    assert!(s.supervisor.standby_takeovers > 0);
    assert!(!s.supervisor.swaps.is_empty());
    let _ = std::fs::remove_dir_all(&out);
}
