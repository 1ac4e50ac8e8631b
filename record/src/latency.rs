//! Per-hop latency from the samples' provenance stamps (CLOCK_MONOTONIC at each publish), in
//! HDR histograms: sensor → estimate, estimate → command, sensor → command (end to end), the age
//! of the plan a command used, and command → applied (the sim's step start); and each
//! process's compute time per output (`Header::compute_ns`). The supervisor reads the streams
//! whole, so every tick counts.

pub use results::Percentiles;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use shm_types::{JointCommand, StateEstimate};

/// The hops' histograms (ns), and each process's compute time over the run.
pub struct LatencyMeter {
    hops: BTreeMap<&'static str, Histogram<u64>>,
    compute: BTreeMap<&'static str, Histogram<u64>>,
    /// (sim time s, compute µs) per output, for `supervisor profile`'s plot over the run.
    compute_series: BTreeMap<&'static str, Vec<(f64, f32)>>,
}

/// The histograms' buckets, for `supervisor profile` (`kind,series,value_ns,count`).
pub const HISTOGRAM_FILE: &str = "latency_hist.csv";
/// Compute time per output over the run (`process,sim_time_s,compute_us`).
pub const COMPUTE_FILE: &str = "compute.csv";

/// Largest latency recorded, ns (10 s: anything above is clamped).
const MAX_NS: u64 = 10_000_000_000;

impl Default for LatencyMeter {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyMeter {
    pub fn new() -> Self {
        let mut hops = BTreeMap::new();
        for hop in [
            "sensor_to_estimate",
            "estimate_to_command",
            "sensor_to_command",
            "plan_age_at_command",
            "command_to_applied",
        ] {
            if let Some(h) = histogram() {
                hops.insert(hop, h);
            }
        }
        let mut compute = BTreeMap::new();
        for p in ["sim", "estimator", "planner", "vmc"] {
            if let Some(h) = histogram() {
                compute.insert(p, h);
            }
        }
        Self {
            hops,
            compute,
            compute_series: BTreeMap::new(),
        }
    }

    fn record_compute(&mut self, process: &'static str, header: &shm_types::Header) {
        let ns = header.compute_ns;
        if ns == 0 {
            return;
        }
        if let Some(h) = self.compute.get_mut(process) {
            h.saturating_record(u64::from(ns).clamp(1, MAX_NS));
            self.compute_series
                .entry(process)
                .or_default()
                .push((header.sim_time_s, ns as f32 / 1e3));
        }
    }

    pub fn add_truth(&mut self, t: &shm_types::GroundTruth) {
        self.record(
            "command_to_applied",
            t.applied_at_ns,
            t.applied_command_stamp_ns,
        );
        self.record_compute("sim", &t.header);
    }

    pub fn add_plan(&mut self, p: &shm_types::PlanSample) {
        self.record_compute("planner", &p.header);
    }

    fn record(&mut self, hop: &'static str, later_ns: u64, earlier_ns: u64) {
        if earlier_ns == 0 || later_ns < earlier_ns {
            return;
        }
        if let Some(h) = self.hops.get_mut(hop) {
            h.saturating_record((later_ns - earlier_ns).clamp(1, MAX_NS));
        }
    }

    pub fn add_estimate(&mut self, e: &StateEstimate) {
        self.record_compute("estimator", &e.header);
        self.record(
            "sensor_to_estimate",
            e.header.stamp_ns,
            e.header.inputs.sensor_stamp_ns,
        );
    }

    pub fn add_command(&mut self, c: &JointCommand) {
        let (t, i) = (c.header.stamp_ns, c.header.inputs);
        self.record("estimate_to_command", t, i.estimate_stamp_ns);
        self.record("sensor_to_command", t, i.sensor_stamp_ns);
        self.record("plan_age_at_command", t, i.plan_stamp_ns);
        self.record_compute("vmc", &c.header);
    }

    /// `latency_us` of summary.json.
    pub fn finish(&self) -> BTreeMap<String, Percentiles> {
        Self::table(&self.hops)
    }

    /// `compute_us` of summary.json.
    pub fn compute(&self) -> BTreeMap<String, Percentiles> {
        Self::table(&self.compute)
    }

    /// Writes the histograms' buckets and the compute series into `dir` (see
    /// [`HISTOGRAM_FILE`], [`COMPUTE_FILE`]).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(HISTOGRAM_FILE);
        let mut out = BufWriter::new(
            File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(out, "kind,series,value_ns,count")?;
        for (kind, hists) in [("hop", &self.hops), ("compute", &self.compute)] {
            for (name, h) in hists {
                for v in h.iter_recorded() {
                    let value_ns = h.highest_equivalent(v.value_iterated_to());
                    writeln!(out, "{kind},{name},{value_ns},{}", v.count_at_value())?;
                }
            }
        }
        out.flush()
            .with_context(|| format!("writing {}", path.display()))?;
        let path = dir.join(COMPUTE_FILE);
        let mut out = BufWriter::new(
            File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(out, "process,sim_time_s,compute_us")?;
        for (name, series) in &self.compute_series {
            for (t, us) in series {
                writeln!(out, "{name},{t:.4},{us:.3}")?;
            }
        }
        out.flush()
            .with_context(|| format!("writing {}", path.display()))
    }

    fn table(hists: &BTreeMap<&'static str, Histogram<u64>>) -> BTreeMap<String, Percentiles> {
        hists
            .iter()
            .filter(|(_, h)| !h.is_empty())
            .map(|(name, h)| ((*name).to_owned(), percentiles(h)))
            .collect()
    }
}

/// An empty histogram of the meter's range and precision (ns).
pub fn histogram() -> Option<Histogram<u64>> {
    Histogram::new_with_bounds(1, MAX_NS, 3).ok()
}

/// The figures of a histogram of nanoseconds, in µs.
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let us = |v: u64| v as f64 / 1e3;
    Percentiles {
        count: h.len(),
        mean: h.mean() / 1e3,
        p50: us(h.value_at_quantile(0.5)),
        p90: us(h.value_at_quantile(0.9)),
        p99: us(h.value_at_quantile(0.99)),
        p999: us(h.value_at_quantile(0.999)),
        max: us(h.max()),
    }
}
