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
use serde_json::{Value, json};
use shm_types::{
    Control, FaultOrder, GroundTruth, Header, JointCommand, PlanSample, ProcessStatus,
    SensorSample, StateEstimate, TerrainPatch,
};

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

/// A sample for the log, by its service. Samples go by value, but for the terrain patch (2 KB,
/// ten times a second): every message is copied into a batch, and a patch-sized enum made
/// those copies a tenth of the in-process runner's time.
#[allow(clippy::large_enum_variant)]
pub enum Logged {
    Sensors(SensorSample),
    Truth(GroundTruth),
    TerrainPatch(Box<TerrainPatch>),
    Estimate(StateEstimate),
    Plan(PlanSample),
    Command(JointCommand),
    Status(ProcessStatus),
    Control(Control),
    Fault(FaultOrder),
}

impl Logged {
    fn topic(&self) -> &'static str {
        match self {
            Logged::Sensors(_) => topic::SENSORS,
            Logged::Truth(_) => topic::TRUTH,
            Logged::TerrainPatch(_) => topic::TERRAIN_PATCH,
            Logged::Estimate(_) => topic::ESTIMATE,
            Logged::Plan(_) => topic::PLAN,
            Logged::Command(_) => topic::COMMAND,
            Logged::Status(_) => topic::STATUS,
            Logged::Control(_) => topic::CONTROL,
            Logged::Fault(_) => topic::FAULT,
        }
    }

    /// The schema's name and the header of the sample.
    fn describe(&self) -> (&'static str, Header) {
        match self {
            Logged::Sensors(x) => ("SensorSample", x.header),
            Logged::Truth(x) => ("GroundTruth", x.header),
            Logged::TerrainPatch(x) => ("TerrainPatch", x.header),
            Logged::Estimate(x) => ("StateEstimate", x.header),
            Logged::Plan(x) => ("PlanSample", x.header),
            Logged::Command(x) => ("JointCommand", x.header),
            Logged::Status(x) => ("ProcessStatus", x.header),
            Logged::Control(x) => ("Control", x.header),
            Logged::Fault(x) => ("FaultOrder", x.header),
        }
    }

    /// The sample as JSON text (straight from the type: no tree of values per message).
    fn json(&self, out: &mut Vec<u8>) -> serde_json::Result<()> {
        use serde_json::to_writer as w;
        match self {
            Logged::Sensors(x) => w(out, x),
            Logged::Truth(x) => w(out, x),
            Logged::TerrainPatch(x) => w(out, x),
            Logged::Estimate(x) => w(out, x),
            Logged::Plan(x) => w(out, x),
            Logged::Command(x) => w(out, x),
            Logged::Status(x) => w(out, x),
            Logged::Control(x) => w(out, x),
            Logged::Fault(x) => w(out, x),
        }
    }

    /// The tick of a stream that has a sample every tick.
    fn per_tick(&self) -> Option<u64> {
        match self {
            Logged::Sensors(x) => Some(x.header.tick),
            Logged::Truth(x) => Some(x.header.tick),
            _ => None,
        }
    }
}

/// The writer's side, on a thread of its own: encoding and compressing every sample of the
/// run costs more than the supervisor's loop may spend (it must see a dead child within a
/// few ms).
struct Writer {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, Channel>,
    counts: BTreeMap<&'static str, u64>,
    /// One message's JSON (reused).
    buffer: Vec<u8>,
}

impl Writer {
    fn write(&mut self, sample: &Logged) -> Result<()> {
        let topic = sample.topic();
        let (schema, header) = sample.describe();
        self.buffer.clear();
        sample.json(&mut self.buffer)?;
        let channel = match self.channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let value: Value = serde_json::from_slice(&self.buffer)?;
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
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channel.id,
                    sequence: channel.sequence,
                    log_time,
                    publish_time: header.stamp_ns,
                },
                &self.buffer,
            )
            .with_context(|| format!("writing {}", self.path.display()))?;
        *self.counts.entry(topic).or_default() += 1;
        Ok(())
    }

    /// Finishes the file; the messages written per topic.
    fn end(mut self: Box<Self>) -> Result<Counts> {
        self.writer
            .finish()
            .with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(std::mem::take(&mut self.counts))
    }
}

type Counts = BTreeMap<&'static str, u64>;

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

/// Samples handed to the writer's thread at once: one wake-up of it per batch, not per sample
/// (a wake-up per sample cost the in-process runner a sixth of its time).
const BATCH: usize = 256;

/// Where the log's samples go.
enum Sink {
    /// To the writer's thread, in batches (the supervisor: its loop must see a dead child
    /// within a few ms, whatever encoding and compressing cost).
    Thread {
        tx: Option<crossbeam::channel::Sender<Vec<Logged>>>,
        batch: Vec<Logged>,
        thread: Option<std::thread::JoinHandle<Result<Counts>>>,
    },
    /// Written at once (a caller that is a recording thread itself: the in-process runner).
    Inline(Box<Writer>),
}

/// The run's log.
pub struct McapLog {
    sink: Sink,
    /// Per-tick streams: the last tick logged, and the ticks missing.
    last_tick: BTreeMap<&'static str, u64>,
    lost: Counts,
}

impl McapLog {
    /// `threaded`: on a writer thread of its own; else in the caller's.
    pub fn create(dir: &Path, threaded: bool) -> Result<Self> {
        let path = dir.join(FILE);
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // zstd's fastest level on this thread only: the default level with a worker per
            // CPU took the CPU the stack's processes run on.
            .compression_level(1)
            .compression_threads(0)
            .profile("")
            .create(BufWriter::new(file))
            .with_context(|| format!("starting {}", path.display()))?;
        let mut w = Box::new(Writer {
            path,
            writer,
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
            buffer: Vec::with_capacity(8192),
        });
        let sink = if threaded {
            let (tx, rx) = crossbeam::channel::unbounded::<Vec<Logged>>();
            let thread = std::thread::Builder::new().name("mcap".into()).spawn(
                move || -> Result<Counts> {
                    for batch in rx {
                        for sample in &batch {
                            w.write(sample)?;
                        }
                    }
                    w.end()
                },
            )?;
            Sink::Thread {
                tx: Some(tx),
                batch: Vec::with_capacity(BATCH),
                thread: Some(thread),
            }
        } else {
            Sink::Inline(w)
        };
        Ok(Self {
            sink,
            last_tick: BTreeMap::new(),
            lost: BTreeMap::new(),
        })
    }

    /// Logs one sample (counting the ticks a per-tick stream skipped). An error: the file is
    /// broken (on the writer's thread: it has stopped), later samples are not to be logged.
    pub fn log(&mut self, sample: Logged) -> Result<()> {
        let topic = sample.topic();
        if let Some(tick) = sample.per_tick() {
            let lost = self.lost.entry(topic).or_default();
            if let Some(last) = self.last_tick.insert(topic, tick) {
                *lost += tick.saturating_sub(last + 1);
            }
        }
        match &mut self.sink {
            Sink::Inline(w) => w.write(&sample)?,
            Sink::Thread { batch, .. } => {
                batch.push(sample);
                if batch.len() >= BATCH {
                    self.flush()?;
                }
            }
        }
        Ok(())
    }

    /// Hands the samples gathered so far to the writer's thread; its error once it stopped on
    /// one.
    fn flush(&mut self) -> Result<()> {
        if let Sink::Thread { tx, batch, thread } = &mut self.sink {
            let full = std::mem::replace(batch, Vec::with_capacity(BATCH));
            if let Some(t) = tx
                && t.send(full).is_err()
            {
                *tx = None;
                return match thread.take().map(std::thread::JoinHandle::join) {
                    Some(Ok(Err(e))) => Err(e),
                    _ => Err(anyhow::anyhow!("the MCAP writer's thread stopped")),
                };
            }
        }
        Ok(())
    }

    /// Ends the file (summary, indexes); returns the messages per topic, the ticks missing
    /// from the per-tick streams, and the error that ended the file early, if one did.
    pub fn finish(mut self) -> (Counts, Counts, Option<anyhow::Error>) {
        let flushed = self.flush();
        let lost = std::mem::take(&mut self.lost);
        let ended = match self.sink {
            Sink::Inline(w) => w.end(),
            Sink::Thread {
                mut tx, mut thread, ..
            } => {
                drop(tx.take());
                match thread.take().map(|t| t.join()) {
                    Some(Ok(r)) => r,
                    Some(Err(_)) => Err(anyhow::anyhow!("the MCAP writer's thread panicked")),
                    None => Ok(BTreeMap::new()),
                }
            }
        };
        match (flushed, ended) {
            (Ok(()), Ok(counts)) => (counts, lost, None),
            (Err(e), _) | (_, Err(e)) => (BTreeMap::new(), lost, Some(e)),
        }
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
