//! The latency figures of a run: every hop's histogram filled from every tick, the end-to-end
//! figure equal to the hops it spans, compute time per output for each process.

use crate::common::*;

#[test]
fn every_hop_is_measured_and_the_end_to_end_equals_its_hops() {
    let run = run_launch("configs/launch/stand.ron", "latency", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let ticks = s.ticks;
    let hop = |name: &str| {
        s.latency_us
            .get(name)
            .unwrap_or_else(|| panic!("latency_us.{name} in {:?}", s.latency_us))
    };
    for name in [
        "sensor_to_estimate",
        "estimate_to_command",
        "sensor_to_command",
        "plan_age_at_command",
        "command_to_applied",
    ] {
        // Every tick's sample (the supervisor reads the streams whole).
        let h = hop(name);
        assert!(h.count >= ticks, "{name}: {} of {ticks} ticks", h.count);
        assert!(h.p50 > 0.0 && h.p50 <= h.p99);
        assert!(h.p99 <= h.max);
    }
    // Sensor → command is sensor → estimate plus estimate → command, sample by sample, so the
    // means add up (HDR histograms keep 3 significant digits).
    let sum = hop("sensor_to_estimate").mean + hop("estimate_to_command").mean;
    let e2e = hop("sensor_to_command").mean;
    assert!(
        (e2e - sum).abs() <= 0.01 * e2e + 1.0,
        "e2e {e2e} µs, hops {sum} µs"
    );
    for p in ["sim", "estimator", "planner", "vmc"] {
        let c = &s.compute_us[p];
        assert!(c.count > 0, "compute_us.{p}: {c:?}");
        assert!(c.p50 > 0.0, "compute_us.{p}: {c:?}");
    }
    // The sim's step dominates the cycle.
    assert!(s.compute_us["sim"].p50 > s.compute_us["vmc"].p50);
    assert_clean(&run);
    profile_matches_the_summary(&run, &s);
}

/// `supervisor profile DIR` on the run: its table is the summary's figures, and it draws its
/// two plots.
fn profile_matches_the_summary(run: &Run, s: &Summary) {
    let out = std::process::Command::new(supervisor())
        .arg("profile")
        .arg(&run.out)
        .output()
        .expect("starting supervisor profile");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut rows = 0;
    for line in stdout.lines().filter(|l| l.starts_with("| ")) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let name = cells[0];
        let Some(p) = s.latency_us.get(name).or(s.compute_us.get(name)) else {
            continue; // a header row
        };
        rows += 1;
        assert_eq!(cells[1], p.count.to_string(), "{name} count");
        for (i, (what, summary)) in [
            ("mean", p.mean),
            ("p50", p.p50),
            ("p90", p.p90),
            ("p99", p.p99),
            ("p999", p.p999),
            ("max", p.max),
        ]
        .into_iter()
        .enumerate()
        {
            let table: f64 = cells[2 + i].parse().expect("a number in the table");
            // The table rounds to 0.1 µs; the mean is rebuilt from bucket values.
            let tolerance = if what == "mean" {
                0.01 * summary + 0.1
            } else {
                0.051
            };
            assert!(
                (table - summary).abs() <= tolerance,
                "{name} {what}: table {table}, summary {summary}"
            );
        }
    }
    assert_eq!(rows, 5 + 4, "five hops and four processes:\n{stdout}");
    for png in ["profile_latency.png", "profile_compute.png"] {
        let bytes = std::fs::read(run.out.join(png)).expect(png);
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{png}: {} bytes",
            bytes.len()
        );
    }
}
