//! `DIR/run.mcap` and the live view: every sample of the run, for Foxglove, the ROS 2 tools or
//! any MCAP reader, and the same channels served live over the Foxglove WebSocket protocol
//! (`supervisor run --foxglove`). Both are sinks of one Foxglove SDK context, so they carry the
//! same channels with the same schemas:
//!
//! - one channel per contract service (topics as in ARCHITECTURE.md, without the domain), each
//!   sample its own CDR message (the sample's bytes after the 4-byte encapsulation header,
//!   `shm_types::WireBytes`) under its `ros2msg` schema from `shm_types::spec::ros2msg`;
//! - the well-known Foxglove channels drawn from them ([`crate::viz`]): `/tf`
//!   and `/tf_estimate` (`foxglove.FrameTransforms`), `/viz/scene` and `/viz/terrain` (`foxglove.SceneUpdate`),
//!   `/viz/motion` (`qv.Motion`, JSON, for plots) and `/events` (`foxglove.Log`, one per line
//!   of events.jsonl);
//! - `/robot_description`, the URDF (`std_msgs/msg/String`), which Foxglove's 3D panel draws.
//!
//! zstd-compressed chunks. A message's log time is its sample's sim time (the timeline is the
//! robot's, the same in lockstep and real time), or its channel's last log time when that is
//! later (never back within a channel); the sample's sim time and CLOCK_MONOTONIC stamp are in
//! its header.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context as _, Result};
use foxglove::messages::{FrameTransforms, Log, SceneUpdate};
use foxglove::{
    Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle, PartialMetadata,
    RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use robot_model::RobotDescription;
use shm_types::{
    Control, FaultOrder, GroundTruth, Header, JointCommand, OperatorCommand, PlanSample,
    ProcessStatus, SensorSample, StateEstimate, TerrainPatch, WireBytes,
};

use crate::viz::{Drawn, Viz, VizSettings};

pub const FILE: &str = "run.mcap";

/// Topics of the log, one per service, then the well-known channels.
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
    pub const OPERATOR: &str = "/supervisor/operator";
    /// `foxglove.FrameTransforms`: the ground truth's frame tree.
    pub const TF: &str = "/tf";
    /// `foxglove.FrameTransforms`: the estimate's trunk frame (`trunk_estimate`).
    pub const TF_ESTIMATE: &str = "/tf_estimate";
    /// `foxglove.SceneUpdate`: the robot, foot forces, footholds, the commanded path.
    pub const SCENE: &str = "/viz/scene";
    /// `foxglove.SceneUpdate`: the terrain under the robot.
    pub const TERRAIN: &str = "/viz/terrain";
    /// `foxglove.Log`: the run's events.
    pub const EVENTS: &str = "/events";
    /// `qv.Motion` (JSON): speed against the command, attitude against the estimate's.
    pub const MOTION: &str = "/viz/motion";
    /// `std_msgs/msg/String`: the robot's URDF, for Foxglove's 3D panel, which draws it on
    /// `/tf` by itself.
    pub const ROBOT_DESCRIPTION: &str = "/robot_description";

    /// The contract's channels: (topic, wire type).
    pub const CONTRACT: [(&str, &str); 10] = [
        (SENSORS, "SensorSample"),
        (TRUTH, "GroundTruth"),
        (TERRAIN_PATCH, "TerrainPatch"),
        (ESTIMATE, "StateEstimate"),
        (PLAN, "PlanSample"),
        (COMMAND, "JointCommand"),
        (STATUS, "ProcessStatus"),
        (CONTROL, "Control"),
        (FAULT, "FaultOrder"),
        (OPERATOR, "OperatorCommand"),
    ];
}

/// CDR's encapsulation header: plain CDR, little-endian.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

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
    Operator(OperatorCommand),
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
            Logged::Operator(_) => topic::OPERATOR,
        }
    }

    /// The sample's header and its bytes on the wire.
    fn wire(&self) -> (&Header, &[u8]) {
        fn w<T: WireBytes>(x: &T) -> (&Header, &[u8]) {
            (x.header(), x.wire_bytes())
        }
        match self {
            Logged::Sensors(x) => w(x),
            Logged::Truth(x) => w(x),
            Logged::TerrainPatch(x) => w(x.as_ref()),
            Logged::Estimate(x) => w(x),
            Logged::Plan(x) => w(x),
            Logged::Command(x) => w(x),
            Logged::Status(x) => w(x),
            Logged::Control(x) => w(x),
            Logged::Fault(x) => w(x),
            Logged::Operator(x) => w(x),
        }
    }

    /// The tick of a stream that has a sample every tick (whose loss is counted).
    fn per_tick(&self) -> Option<u64> {
        match self {
            Logged::Sensors(x) => Some(x.header.tick),
            Logged::Truth(x) => Some(x.header.tick),
            _ => None,
        }
    }

    /// The tick of a 1 kHz stream (recorded every `record.every_ticks`).
    fn high_rate(&self) -> Option<u64> {
        match self {
            Logged::Estimate(x) => Some(x.header.tick),
            Logged::Command(x) => Some(x.header.tick),
            _ => self.per_tick(),
        }
    }
}

fn at(sim_time_s: f64) -> PartialMetadata {
    PartialMetadata {
        log_time: Some((sim_time_s.max(0.0) * 1e9).round() as u64),
    }
}

type Counts = BTreeMap<&'static str, u64>;

/// The run's channels on one Foxglove context, and what draws the well-known ones.
struct Channels {
    contract: BTreeMap<&'static str, Arc<RawChannel>>,
    tf: Channel<FrameTransforms>,
    tf_estimate: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    terrain: Channel<SceneUpdate>,
    motion: Arc<RawChannel>,
    robot_description: Arc<RawChannel>,
    /// The URDF as CDR, and the sim time it is next due at (a live client that connects late
    /// gets it within [`ROBOT_DESCRIPTION_EVERY_S`]).
    urdf_cdr: Vec<u8>,
    urdf_due_s: f64,
    viz: Viz,
    counts: Counts,
    /// Per contract topic, the last log time given (ns).
    last_log_ns: BTreeMap<&'static str, u64>,
    /// One message's bytes (reused).
    buffer: Vec<u8>,
    /// The live server, to be told the sim time (it serves with the Time capability).
    live: Option<Arc<WebSocketServerHandle>>,
}

impl Channels {
    fn new(
        ctx: &Arc<Context>,
        robot: &RobotDescription,
        viz: VizSettings,
        live: Option<Arc<WebSocketServerHandle>>,
    ) -> Result<Self> {
        let mut contract = BTreeMap::new();
        for (topic, ty) in topic::CONTRACT {
            let text = shm_types::spec::ros2msg(ty)
                .with_context(|| format!("no ros2msg schema for {ty}"))?;
            let name = format!("{}/msg/{ty}", shm_types::spec::ROS2_PACKAGE);
            let channel = raw_channel(ctx, topic, "cdr", name, "ros2msg", text.into_bytes())?;
            contract.insert(topic, channel);
        }
        let motion = raw_channel(
            ctx,
            topic::MOTION,
            "json",
            "qv.Motion".into(),
            "jsonschema",
            crate::viz::Motion::json_schema().into_bytes(),
        )?;
        let robot_description = raw_channel(
            ctx,
            topic::ROBOT_DESCRIPTION,
            "cdr",
            "std_msgs/msg/String".into(),
            "ros2msg",
            b"string data".to_vec(),
        )?;
        Ok(Self {
            contract,
            motion,
            robot_description,
            urdf_cdr: cdr_string(&robot_model::urdf::urdf(robot)),
            urdf_due_s: 0.0,
            tf: ctx.channel_builder(topic::TF).build(),
            tf_estimate: ctx.channel_builder(topic::TF_ESTIMATE).build(),
            scene: ctx.channel_builder(topic::SCENE).build(),
            terrain: ctx.channel_builder(topic::TERRAIN).build(),
            viz: Viz::new(viz, robot),
            counts: BTreeMap::new(),
            last_log_ns: BTreeMap::new(),
            buffer: Vec::with_capacity(4096),
            live,
        })
    }

    fn write(&mut self, sample: &Logged) {
        let topic = sample.topic();
        let (header, bytes) = sample.wire();
        self.buffer.clear();
        self.buffer.extend_from_slice(&CDR_LE);
        self.buffer.extend_from_slice(bytes);
        let meta = at(header.sim_time_s);
        if let Some(c) = self.contract.get(topic) {
            // Log times never go back within a channel: the samples of several producers
            // (every process's /status, a standby's estimates) come in a little out of order,
            // and a reader streaming the file in order saw time step back 10-13 times a run.
            // The sample's own sim time stays in its header.
            let last = self.last_log_ns.entry(topic).or_default();
            let log_ns = meta.log_time.unwrap_or_default().max(*last);
            *last = log_ns;
            c.log_with_meta(
                &self.buffer,
                PartialMetadata {
                    log_time: Some(log_ns),
                },
            );
            *self.counts.entry(topic).or_default() += 1;
        }
        if let Logged::Truth(t) = sample
            && t.header.sim_time_s >= self.urdf_due_s
        {
            self.robot_description.log_with_meta(&self.urdf_cdr, meta);
            *self.counts.entry(topic::ROBOT_DESCRIPTION).or_default() += 1;
            self.urdf_due_s = t.header.sim_time_s + ROBOT_DESCRIPTION_EVERY_S;
        }
        let drawn = match sample {
            Logged::Truth(t) => {
                let drawn = self.viz.truth(t);
                // The clients' clock is the sim's, at the drawing rate (not every tick).
                if let (Some(live), Some(_)) = (&self.live, &drawn.transforms) {
                    live.broadcast_time(meta.log_time.unwrap_or_default());
                }
                drawn
            }
            Logged::Estimate(e) => self.viz.estimate(e),
            Logged::TerrainPatch(p) => self.viz.terrain(p),
            Logged::Plan(p) => {
                self.viz.plan(p);
                Drawn::default()
            }
            _ => Drawn::default(),
        };
        if let Some(m) = drawn.transforms {
            self.tf.log_with_meta(&m, meta);
            *self.counts.entry(topic::TF).or_default() += 1;
        }
        if let Some(m) = drawn.estimate {
            self.tf_estimate.log_with_meta(&m, meta);
            *self.counts.entry(topic::TF_ESTIMATE).or_default() += 1;
        }
        if let Some(m) = drawn.scene {
            self.scene.log_with_meta(&m, meta);
            *self.counts.entry(topic::SCENE).or_default() += 1;
        }
        if let Some(m) = drawn.terrain {
            self.terrain.log_with_meta(&m, meta);
            *self.counts.entry(topic::TERRAIN).or_default() += 1;
        }
        if let Some(m) = drawn.motion
            && let Ok(json) = serde_json::to_vec(&m)
        {
            self.motion.log_with_meta(&json, meta);
            *self.counts.entry(topic::MOTION).or_default() += 1;
        }
    }
}

/// A channel of messages the record encodes itself: `encoding` under the schema `name`, written
/// in `schema_encoding`.
fn raw_channel(
    ctx: &Arc<Context>,
    topic: &str,
    encoding: &str,
    name: String,
    schema_encoding: &str,
    schema: Vec<u8>,
) -> Result<Arc<RawChannel>> {
    ctx.channel_builder(topic)
        .message_encoding(encoding)
        .schema(Schema::new(name, schema_encoding, schema))
        .build_raw()
        .with_context(|| format!("channel {topic}"))
}

/// How often the URDF is logged again, s of sim time: a live client gets it within this of
/// connecting (a file's reader has it from the first tick).
const ROBOT_DESCRIPTION_EVERY_S: f64 = 5.0;

/// `s` as a CDR `string` message (little-endian: the header, the length with its NUL, the
/// bytes, the NUL).
fn cdr_string(s: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(9 + s.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
    out.push(0);
    out
}

/// The run's events as `foxglove.Log` messages on `/events` (logged from the supervisor's
/// thread: they are few, and the sinks take them at once).
#[derive(Clone)]
pub struct EventTap {
    channel: Arc<Channel<Log>>,
    written: Arc<AtomicU64>,
}

impl EventTap {
    /// One line of events.jsonl: its sim time, process, kind and JSON text.
    pub fn log(&self, line: &results::EventLine, text: &str) {
        use foxglove::messages::log::Level;
        let level = match &line.event {
            results::Event::DeadlineMiss { .. }
            | results::Event::StageSilent { .. }
            | results::Event::Unresponsive { .. }
            | results::Event::FaultInjected { .. }
            | results::Event::SwapRefused { .. }
            | results::Event::FaultRefused { .. }
            | results::Event::Warning { .. }
            | results::Event::PolicyEngaged { .. } => Level::Warning,
            results::Event::ProcessExited { .. } | results::Event::RecordingError { .. } => {
                Level::Error
            }
            _ => Level::Info,
        };
        let message = Log {
            timestamp: Some(
                foxglove::messages::Timestamp::saturating_from_epoch_secs_f64(
                    line.sim_time_s.max(0.0),
                ),
            ),
            level: level as i32,
            message: text.to_owned(),
            name: line.process.clone(),
            file: line.event.kind().to_owned(),
            line: 0,
        };
        self.channel.log_with_meta(&message, at(line.sim_time_s));
        self.written.fetch_add(1, Ordering::Relaxed);
    }
}

/// The file under the MCAP sink: the first failed write (a full disk, a file-size limit) is
/// kept for the run's record, and every later one is dropped, so the file ends there (a hole,
/// not garbage) and the SDK, which only logs a sink's errors, does not log one per message.
struct FailOnce {
    file: File,
    failed: FirstError,
}

/// A file's first failed write, shared by the file and the writer that reports it.
type FirstError = Arc<std::sync::OnceLock<String>>;

impl FailOnce {
    fn check<T: Default>(&mut self, r: std::io::Result<T>) -> std::io::Result<T> {
        r.or_else(|e| {
            let _ = self.failed.set(e.to_string());
            Ok(T::default())
        })
    }

    fn broken(&self) -> bool {
        self.failed.get().is_some()
    }
}

impl std::io::Write for FailOnce {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.broken() {
            return Ok(buf.len());
        }
        let r = self.file.write_all(buf).map(|()| buf.len());
        self.check(r).map(|_| buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if self.broken() {
            return Ok(());
        }
        let r = self.file.flush();
        self.check(r)
    }
}

impl std::io::Seek for FailOnce {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        if self.broken() {
            return Ok(0);
        }
        let r = self.file.seek(to);
        self.check(r)
    }
}

/// The writer's side: the context with its MCAP sink (and the live server's), on a thread of
/// its own in the supervisor (encoding and compressing every sample of the run costs more than
/// the supervisor's loop may spend: it must see a dead child within a few ms).
struct Writer {
    path: PathBuf,
    channels: Channels,
    mcap: McapWriterHandle<BufWriter<FailOnce>>,
    /// The file's first failed write.
    failed: FirstError,
    events: EventTap,
    /// Kept for the run's length: the context's channels live as long as it does.
    _ctx: Arc<Context>,
}

impl Writer {
    fn write(&mut self, sample: &Logged) -> Result<()> {
        self.channels.write(sample);
        self.broken()
    }

    /// The file's first failed write, as the error that ends it.
    fn broken(&self) -> Result<()> {
        match self.failed.get() {
            Some(e) => Err(anyhow::anyhow!("writing {}: {e}", self.path.display())),
            None => Ok(()),
        }
    }

    /// Finishes the file; the messages written per topic.
    fn end(self: Box<Self>) -> Result<Counts> {
        self.broken()?;
        let Writer {
            path,
            channels,
            mcap,
            events,
            failed,
            _ctx,
        } = *self;
        let mut counts = channels.counts;
        let events_written = events.written.load(Ordering::Relaxed);
        if events_written > 0 {
            counts.insert(topic::EVENTS, events_written);
        }
        let file = mcap
            .close()
            .with_context(|| format!("finishing {}", path.display()))?;
        // Its last buffered bytes go through the file too, which keeps their error.
        if let Err(e) = file.into_inner() {
            let _ = failed.set(e.error().to_string());
        }
        match failed.get() {
            Some(e) => Err(anyhow::anyhow!("finishing {}: {e}", path.display())),
            None => Ok(counts),
        }
    }
}

/// How the run is recorded and served.
pub struct RecordOptions<'a> {
    pub robot: &'a RobotDescription,
    pub viz: VizSettings,
    /// Serve the live view here (`--foxglove`).
    pub live: Option<SocketAddr>,
    /// Keep the 1 kHz streams every this many ticks (≥ 1).
    pub every_ticks: u64,
    /// Live clients may drive the robot (the launch file takes operator commands).
    pub teleop: bool,
}

/// What the log's end says.
pub struct Finished {
    /// Messages per topic.
    pub messages: Counts,
    /// Ticks missing from the per-tick streams.
    pub lost: Counts,
    /// The error that ended the file early, if one did.
    pub error: Option<anyhow::Error>,
    /// The live view's clients, when it was served.
    pub live: Option<results::LiveFigures>,
}

/// The live server, stopped when the run's record ends.
pub struct Live {
    handle: Arc<WebSocketServerHandle>,
    /// The address clients connect to: the front, which hands them to the SDK's loopback port.
    pub addr: SocketAddr,
    front: crate::live_front::Front,
    /// What the clients were sent and lost.
    meter: Arc<crate::live_front::LiveMeter>,
    /// The topics clients subscribe to, as they do.
    subscribed: crossbeam::channel::Receiver<String>,
    /// Clients' teleop, where the launch file takes operator commands.
    teleop: Option<Arc<Teleop>>,
}

/// Tells the run which topics live clients subscribe to. The server's callbacks must not block,
/// and a client may subscribe and unsubscribe millions of times: the channel is bounded and a
/// subscription it has no room for is dropped (only `--foxglove-wait` reads it, before the
/// stack starts; an unbounded one kept ~70 B per subscribe for the whole run).
struct Subscriptions(crossbeam::channel::Sender<String>, Option<Arc<Teleop>>);

/// The subscriptions kept for `--foxglove-wait` to read.
const SUBSCRIPTIONS_KEPT: usize = 1024;

impl foxglove::websocket::ServerListener for Subscriptions {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        channel: foxglove::websocket::ChannelView,
    ) {
        let _ = self.0.try_send(channel.topic().to_owned());
    }

    fn on_message_data(
        &self,
        _client: foxglove::websocket::Client,
        channel: &foxglove::websocket::ClientChannel,
        payload: &[u8],
    ) {
        if let Some(teleop) = &self.1 {
            teleop.offer(channel, payload);
        }
    }
}

/// A live client's teleop: the Twists it publishes on [`crate::teleop::TELEOP_TOPIC`], decoded
/// for the supervisor (bounded: a client that floods it loses its oldest asks, not the
/// supervisor's memory), and what was refused.
struct Teleop {
    tx: crossbeam::channel::Sender<crate::teleop::TeleopTwist>,
    rx: crossbeam::channel::Receiver<crate::teleop::TeleopTwist>,
    /// Messages not taken since the last warning (another topic or type, or malformed), and
    /// the newest reason.
    refused: std::sync::Mutex<(u64, String)>,
}

/// A client's asks kept between two of the supervisor's loops (it drains them every 1–5 ms; a
/// Teleop panel sends a few a second).
const TELEOP_KEPT: usize = 64;

impl Teleop {
    fn new() -> Self {
        let (tx, rx) = crossbeam::channel::bounded(TELEOP_KEPT);
        Self {
            tx,
            rx,
            refused: std::sync::Mutex::default(),
        }
    }

    fn offer(&self, channel: &foxglove::websocket::ClientChannel, payload: &[u8]) {
        let why = if !crate::teleop::is_teleop(&channel.topic, &channel.schema_name) {
            format!(
                "{} ({}): only {} (geometry_msgs/Twist) drives the robot",
                channel.topic,
                channel.schema_name,
                crate::teleop::TELEOP_TOPIC
            )
        } else {
            match crate::teleop::decode(&channel.encoding, payload) {
                Ok(twist) => {
                    if let Err(crossbeam::channel::TrySendError::Full(twist)) =
                        self.tx.try_send(twist)
                    {
                        let _ = self.rx.try_recv();
                        let _ = self.tx.try_send(twist);
                    }
                    return;
                }
                Err(crate::teleop::Refused::Malformed(m)) => {
                    format!("{}: {m}", crate::teleop::TELEOP_TOPIC)
                }
            }
        };
        let mut refused = self.refused.lock().unwrap_or_else(|e| e.into_inner());
        refused.0 += 1;
        refused.1 = why;
    }
}

impl Live {
    /// Serves `addr`, holding at most `buffer_bytes` for each client; `teleop`: clients may
    /// publish Twists that drive the robot (the launch file takes operator commands).
    fn start(
        ctx: &Arc<Context>,
        addr: SocketAddr,
        buffer_bytes: usize,
        teleop: bool,
    ) -> Result<Self> {
        let (tx, subscribed) = crossbeam::channel::bounded(SUBSCRIPTIONS_KEPT);
        let teleop = teleop.then(|| Arc::new(Teleop::new()));
        let mut capabilities = vec![foxglove::websocket::Capability::Time];
        if teleop.is_some() {
            capabilities.push(foxglove::websocket::Capability::ClientPublish);
        }
        // The SDK on a loopback port of its own, the front on the user's address: every client
        // connects, whatever name of the protocol it offers (crate::live_front).
        let handle = WebSocketServer::new()
            .name("quadvmc supervisor")
            .bind("127.0.0.1", 0)
            .capabilities(capabilities)
            .supported_encodings(["json", "cdr"])
            .listener(Arc::new(Subscriptions(tx, teleop.clone())))
            .context(ctx)
            .start_blocking()
            .context("starting the Foxglove SDK's server on loopback")?;
        let backend = SocketAddr::from(([127, 0, 0, 1], handle.port()));
        let meter = Arc::new(crate::live_front::LiveMeter::default());
        let front = crate::live_front::Front::start(addr, backend, meter.clone(), buffer_bytes)
            .with_context(|| format!("serving the live view on {addr}"))?;
        Ok(Self {
            handle: Arc::new(handle),
            addr: front.addr,
            front,
            meter,
            subscribed,
            teleop,
        })
    }

    /// Stops the server and the front; what the clients were sent and lost.
    fn stop(self) -> results::LiveFigures {
        if let Ok(h) = Arc::try_unwrap(self.handle) {
            h.stop().wait_blocking();
        }
        drop(self.front);
        self.meter.figures()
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
    /// Per-tick streams: the last tick logged, and the ticks missing (of those to be kept).
    last_tick: BTreeMap<&'static str, u64>,
    lost: Counts,
    every_ticks: u64,
    events: EventTap,
    live: Option<Live>,
}

impl McapLog {
    /// `threaded`: on a writer thread of its own; else in the caller's. Fails when the file
    /// cannot be created or the live view's address cannot be served (nothing has started).
    pub fn create(dir: &Path, threaded: bool, options: RecordOptions) -> Result<Self> {
        let path = dir.join(FILE);
        let failed = FirstError::default();
        let file = FailOnce {
            file: File::create(&path).with_context(|| format!("creating {}", path.display()))?,
            failed: failed.clone(),
        };
        let ctx = Context::new();
        let mcap = ctx
            .mcap_writer_with_options(
                McapWriteOptions::new()
                    .compression(Some(McapCompression::Zstd))
                    // zstd on this thread only: a worker per CPU took the CPU the stack's
                    // processes run on. Level 3 (zstd's default) made the file 8 % smaller
                    // than level 1 at the same writer-thread load on the demo.
                    .compression_level(1)
                    .compression_threads(0)
                    // Each chunk is made in memory and written whole: a killed supervisor's
                    // file ends at a complete chunk (`supervisor repair` indexes it), and a
                    // full disk fails a write instead of a seek back into a chunk's header.
                    .disable_seeking(true)
                    .profile(""),
            )
            .create(BufWriter::new(file))
            .with_context(|| format!("starting {}", path.display()))?;
        let buffer_bytes = (options.viz.live_buffer_mb * 1024.0 * 1024.0) as usize;
        let live = options
            .live
            .map(|a| Live::start(&ctx, a, buffer_bytes, options.teleop))
            .transpose()?;
        let events = EventTap {
            channel: Arc::new(ctx.channel_builder(topic::EVENTS).build()),
            written: Arc::new(AtomicU64::new(0)),
        };
        let channels = Channels::new(
            &ctx,
            options.robot,
            options.viz,
            live.as_ref().map(|l| l.handle.clone()),
        )?;
        let mut w = Box::new(Writer {
            path,
            channels,
            mcap,
            failed,
            events: events.clone(),
            _ctx: ctx,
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
            every_ticks: options.every_ticks.max(1),
            events,
            live,
        })
    }

    /// Where the run's events go as `foxglove.Log` messages.
    pub fn event_tap(&self) -> EventTap {
        self.events.clone()
    }

    /// The live view's address, when it is served.
    pub fn live_addr(&self) -> Option<SocketAddr> {
        self.live.as_ref().map(|l| l.addr)
    }

    /// The live clients' losses said since the last call (for the run's `warning` events).
    pub fn take_live_warnings(&self) -> Vec<String> {
        let Some(live) = self.live.as_ref() else {
            return Vec::new();
        };
        let mut warnings = live.meter.take_warnings();
        if let Some(teleop) = &live.teleop {
            let mut refused = teleop.refused.lock().unwrap_or_else(|e| e.into_inner());
            let (n, newest) = std::mem::take(&mut *refused);
            if n > 0 {
                warnings.push(format!(
                    "{n} message(s) of live clients refused, the newest: {newest}"
                ));
            }
        }
        warnings
    }

    /// The Twists live clients published on the teleop topic since the last call.
    pub fn take_teleop(&self) -> Vec<crate::teleop::TeleopTwist> {
        self.live
            .as_ref()
            .and_then(|l| l.teleop.as_ref())
            .map(|t| t.rx.try_iter().collect())
            .unwrap_or_default()
    }

    /// Blocks until a live client subscribes to `topic` (`--foxglove-wait`: a viewer sees the
    /// run from its first tick). Returns at once without a live view.
    pub fn wait_for_subscriber(&self, topic: &str) {
        if let Some(live) = &self.live {
            while let Ok(t) = live.subscribed.recv() {
                if t == topic {
                    return;
                }
            }
        }
    }

    /// Logs one sample (counting the ticks a per-tick stream skipped). An error: the file is
    /// broken (on the writer's thread: it has stopped), later samples are not to be logged.
    pub fn log(&mut self, sample: Logged) -> Result<()> {
        let topic = sample.topic();
        let every = self.every_ticks;
        if sample.high_rate().is_some_and(|tick| tick % every != 0) {
            return Ok(());
        }
        if let Some(tick) = sample.per_tick() {
            let lost = self.lost.entry(topic).or_default();
            if let Some(last) = self.last_tick.insert(topic, tick) {
                *lost += (tick.saturating_sub(last) / every).saturating_sub(1);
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

    /// Ends the file (summary, indexes) and the live view.
    pub fn finish(mut self) -> Finished {
        let flushed = self.flush();
        let live = self.live.take();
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
        // The writer's channels are gone: the server's last handle stops it.
        let live = live.map(Live::stop);
        let (messages, error) = match (flushed, ended) {
            (Ok(()), Ok(counts)) => (counts, None),
            (Err(e), _) | (_, Err(e)) => (BTreeMap::new(), Some(e)),
        };
        Finished {
            messages,
            lost,
            error,
            live,
        }
    }
}
