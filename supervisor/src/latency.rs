//! Per-hop latency from the samples' provenance stamps (CLOCK_MONOTONIC at each publish), in
//! HDR histograms: sensor → estimate, estimate → command, sensor → command (end to end), and the
//! age of the plan a command used. The supervisor samples the streams (small buffers drained
//! every poll), so the figures are over a subset of ticks.

use std::collections::BTreeMap;

use hdrhistogram::Histogram;
use serde::Serialize;
use shm_types::{JointCommand, StateEstimate};

/// Percentiles of one hop, µs.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Percentiles {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

/// The hops' histograms (ns).
pub struct LatencyMeter {
    hops: BTreeMap<&'static str, Histogram<u64>>,
}

/// Largest latency recorded, ns (10 s: anything above is clamped).
const MAX_NS: u64 = 10_000_000_000;

impl LatencyMeter {
    pub fn new() -> Self {
        let mut hops = BTreeMap::new();
        for hop in [
            "sensor_to_estimate",
            "estimate_to_command",
            "sensor_to_command",
            "plan_age_at_command",
        ] {
            if let Ok(h) = Histogram::new_with_bounds(1, MAX_NS, 3) {
                hops.insert(hop, h);
            }
        }
        Self { hops }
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
    }

    /// `latency_us` of summary.json.
    pub fn finish(&self) -> BTreeMap<String, Percentiles> {
        self.hops
            .iter()
            .filter(|(_, h)| !h.is_empty())
            .map(|(name, h)| {
                let us = |v: u64| v as f64 / 1e3;
                (
                    (*name).to_owned(),
                    Percentiles {
                        count: h.len(),
                        p50: us(h.value_at_quantile(0.5)),
                        p90: us(h.value_at_quantile(0.9)),
                        p99: us(h.value_at_quantile(0.99)),
                        p999: us(h.value_at_quantile(0.999)),
                        max: us(h.max()),
                    },
                )
            })
            .collect()
    }
}
