//! `supervisor bench-lockstep`: how much faster than real time a lockstep run goes, with the
//! stack as processes and in one process (`--in-process`), several runs of each in one command,
//! and whether their traces agree. Not a test (wall-clock figures of a noisy machine).

use std::path::PathBuf;

use anyhow::{Context, Result, ensure};

use crate::BenchLockstepArgs;
use supervisor::RunArgs;

/// One run's real-time factor and trace.
fn run_once(args: &BenchLockstepArgs, in_process: bool, out: PathBuf) -> Result<(f64, Vec<u8>)> {
    let code = crate::run(RunArgs {
        launch: args.launch.clone(),
        out: Some(out.clone()),
        mode: Some(runtime::ClockMode::Lockstep),
        domain: None,
        bin_dir: args.bin_dir.clone(),
        in_process,
        foxglove: None,
        foxglove_wait: false,
        pace: None,
        operator_from: None,
        check: false,
    });
    let summary = results::Summary::read(&out)
        .with_context(|| format!("the run wrote no summary ({code:?})"))?;
    ensure!(
        summary.outcome == results::Outcome::Completed,
        "the run did not complete: {}",
        summary.reason
    );
    let rtf = summary.real_time_factor;
    let truth = std::fs::read(out.join("truth.csv"))?;
    let _ = std::fs::remove_dir_all(&out);
    Ok((rtf, truth))
}

pub fn run(args: &BenchLockstepArgs) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("qv-bench-lockstep-{}", std::process::id()));
    let mut rows = Vec::new();
    let mut traces = Vec::new();
    for in_process in [false, true] {
        let mut rtf = Vec::new();
        for i in 0..args.runs {
            let (r, truth) = run_once(args, in_process, dir.join(format!("{in_process}-{i}")))?;
            rtf.push(r);
            traces.push(truth);
        }
        rtf.sort_by(f64::total_cmp);
        rows.push((in_process, rtf));
    }
    let _ = std::fs::remove_dir_all(&dir);
    let same = traces.windows(2).all(|w| w[0] == w[1]);
    println!("{}: lockstep × real time", args.launch.display());
    println!("| stack | runs | min | median | max |");
    println!("| --- | --- | --- | --- | --- |");
    for (in_process, rtf) in &rows {
        println!(
            "| {} | {} | {:.2} | {:.2} | {:.2} |",
            if *in_process {
                "one process (--in-process)"
            } else {
                "processes"
            },
            rtf.len(),
            rtf[0],
            rtf[rtf.len() / 2],
            rtf[rtf.len() - 1]
        );
    }
    println!(
        "truth.csv of every run {}",
        if same {
            "byte-identical"
        } else {
            "NOT identical"
        }
    );
    ensure!(same, "the runs' traces differ");
    Ok(())
}
