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
    let a = shared_run("configs/launch/demo.ron");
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

/// The pid of the process of `domain` whose command line has `word` as its second argument
/// (`supervisor guard …`, `planner --domain …`).
fn pid_of(domain: &str, word: &str) -> Option<libc::pid_t> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: libc::pid_t = e.file_name().to_str()?.parse().ok()?;
        let bytes = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<String> = bytes
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let named = args.iter().any(|a| a == domain);
        let program = args.first()?.rsplit('/').next()?.to_owned();
        (named && (program == word || args.get(1).is_some_and(|a| a == word))).then_some(pid)
    })
}

/// Starts `launch` in the background and returns once all four children exist.
fn started(launch: &str, label: &str) -> (std::process::Child, String, std::path::PathBuf) {
    use std::process::Stdio;
    use std::time::{Duration, Instant};
    let (mut cmd, domain, out) = run_command(launch, label);
    let mut supervisor = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while ["estimator", "planner", "vmc", "sim_process"]
        .iter()
        .any(|p| pid_of(&domain, p).is_none())
    {
        assert!(Instant::now() < deadline, "the stack never started");
        assert!(
            supervisor.try_wait().unwrap().is_none(),
            "the supervisor ended early"
        );
        std::thread::yield_now();
    }
    (supervisor, domain, out)
}

#[test]
fn a_killed_supervisors_children_stopped_or_not_end_and_nothing_is_left() {
    use std::time::{Duration, Instant};
    // Killed a few seconds into the trot: the record has chunks to keep.
    let mut run = Background::start_with(
        "configs/launch/trot_ctl.ron",
        "stopkill",
        &["--pace", "max"],
    );
    run.wait_for_sim_time(5.0);
    let (domain, out) = (run.domain.clone(), run.out.clone());
    // A stopped child acts on no signal but SIGKILL and SIGCONT: PDEATHSIG's SIGTERM waits.
    let planner = pid_of(&domain, "planner").expect("the planner");
    // SAFETY: signals to a child of the run.
    unsafe { libc::kill(planner, libc::SIGSTOP) };
    run.kill();
    // The guard continues and ends every process of the run, then removes the domain's files.
    let killed = Instant::now();
    while !processes_of(&domain).is_empty() || !leftover_files(&domain).is_empty() {
        assert!(
            killed.elapsed() < Duration::from_secs(20),
            "20 s after the supervisor was killed: processes {:?}, files {:?}",
            processes_of(&domain),
            leftover_files(&domain)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // The record up to the kill: every event line whole, and run.mcap mended into a file an
    // indexed reader reads, with the messages up to its last complete chunk.
    let events = results::read_events(&out).expect("events.jsonl reads");
    assert!(
        events
            .iter()
            .any(|e| matches!(e.event, Event::Ready { .. })),
        "{events:?}"
    );
    let o = std::process::Command::new(crate::common::supervisor())
        .arg("repair")
        .arg(out.join("run.mcap"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(out.join("run.repaired.mcap")).expect("the repaired file");
    let summary = mcap::Summary::read(&bytes)
        .expect("an indexed file")
        .expect("with a summary");
    let stats = summary.stats.expect("statistics");
    assert!(stats.message_count > 1000, "{stats:?}");
    assert!(!summary.chunk_indexes.is_empty());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_killed_supervisors_children_exit_and_the_next_run_starts_clean() {
    use std::time::{Duration, Instant};
    let (mut supervisor, domain, out) = started("configs/launch/trot_ctl.ron", "kill");
    // The guard killed first: what is left is the children's own PR_SET_PDEATHSIG.
    let guard = pid_of(&domain, "guard").expect("the run's guard");
    // SAFETY: a signal to the run's guard.
    unsafe { libc::kill(guard, libc::SIGKILL) };
    supervisor.kill().unwrap();
    supervisor.wait().unwrap();
    // The children notice (PR_SET_PDEATHSIG) and exit on their own.
    let killed = Instant::now();
    while !processes_of(&domain).is_empty() {
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "children still running 10 s after the supervisor was killed: {:?}",
            processes_of(&domain)
        );
        std::thread::yield_now();
    }
    // Neither the killed supervisor nor its guard could clean the node up.
    assert!(
        !leftover_files(&domain).is_empty(),
        "a SIGKILLed supervisor without its guard leaves its node's files"
    );
    // The next run removes what the killed one left behind before it starts.
    assert_the_next_run_removes_what_was_left(&domain);
    let _ = std::fs::remove_dir_all(&out);
}
