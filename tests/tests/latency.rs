//! The latency figures of a run: every hop's histogram filled from every tick, the end-to-end
//! figure equal to the hops it spans, compute time per output for each process.

mod common;

use common::*;

#[test]
fn every_hop_is_measured_and_the_end_to_end_equals_its_hops() {
    let run = run_launch("configs/launch/stand.ron", "latency", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let ticks = s["ticks"].as_u64().unwrap();
    let hop = |name: &str, what: &str| {
        s["latency_us"][name][what]
            .as_f64()
            .unwrap_or_else(|| panic!("latency_us.{name}.{what} in {}", s["latency_us"]))
    };
    for name in [
        "sensor_to_estimate",
        "estimate_to_command",
        "sensor_to_command",
        "plan_age_at_command",
        "command_to_applied",
    ] {
        // Every tick's sample (the supervisor reads the streams whole).
        let count = hop(name, "count") as u64;
        assert!(count >= ticks, "{name}: {count} of {ticks} ticks");
        assert!(hop(name, "p50") > 0.0 && hop(name, "p50") <= hop(name, "p99"));
        assert!(hop(name, "p99") <= hop(name, "max"));
    }
    // Sensor → command is sensor → estimate plus estimate → command, sample by sample, so the
    // means add up (HDR histograms keep 3 significant digits).
    let sum = hop("sensor_to_estimate", "mean") + hop("estimate_to_command", "mean");
    let e2e = hop("sensor_to_command", "mean");
    assert!(
        (e2e - sum).abs() <= 0.01 * e2e + 1.0,
        "e2e {e2e} µs, hops {sum} µs"
    );
    for p in ["sim", "estimator", "planner", "vmc"] {
        let c = &s["compute_us"][p];
        assert!(c["count"].as_u64().unwrap() > 0, "compute_us.{p}: {c}");
        assert!(c["p50"].as_f64().unwrap() > 0.0, "compute_us.{p}: {c}");
    }
    // The sim's step dominates the cycle.
    assert!(s["compute_us"]["sim"]["p50"].as_f64() > s["compute_us"]["vmc"]["p50"].as_f64());
    assert_clean(&run);
}
