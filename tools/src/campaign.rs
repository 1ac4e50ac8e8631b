//! `supervisor campaign`: N random faults over M minutes of trot, from a seed, and what became of
//! them — detections and their times, recoveries, falls, leaks. Not a test (it takes minutes);
//! its figures go in the fault-injection issue's closing note.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use results::{FaultRecord, Summary};

use crate::CampaignArgs;
use supervisor::RunArgs;

/// The launch file a campaign's run is built from (its processes, deadlines and CPUs).
const BASE_LAUNCH: &str = "configs/launch/realtime_trot.ron";
/// Sim time before the first fault (stand-up and the trot settling), s.
const FIRST_FAULT_S: f64 = 4.0;
/// Sim time after the last fault, s.
const TAIL_S: f64 = 4.0;

/// One random fault in launch-file syntax: its process, the fault, and whether it goes into
/// the process's hot standby. Every kind on every process: the estimator and the VMC (and their
/// standbys), the planner, and the sim (stalls and rogue publishers: a kill ends the run).
fn random_fault(rng: &mut ChaCha8Rng) -> (&'static str, String, bool) {
    let processes = ["estimator", "planner", "vmc", "sim"];
    let who = processes[rng.random_range(0..4)];
    if who == "sim" {
        return match rng.random_range(0..2) {
            0 => (
                "sim",
                format!("Stall(duration_ms: {})", rng.random_range(5..50)),
                false,
            ),
            _ => ("sim", "Rogue(samples: 5)".to_owned(), false),
        };
    }
    // The estimator and the VMC run a hot standby (realtime_trot.ron): one fault in four goes
    // into it.
    let standby = who != "planner" && rng.random_range(0..4) == 0;
    // Windows in outputs, from any tick: the planner publishes one plan per 5 ticks, so its
    // windows (and the estimator's) often end between two plan ticks.
    let per_output: u64 = if who == "planner" { 5 } else { 1 };
    let fault = match rng.random_range(0..7) {
        0 => {
            let ms = [2.0, 5.0, 20.0][rng.random_range(0..3)];
            let n = 10 * per_output;
            format!("Delay(delay_ms: {ms:.1}, ticks: {n})")
        }
        1 => format!(
            "Drop(ticks: {})",
            rng.random_range(1..6) * per_output + rng.random_range(0..3)
        ),
        2 => {
            let v = ["Nan", "Inf", "OutOfRange"][rng.random_range(0..3)];
            let n = rng.random_range(1..6) * per_output + rng.random_range(0..3);
            format!("Corrupt(ticks: {n}, value: {v})")
        }
        3 => {
            // Short enough for the robot to ride through on held commands.
            let ms = if who == "planner" {
                rng.random_range(50.0..200.0)
            } else {
                rng.random_range(5.0..20.0)
            };
            format!("Stall(duration_ms: {ms:.0})")
        }
        4 => "Rogue(samples: 5)".to_owned(),
        5 => "Kill(sigterm: true)".to_owned(),
        _ => "Kill()".to_owned(),
    };
    (who, fault, standby)
}

/// Faults per planner swap drawn: a swap lands a few ms after a fault (mid-fault).
const FAULTS_PER_SWAP: usize = 10;
/// The planners a swap goes to, in turn (relative to the configs folder).
const SWAP_CONFIGS: [&str; 2] = ["controllers/planner_slow.ron", "controllers/planner.ron"];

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
    let configs = root.join("configs").canonicalize()?;
    let mut faults = String::new();
    let mut swaps = String::new();
    for i in 0..args.faults {
        let (process, fault, standby) = random_fault(&mut rng);
        let at = FIRST_FAULT_S + spacing * (i as f64 + rng.random_range(0.0..0.5));
        let standby = if standby { ", standby: true" } else { "" };
        faults +=
            &format!("        (at_s: {at:.3}, process: \"{process}\", fault: {fault}{standby}),\n");
        if i % FAULTS_PER_SWAP == FAULTS_PER_SWAP / 2 {
            let config = configs.join(SWAP_CONFIGS[(i / FAULTS_PER_SWAP) % SWAP_CONFIGS.len()]);
            let at = at + rng.random_range(0.002..0.020);
            swaps += &format!(
                "        (at_s: {at:.3}, process: \"planner\", config: \"{}\"),\n",
                config.display()
            );
        }
    }
    let mut launch = realtime_trot_as(root, "campaign", "campaign_scenario.ron")?;
    // The campaign tests detection and recovery, not the restart budget (5 in 60 s by
    // default): at 100 faults in 2 min one instance of the VMC was killed 6 times in 60 s
    // (seed 10), which ended the run on its budget. Every fault may be a kill.
    for process in ["estimator", "planner", "vmc"] {
        let entry = format!("name: \"{process}\",");
        anyhow::ensure!(launch.contains(&entry), "{BASE_LAUNCH} has no `{entry}`");
        launch = launch.replace(
            &entry,
            &format!(
                "{entry} restart: Some((when: Always, max_restarts: {}, window_s: 60.0)),",
                args.faults
            ),
        );
    }
    let launch = match launch.rfind(')') {
        Some(end) => format!(
            "{}    faults: [\n{faults}    ],\n    swaps: [\n{swaps}    ],\n)\n",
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
    let s = run_once(args, &launch, &dir.join("run"), &domain)?;
    report(args, &s, &dir.join("run"), &domain)?;
    if !args.twice {
        return Ok(());
    }
    anyhow::ensure!(
        s.mode == "lockstep",
        "--twice compares lockstep runs (a realtime run's trace depends on the machine)"
    );
    let again = format!("{domain}b");
    let s2 = run_once(args, &launch, &dir.join("run2"), &again)?;
    report(args, &s2, &dir.join("run2"), &again)?;
    let (a, b) = (
        std::fs::read(dir.join("run/truth.csv"))?,
        std::fs::read(dir.join("run2/truth.csv"))?,
    );
    match a.iter().zip(&b).position(|(x, y)| x != y) {
        None if a.len() == b.len() => {
            println!("  twice: truth.csv identical ({} bytes)", a.len());
            Ok(())
        }
        at => anyhow::bail!(
            "the two runs' truth.csv differ (from byte {}; {} and {} bytes)",
            at.unwrap_or(a.len().min(b.len())),
            a.len(),
            b.len()
        ),
    }
}

/// One run of the campaign's launch file into `out`; its summary.
fn run_once(args: &CampaignArgs, launch: &Path, out: &Path, domain: &str) -> Result<Summary> {
    let run_args = RunArgs {
        launch: launch.to_owned(),
        out: Some(out.to_owned()),
        mode: args.mode,
        domain: Some(domain.to_owned()),
        bin_dir: args.bin_dir.clone(),
        in_process: false,
        foxglove: None,
        foxglove_wait: false,
        pace: None,
        operator_from: None,
        check: false,
    };
    let code = crate::run(run_args);
    Summary::read(out).with_context(|| format!("the run wrote no summary (exit {code:?})"))
}

/// What became of one run's faults.
fn report(args: &CampaignArgs, s: &Summary, dir: &Path, domain: &str) -> Result<()> {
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
    let leftover_files = runtime::Domain::new(domain)?.leftover_files();
    let leftover_procs = processes_of(domain);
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
    let swaps = &s.supervisor.swaps;
    let completed = swaps
        .iter()
        .filter(|sw| sw.outcome == results::SwapOutcome::Completed)
        .count();
    println!(
        "  swaps: {} ({completed} completed, {} rolled back); standby takeovers {}",
        swaps.len(),
        swaps.len() - completed,
        s.supervisor.standby_takeovers
    );
    // In lockstep a delay or a stall is wall-clock only: the sim waits, the trace is the same
    // (the stall test holds it byte for byte), so there is nothing to detect.
    let lockstep = s.mode == "lockstep";
    let wall_clock_only =
        |f: &FaultRecord| lockstep && matches!(f.kind.as_str(), "delay" | "stall");
    let (standby, active): (Vec<&FaultRecord>, Vec<&FaultRecord>) =
        faults.iter().partition(|f| f.standby);
    println!(
        "  into standbys: {} ({} detected); wall-clock only in lockstep: {}",
        standby.len(),
        standby.iter().filter(|f| f.detected_at_s.is_some()).count(),
        active.iter().filter(|f| wall_clock_only(f)).count()
    );
    for f in active
        .iter()
        .filter(|f| f.detected_at_s.is_none() && !wall_clock_only(f))
    {
        println!("  undetected: {f:?}");
    }
    println!("  details: {}", dir.join("summary.json").display());
    let leaked = leftover_files.len() + leftover_procs.len();
    anyhow::ensure!(
        s.outcome == results::Outcome::Completed && !s.fell && leaked == 0,
        "the campaign's run {}{}{}",
        s.outcome.as_str(),
        if s.fell { ", fell" } else { "" },
        if leaked > 0 { ", leaked" } else { "" }
    );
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
