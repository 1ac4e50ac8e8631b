//! `supervisor profile DIR`: the run's latency and compute profile — a table (printed, and in
//! `DIR/profile.md`) and two PNGs: `profile_latency.png`, the distribution of every hop (the
//! fraction of samples above each latency, log–log, each stage's deadline budget drawn at the
//! hop it bounds with its late outputs counted), and `profile_compute.png`, each process's
//! compute time over the run against its compute budget (one tick: each stage of a 1 kHz chain
//! computes within it), its deadline misses marked where they happened.
//!
//! Read from what every run writes: the histograms' buckets (`latency_hist.csv`), the compute
//! series (`compute.csv`) and the budgets in `summary.json`; the table is the summary's
//! `latency_us` / `compute_us` computed again from the same buckets.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;

use crate::plot::{self, Axis, Mark, Panel, Series};
use record::latency::{self, COMPUTE_FILE, HISTOGRAM_FILE};

/// The compute plot shows the largest value of each bin of this much sim time, s.
const COMPUTE_BIN_S: f64 = 0.01;
/// Misses closer together than this are one mark, s of sim time (a fault's window of misses).
const MISS_GROUP_S: f64 = 0.5;

/// The hop whose latency each stage's deadline bounds (budgets are from the sensor stamp).
const BUDGET_HOP: [(&str, &str); 2] = [
    ("estimator", "sensor_to_estimate"),
    ("vmc", "sensor_to_command"),
];

pub struct Profile {
    pub hops: BTreeMap<String, Histogram<u64>>,
    pub compute: BTreeMap<String, Histogram<u64>>,
    /// (sim time s, compute µs) per output, per process.
    pub compute_series: BTreeMap<String, Vec<(f64, f64)>>,
    /// Deadline budgets per process, µs, and the tick period (the sim's budget in real time).
    pub budgets_us: BTreeMap<String, f64>,
    /// Late and missing outputs per process (summary.json's `deadlines`).
    pub misses: BTreeMap<String, (u64, u64)>,
    /// Each deadline miss: process, sim time s (events.jsonl).
    pub miss_times: Vec<(String, f64)>,
    /// One tick, µs.
    pub period_us: Option<f64>,
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| {
        format!(
            "reading {} (written at the end of every `supervisor run`; is this a run's folder?)",
            path.display()
        )
    })
}

fn field<'a>(path: &Path, line_no: usize, fields: &[&'a str], i: usize) -> Result<&'a str> {
    fields.get(i).copied().with_context(|| {
        format!(
            "{}:{}: column {} is missing",
            path.display(),
            line_no + 1,
            i + 1
        )
    })
}

fn number<T: std::str::FromStr>(path: &Path, line_no: usize, s: &str, what: &str) -> Result<T> {
    s.parse().ok().with_context(|| {
        format!(
            "{}:{}: {what} {s:?} is not a number",
            path.display(),
            line_no + 1
        )
    })
}

impl Profile {
    pub fn load(dir: &Path) -> Result<Self> {
        let mut hops = BTreeMap::new();
        let mut compute = BTreeMap::new();
        let path = dir.join(HISTOGRAM_FILE);
        for (n, line) in read(&path)?.lines().enumerate().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let kind = field(&path, n, &f, 0)?;
            let series = field(&path, n, &f, 1)?.to_owned();
            let value_ns: u64 = number(&path, n, field(&path, n, &f, 2)?, "value_ns")?;
            let count: u64 = number(&path, n, field(&path, n, &f, 3)?, "count")?;
            let map = match kind {
                "hop" => &mut hops,
                "compute" => &mut compute,
                other => bail!(
                    "{}:{}: kind {other:?} is neither hop nor compute",
                    path.display(),
                    n + 1
                ),
            };
            if !map.contains_key(&series) {
                let h = latency::histogram().context("allocating a histogram")?;
                map.insert(series.clone(), h);
            }
            if let Some(h) = map.get_mut(&series) {
                h.record_n(value_ns, count)
                    .with_context(|| format!("{}:{}: value out of range", path.display(), n + 1))?;
            }
        }
        let mut compute_series: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
        let path = dir.join(COMPUTE_FILE);
        for (n, line) in read(&path)?.lines().enumerate().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let process = field(&path, n, &f, 0)?;
            let t: f64 = number(&path, n, field(&path, n, &f, 1)?, "sim_time_s")?;
            let us: f64 = number(&path, n, field(&path, n, &f, 2)?, "compute_us")?;
            compute_series
                .entry(process.to_owned())
                .or_default()
                .push((t, us));
        }
        let summary = results::Summary::read(dir)?;
        let budgets_us = summary
            .supervisor
            .deadlines
            .iter()
            .map(|(p, m)| (p.clone(), m.budget_us))
            .collect();
        let misses = summary
            .supervisor
            .deadlines
            .iter()
            .map(|(p, m)| (p.clone(), (m.late, m.missing)))
            .collect();
        let miss_times = results::read_events(dir)
            .unwrap_or_default()
            .into_iter()
            .filter(|e| matches!(e.event, results::Event::DeadlineMiss { .. }))
            .map(|e| (e.process, e.sim_time_s))
            .collect();
        let period_us =
            (summary.ticks > 0).then(|| summary.sim_time_s / summary.ticks as f64 * 1e6);
        Ok(Self {
            hops,
            compute,
            compute_series,
            budgets_us,
            misses,
            miss_times,
            period_us,
        })
    }

    /// The table of hops and compute times, Markdown.
    pub fn table(&self) -> String {
        let mut out = String::new();
        for (title, hists) in [
            ("latency per hop, µs", &self.hops),
            ("compute per output, µs", &self.compute),
        ] {
            let _ = writeln!(
                out,
                "| {title} | count | mean | p50 | p90 | p99 | p99.9 | max |"
            );
            let _ = writeln!(
                out,
                "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
            );
            for (name, h) in hists {
                let p = record::latency::percentiles(h);
                let _ = writeln!(
                    out,
                    "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                    p.count, p.mean, p.p50, p.p90, p.p99, p.p999, p.max
                );
            }
            out.push('\n');
        }
        out
    }

    /// The fraction of samples above each latency, log10 of both (one point per bucket).
    fn exceedance(h: &Histogram<u64>) -> Vec<(f64, f64)> {
        let total = h.len() as f64;
        let mut above = total;
        let mut points = Vec::new();
        for v in h.iter_recorded() {
            above -= v.count_at_value() as f64;
            let us = h.highest_equivalent(v.value_iterated_to()) as f64 / 1e3;
            if above > 0.0 && us > 0.0 {
                points.push((us.log10(), (above / total).log10()));
            }
        }
        points
    }

    /// The budget a process's compute is held to: one tick (at 1 kHz each stage of the chain
    /// computes within the tick; the deadline budgets are end to end, from the sensor stamp).
    fn compute_budget(&self) -> Option<(f64, String)> {
        self.period_us
            .map(|p| (p, format!("compute budget: one tick, {p:.0} µs")))
    }

    /// The deadline budgets as vertical lines on the latency panel (log10 µs), each at the hop
    /// it bounds, with the stage's late and missing outputs.
    fn budget_lines(&self, floor: f64) -> Vec<Series> {
        BUDGET_HOP
            .iter()
            .filter_map(|(process, hop)| {
                let budget = *self.budgets_us.get(*process)?;
                let (late, missing) = self.misses.get(*process).copied().unwrap_or_default();
                let x = budget.log10();
                Some(Series {
                    label: format!(
                        "{process} budget {budget:.0} µs ({}): {late} late, {missing} missing",
                        hop.replace('_', " ")
                    ),
                    points: vec![(x, floor), (x, 0.0)],
                    limit: true,
                })
            })
            .collect()
    }

    /// `process`'s deadline misses as marks, those within [`MISS_GROUP_S`] of each other as one.
    fn miss_marks(&self, process: &str) -> Vec<Mark> {
        let mut marks: Vec<(f64, f64, u64)> = Vec::new();
        for (_, t) in self.miss_times.iter().filter(|(p, _)| p == process) {
            match marks.last_mut() {
                Some((_, last, n)) if t - *last <= MISS_GROUP_S => {
                    *last = *t;
                    *n += 1;
                }
                _ => marks.push((*t, *t, 1)),
            }
        }
        marks
            .into_iter()
            .map(|(x, _, n)| Mark {
                x,
                label: format!("{n} miss{}", if n == 1 { "" } else { "es" }),
            })
            .collect()
    }

    /// Writes `profile.md`, `profile_latency.png` and `profile_compute.png` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let md = dir.join("profile.md");
        std::fs::write(&md, self.table()).with_context(|| format!("writing {}", md.display()))?;
        let latency_png = dir.join("profile_latency.png");
        let mut series: Vec<Series> = self
            .hops
            .iter()
            .map(|(name, h)| Series {
                label: name.replace('_', " "),
                points: Self::exceedance(h),
                limit: false,
            })
            .collect();
        let floor = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .fold(0.0, f64::min);
        series.extend(self.budget_lines(floor));
        plot::panels_png(
            &latency_png,
            &[Panel {
                title: "latency per hop: fraction of samples above".into(),
                x: Axis {
                    label: "latency, µs",
                    log10: true,
                },
                y: Axis {
                    label: "fraction above",
                    log10: true,
                },
                series,
                marks: Vec::new(),
                equal_axes: false,
            }],
        )?;
        let compute_png = dir.join("profile_compute.png");
        let panels: Vec<Panel> = self
            .compute_series
            .iter()
            .map(|(process, points)| {
                let binned = max_per_bin(points, COMPUTE_BIN_S);
                let mut series = vec![Series {
                    label: format!("{process}: max per {:.0} ms", COMPUTE_BIN_S * 1e3),
                    points: binned,
                    limit: false,
                }];
                if let Some((budget, label)) = self.compute_budget() {
                    let (t0, t1) = (
                        points.first().map_or(0.0, |p| p.0),
                        points.last().map_or(0.0, |p| p.0),
                    );
                    series.push(Series {
                        label,
                        points: vec![(t0, budget), (t1, budget)],
                        limit: true,
                    });
                }
                Panel {
                    title: format!("{process}: compute time per output"),
                    x: Axis {
                        label: "sim time, s",
                        log10: false,
                    },
                    y: Axis {
                        label: "compute, µs",
                        log10: false,
                    },
                    series,
                    marks: self.miss_marks(process),
                    equal_axes: false,
                }
            })
            .collect();
        plot::panels_png(&compute_png, &panels)?;
        Ok(vec![md, latency_png, compute_png])
    }
}

/// The largest value in each bin of `bin_s`, at the bin's start.
fn max_per_bin(points: &[(f64, f64)], bin_s: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for &(t, v) in points {
        let bin = (t / bin_s).floor() * bin_s;
        match out.last_mut() {
            Some(last) if (last.0 - bin).abs() < bin_s * 0.5 => last.1 = last.1.max(v),
            _ => out.push((bin, v)),
        }
    }
    out
}

/// `supervisor profile DIR`.
pub fn main(dir: &Path) -> Result<()> {
    let profile = Profile::load(dir)?;
    print!("{}", profile.table());
    for path in profile.write(dir)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misses_close_together_are_one_mark_with_their_count() {
        let profile = Profile {
            hops: BTreeMap::new(),
            compute: BTreeMap::new(),
            compute_series: BTreeMap::new(),
            budgets_us: BTreeMap::new(),
            misses: BTreeMap::new(),
            miss_times: [
                ("vmc", 1.0),
                ("vmc", 1.3),
                ("estimator", 1.4),
                ("vmc", 1.7),
                ("vmc", 5.0),
            ]
            .map(|(p, t)| (p.to_owned(), t))
            .to_vec(),
            period_us: Some(1000.0),
        };
        let marks = profile.miss_marks("vmc");
        let marks: Vec<(f64, &str)> = marks.iter().map(|m| (m.x, m.label.as_str())).collect();
        assert_eq!(marks, [(1.0, "3 misses"), (5.0, "1 miss")]);
    }

    #[test]
    fn bins_keep_the_largest_value() {
        let points = [
            (0.0, 1.0),
            (0.004, 5.0),
            (0.011, 2.0),
            (0.019, 3.0),
            (0.05, 1.0),
        ];
        assert_eq!(
            max_per_bin(&points, 0.01),
            vec![(0.0, 5.0), (0.01, 3.0), (0.05, 1.0)]
        );
    }
}
