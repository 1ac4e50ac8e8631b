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
