//! `tools campaign`: N random faults over M minutes of trot, from a seed, and what became of
//! them — detections and their times, recoveries, falls, leaks. Not a test (it takes minutes);
//! its figures go in the fault-injection issue's closing note.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use results::FaultRecord;

use crate::CampaignArgs;
use supervisor::RunArgs;

/// The launch file a campaign's run is built from (its processes, deadlines and CPUs).
const BASE_LAUNCH: &str = "configs/launch/realtime_trot.ron";
/// Sim time before the first fault (stand-up and the trot settling), s.
const FIRST_FAULT_S: f64 = 4.0;
/// Sim time after the last fault, s.
const TAIL_S: f64 = 4.0;

/// One random fault in launch-file syntax.
fn random_fault(rng: &mut ChaCha8Rng) -> (&'static str, String) {
    let controllers = ["estimator", "planner", "vmc"];
    let who = controllers[rng.random_range(0..3)];
    // Windows in outputs: the planner publishes one plan per 5 ticks.
    let per_output: u64 = if who == "planner" { 5 } else { 1 };
    match rng.random_range(0..7) {
        0 => {
            let ms = [2.0, 5.0, 20.0][rng.random_range(0..3)];
            let n = 10 * per_output;
            (who, format!("Delay(delay_ms: {ms:.1}, ticks: {n})"))
        }
        1 => {
            let n = rng.random_range(1..6) * per_output;
            (who, format!("Drop(ticks: {n})"))
        }
        2 => {
            let v = ["Nan", "Inf", "OutOfRange"][rng.random_range(0..3)];
            let n = rng.random_range(1..6) * per_output;
            (who, format!("Corrupt(ticks: {n}, value: {v})"))
        }
        3 => {
            // Short enough for the robot to ride through on held commands.
            let ms = if who == "planner" {
                rng.random_range(50.0..200.0)
            } else {
                rng.random_range(5.0..20.0)
            };
            (who, format!("Stall(duration_ms: {ms:.0})"))
        }
        4 => {
            let whose = ["estimator", "planner", "vmc", "sim"][rng.random_range(0..4)];
            (whose, "Rogue(samples: 5)".to_owned())
        }
        5 => (who, "Kill(sigterm: true)".to_owned()),
        _ => (who, "Kill()".to_owned()),
    }
}

/// The text of `realtime_trot.ron` (its processes, deadlines and CPUs) as a launch file named
/// `name` for `scenario_file` (beside it), its robot and controllers named by absolute paths so
/// it can live in a run's folder. Also the rate sweep's base.
pub fn realtime_trot_as(root: &Path, name: &str, scenario_file: &str) -> Result<String> {
    let base = std::fs::read_to_string(root.join(BASE_LAUNCH))
        .with_context(|| format!("reading {BASE_LAUNCH}"))?;
    let configs = root.join("configs").canonicalize()?;
    let launch = base
        .replace("name: \"realtime_trot\"", &format!("name: \"{name}\""))
        .replace("../scenarios/trot_60s.ron", scenario_file)
        .replace("../robots/", &format!("{}/robots/", configs.display()))
        .replace(
            "../controllers/",
            &format!("{}/controllers/", configs.display()),
        );
    anyhow::ensure!(
        launch.contains(scenario_file) && launch.contains(&format!("name: \"{name}\"")),
        "{BASE_LAUNCH} changed its layout"
    );
    Ok(launch)
}

/// Writes the campaign's scenario and launch file into `dir`; returns the launch file.
fn write_run(args: &CampaignArgs, root: &Path, dir: &Path) -> Result<PathBuf> {
    let span_s = args.minutes * 60.0;
    let duration = FIRST_FAULT_S + span_s + TAIL_S;
    let base_scenario = std::fs::read_to_string(root.join("configs/scenarios/trot_30s.ron"))?;
    let scenario = base_scenario
        .replace("name: \"trot_30s\"", "name: \"campaign\"")
        .replace("duration_s: 30.0", &format!("duration_s: {duration:.1}"));
    anyhow::ensure!(scenario != base_scenario, "trot_30s.ron changed its layout");
    std::fs::write(dir.join("campaign_scenario.ron"), scenario)?;

    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let spacing = span_s / args.faults as f64;
    let mut faults = String::new();
    for i in 0..args.faults {
        let (process, fault) = random_fault(&mut rng);
        let at = FIRST_FAULT_S + spacing * (i as f64 + rng.random_range(0.0..0.5));
        faults += &format!("        (at_s: {at:.3}, process: \"{process}\", fault: {fault}),\n");
    }
    let launch = realtime_trot_as(root, "campaign", "campaign_scenario.ron")?;
    let launch = match launch.rfind(')') {
        Some(end) => format!(
            "{}    faults: [\n{faults}    ],\n)\n",
            launch[..end].trim_end()
        ),
        None => anyhow::bail!("{BASE_LAUNCH} does not end its Launch(...)"),
    };
    let path = dir.join("campaign_launch.ron");
    std::fs::write(&path, launch)?;
    Ok(path)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

pub fn run(args: &CampaignArgs) -> Result<()> {
    anyhow::ensure!(
        args.faults > 0 && args.minutes > 0.0,
        "need faults > 0 and minutes > 0"
    );
    let root = std::env::current_dir()?;
    let dir = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("campaign-{}-{}", args.seed, args.faults))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let launch = write_run(args, &root, &dir)?;
    let domain = format!("campaign{}x{}", std::process::id(), args.seed);
    let run_args = RunArgs {
        launch,
        out: Some(dir.join("run")),
        mode: args.mode,
        domain: Some(domain.clone()),
        bin_dir: args.bin_dir.clone(),
        in_process: false,
        foxglove: None,
        foxglove_wait: false,
    };
    let code = crate::run(run_args);
    let s = results::Summary::read(&dir.join("run"))
        .with_context(|| format!("the run wrote no summary (exit {code:?})"))?;
    let faults = &s.supervisor.faults;
    let detected: Vec<&FaultRecord> = faults
        .iter()
        .filter(|f| f.detected_at_s.is_some())
        .collect();
    let recovered = faults.iter().filter(|f| f.recovered_at_s.is_some()).count();
    let is_kill = |f: &FaultRecord| matches!(f.kind.as_str(), "kill" | "terminate");
    let mut times: Vec<f64> = detected
        .iter()
        .filter_map(|f| {
            // Kills and stalls from the signal; outputs faults from their first affected tick.
            f.detection_sim_ms
                .filter(|_| !is_kill(f))
                .or(f.detection_ms)
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let mut kills: Vec<f64> = detected
        .iter()
        .filter(|f| is_kill(f))
        .filter_map(|f| f.detection_ms)
        .collect();
    kills.sort_by(f64::total_cmp);
    let leftover_files = runtime::Domain::new(&domain)?.leftover_files();
    let leftover_procs = processes_of(&domain);
    println!(
        "campaign: seed {}, {} faults over {} min, {} mode",
        args.seed, args.faults, args.minutes, s.mode
    );
    println!("  run: {} ({})", s.outcome.as_str(), s.reason);
    println!(
        "  injected {}, detected {}, recovered {}",
        faults.len(),
        detected.len(),
        recovered
    );
    println!(
        "  detection (ms): p50 {:.1}, p99 {:.1}, max {:.1} over {}",
        percentile(&times, 0.5),
        percentile(&times, 0.99),
        times.last().copied().unwrap_or(f64::NAN),
        times.len()
    );
    println!(
        "  kills: detection (ms) p50 {:.2}, p99 {:.2}, max {:.2} over {}; restarts {}",
        percentile(&kills, 0.5),
        percentile(&kills, 0.99),
        kills.last().copied().unwrap_or(f64::NAN),
        kills.len(),
        s.supervisor.restarts.values().sum::<u32>()
    );
    println!("  fell: {} (at {:?} s)", s.fell, s.fell_at_s);
    println!(
        "  leaks: {} files, {} processes",
        leftover_files.len(),
        leftover_procs.len()
    );
    for f in faults.iter().filter(|f| f.detected_at_s.is_none()) {
        println!("  undetected: {f:?}");
    }
    println!("  details: {}", dir.join("run/summary.json").display());
    Ok(())
}

/// Processes whose command line names `domain`.
fn processes_of(domain: &str) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
        .filter(|c| c.contains(domain) && !c.contains(" campaign"))
        .collect()
}
