//! Realtime runs (the sim on the wall clock at 1 kHz, SCHED_FIFO): the deadlines and their
//! policies. They measure wall-clock behaviour, so they must not share the machine with other
//! tests: cargo runs test binaries one after another, and the tests of this binary take a lock
//! so they also run one at a time.

mod common;

use std::sync::Mutex;

use common::*;
use serde_json::Value;

static ALONE: Mutex<()> = Mutex::new(());

fn misses(s: &Value, process: &str, what: &str) -> u64 {
    s["deadlines"][process][what]
        .as_u64()
        .unwrap_or_else(|| panic!("deadlines.{process}.{what} in {}", s["deadlines"]))
}

#[test]
fn a_minute_of_realtime_trot_keeps_its_deadlines() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let run = run_launch("configs/launch/realtime_trot.ron", "rt60", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["fell"], false, "fell at {}", s["fell_at_s"]);
    let ticks = s["ticks"].as_u64().unwrap();
    assert_eq!(ticks, 62_000);
    // Zero misses is not reachable on a machine whose own timer wake-ups are late by
    // milliseconds a few dozen times a minute (cyclictest figures in the closing note of the
    // supervisor issue); what is checked is that misses stay rare and are all accounted for.
    let mut total = 0;
    for p in ["estimator", "planner", "vmc"] {
        let m = misses(&s, p, "total");
        assert!(
            m <= ticks / 100,
            "{p}: {m} deadline misses in {ticks} ticks"
        );
        assert_eq!(m, misses(&s, p, "late") + misses(&s, p, "missing"));
        total += m;
    }
    let ev = events(&run);
    let miss_events = ev.iter().filter(|e| e["kind"] == "deadline_miss").count() as u64;
    assert!(miss_events > 0 || total == 0);
    assert!(
        miss_events <= total,
        "{miss_events} events for {total} misses"
    );
    // The sim held a command it did not get in time on at most 1 % of ticks.
    assert!(s["late_commands"].as_u64().unwrap() <= ticks / 100);
    let p99 = s["latency_us"]["sensor_to_command"]["p99"]
        .as_f64()
        .unwrap();
    assert!(p99 > 0.0);
    assert_clean(&run);
}

#[test]
fn late_planner_and_estimator_engage_their_policies() {
    let _alone = ALONE.lock().unwrap_or_else(|e| e.into_inner());
    let run = run_launch("configs/launch/deadline_faults.ron", "rtlate", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s["fell"], false, "fell at {}", s["fell_at_s"]);
    let applied = |p: &str| s["process_figures"][p]["faults_applied"].as_u64().unwrap();
    // Every output the switch delayed was seen late (the machine adds a few of its own).
    let (planner_delayed, estimator_delayed) = (applied("planner"), applied("estimator"));
    assert!(planner_delayed >= 20, "{planner_delayed}");
    assert!(estimator_delayed >= 5, "{estimator_delayed}");
    assert!(misses(&s, "planner", "late") >= planner_delayed);
    assert!(misses(&s, "estimator", "late") >= estimator_delayed);
    // The policies: the VMC held the plan while the planner was late, stood safely while the
    // estimate was late, and the stack came back to nominal.
    let changes = s["mode_changes"].as_array().unwrap();
    let entered = |mode: &str, from: f64, to: f64| {
        changes.iter().any(|c| {
            let t = c["at_s"].as_f64().unwrap();
            c["to"] == mode && t >= from && t <= to
        })
    };
    assert!(entered("hold_plan", 6.0, 6.7), "{changes:?}");
    assert!(entered("safe_stand", 12.0, 12.2), "{changes:?}");
    assert!(entered("nominal", 12.05, 19.0), "{changes:?}");
    let ev = events(&run);
    for (process, kind) in [
        ("planner", "policy_engaged"),
        ("estimator", "policy_engaged"),
        ("estimator", "policy_released"),
    ] {
        assert!(
            ev.iter()
                .any(|e| e["kind"] == kind && e["process"] == process),
            "no {kind} for {process}"
        );
    }
    // The trot went on.
    let v = mean_forward_mps(&run, 15.0, 20.0);
    assert!((v - 0.3).abs() < 0.05, "{v} m/s");
    assert_clean(&run);
}
