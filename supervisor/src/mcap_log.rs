//! `DIR/run.mcap`: every sample of the run, for Foxglove, the ROS 2 tools or the `mcap` crate.
//! One channel per service (topics as in ARCHITECTURE.md, without the domain), messages as JSON
//! with a JSON Schema derived from the sample type, zstd-compressed chunks. A message's log time
//! is its sample's sim time (so the timeline is the robot's, the same in lockstep and real
//! time); its publish time is the sample's CLOCK_MONOTONIC stamp.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use mcap::records::MessageHeader;
use serde::Serialize;
use serde_json::{Value, json};
use shm_types::Header;

pub const FILE: &str = "run.mcap";

/// Topics of the log, one per service.
pub mod topic {
    pub const SENSORS: &str = "/sim/sensors";
    pub const TRUTH: &str = "/sim/ground_truth";
    pub const TERRAIN_PATCH: &str = "/sim/terrain_patch";
    pub const ESTIMATE: &str = "/estimator/estimate";
    pub const PLAN: &str = "/planner/plan";
    pub const COMMAND: &str = "/vmc/command";
    pub const STATUS: &str = "/status";
    pub const CONTROL: &str = "/supervisor/control";
    pub const FAULT: &str = "/supervisor/fault";
}

struct Channel {
    id: u16,
    sequence: u32,
}

pub struct McapLog {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, Channel>,
    counts: BTreeMap<&'static str, u64>,
}

/// A JSON Schema for values shaped like `v` (fixed-size samples: every value has one shape).
fn schema_of(v: &Value) -> Value {
    match v {
        Value::Object(m) => json!({
            "type": "object",
            "properties": m.iter().map(|(k, v)| (k.clone(), schema_of(v))).collect::<serde_json::Map<_, _>>(),
        }),
        Value::Array(a) => json!({
            "type": "array",
            "items": a.first().map_or(json!({}), schema_of),
        }),
        Value::Number(_) => json!({"type": "number"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Null => json!({}),
    }
}

impl McapLog {
    pub fn create(dir: &Path) -> Result<Self> {
        let path = dir.join(FILE);
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .create(BufWriter::new(file))
            .with_context(|| format!("starting {}", path.display()))?;
        Ok(Self {
            path,
            writer,
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
        })
    }

    /// Logs one sample of `topic`; `schema` names its type.
    pub fn log<T: Serialize>(
        &mut self,
        topic: &'static str,
        schema: &str,
        header: &Header,
        sample: &T,
    ) -> Result<()> {
        let value = serde_json::to_value(sample)?;
        let channel = match self.channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let schema_text = serde_json::to_vec(&schema_of(&value))?;
                let schema_id = self
                    .writer
                    .add_schema(schema, "jsonschema", &schema_text)
                    .with_context(|| format!("{}: schema {schema}", self.path.display()))?;
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "json", &BTreeMap::new())
                    .with_context(|| format!("{}: channel {topic}", self.path.display()))?;
                self.channels
                    .entry(topic)
                    .or_insert(Channel { id, sequence: 0 })
            }
        };
        channel.sequence = channel.sequence.wrapping_add(1);
        let log_time = (header.sim_time_s.max(0.0) * 1e9).round() as u64;
        let data = serde_json::to_vec(&value)?;
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channel.id,
                    sequence: channel.sequence,
                    log_time,
                    publish_time: header.stamp_ns,
                },
                &data,
            )
            .with_context(|| format!("writing {}", self.path.display()))?;
        *self.counts.entry(topic).or_default() += 1;
        Ok(())
    }

    /// Ends the file (summary, indexes); returns the messages per topic.
    pub fn finish(mut self) -> Result<BTreeMap<&'static str, u64>> {
        self.writer
            .finish()
            .with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(self.counts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schema_follows_the_shape() {
        let s = schema_of(&json!({"a": [1.0, 2.0], "b": {"c": true}}));
        assert_eq!(s["properties"]["a"]["items"]["type"], "number");
        assert_eq!(s["properties"]["b"]["properties"]["c"]["type"], "boolean");
    }
}
