//! The foundation standing: the whole stack of real processes over real shared memory.

use crate::common::*;

#[test]
fn stand_holds_the_stand_height_and_leaves_nothing_behind() {
    let run = run_launch("configs/launch/stand.ron", "stand", &[]);
    assert!(
        run.output.status.success(),
        "supervisor failed:\n{}",
        run.stderr()
    );
    let s = run.summary();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.fell);
    assert!(s.sim_time_s >= 5.0, "{s:?}");
    assert_eq!(s.truth_samples_lost, 0);
    assert_eq!(s.late_commands, 0, "lockstep never holds a command");
    let stand = s.stand_height_m;
    let h = s.trunk_height_m.expect("trunk height");
    for (k, v) in [("min", h.min), ("mean", h.mean), ("max", h.max)] {
        assert!(
            (v - stand).abs() <= 0.01,
            "trunk height {k} {v} m, stand {stand} m"
        );
    }
    for p in ["sim", "estimator", "planner", "vmc"] {
        assert!(s.processes.iter().any(|x| x == p));
        assert!(s.process_counters[p].cycles > 0, "{p} ran");
    }
    assert!(s.real_time_factor > 0.0);
    assert!(s.leftover_files.is_empty());
    assert_clean(&run);
}

#[test]
fn two_lockstep_runs_give_identical_ground_truth() {
    let a = run_launch("configs/launch/demo.ron", "deta", &[]);
    let b = run_launch("configs/launch/demo.ron", "detb", &[]);
    assert!(a.output.status.success() && b.output.status.success());
    let (ta, tb) = (a.truth(), b.truth());
    assert!(ta.len() > 100_000, "a full trace");
    assert!(ta == tb, "ground-truth traces differ");
    assert_clean(&a);
    assert_clean(&b);
}

#[test]
fn two_runs_in_parallel_do_not_interfere() {
    let handles: Vec<_> = (0..2)
        .map(|i| {
            std::thread::spawn(move || {
                run_launch("configs/launch/stand.ron", &format!("par{i}"), &[])
            })
        })
        .collect();
    let runs: Vec<Run> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    for r in &runs {
        assert!(r.output.status.success(), "{}", r.stderr());
        let s = r.summary();
        assert_eq!(s.outcome, Outcome::Completed);
        assert_eq!(s.truth_samples_lost, 0);
        // Each stack saw exactly its own samples: one cycle of the estimator per sim tick.
        assert_eq!(s.process_counters["estimator"].cycles, s.ticks + 1);
        assert_clean(r);
    }
    assert!(
        runs[0].truth() == runs[1].truth(),
        "same scenario, same trace, even side by side"
    );
}

#[test]
fn a_killed_supervisors_children_exit_and_the_next_run_starts_clean() {
    use std::process::Stdio;
    use std::time::{Duration, Instant};

    let (mut cmd, domain, out) = run_command("configs/launch/trot_in_place.ron", "kill");
    let mut supervisor = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The run is under way once the sim has written its log and all four children exist.
    let deadline = Instant::now() + Duration::from_secs(60);
    while processes_of(&domain).len() < 4 {
        assert!(Instant::now() < deadline, "the stack never started");
        assert!(
            supervisor.try_wait().unwrap().is_none(),
            "the supervisor ended early"
        );
        std::thread::yield_now();
    }
    supervisor.kill().unwrap();
    supervisor.wait().unwrap();
    // The children notice (PR_SET_PDEATHSIG) and exit on their own within 1 s.
    let killed = Instant::now();
    while !processes_of(&domain).is_empty() {
        assert!(
            killed.elapsed() < Duration::from_secs(1),
            "children still running 1 s after the supervisor was killed: {:?}",
            processes_of(&domain)
        );
        std::thread::yield_now();
    }
    // The killed supervisor could not clean its own node up.
    assert!(
        !leftover_files(&domain).is_empty(),
        "a SIGKILLed supervisor leaves its node's files"
    );
    // The next run removes what the killed one left behind before it starts.
    let next = run_launch("configs/launch/stand.ron", "afterkill", &[]);
    assert!(next.output.status.success(), "{}", next.stderr());
    assert!(
        leftover_files(&domain).is_empty(),
        "files of the killed run remain: {:?}",
        leftover_files(&domain)
    );
    assert_clean(&next);
    let _ = std::fs::remove_dir_all(&out);
}
