//! A stage's task on another host, over Zenoh through the run's bridge: the planner role (or a
//! swap candidate) served by a [`node::Task`] that runs elsewhere.
//!
//! Two halves, one per host:
//! - [`Proxy<T>`] runs on the robot's host as the stage's process (`planner_proxy`): to the
//!   supervisor and the stack it is that stage (its ports, heartbeats, deadlines, faults), and
//!   its [`node::Driver`] makes every decision as for a local task. It forwards each side
//!   sample and each due input to the remote, in order, and takes its outputs back, checked
//!   as any sample from outside (size, finite, consistent, the tick it was asked for).
//! - [`serve`] runs task `T` on the other host (`remote_planner`): it steps it on what the
//!   proxy forwards and answers each step.
//!
//! Lockstep: the proxy's step waits for the remote's answer to that very step, so the trace is
//! the local task's (only the speed changes); a remote that does not answer within
//! `step_timeout_s` ends the process with an error (the run cannot go on the same). Realtime:
//! the step waits at most `realtime_wait_s`, then goes on with the newest answer that came late
//! (an older tick's plan, which the VMC judges by its age) or with none (the stage's deadline
//! counts a miss, the supervisor holds the plan); the robot's chain never waits on the network.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use node::{ConfigFacts, Due, Received, Setup, SideInput, SideSample, Task};
use serde::Deserialize;
use shm_types::{
    Awaits, Control, GroundTruth, Header, OperatorCommand, PlanSample, ProducerKind, Sample,
    StateEstimate, TerrainPatch, WireBytes,
};
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// The keys of instance `instance` of stage `kind` in run `domain`: `qv/remote/<domain>/<stage><instance>/…`.
#[derive(Clone, Debug)]
pub struct Keys {
    /// Proxy → remote: side samples and steps, in order.
    pub inputs: String,
    /// Remote → proxy: one answer per step.
    pub outputs: String,
    /// The proxy's liveliness token (the remote serves while it is there).
    pub proxy: String,
    /// The remote's liveliness token (the proxy is ready once it is there).
    pub remote: String,
}

impl Keys {
    pub fn new(domain: &str, kind: ProducerKind, instance: u32) -> Self {
        let base = format!("qv/remote/{domain}/{}{instance}", kind.process_name());
        Self {
            inputs: format!("{base}/in"),
            outputs: format!("{base}/out"),
            proxy: format!("{base}/proxy"),
            remote: format!("{base}/remote"),
        }
    }
}

/// The proxy's config file (`configs/remote/planner.ron`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteSettings {
    /// Where to reach the remote: the run's bridge, `tcp/HOST:PORT` (its `bridge.listen`).
    pub endpoint: String,
    /// The task's own config, relative to this file. The supervisor checks it and judges the
    /// stage by its facts, the proxy's schedule follows it; the remote must run the same.
    pub config: PathBuf,
    /// A Zenoh configuration file (JSON5: TLS, user and password), relative to this file.
    #[serde(default)]
    pub zenoh_config: Option<PathBuf>,
    /// How long the proxy waits at its start for the remote to be there, s.
    #[serde(default = "default_connect_timeout_s")]
    pub connect_timeout_s: f64,
    /// Lockstep: how long a step waits for the remote's answer before the process gives up, s.
    #[serde(default = "default_step_timeout_s")]
    pub step_timeout_s: f64,
    /// Realtime: how long a step waits for its answer before it goes on without it, s.
    #[serde(default = "default_realtime_wait_s")]
    pub realtime_wait_s: f64,
}

fn default_connect_timeout_s() -> f64 {
    30.0
}
fn default_step_timeout_s() -> f64 {
    30.0
}
/// Under the 5 ms period of the project's 200 Hz planner: the step returns before the next
/// due estimate comes.
fn default_realtime_wait_s() -> f64 {
    0.003
}

/// The longest wait the config may set, s.
const MAX_WAIT_S: f64 = 600.0;

impl config_io::Validate for RemoteSettings {
    fn validate(&self) -> Result<(), config_io::Invalid> {
        supervisor::launch::check_endpoint("endpoint", &self.endpoint)?;
        use config_io::check::{positive, up_to};
        for (field, v, hi) in [
            ("connect_timeout_s", self.connect_timeout_s, MAX_WAIT_S),
            ("step_timeout_s", self.step_timeout_s, MAX_WAIT_S),
            ("realtime_wait_s", self.realtime_wait_s, 1.0),
        ] {
            positive(field, v)?;
            up_to(field, v, hi)?;
        }
        Ok(())
    }
}

/// The proxy's config: its own settings and the task's config.
pub struct ProxyConfig<C> {
    pub settings: RemoteSettings,
    pub inner: C,
}

// ---- The messages -------------------------------------------------------------------------

const STEP: u8 = 0x01;
const END: u8 = 0x02;
const GROUND_TRUTH: u8 = 0x10;
const TERRAIN_PATCH: u8 = 0x11;
const PLAN: u8 = 0x12;
const PLAN_WITHHELD: u8 = 0x13;
const PLAN_REJECTED: u8 = 0x14;
const PLAN_REJECTED_UNTRUSTED: u8 = 0x15;
const PEER_ESTIMATE: u8 = 0x16;
const OPERATOR: u8 = 0x17;

/// A side sample as the remote holds it.
// A message is decoded and used at once, never stored in bulk: its size does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub enum Side {
    GroundTruth(GroundTruth),
    TerrainPatch(TerrainPatch),
    Plan(Received<PlanSample>),
    PeerEstimate(StateEstimate),
    Operator(OperatorCommand),
}

impl Side {
    pub fn as_sample(&self) -> SideSample<'_> {
        match self {
            Side::GroundTruth(s) => SideSample::GroundTruth(s),
            Side::TerrainPatch(s) => SideSample::TerrainPatch(s),
            Side::Plan(r) => SideSample::Plan(r),
            Side::PeerEstimate(s) => SideSample::PeerEstimate(s),
            Side::Operator(s) => SideSample::Operator(s),
        }
    }
}

/// A message to the remote.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub enum ToRemote<I> {
    Offer(Side),
    Step {
        seq: u64,
        due: Due,
        input: I,
    },
    /// The proxy ends (its process stops).
    End,
}

fn tagged(tag: u8, body: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(1 + body.len());
    m.push(tag);
    m.extend_from_slice(body);
    m
}

/// A plan marker's header in a plan's bytes (a withheld or refused plan has only its header).
fn plan_of(h: &Header) -> PlanSample {
    PlanSample {
        header: *h,
        ..Default::default()
    }
}

/// The message of a side sample.
pub fn encode_offer(side: SideSample<'_>) -> Vec<u8> {
    match side {
        SideSample::GroundTruth(s) => tagged(GROUND_TRUTH, s.wire_bytes()),
        SideSample::TerrainPatch(s) => tagged(TERRAIN_PATCH, s.wire_bytes()),
        SideSample::Plan(Received::Valid(p)) => tagged(PLAN, p.wire_bytes()),
        SideSample::Plan(Received::Withheld(h)) => tagged(PLAN_WITHHELD, plan_of(h).wire_bytes()),
        SideSample::Plan(Received::Rejected(Some(h))) => {
            tagged(PLAN_REJECTED, plan_of(h).wire_bytes())
        }
        SideSample::Plan(Received::Rejected(None)) => vec![PLAN_REJECTED_UNTRUSTED],
        SideSample::PeerEstimate(s) => tagged(PEER_ESTIMATE, s.wire_bytes()),
        SideSample::Operator(s) => tagged(OPERATOR, s.wire_bytes()),
    }
}

/// The message of a step: its sequence number, what is due and the input.
pub fn encode_step<I: WireBytes>(seq: u64, due: &Due, input: &I) -> Vec<u8> {
    let mut m = vec![STEP];
    m.extend_from_slice(&seq.to_le_bytes());
    m.extend_from_slice(&due.tick.to_le_bytes());
    m.extend_from_slice(&due.next_tick.to_le_bytes());
    m.extend_from_slice(due.control.wire_bytes());
    m.extend_from_slice(input.wire_bytes());
    m
}

/// A sample of the wire from outside: its size, finite and consistent, or why not.
pub(crate) fn sample_of<S: WireBytes>(bytes: &[u8]) -> Result<S> {
    let s = S::from_wire_bytes(bytes).ok_or_else(|| {
        anyhow!(
            "{} bytes, not a {} ({} bytes)",
            bytes.len(),
            std::any::type_name::<S>(),
            std::mem::size_of::<S>()
        )
    })?;
    if !(s.is_finite() && s.is_consistent()) {
        bail!(
            "a non-finite or inconsistent {}",
            std::any::type_name::<S>()
        );
    }
    Ok(s)
}

fn u64_at(bytes: &[u8], at: usize) -> Result<u64> {
    let b: [u8; 8] = bytes
        .get(at..at + 8)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| anyhow!("a message of {} bytes is too short", bytes.len()))?;
    Ok(u64::from_le_bytes(b))
}

/// A message the proxy sent, or why it is refused.
pub fn decode_to_remote<I: WireBytes>(m: &[u8]) -> Result<ToRemote<I>> {
    let (&tag, body) = m.split_first().ok_or_else(|| anyhow!("an empty message"))?;
    let header_of = |b: &[u8]| -> Result<Header> {
        Ok(PlanSample::from_wire_bytes(b)
            .ok_or_else(|| anyhow!("a plan marker of {} bytes", b.len()))?
            .header)
    };
    Ok(match tag {
        STEP => {
            let control_len = std::mem::size_of::<Control>();
            let (seq, tick, next_tick) = (u64_at(body, 0)?, u64_at(body, 8)?, u64_at(body, 16)?);
            let control = body
                .get(24..24 + control_len)
                .ok_or_else(|| anyhow!("a step of {} bytes is too short", body.len()))?;
            ToRemote::Step {
                seq,
                due: Due {
                    tick,
                    next_tick,
                    control: sample_of(control)?,
                },
                input: sample_of(&body[24 + control_len..])?,
            }
        }
        END if body.is_empty() => ToRemote::End,
        GROUND_TRUTH => ToRemote::Offer(Side::GroundTruth(sample_of(body)?)),
        TERRAIN_PATCH => ToRemote::Offer(Side::TerrainPatch(sample_of(body)?)),
        PLAN => ToRemote::Offer(Side::Plan(Received::Valid(sample_of(body)?))),
        PLAN_WITHHELD => ToRemote::Offer(Side::Plan(Received::Withheld(header_of(body)?))),
        PLAN_REJECTED => ToRemote::Offer(Side::Plan(Received::Rejected(Some(header_of(body)?)))),
        PLAN_REJECTED_UNTRUSTED => ToRemote::Offer(Side::Plan(Received::Rejected(None))),
        PEER_ESTIMATE => ToRemote::Offer(Side::PeerEstimate(sample_of(body)?)),
        OPERATOR => ToRemote::Offer(Side::Operator(sample_of(body)?)),
        other => bail!("an unknown message kind {other:#04x}"),
    })
}

/// The remote's answer to step `seq`: its output, or none (nothing usable for that tick).
pub fn encode_answer<O: WireBytes>(seq: u64, output: Option<&O>) -> Vec<u8> {
    let mut m = seq.to_le_bytes().to_vec();
    match output {
        Some(o) => {
            m.push(1);
            m.extend_from_slice(o.wire_bytes());
        }
        None => m.push(0),
    }
    m
}

/// An answer from the remote, or why it is refused.
pub fn decode_answer<O: WireBytes>(m: &[u8]) -> Result<(u64, Option<O>)> {
    let seq = u64_at(m, 0)?;
    match m.get(8) {
        Some(0) if m.len() == 9 => Ok((seq, None)),
        Some(1) => Ok((seq, Some(sample_of(&m[9..])?))),
        _ => bail!("an answer of {} bytes is malformed", m.len()),
    }
}

// ---- The proxy ------------------------------------------------------------------------------

/// The steps asked and not yet answered that an answer may still be for.
const ASKED_KEPT: usize = 64;
/// The answers queued for the proxy (a realtime backlog beyond it is dropped by Zenoh's
/// handler, the newest kept).
const ANSWER_QUEUE: usize = 256;
/// The messages queued for the remote.
const INPUT_QUEUE: usize = 16_384;
/// How often a wait for the other half looks again.
const POLL: Duration = Duration::from_millis(10);
/// How long a proxy that sent its end waits for the remote to go before it closes its session.
const END_LINGER: Duration = Duration::from_secs(1);
/// How long the remote waits before it tries to reach a run that is not up yet.
const RECONNECT: Duration = Duration::from_millis(250);

fn zerr(what: &str, key: &str, e: zenoh::Error) -> anyhow::Error {
    anyhow!("{what} {key}: {e}")
}

type Inbound = zenoh::pubsub::Subscriber<FifoChannelHandler<zenoh::sample::Sample>>;

/// One half's end of the link: what it reads (a queue of `queue` messages), what it sends, the
/// other half's liveliness (with its history), and its own token, declared last: the other half
/// seeing it means this one reads.
struct Half {
    incoming: Inbound,
    outgoing: zenoh::pubsub::Publisher<'static>,
    peer: Inbound,
    _token: zenoh::liveliness::LivelinessToken,
    _session: zenoh::Session,
}

impl Half {
    fn open(
        session: zenoh::Session,
        (incoming, queue): (&str, usize),
        (outgoing, congestion): (&str, CongestionControl),
        peer: &str,
        own: &str,
    ) -> Result<Self> {
        let incoming_sub = session
            .declare_subscriber(incoming.to_owned())
            .with(FifoChannel::new(queue))
            .wait()
            .map_err(|e| zerr("subscribing to", incoming, e))?;
        let outgoing_pub = session
            .declare_publisher(outgoing.to_owned())
            .congestion_control(congestion)
            .wait()
            .map_err(|e| zerr("publishing on", outgoing, e))?;
        let peer_sub = session
            .liveliness()
            .declare_subscriber(peer.to_owned())
            .history(true)
            .with(FifoChannel::new(16))
            .wait()
            .map_err(|e| zerr("watching", peer, e))?;
        let token = session
            .liveliness()
            .declare_token(own.to_owned())
            .wait()
            .map_err(|e| zerr("declaring", own, e))?;
        Ok(Self {
            incoming: incoming_sub,
            outgoing: outgoing_pub,
            peer: peer_sub,
            _token: token,
            _session: session,
        })
    }
}

/// Stage `T` served by a remote task (see the module's doc).
pub struct Proxy<T: Task> {
    /// Task `T` opened here on the same config: it answers the schedule (period, side inputs
    /// wanted, what a lockstep tick awaits) from the side samples it is offered; it never steps.
    shadow: T,
    keys: Keys,
    lockstep: bool,
    step_timeout: Duration,
    realtime_wait: Duration,
    /// Answers in, side samples and steps out, the remote's liveliness.
    link: Half,
    seq: u64,
    /// (seq, tick) of the steps an answer may still come for.
    asked: VecDeque<(u64, u64)>,
    /// Realtime: the newest answer that came after its step gave up on it.
    late_answer: Option<(u64, T::Output)>,
    /// The tick of the last output handed out (an older late answer is no use).
    last_out_tick: Option<u64>,
    rejected: u64,
    late: u64,
}

impl<T: Task> Proxy<T>
where
    T::Input: WireBytes,
    T::Output: WireBytes,
{
    /// Publishes one message to the remote.
    fn put(&self, m: Vec<u8>) {
        if let Err(e) = self.link.outgoing.put(m).wait() {
            tracing::warn!("{}: {e}", self.keys.inputs);
        }
    }

    /// An answer checked: for a step asked (its tick the one asked), an output finite and
    /// consistent; else counted as refused.
    fn checked(&mut self, bytes: &[u8]) -> Option<(u64, Option<T::Output>)> {
        let why = match decode_answer::<T::Output>(bytes) {
            Ok((seq, out)) => match self.asked.iter().find(|(s, _)| *s == seq) {
                Some(&(_, tick)) if out.is_none_or(|o| o.header().tick == tick) => {
                    return Some((seq, out));
                }
                Some(_) => anyhow!("the answer to step {seq} is for another tick"),
                None => anyhow!("an answer to step {seq}, which was not asked"),
            },
            Err(e) => e,
        };
        self.rejected += 1;
        tracing::warn!("{}: refused: {why:#}", self.keys.outputs);
        None
    }
}

impl<T: Task> Task for Proxy<T>
where
    T::Input: WireBytes,
    T::Output: WireBytes,
{
    type Config = ProxyConfig<T::Config>;
    type Input = T::Input;
    type Output = T::Output;
    const KIND: ProducerKind = T::KIND;
    const ACTIVE_OF: Option<fn(&Control) -> u32> = T::ACTIVE_OF;

    fn load(path: &Path) -> Result<Self::Config> {
        let mut settings: RemoteSettings = config_io::load(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        settings.config = base.join(&settings.config);
        settings.zenoh_config = settings.zenoh_config.map(|z| base.join(z));
        let inner = T::load(&settings.config)
            .with_context(|| format!("{}: field `config`", path.display()))?;
        Ok(ProxyConfig { settings, inner })
    }

    fn facts(config: &Self::Config) -> ConfigFacts {
        T::facts(&config.inner)
    }

    fn open(config: Self::Config, setup: &Setup) -> Result<Self> {
        let s = config.settings;
        let domain = setup
            .domain
            .ok_or_else(|| anyhow!("a remote task runs only as a process of a run"))?;
        let keys = Keys::new(domain, T::KIND, setup.instance);
        let shadow = T::open(config.inner, setup)?;
        let session = zenoh::open(crate::remote::client_config(
            &s.endpoint,
            s.zenoh_config.as_deref(),
        )?)
        .wait()
        .map_err(|e| anyhow!("connecting to {}: {e}", s.endpoint))?;
        // Lockstep loses nothing (a full queue waits); realtime drops rather than wait.
        let congestion = match setup.lockstep() {
            true => CongestionControl::Block,
            false => CongestionControl::Drop,
        };
        let link = Half::open(
            session,
            (&keys.outputs, ANSWER_QUEUE),
            (&keys.inputs, congestion),
            &keys.remote,
            &keys.proxy,
        )?;
        // Ready once the remote is there and reads what is sent.
        let deadline = Instant::now() + Duration::from_secs_f64(s.connect_timeout_s);
        let mut there = false;
        loop {
            while let Ok(Some(ev)) = link.peer.try_recv() {
                there = ev.kind() == SampleKind::Put;
            }
            let reads = link
                .outgoing
                .matching_status()
                .wait()
                .map_err(|e| zerr("the readers of", &keys.inputs, e))?
                .matching();
            if there && reads {
                break;
            }
            if Instant::now() >= deadline {
                bail!(
                    "no remote {} at {} ({}) within connect_timeout_s = {} s",
                    T::KIND.process_name(),
                    s.endpoint,
                    keys.remote,
                    s.connect_timeout_s
                );
            }
            // A bounded wait for another host before the stage reports ready.
            if let Ok(Some(ev)) = link.peer.recv_timeout(POLL) {
                there = ev.kind() == SampleKind::Put;
            }
        }
        tracing::info!(
            "{}: served by the remote at {} ({})",
            T::KIND.process_name(),
            s.endpoint,
            keys.inputs
        );
        Ok(Self {
            shadow,
            keys,
            lockstep: setup.lockstep(),
            step_timeout: Duration::from_secs_f64(s.step_timeout_s),
            realtime_wait: Duration::from_secs_f64(s.realtime_wait_s),
            link,
            seq: 0,
            asked: VecDeque::with_capacity(ASKED_KEPT),
            late_answer: None,
            last_out_tick: None,
            rejected: 0,
            late: 0,
        })
    }

    fn wants(&self, side: SideInput, named: bool) -> bool {
        self.shadow.wants(side, named)
    }
    fn offer(&mut self, side: SideSample<'_>) {
        self.put(encode_offer(side));
        self.shadow.offer(side);
    }
    fn period_ticks(&self) -> u64 {
        self.shadow.period_ticks()
    }
    fn accepts(&mut self, input: &Self::Input) -> bool {
        self.shadow.accepts(input)
    }
    fn rejected(&self) -> u64 {
        self.rejected
    }
    fn late(&self) -> u64 {
        self.late
    }
    fn awaits(&mut self, tick: u64, control: &Control) -> Option<Awaits> {
        self.shadow.awaits(tick, control)
    }

    fn step(&mut self, input: &Self::Input, due: Due) -> Option<Self::Output> {
        self.seq += 1;
        let seq = self.seq;
        if self.asked.len() == ASKED_KEPT {
            self.asked.pop_front();
        }
        self.asked.push_back((seq, due.tick));
        self.put(encode_step(seq, &due, input));
        let wait = match self.lockstep {
            true => self.step_timeout,
            false => self.realtime_wait,
        };
        let deadline = Instant::now() + wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let bytes = match self.link.incoming.recv_timeout(left) {
                Ok(Some(sample)) => sample.payload().to_bytes().into_owned(),
                Ok(None) | Err(_) => break,
            };
            match self.checked(&bytes) {
                Some((s, out)) if s == seq => {
                    if let Some(o) = &out {
                        self.last_out_tick = Some(o.header().tick);
                    }
                    return out;
                }
                Some((s, Some(out)))
                    if !self.lockstep && self.late_answer.is_none_or(|(newest, _)| s > newest) =>
                {
                    self.late_answer = Some((s, out));
                }
                _ => {}
            }
            if left.is_zero() {
                break;
            }
        }
        if self.lockstep {
            // The trace cannot go on without this step's answer: end, as a failed stage.
            tracing::error!(
                "{}: no answer from the remote for tick {} within step_timeout_s = {} s",
                T::KIND.process_name(),
                due.tick,
                self.step_timeout.as_secs_f64()
            );
            std::process::exit(2);
        }
        // Realtime: the newest late answer, if newer than what went out.
        let (_, out) = self.late_answer.take()?;
        let tick = out.header().tick;
        if self.last_out_tick.is_some_and(|t| t >= tick) {
            return None;
        }
        self.late += 1;
        self.last_out_tick = Some(tick);
        Some(out)
    }
}

impl<T: Task> Drop for Proxy<T> {
    fn drop(&mut self) {
        // The remote ends at once (its watch of the proxy's token is only for a proxy that
        // dies without a word).
        if let Err(e) = self.link.outgoing.put(vec![END]).wait() {
            tracing::warn!("{}: {e}", self.keys.inputs);
            return;
        }
        // Closing the session at once could cancel the end's write to a remote behind (as the
        // bridge's end was lost): wait, bounded, for the remote to go once it has it.
        let until = Instant::now() + END_LINGER;
        while let Ok(Some(ev)) = self
            .link
            .peer
            .recv_timeout(until.saturating_duration_since(Instant::now()))
        {
            if ev.kind() == SampleKind::Delete {
                break;
            }
        }
    }
}

// ---- The remote -----------------------------------------------------------------------------

/// `remote_planner`'s command line: the run to serve and the task's files on this host.
#[derive(clap::Parser, Debug)]
pub struct RemoteArgs {
    /// The run's bridge, `tcp/HOST:PORT`.
    #[arg(long)]
    pub zenoh: String,
    /// A Zenoh configuration file (JSON5: TLS, user and password).
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// The run's domain (its `supervisor run --domain`), robot, scenario and clock mode as the
    /// run has them, and the instance of the stage it serves (a swap candidate's: 1).
    #[command(flatten)]
    pub common: runtime::ProcessArgs,
    /// The task's config (the one the proxy's `config` names).
    #[arg(long)]
    pub config: PathBuf,
    /// How long to wait for the run's proxy to appear, s.
    #[arg(long, default_value_t = 60.0)]
    pub wait_s: f64,
    /// How long to wait for a proxy whose liveliness token went without its end message (a
    /// partition takes the token away too) before taking it for dead, s.
    #[arg(long, default_value_t = 15.0)]
    pub lost_proxy_s: f64,
}

/// What the remote did, its last line on stdout (JSON).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RemoteCounts {
    pub steps: u64,
    /// Realtime: steps left for a newer one that came with them (a backlog after a partition).
    pub skipped: u64,
    pub offers: u64,
    /// Messages refused (malformed, non-finite, inconsistent).
    pub rejected: u64,
}

/// Serves task `T` to a run's proxy until the proxy is gone.
pub fn serve<T: Task>(args: &RemoteArgs) -> Result<RemoteCounts>
where
    T::Input: WireBytes,
    T::Output: WireBytes,
{
    let c = &args.common;
    // Its own --rt-priority, --cpu and --lock-memory, as a stage's (applied before Zenoh's
    // threads start, so they inherit them).
    for w in runtime::realtime::apply(c) {
        tracing::warn!("{w}");
    }
    let robot = robot_model::RobotDescription::load(&c.robot)?;
    let scenario = scenario::Scenario::load(&c.scenario)?;
    let config = T::load(&args.config)?;
    let setup = c.setup(&robot, &scenario, false);
    let mut task = T::open(config, &setup)?;
    let lockstep = setup.lockstep();
    let keys = Keys::new(&c.domain, T::KIND, c.instance);
    let wait_until = Instant::now() + Duration::from_secs_f64(args.wait_s);
    let config = crate::remote::client_config(&args.zenoh, args.zenoh_config.as_deref())?;
    // The run (and its bridge) may start after the remote: it tries again until --wait-s.
    let session = loop {
        match zenoh::open(config.clone()).wait() {
            Ok(s) => break s,
            Err(e) if Instant::now() >= wait_until => {
                bail!(
                    "connecting to {} within --wait-s {} s: {e}",
                    args.zenoh,
                    args.wait_s
                )
            }
            Err(_) => std::thread::sleep(RECONNECT),
        }
    };
    let link = Half::open(
        session,
        (&keys.inputs, INPUT_QUEUE),
        (&keys.outputs, CongestionControl::Block),
        &keys.proxy,
        &keys.remote,
    )?;
    println!("remote {} ready", T::KIND.process_name());
    use std::io::Write;
    std::io::stdout().flush()?;
    let mut seen = false;
    let mut gone_since: Option<Instant> = None;
    let mut counts = RemoteCounts::default();
    let mut batch = Vec::new();
    loop {
        while let Ok(Some(ev)) = link.peer.try_recv() {
            match ev.kind() {
                SampleKind::Put => {
                    seen = true;
                    gone_since = None;
                }
                SampleKind::Delete => gone_since = Some(Instant::now()),
            }
        }
        if gone_since.is_some_and(|t| t.elapsed().as_secs_f64() >= args.lost_proxy_s) {
            tracing::warn!(
                "{}: the proxy is gone without a word for {} s",
                keys.proxy,
                args.lost_proxy_s
            );
            return Ok(counts);
        }
        if !seen && Instant::now() > wait_until {
            bail!(
                "no proxy at {} ({}) within --wait-s {} s",
                args.zenoh,
                keys.proxy,
                args.wait_s
            );
        }
        batch.clear();
        match link.incoming.recv_timeout(POLL) {
            Ok(Some(s)) => batch.push(s),
            Ok(None) => continue,
            Err(e) => bail!("{}: {e}", keys.inputs),
        }
        while let Ok(Some(s)) = link.incoming.try_recv() {
            batch.push(s);
        }
        let mut messages = Vec::with_capacity(batch.len());
        for s in &batch {
            match decode_to_remote::<T::Input>(&s.payload().to_bytes()) {
                Ok(m) => messages.push(m),
                Err(e) => {
                    counts.rejected += 1;
                    tracing::warn!("{}: refused: {e:#}", keys.inputs);
                }
            }
        }
        // Realtime: a backlog (after a partition) is stepped on its newest input only.
        let last_step = messages
            .iter()
            .rposition(|m| matches!(m, ToRemote::Step { .. }));
        for (i, m) in messages.iter().enumerate() {
            match m {
                ToRemote::End => return Ok(counts),
                ToRemote::Offer(side) => {
                    counts.offers += 1;
                    task.offer(side.as_sample());
                }
                ToRemote::Step { .. } if !lockstep && Some(i) != last_step => counts.skipped += 1,
                ToRemote::Step { seq, due, input } => {
                    counts.steps += 1;
                    let out = task.step(input, *due);
                    link.outgoing
                        .put(encode_answer(*seq, out.as_ref()))
                        .wait()
                        .map_err(|e| zerr("answering on", &keys.outputs, e))?;
                }
            }
        }
    }
}

/// The `main` of a remote task's process: serves until the run's proxy is gone, then prints
/// its counts (JSON) as its last line.
pub fn main<T: Task>() -> std::process::ExitCode
where
    T::Input: WireBytes,
    T::Output: WireBytes,
{
    use clap::Parser;
    let args = RemoteArgs::parse();
    let name = format!("remote_{}", T::KIND.process_name());
    runtime::init_logging(&name);
    match serve::<T>(&args) {
        Ok(counts) => {
            println!("{}", serde_json::to_string(&counts).unwrap_or_default());
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{name}: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan its consumers take.
    fn a_plan() -> PlanSample {
        PlanSample {
            header: Header {
                next_tick: 10,
                ..Default::default()
            },
            height_m: 0.3,
            stance_s: 0.2,
            swing_s: 0.2,
            valid_for_s: 0.1,
            ..Default::default()
        }
    }

    #[test]
    fn every_message_reads_back_as_it_was_sent() {
        let mut e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        e.header.tick = 40;
        e.header.sim_time_s = 0.04;
        let control = Control {
            active_vmc: 1,
            ..Default::default()
        };
        let due = Due {
            tick: 40,
            next_tick: 50,
            control,
        };
        match decode_to_remote::<StateEstimate>(&encode_step(7, &due, &e)).unwrap() {
            ToRemote::Step { seq, due: d, input } => {
                assert_eq!((seq, d.tick, d.next_tick), (7, 40, 50));
                assert_eq!(d.control.active_vmc, 1);
                assert_eq!(input.wire_bytes(), e.wire_bytes());
            }
            other => panic!("{other:?}"),
        }
        let h = Header {
            tick: 30,
            ..Default::default()
        };
        for r in [
            Received::Withheld(h),
            Received::Rejected(Some(h)),
            Received::Rejected(None),
        ] {
            let m = encode_offer(SideSample::Plan(&r));
            match decode_to_remote::<StateEstimate>(&m).unwrap() {
                ToRemote::Offer(Side::Plan(back)) => assert_eq!(back.done_tick(), r.done_tick()),
                other => panic!("{other:?}"),
            }
        }
        let mut plan = a_plan();
        plan.header.tick = 40;
        plan.header.next_tick = 50;
        let (seq, out) = decode_answer::<PlanSample>(&encode_answer(7, Some(&plan))).unwrap();
        assert_eq!((seq, out.map(|p| p.header.tick)), (7, Some(40)));
        let (seq, out) =
            decode_answer::<PlanSample>(&encode_answer::<PlanSample>(8, None)).unwrap();
        assert_eq!((seq, out.is_none()), (8, true));
    }

    #[test]
    fn a_malformed_or_non_finite_message_is_refused_with_its_reason() {
        let mut plan = a_plan();
        let good = encode_answer(1, Some(&plan));
        let e = decode_answer::<PlanSample>(&good[..good.len() - 1]).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
        plan.header.sim_time_s = f64::NAN;
        let e = decode_answer::<PlanSample>(&encode_answer(1, Some(&plan))).unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
        assert!(decode_to_remote::<StateEstimate>(&[0x7f]).is_err());
        assert!(decode_to_remote::<StateEstimate>(&[]).is_err());
        assert!(decode_to_remote::<StateEstimate>(&[STEP, 1, 2]).is_err());
    }

    #[test]
    fn a_remote_settings_file_names_its_bad_field() {
        let parse = |text: &str| {
            config_io::parse::<RemoteSettings>(Path::new("remote.ron"), text).map(|_| ())
        };
        assert!(parse(r#"(endpoint: "tcp/127.0.0.1:7447", config: "p.ron")"#).is_ok());
        for (text, field) in [
            (r#"(endpoint: "udp/1:2", config: "p.ron")"#, "endpoint"),
            (
                r#"(endpoint: "tcp/a:1", config: "p.ron", realtime_wait_s: 0.0)"#,
                "realtime_wait_s",
            ),
            (
                r#"(endpoint: "tcp/a:1", config: "p.ron", step_timeout_s: 1e9)"#,
                "step_timeout_s",
            ),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(&format!("`{field}`")), "{text}: {e}");
        }
    }
}
