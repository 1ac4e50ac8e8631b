//! `supervisor report DIR [DIR…]`: the paper's quantitative table for the runs (walking speed,
//! CoT eq. 37, dynamic stability eq. 38, attitude, tracking errors, lateral deviation) with the
//! paper's figures beside ours, as `report.md` and `report.json`, and PNG figures: the trunk's
//! displacement, velocity, attitude, energy and stability over time for each run (the paper's
//! Fig. 13, 16, 18), the slope with and without k_F (Fig. 14) and VMC against ID (Fig. 19).
//!
//! Everything comes from the runs' folders: `summary.json` for the table (the numbers are the
//! summaries' own), `series.csv` and `leg_series.csv` for the figures.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use results::{Event, Summary};
use serde::Serialize;

use crate::plot::{self, Axis, Mark, Panel, Series};

/// One run's row of the table.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Row {
    /// The launch file's name (e.g. `slope_no_kf`), the row's key.
    pub run: String,
    pub scenario: String,
    pub dir: String,
    pub fell: bool,
    pub command_mps: Option<f64>,
    pub walking_speed_mps: Option<f64>,
    pub cot: Option<f64>,
    pub dynamic_stability: Option<f64>,
    /// Attitude ranges over the window, [min, max] rad.
    pub roll_rad: Option<[f64; 2]>,
    pub pitch_rad: Option<[f64; 2]>,
    pub yaw_rad: Option<[f64; 2]>,
    pub velocity_rmse_mps: Option<f64>,
    pub lateral_deviation_m: Option<f64>,
    pub path_lateral_steady_m: Option<f64>,
    pub path_forward_steady_m: Option<f64>,
    /// Following a path: the attitude errors against the path's heading (the paper's Fig. 18),
    /// roll, pitch, yaw [min, max] rad; the table shows these instead of the attitude ranges.
    pub path_attitude_error_rad: Option<[[f64; 2]; 3]>,
    /// On a course of segments (the slope): mean forward velocity per segment, m/s.
    pub segments_mps: Vec<(String, f64)>,
    /// The leg test: foot RMSE and compute per cycle of VMC and ID.
    pub leg_foot_rmse_m: Option<[f64; 2]>,
    pub leg_compute_us: Option<[f64; 2]>,
}

/// What the paper reports for a scenario (§VII, its text; TABLE 3 was lost in conversion).
fn paper(scenario: &str, run: &str) -> &'static str {
    match (scenario, run) {
        ("slope", "slope_no_kf" | "slope_no_kf_velocity_only") => {
            "slows uphill, speeds up downhill without k_F"
        }
        ("slope", _) => "CoT ≈ 0.79, no fall at 0.1 m/s",
        ("hits", _) => "lateral deviation ≈ 0.45 m, CoT ≈ 1.44",
        ("sine", _) => "lateral 0.02 m, forward 0.003 m; roll ±0.1, pitch ±0.05, yaw ±0.04 rad",
        ("leg_test", _) => "ID tracks better; 0.51 ms VMC vs 0.75 ms ID per cycle (MATLAB)",
        _ => "",
    }
}

fn run_name(s: &Summary, dir: &Path) -> String {
    Path::new(&s.launch)
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

impl Row {
    fn of(dir: &Path, s: &Summary) -> Self {
        let loco = s.locomotion.as_ref();
        let path = s.path_tracking.as_ref();
        let leg = s.leg_test.as_ref();
        Row {
            run: run_name(s, dir),
            scenario: s.scenario.clone(),
            dir: dir.display().to_string(),
            fell: s.fell,
            command_mps: loco.map(|l| l.velocity.command_mps),
            walking_speed_mps: loco.map(|l| l.velocity.mean_forward_mps),
            cot: loco.and_then(|l| l.cot),
            dynamic_stability: loco.and_then(|l| l.dynamic_stability),
            roll_rad: loco.map(|l| l.attitude_rad.roll),
            pitch_rad: loco.map(|l| l.attitude_rad.pitch),
            yaw_rad: loco.map(|l| l.attitude_rad.yaw),
            velocity_rmse_mps: loco.map(|l| l.velocity.rmse_mps),
            lateral_deviation_m: Some(s.lateral_deviation_m),
            path_lateral_steady_m: path.map(|p| p.lateral_steady_m),
            path_forward_steady_m: path.map(|p| p.forward_steady_m),
            path_attitude_error_rad: path
                .map(|p| [p.roll_error_rad, p.pitch_error_rad, p.yaw_error_rad]),
            segments_mps: s
                .segments
                .iter()
                .flatten()
                .map(|g| (g.name.clone(), g.mean_forward_mps))
                .collect(),
            leg_foot_rmse_m: leg.map(|l| [l.vmc.foot_rmse_m, l.id.foot_rmse_m]),
            leg_compute_us: leg.map(|l| [l.vmc.mean_compute_us, l.id.mean_compute_us]),
        }
    }
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_owned(), |v| format!("{v:.digits$}"))
}

fn range(v: Option<[f64; 2]>) -> String {
    v.map_or("–".to_owned(), |[a, b]| format!("{a:+.3} … {b:+.3}"))
}

/// The Markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut out = String::from(
        "| run | fell | command m/s | speed m/s | CoT | stability | roll rad | pitch rad | yaw rad | velocity RMSE m/s | lateral deviation m | path lateral / forward m | speed per segment m/s | leg foot RMSE VMC / ID m | leg compute VMC / ID µs | paper |\n\
         | --- | --- | ---: | ---: | ---: | ---: | --- | --- | --- | ---: | ---: | --- | --- | --- | --- | --- |\n",
    );
    for r in rows {
        let path = match (r.path_lateral_steady_m, r.path_forward_steady_m) {
            (Some(a), Some(b)) => format!("{a:.4} / {b:.4}"),
            _ => "–".to_owned(),
        };
        let legs = |v: Option<[f64; 2]>, d: usize| {
            v.map_or("–".to_owned(), |[a, b]| format!("{a:.d$} / {b:.d$}"))
        };
        // Following a path, the attitude errors against its heading (marked "err").
        let attitude = |k: usize, whole: Option<[f64; 2]>| match r.path_attitude_error_rad {
            Some(e) => format!("err {}", range(Some(e[k]))),
            None => range(whole),
        };
        let segments = if r.segments_mps.is_empty() {
            "–".to_owned()
        } else {
            r.segments_mps
                .iter()
                .map(|(n, v)| format!("{n} {v:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.run,
            if r.fell { "yes" } else { "no" },
            cell(r.command_mps, 3),
            cell(r.walking_speed_mps, 3),
            cell(r.cot, 3),
            cell(r.dynamic_stability, 2),
            attitude(0, r.roll_rad),
            attitude(1, r.pitch_rad),
            attitude(2, r.yaw_rad),
            cell(r.velocity_rmse_mps, 3),
            cell(r.lateral_deviation_m, 3),
            path,
            segments,
            legs(r.leg_foot_rmse_m, 5),
            legs(r.leg_compute_us, 2),
            paper(&r.scenario, &r.run),
        );
    }
    out
}

/// A CSV file with a header row: its columns by name.
struct Table {
    columns: BTreeMap<String, Vec<f64>>,
}

impl Table {
    fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .with_context(|| format!("{}: empty", path.display()))?
            .split(',')
            .map(str::to_owned)
            .collect();
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
        for (n, line) in lines.enumerate() {
            for (i, v) in line.split(',').enumerate().take(header.len()) {
                let x = v.parse::<f64>().with_context(|| {
                    format!("{}:{}: {v:?} is not a number", path.display(), n + 2)
                })?;
                columns[i].push(x);
            }
        }
        Ok(Self {
            columns: header.into_iter().zip(columns).collect(),
        })
    }

    fn col(&self, name: &str) -> &[f64] {
        self.columns.get(name).map_or(&[], Vec::as_slice)
    }

    /// (x, y) points of two columns, NaNs left out.
    fn xy(&self, x: &str, y: &str) -> Vec<(f64, f64)> {
        self.col(x)
            .iter()
            .zip(self.col(y))
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| (*a, *b))
            .collect()
    }
}

fn series(label: &str, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.to_owned(),
        points,
        limit: false,
    }
}

const TIME: Axis = Axis {
    label: "sim time, s",
    log10: false,
};

fn axis(label: &'static str) -> Axis<'static> {
    Axis {
        label,
        log10: false,
    }
}

/// What to mark on a run's time axes, from its events.jsonl: the pushes, the faults injected,
/// the mode changes and the swaps' ends (none when the folder has no events).
fn marks_of(dir: &Path) -> Vec<Mark> {
    let Ok(events) = results::read_events(dir) else {
        return Vec::new();
    };
    events
        .iter()
        .filter_map(|e| {
            let (x, label) = match &e.event {
                // At the push's own time: the line's is the newest truth's when it was said.
                Event::Push { at_s, force_n, .. } => {
                    let n = force_n.iter().map(|f| f * f).sum::<f64>().sqrt();
                    (*at_s, format!("push {n:.0} N"))
                }
                Event::FaultInjected { fault, .. } => {
                    let kind = fault.split('(').next().unwrap_or(fault);
                    (e.sim_time_s, format!("{kind} {}", e.process))
                }
                Event::ModeChange { to, .. } => (e.sim_time_s, format!("→ {to}")),
                Event::SwapEnded { outcome, .. } => (e.sim_time_s, format!("swap {outcome:?}")),
                _ => return None,
            };
            Some(Mark { x, label })
        })
        .collect()
}

/// Fig. 13 / 16 / 18 for one run: displacement, velocity, attitude, energy, stability; the
/// run's events marked on the time axes; the trunk's path on equal axes, with the scenario's
/// reference path when it has one.
fn motion_plot(
    name: &str,
    t: &Table,
    reference: Option<&Table>,
    marks: &[Mark],
    path: &Path,
) -> Result<()> {
    let time = "sim_time_s";
    let panels = vec![
        Panel {
            title: format!("{name}: trunk displacement"),
            x: TIME,
            y: axis("m"),
            series: vec![
                series("x", t.xy(time, "x_m")),
                series("y", t.xy(time, "y_m")),
                series("z", t.xy(time, "z_m")),
            ],
            marks: marks.to_vec(),
            equal_axes: false,
        },
        Panel {
            title: format!("{name}: velocity (heading frame)"),
            x: TIME,
            y: axis("m/s"),
            series: vec![
                series("forward", t.xy(time, "forward_mps")),
                series("lateral", t.xy(time, "lateral_mps")),
                series("commanded forward", t.xy(time, "command_forward_mps")),
            ],
            marks: marks.to_vec(),
            equal_axes: false,
        },
        Panel {
            title: format!("{name}: attitude"),
            x: TIME,
            y: axis("rad"),
            series: vec![
                series("roll", t.xy(time, "roll_rad")),
                series("pitch", t.xy(time, "pitch_rad")),
                series("yaw", t.xy(time, "yaw_rad")),
            ],
            marks: marks.to_vec(),
            equal_axes: false,
        },
        Panel {
            title: format!("{name}: mechanical work ∫Σ|τ θ̇| dt (eq. 37)"),
            x: TIME,
            y: axis("J"),
            series: vec![series("work", t.xy(time, "work_j"))],
            marks: marks.to_vec(),
            equal_axes: false,
        },
        Panel {
            title: format!("{name}: dynamic stability per gait cycle while trotting (eq. 38)"),
            x: TIME,
            y: axis("1/rad"),
            series: vec![series("stability", t.xy(time, "stability"))],
            marks: marks.to_vec(),
            equal_axes: false,
        },
        Panel {
            title: format!("{name}: path of the trunk"),
            x: axis("x, m"),
            y: axis("y, m"),
            series: reference
                .map(|r| series("reference", r.xy("x_m", "y_m")))
                .into_iter()
                .chain([series("trunk", t.xy("x_m", "y_m"))])
                .collect(),
            marks: Vec::new(),
            equal_axes: true,
        },
    ];
    plot::panels_png(path, &panels)
}

/// Fig. 14: the slope course with and without the slope feed-forward k_F, against position.
fn slope_plot(with: &Table, without: &Table, path: &Path) -> Result<()> {
    let panels = vec![
        Panel {
            title: "slope: forward velocity along the course, with and without k_F (eq. 30)".into(),
            x: axis("x, m"),
            y: axis("m/s"),
            series: vec![
                series("with k_F", with.xy("x_m", "forward_mps")),
                series("k_F = 0", without.xy("x_m", "forward_mps")),
            ],
            marks: Vec::new(),
            equal_axes: false,
        },
        Panel {
            title: "slope: pitch along the course".into(),
            x: axis("x, m"),
            y: axis("rad"),
            series: vec![
                series("with k_F", with.xy("x_m", "pitch_rad")),
                series("k_F = 0", without.xy("x_m", "pitch_rad")),
            ],
            marks: Vec::new(),
            equal_axes: false,
        },
    ];
    plot::panels_png(path, &panels)
}

/// Fig. 19: the foot path and the joint angles of the VMC leg and the ID leg against target.
fn leg_plot(t: &Table, path: &Path) -> Result<()> {
    let time = "sim_time_s";
    let mut panels = vec![Panel {
        title: "leg test: foot path from the hip (x–z), target, VMC, ID".into(),
        x: axis("x, m"),
        y: axis("z, m"),
        series: vec![
            series("target", t.xy("vmc_target_x_m", "vmc_target_z_m")),
            series("VMC", t.xy("vmc_foot_x_m", "vmc_foot_z_m")),
            series("ID", t.xy("id_foot_x_m", "id_foot_z_m")),
        ],
        marks: Vec::new(),
        equal_axes: true,
    }];
    for (j, joint) in ["hip roll", "hip pitch", "knee"].iter().enumerate() {
        panels.push(Panel {
            title: format!("leg test: {joint} angle"),
            x: TIME,
            y: axis("rad"),
            series: vec![
                series("target", t.xy(time, &format!("vmc_target_q{j}_rad"))),
                series("VMC", t.xy(time, &format!("vmc_q{j}_rad"))),
                series("ID", t.xy(time, &format!("id_q{j}_rad"))),
            ],
            marks: Vec::new(),
            equal_axes: false,
        });
    }
    plot::panels_png(path, &panels)
}

/// `report.json`.
#[derive(Serialize)]
struct Report<'a> {
    rows: &'a [Row],
    plots: Vec<String>,
}

pub fn report(dirs: &[PathBuf], out: &Path) -> Result<Vec<PathBuf>> {
    if dirs.is_empty() {
        bail!("name at least one run folder");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut rows = Vec::new();
    let mut tables = BTreeMap::new();
    let mut written = Vec::new();
    for dir in dirs {
        let path = dir.join("summary.json");
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {} (is {} a run's folder?)",
                path.display(),
                dir.display()
            )
        })?;
        let s: Summary = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a summary", path.display()))?;
        let row = Row::of(dir, &s);
        let series_path = dir.join(record::record::SERIES_FILE);
        if series_path.is_file() {
            let t = Table::read(&series_path)?;
            if !t.col("sim_time_s").is_empty() && s.leg_test.is_none() {
                let png = out.join(format!("{}_motion.png", row.run));
                let reference = dir.join(record::record::PATH_FILE);
                let reference = match reference.is_file() {
                    true => Some(Table::read(&reference)?),
                    false => None,
                };
                motion_plot(&row.run, &t, reference.as_ref(), &marks_of(dir), &png)?;
                written.push(png);
            }
            tables.insert(row.run.clone(), t);
        }
        let leg_path = dir.join(record::leg_test::SERIES_FILE);
        if leg_path.is_file() {
            let png = out.join(format!("{}_tracking.png", row.run));
            leg_plot(&Table::read(&leg_path)?, &png)?;
            written.push(png);
        }
        rows.push(row);
    }
    for (with, without, name) in [
        ("slope", "slope_no_kf", "slope_with_and_without_kf.png"),
        (
            "slope_velocity_only",
            "slope_no_kf_velocity_only",
            "slope_velocity_only_with_and_without_kf.png",
        ),
    ] {
        if let (Some(with), Some(without)) = (tables.get(with), tables.get(without)) {
            let png = out.join(name);
            slope_plot(with, without, &png)?;
            written.push(png);
        }
    }
    let md = out.join("report.md");
    std::fs::write(&md, markdown(&rows)).with_context(|| format!("writing {}", md.display()))?;
    let json = out.join("report.json");
    let plots = written.iter().map(|p| p.display().to_string()).collect();
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&Report { rows: &rows, plots })? + "\n",
    )
    .with_context(|| format!("writing {}", json.display()))?;
    written.insert(0, json);
    written.insert(0, md);
    Ok(written)
}

/// `supervisor report`.
pub fn main(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let written = report(dirs, out)?;
    if let Some(md) = written.first() {
        print!("{}", std::fs::read_to_string(md).unwrap_or_default());
    }
    for p in &written {
        println!("wrote {}", p.display());
    }
    Ok(())
}
