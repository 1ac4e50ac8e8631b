//! `supervisor rate-sweep`: the highest sustainable control rate. The realtime trot
//! (`realtime_trot.ron`, its scenario `trot_60s.ron`) run in real time at each rate, with the
//! control period, the per-stage budgets and the estimator's staleness threshold scaled to the
//! rate (the same fractions of a period, the same staleness in seconds), and the solver
//! iterations scaled down as the physics step shrinks (iterations × step constant). Prints
//! misses, late commands and latency per rate, and the highest rate without a miss. Not a test
//! (wall-clock figures of a noisy machine).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};

use crate::RateSweepArgs;

const BASE_SCENARIO: &str = "configs/scenarios/trot_60s.ron";
/// The base files' control rate, Hz, and solver iterations.
const BASE_RATE_HZ: f64 = 1000.0;
const BASE_SIM: &str = "sim: (dt_s: 0.001)";
const BASE_ITERATIONS: f64 = scenario::DEFAULT_SUBSTEPS as f64;

/// Multiplies the number that follows each `key` on the lines `scale` accepts by `factor`.
fn scale_numbers(
    text: &str,
    key: &str,
    factor: f64,
    scale: impl Fn(&str) -> bool,
) -> Result<String> {
    let mut out = String::new();
    for line in text.split_inclusive('\n') {
        let Some(at) = line.find(key).filter(|_| scale(line)) else {
            out.push_str(line);
            continue;
        };
        let start = at + key.len();
        let len = line[start..]
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap_or(line.len() - start);
        let value: f64 = line[start..start + len]
            .parse()
            .with_context(|| format!("no number after {key:?} in {line:?}"))?;
        out.push_str(&line[..start]);
        out.push_str(&format!("{:.0}", (value * factor).max(1.0)));
        out.push_str(&line[start + len..]);
    }
    Ok(out)
}

/// Writes the scenario and launch file of `rate_hz` into `dir`; returns the launch file.
fn write_run(root: &Path, dir: &Path, rate_hz: f64, seconds: f64) -> Result<PathBuf> {
    let factor = rate_hz / BASE_RATE_HZ;
    let iterations = (BASE_ITERATIONS / factor).round().max(1.0);
    let name = format!("trot_{:.0}hz", rate_hz);
    let base_scenario = std::fs::read_to_string(root.join(BASE_SCENARIO))?;
    let scenario = base_scenario
        .replace("name: \"trot_60s\"", &format!("name: \"{name}\""))
        .replace(
            BASE_SIM,
            &format!("sim: (dt_s: {}, substeps: {iterations:.0})", 1.0 / rate_hz),
        )
        .replace(
            "duration_s: 62.0",
            &format!("duration_s: {:.1}", seconds + 2.0),
        );
    ensure!(
        scenario.contains(&name) && scenario.contains(&format!("dt_s: {}", 1.0 / rate_hz)),
        "{BASE_SCENARIO} changed its layout"
    );
    let scenario_file = format!("{name}_scenario.ron");
    std::fs::write(dir.join(&scenario_file), scenario)?;

    let launch = crate::campaign::realtime_trot_as(root, &name, &scenario_file)?;
    // Budgets after the sensor stamp are fractions of the period; the planner's is its own
    // rate's (unchanged). The estimator's staleness threshold stays the same in seconds.
    let launch = scale_numbers(&launch, "budget_us: ", 1.0 / factor, |l| {
        !l.contains("HoldPlan")
    })?;
    let launch = scale_numbers(&launch, "SafeStand(after: ", factor, |_| true)?;
    let path = dir.join(format!("{name}_launch.ron"));
    std::fs::write(&path, launch)?;
    Ok(path)
}

pub fn run(args: &RateSweepArgs) -> Result<()> {
    if args
        .rates_hz
        .iter()
        .any(|r| !(r.is_finite() && *r >= 100.0))
    {
        bail!("--rates-hz: every rate must be at least 100 Hz");
    }
    ensure!(args.seconds > 0.0, "--seconds must be positive");
    let root = std::env::current_dir()?;
    let dir = crate::output_dir(&args.out, "rate-sweep")?;
    let mut rows = Vec::new();
    for &rate in &args.rates_hz {
        let launch = write_run(&root, &dir, rate, args.seconds)?;
        let out = dir.join(format!("{rate:.0}hz"));
        eprintln!("rate-sweep: {rate:.0} Hz for {} s …", args.seconds);
        crate::run_processes(
            launch,
            &out,
            runtime::ClockMode::Realtime,
            args.bin_dir.clone(),
        );
        let s = results::Summary::read(&out)
            .with_context(|| format!("the {rate:.0} Hz run wrote no summary"))?;
        rows.push((rate, s));
    }
    println!(
        "| rate Hz | misses (est / planner / vmc) | late commands | sensor→command p50 / p99 / max µs | sim step p50 µs | RTF | fell |"
    );
    println!("| ---: | --- | ---: | --- | ---: | ---: | --- |");
    let mut best = None;
    for (rate, s) in &rows {
        let miss = |p: &str| s.supervisor.deadline_misses.get(p).copied().unwrap_or(0);
        let total = miss("estimator") + miss("planner") + miss("vmc");
        let e2e = s.latency_us.get("sensor_to_command");
        let pick = |p: Option<&results::Percentiles>, f: fn(&results::Percentiles) -> f64| {
            p.map_or(f64::NAN, f)
        };
        println!(
            "| {rate:.0} | {total} ({} / {} / {}) | {} | {:.0} / {:.0} / {:.0} | {:.0} | {:.3} | {} |",
            miss("estimator"),
            miss("planner"),
            miss("vmc"),
            s.late_commands,
            pick(e2e, |p| p.p50),
            pick(e2e, |p| p.p99),
            pick(e2e, |p| p.max),
            pick(s.compute_us.get("sim"), |p| p.p50),
            s.real_time_factor,
            s.fell,
        );
        if total == 0 && s.late_commands == 0 && !s.fell {
            best = Some(best.map_or(*rate, |b: f64| b.max(*rate)));
        }
    }
    match best {
        Some(r) => println!(
            "highest rate without a miss over {} s: {r:.0} Hz",
            args.seconds
        ),
        None => println!(
            "no rate ran {} s without a miss on this machine",
            args.seconds
        ),
    }
    println!("runs: {}", dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_after_a_key_are_scaled_on_accepted_lines() {
        let text = "a (budget_us: 400, on_miss: X)\nb (budget_us: 2000, on_miss: HoldPlan)\n";
        let out = scale_numbers(text, "budget_us: ", 0.5, |l| !l.contains("HoldPlan")).unwrap();
        assert_eq!(
            out,
            "a (budget_us: 200, on_miss: X)\nb (budget_us: 2000, on_miss: HoldPlan)\n"
        );
    }
}
