//! Realtime runs (the sim on the wall clock at 1 kHz, SCHED_FIFO): the deadlines and their
//! policies. They measure wall-clock behaviour, so they must not share the machine with other
//! tests: cargo runs test binaries one after another, and the tests of this binary take a lock
//! so they also run one at a time.

mod common;

use std::sync::Mutex;

use common::*;
use results::{Detection, FaultRecord, MissCounts, ModeChange};

static ALONE: Mutex<()> = Mutex::new(());

fn misses<'a>(s: &'a Summary, process: &str) -> &'a MissCounts {
    s.supervisor
        .deadlines
        .get(process)
        .unwrap_or_else(|| panic!("deadlines.{process} in {:?}", s.supervisor.deadlines))
}

/// A minute of realtime trot with the hot standbys of `realtime_trot.ron`. Until 2026-12-15 it
/// was kept out of CI: the robot fell in 3 of 7 runs of 2026-12-14 — a bug of the estimator's
/// realtime predictions (found and fixed on 2026-12-15: they said sim time ≈ 0.001 s, so a late
/// sensor sample made the VMC's gait clock jump back).
#[test]
fn a_minute_of_realtime_trot_keeps_its_deadlines() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let run = run_launch("configs/launch/realtime_trot.ron", "rt60", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.mode, "realtime");
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    assert_eq!(s.ticks, 62_000);
    // Zero misses is not reachable on a machine whose own timer wake-ups are late by
    // milliseconds a few dozen times a minute (cyclictest figures in the closing note of the
    // supervisor issue), and the counts are a noisy machine's timing figures: reported, not
    // asserted. What is checked: the robot keeps trotting and every miss is accounted for.
    let mut total = 0;
    for p in ["estimator", "planner", "vmc"] {
        let m = misses(&s, p);
        assert_eq!(m.total, m.late + m.missing);
        total += m.total;
    }
    let ev = events(&run);
    let miss_events = ev
        .iter()
        .filter(|e| matches!(e.event, Event::DeadlineMiss { .. }))
        .count() as u64;
    assert!(miss_events > 0 || total == 0);
    assert!(
        miss_events <= total,
        "{miss_events} events for {total} misses"
    );
    // The robot trotted the commanded speeds (0.3 m/s, then 0.5 m/s).
    let v = mean_forward_mps(&run, 5.0, 19.5);
    assert!((v - 0.3).abs() < 0.06, "{v} m/s in 5–19.5 s");
    // A VM stall of a few ms can let the sim's watchdog damp a tick or two: reported, and
    // bounded far below what a silent controller would give (every tick after watchdog_s).
    assert!(s.watchdog_ticks < 100, "{}", s.watchdog_ticks);
    let p99 = s.latency_us["sensor_to_command"].p99;
    assert!(p99 > 0.0);
    assert_clean(&run);
}

/// Whether the run entered `mode` between `from_s` and `to_s` of sim time.
fn entered(changes: &[ModeChange], mode: &str, from_s: f64, to_s: f64) -> bool {
    changes
        .iter()
        .any(|c| c.to == mode && c.at_s >= from_s && c.at_s <= to_s)
}

/// The run's mode at `t_s` of sim time.
fn mode_at(changes: &[ModeChange], t_s: f64) -> &str {
    changes
        .iter()
        .rev()
        .find(|c| c.at_s <= t_s)
        .map_or("nominal", |c| c.to.as_str())
}

fn faults(s: &Summary) -> &Vec<FaultRecord> {
    &s.supervisor.faults
}

#[test]
fn late_samples_are_all_detected_and_engage_their_policies() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let run = run_launch("configs/launch/deadline_faults.ron", "rtlate", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let f = faults(&s);
    let delays: Vec<(&str, f64)> = f.iter().map(|r| (r.process.as_str(), r.at_s)).collect();
    assert_eq!(delays.len(), 6, "{f:?}");
    // Every output the switch delayed (2, 5, 20 ms) was detected late: injected = detected.
    // A machine that is itself late now and then may add one.
    for r in f {
        assert_eq!(r.kind, "delay");
        let (late, injected) = (r.late, r.injected);
        assert!(injected >= 1, "{r:?}");
        assert!(late >= injected && late <= injected + 1, "{r:?}");
        assert!(r.recovered_at_s.is_some(), "{r:?}");
    }
    // The policies: the VMC held the plan while the planner was late, stood safely while the
    // estimate was late beyond 20 ticks, and the stack came back to nominal each time.
    let changes = &s.supervisor.mode_changes;
    let entered = |mode: &str, from: f64, to: f64| entered(changes, mode, from, to);
    // In hold_plan within half a second of each late window's start (a natural miss just
    // before may have put it there already).
    let mode_at = |t: f64| mode_at(changes, t);
    for at in [4.0, 6.0, 8.0] {
        let held = mode_at(at) == "hold_plan" || entered("hold_plan", at, at + 0.5);
        assert!(held, "{at}: {changes:?}");
    }
    assert!(entered("safe_stand", 15.0, 15.2), "{changes:?}");
    assert!(entered("nominal", 15.05, 20.0), "{changes:?}");
    let ev = events(&run);
    for (process, kind) in [
        ("planner", "policy_engaged"),
        ("estimator", "policy_engaged"),
        ("estimator", "policy_released"),
    ] {
        assert!(
            ev.iter()
                .any(|e| e.event.kind() == kind && e.process == process),
            "no {kind} for {process}"
        );
    }
    // The trot went on.
    let v = mean_forward_mps(&run, 16.0, 20.0);
    assert!((v - 0.3).abs() < 0.05, "{v} m/s");
    assert_clean(&run);
}

#[test]
fn one_fault_of_each_kind_is_detected_and_the_robot_trots_on() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let run = run_launch("configs/launch/faults.ron", "rtfaults", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let f = faults(&s);
    assert_eq!(f.len(), 15, "{f:?}");
    for r in f {
        assert!(r.detected_at_s.is_some(), "undetected: {r:?}");
        assert!(r.recovered_at_s.is_some(), "unrecovered: {r:?}");
        match r.kind.as_str() {
            // Injected = detected.
            "drop" => assert_eq!(r.missing, r.injected, "{r:?}"),
            "corrupt" => {
                assert!(r.injected >= 1, "{r:?}");
                assert_eq!(r.rejected, r.injected, "{r:?}");
            }
            "delay" => assert!(r.late >= r.injected, "{r:?}"),
            "rogue" => assert_eq!(r.rejected, 5, "{r:?}"),
            "kill" | "terminate" => assert_eq!(r.detected_by, Some(Detection::Exit), "{r:?}"),
            "stall" => assert!(r.detected >= 1, "{r:?}"),
            other => panic!("unexpected fault kind {other}"),
        }
    }
    let restarts = &s.supervisor.restarts;
    assert_eq!(restarts["planner"], 2);
    // The killed VMC and estimator: each one's hot standby took over at once, the dead one
    // came back as the standby.
    assert_eq!(restarts["estimator"], 1);
    assert_eq!(restarts["vmc"], 1);
    let incidents = &s.supervisor.incidents;
    assert_eq!(s.supervisor.standby_takeovers, 2, "{incidents:?}");
    for process in ["vmc", "estimator"] {
        let kill = incidents
            .iter()
            .find(|i| i.process == process)
            .unwrap_or_else(|| panic!("the {process}'s incident"));
        assert!(kill.standby_took_over, "{kill:?}");
        assert!(kill.detection_ms.expect("detection_ms") < 20.0, "{kill:?}");
    }
    let v = mean_forward_mps(&run, 39.0, 42.5);
    assert!((v - 0.3).abs() < 0.08, "{v} m/s after the VMC's kill");
    // The estimator's standby drove on: no safe stand for its death at 43 s.
    let safe_stands: Vec<_> = s
        .supervisor
        .mode_changes
        .iter()
        .filter(|m| m.to == "safe_stand" && m.at_s >= 42.9)
        .collect();
    assert!(safe_stands.is_empty(), "{safe_stands:?}");
    // Corrupted commands never became torques: the sim refused each one.
    let vmc_corrupt: u64 = f
        .iter()
        .filter(|r| r.kind == "corrupt" && r.process == "vmc")
        .map(|r| r.injected)
        .sum();
    assert!(s.process_counters["sim"].rejected_samples >= vmc_corrupt);
    let v = mean_forward_mps(&run, 44.5, 48.0);
    assert!((v - 0.3).abs() < 0.08, "{v} m/s after the last restart");
    assert_clean(&run);
}

/// The realtime trot of trot_ctl.ron's scenario with the VMC's hot standby, to drive with ctl.
fn realtime_with_vmc_standby(name: &str) -> TempFile {
    launch_file(name, "Realtime", "trot_60s.ron", "", "standby: true", "")
}

#[test]
fn a_swap_candidate_whose_check_hangs_blinds_nothing_a_vmc_kill_meanwhile_is_taken_over() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let launch = realtime_with_vmc_standby("hanging_check");
    let mut run = Background::start(launch.to_str().unwrap(), "hangcheck");
    run.wait_for_sim_time(4.0);
    // The swap's check hangs (until its 10 s bound); the VMC is killed while it does.
    let swap = {
        let domain = run.domain.clone();
        std::thread::spawn(move || {
            std::process::Command::new(supervisor())
                .current_dir(root())
                .args(["ctl", "--domain", &domain, "swap", "planner", "--command"])
                .arg(fixture("hanging_check.sh"))
                .args(["--config", "configs/controllers/planner.ron"])
                .output()
                .expect("ctl runs")
        })
    };
    // ctl answers status while the check hangs: the loop is not blinded.
    let status = run.wait_for_sim_time(5.0);
    assert_eq!(status["swap_in_progress"], false, "{status}");
    let (ok, text) = run.ctl(&["inject", "vmc", "Kill()"]);
    assert!(ok, "{text}");
    let refused = swap.join().expect("the swap's ctl");
    run.wait_for_sim_time(8.0);
    let (ok, _) = run.ctl(&["stop"]);
    assert!(ok);
    let done = run.finish();
    let s = done.summary();
    // The candidate's check timed out and the swap was refused.
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("did not answer within"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let kill = s
        .supervisor
        .incidents
        .iter()
        .find(|i| i.process == "vmc")
        .expect("the VMC's death");
    // Seen at once (the hang blinded the supervisor for 8 s before: 8 039 watchdog ticks) and
    // taken over by the standby: the watchdog drives the robot for a tick or none (0 in two
    // runs, 1 in a third; the bound leaves room for a loaded machine).
    assert!(kill.standby_took_over, "{kill:?}");
    assert!(kill.detection_ms.is_some_and(|ms| ms < 1000.0), "{kill:?}");
    assert!(
        s.watchdog_ticks < 500,
        "{} watchdog ticks",
        s.watchdog_ticks
    );
    assert!(!s.fell);
    assert_clean(&done);
}

/// A launch file of the project's stack on `scenario` that takes operator commands.
fn drivable(name: &str, mode: &str, scenario: &str) -> TempFile {
    launch_file(name, mode, scenario, "", "", "operator: Some(Resume),")
}

#[test]
fn ctl_drive_changes_the_speed_of_a_realtime_trot() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let launch = drivable("rtdrive", "Realtime", "trot_forward_0_3.ron");
    let mut bg = Background::start(launch.to_str().unwrap(), "rtdrive");
    bg.wait_for_sim_time(3.0);
    let (ok, answer) = bg.ctl(&["drive", "--forward", "0.6", "--for", "6"]);
    assert!(ok, "{answer}");
    let from_s = driven_from_s(&answer);
    bg.wait_for_sim_time(from_s + 7.0);
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    let s = run.summary();
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let driven = mean_forward_mps(&run, from_s + 2.5, from_s + 6.0);
    println!("realtime drive: {driven:.3} m/s for 0.6 from {from_s} s");
    assert!(
        (driven - 0.6).abs() <= 0.06,
        "driven at 0.6 m/s from {from_s} s: {driven} m/s"
    );
    assert_clean(&run);
}

/// A tmux server of the test's own (its socket named for the test), ended on every way out.
struct Tmux(String);

impl Tmux {
    fn cmd(&self) -> std::process::Command {
        let mut c = std::process::Command::new("tmux");
        c.args(["-L", &self.0]);
        c
    }
    fn run(&self, args: &[&str]) -> bool {
        self.cmd()
            .args(args)
            .status()
            .expect("tmux runs (.ci/run installs it)")
            .success()
    }
    fn screen(&self) -> String {
        let o = self
            .cmd()
            .args(["capture-pane", "-p", "-t", "teleop"])
            .output()
            .expect("tmux runs");
        String::from_utf8_lossy(&o.stdout).into_owned()
    }
    /// Polls the pane until it shows `text` (bounded).
    fn wait_for(&self, text: &str) -> String {
        let started = std::time::Instant::now();
        loop {
            let screen = self.screen();
            if screen.contains(text) {
                return screen;
            }
            assert!(
                started.elapsed().as_secs() < 30,
                "the teleop never showed `{text}`:\n{screen}"
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self
            .cmd()
            .arg("kill-server")
            .stderr(std::process::Stdio::null())
            .status();
    }
}

#[test]
fn ctl_teleop_driven_through_tmux_turns_the_robot() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let launch = drivable("teleop", "Lockstep", "trot_in_place.ron");
    let mut bg = Background::start_with(launch.to_str().unwrap(), "teleop", &["--pace", "2"]);
    bg.wait_for_sim_time(3.0);
    let tmux = Tmux(format!("qv-{}", bg.domain));
    let teleop = format!(
        "cd {} && {} ctl --domain {} teleop",
        root().display(),
        supervisor().display(),
        bg.domain
    );
    assert!(tmux.run(&[
        "new-session",
        "-d",
        "-s",
        "teleop",
        "-x",
        "160",
        "-y",
        "12",
        &teleop
    ]));
    tmux.wait_for("q quit");
    // Three presses of ← : 0.6 rad/s to the left, shown live.
    for _ in 0..3 {
        assert!(tmux.run(&["send-keys", "-t", "teleop", "Left"]));
    }
    let screen = tmux.wait_for("+0.60 rad/s yaw");
    assert!(screen.contains("driving from tick"), "{screen}");
    let t0 = bg.status().expect("status")["sim_time_s"].as_f64().unwrap();
    bg.wait_for_sim_time(t0 + 4.0);
    assert!(tmux.run(&["send-keys", "-t", "teleop", "q"]));
    bg.wait_for_sim_time(t0 + 5.0);
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert!(!run.summary().fell);
    let turned = heading_at(&run, t0 + 4.0) - heading_at(&run, t0 + 1.0);
    println!("teleop: turned {turned:.3} rad in 3 s at 0.6 rad/s");
    // 3 s at 0.6 rad/s: 1.8 rad; in place the heading holds (yaw drift ≤ 0.05 rad).
    assert!(
        (turned - 1.8).abs() <= 0.3,
        "turned {turned} rad in 3 s at 0.6 rad/s"
    );
    let said: Vec<_> = run
        .events()
        .into_iter()
        .filter(|e| e.event.kind() == "operator_command")
        .collect();
    assert!(said.len() >= 3, "every key press is an event: {said:?}");
    assert_clean(&run);
}

/// realtime_trot.ron's stack (its deadlines, priorities and CPUs; no standbys) on `scenario` (a
/// path), `planner` the planner entry's command and config, `extra` more of the launch file's
/// fields.
fn realtime_stack(name: &str, scenario: &str, planner: &str, extra: &str) -> TempFile {
    let c = root().join("configs");
    let text = format!(
        r#"Launch(
    name: "{name}",
    robot: "{robot}",
    scenario: "{scenario}",
    mode: Realtime,
    {extra}
    processes: [
        (
            name: "estimator",
            config: Some("{ctrl}/estimator.ron"),
            rt: (priority: Some(80), cpu: Some(1), lock_memory: true),
            deadline: Some((budget_us: 400, on_miss: SafeStand(after: 20))),
        ),
        (
            name: "planner",
            {planner},
            after: ["estimator"],
            rt: (priority: Some(70), cpu: Some(1), lock_memory: true),
            // A plan through the network: 5 ms (a local one has 2).
            deadline: Some((budget_us: 5000, on_miss: HoldPlan)),
        ),
        (
            name: "vmc",
            config: Some("{ctrl}/vmc.ron"),
            after: ["estimator", "planner"],
            rt: (priority: Some(80), cpu: Some(1), lock_memory: true),
            deadline: Some((budget_us: 700, on_miss: Watchdog)),
        ),
        (
            name: "sim",
            after: ["estimator", "planner", "vmc"],
            rt: (priority: Some(90), cpu: Some(0), lock_memory: true),
        ),
    ],
)"#,
        robot = c.join("robots/a1.ron").display(),
        ctrl = c.join("controllers").display(),
    );
    temp_file(&format!("{name}.ron"), &text)
}

/// The pid of the bridge of the run in `domain`.
fn bridge_of(domain: &str) -> i32 {
    std::fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .find_map(|e| {
            let argv = std::fs::read(e.path().join("cmdline")).ok()?;
            let argv: Vec<String> = argv
                .split(|b| *b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            (argv[0].ends_with("/bridge") && argv.iter().any(|a| a == domain))
                .then(|| e.file_name().to_str()?.parse().ok())?
        })
        .unwrap_or_else(|| panic!("no bridge of {domain}"))
}

/// The planner role served from a second host (a network namespace, through the bridge): the
/// link delayed 50 ms each way for 2 s, then losing 10 % of its packets each way for 2 s, then
/// cut for 2 s, then the bridge killed. The robot's chain never waits on the network; a lost
/// remote planner is a late planner (its deadline counts it, the plan is held) and its plans
/// come back with the link.
#[test]
fn a_remote_planner_cut_off_is_a_late_planner_whose_plans_come_back_with_the_link() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    // A second host where the machine gives one (root); else the remote runs here and the cut
    // is the remote stopped (SIGSTOP): silent with its link up, which the proxy sees the same.
    let mut host = OtherHost::new()
        .inspect_err(|why| {
            println!("no second host ({why}): no delay or loss, the cut is the remote stopped")
        })
        .ok();
    // Delay and loss where the machine can make them (else said, and the cut and the kill
    // only).
    let delay_and_loss = host.as_ref().is_some_and(|h| {
        h.can_delay_and_lose()
            .inspect_err(|why| println!("no delay or loss on the link: {why}"))
            .is_ok()
    });
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let here = format!("tcp/127.0.0.1:{port}");
    let far = match &host {
        Some(h) => format!("tcp/{}:{port}", h.here_ip),
        None => here.clone(),
    };
    let trot = std::fs::read_to_string(root().join("configs/scenarios/trot_forward_0_3.ron"))
        .expect("the scenario");
    let scenario = temp_file(
        "trot_15s.ron",
        &trot.replacen("duration_s: 22.0", "duration_s: 15.0", 1),
    );
    let scenario = scenario.to_str().expect("utf-8").to_owned();
    let proxy = proxy_config("remote_realtime", &here, "planner.ron");
    let launch = realtime_stack(
        "remote_realtime",
        &scenario,
        &format!(
            r#"command: Some("planner_proxy"), config: Some("{}")"#,
            proxy.display()
        ),
        &format!(
            "ready_timeout_s: 60.0, bridge: Some((listen: {})),",
            serde_json::to_string(&[&here, &far][..if host.is_some() { 2 } else { 1 }])
                .expect("JSON")
        ),
    );
    let mut bg = Background::start(launch.to_str().expect("utf-8"), "rtremote");
    let wrap: Vec<&str> = host.as_ref().map_or(Vec::new(), |h| h.wrap().to_vec());
    let remote = RemotePlanner::start_with(
        &wrap,
        &far,
        &bg.domain,
        "realtime",
        &scenario,
        "planner.ron",
        &["--lost-proxy-s", "3"],
    );
    let at = |s: &serde_json::Value| s["sim_time_s"].as_f64().expect("sim time");
    // Delayed, then lossy (where the machine can make them), then cut.
    let delayed_at = at(&bg.wait_for_sim_time(3.0));
    if let Some(h) = host.as_mut().filter(|_| delay_and_loss) {
        h.delay(Some(std::time::Duration::from_millis(50)));
    }
    let lossy_at = at(&bg.wait_for_sim_time(delayed_at + 2.0));
    if let Some(h) = host.as_mut().filter(|_| delay_and_loss) {
        h.delay(None);
        h.lose(Some(0.1));
    }
    let cut_at = at(&bg.wait_for_sim_time(lossy_at + 2.0));
    if let Some(h) = host.as_mut().filter(|_| delay_and_loss) {
        h.lose(None);
    }
    let cut = |on: bool| match &host {
        Some(h) => h.cut(on),
        None => remote.pause(on),
    };
    cut(true);
    let restored_at = at(&bg.wait_for_sim_time(cut_at + 2.0));
    cut(false);
    let killed_at = at(&bg.wait_for_sim_time(12.0));
    // SAFETY: a signal to the run's bridge, which this test's run started.
    assert_eq!(
        unsafe { libc::kill(bridge_of(&bg.domain), libc::SIGKILL) },
        0
    );
    let run = bg.finish();
    let counts = remote.finish();
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let changes = &s.supervisor.mode_changes;
    println!(
        "remote planner: delayed {delayed_at:.2}–{lossy_at:.2} s, lossy {lossy_at:.2}–{cut_at:.2} s, \
         cut {cut_at:.2}–{restored_at:.2} s, bridge killed at {killed_at:.2} s; \
         remote {counts}; planner {:?}, estimator {:?}, vmc {:?}; modes {changes:?}",
        misses(&s, "planner"),
        misses(&s, "estimator"),
        misses(&s, "vmc"),
    );
    assert!(!s.fell, "fell at {:?} s", s.fell_at_s);
    let entered = |mode: &str, from: f64, to: f64| entered(changes, mode, from, to);
    let mode_at = |t: f64| mode_at(changes, t);
    // Held at `t` or within a second of it (a remote plan late now and then, as at the run's
    // start, may have put it there already).
    let held = |t: f64| mode_at(t) == "hold_plan" || entered("hold_plan", t, t + 1.0);
    // Cut off: the plan held (the planner's deadline is 5 ms, a plan every 5 ms) through the
    // cut; the plans back (nominal) within 4 s of the link (TCP's retransmission backs off
    // while the link is down); the bridge killed: held again.
    // 100 ms away, a planner of a 5 ms deadline is a late one: held (its newest late plan
    // still goes out; 10 % loss adds TCP's retransmissions to that).
    if delay_and_loss {
        assert!(held(delayed_at + 0.2), "{changes:?}");
    }
    assert!(held(cut_at), "{changes:?}");
    assert!(
        !entered("nominal", cut_at + 1.0, restored_at),
        "nominal while cut off: {changes:?}"
    );
    assert!(
        entered("nominal", restored_at, restored_at + 4.0),
        "{changes:?}"
    );
    assert!(held(killed_at), "{changes:?}");
    assert!(misses(&s, "planner").missing > 0);
    // The remote stepped through the whole run but the cut, and refused nothing.
    assert!(counts["steps"].as_u64().expect("steps") > 500, "{counts}");
    assert_eq!(counts["rejected"], 0, "{counts}");
    assert_clean(&run);
}
