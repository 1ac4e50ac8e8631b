//! `bridge`: the run's contract services on Zenoh, off the control chain. It reads every
//! service as the supervisor's recorder does (a polled subscriber of its own: the stack never
//! waits for it, and a bridge that falls behind loses samples to iceoryx2's safe overflow,
//! counted, never a tick), and publishes each sample's CDR bytes under rmw_zenoh's key with its
//! attachment, so `ros2 topic list/echo` on rmw_zenoh sees them (see [`ros2`]). It also answers
//! `supervisor ctl --zenoh ENDPOINT status` from afar ([`remote`]); a remote command that
//! changes the run only where the launch file's `bridge.remote_writes` allows it.

pub mod remote;
pub mod remote_task;
pub mod ros2;

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, anyhow};
use runtime::iceoryx2::prelude::*;
use runtime::ports::{SERVICES, ServiceSpec, Visit, on_sample};
use runtime::{Domain, Inbox, Received};
use shm_types::WireBytes;
use supervisor::launch::BridgeSettings;
use zenoh::Wait;

/// CDR's encapsulation header: plain CDR, little-endian (a sample's bytes are its CDR body).
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// How often the bridge takes in what came: a 1 kHz stream's samples in batches of ~2, well
/// inside the smallest subscriber buffer (16).
const POLL: Duration = Duration::from_millis(2);
/// How long the bridge keeps its session after its end for a reader still subscribed: Zenoh's
/// put returns once the end is queued, and closing the session cancels a write the socket has
/// not taken yet (a reader behind), losing the end. A reader that unsubscribes once it has the
/// end lets the bridge close at once. Inside the supervisor's grace before SIGKILL.
const END_LINGER: Duration = Duration::from_secs(2);
const _: () = assert!(END_LINGER.as_millis() < supervisor::children::STOP_GRACE.as_millis());
/// The line the bridge prints on stdout once every port is open (the supervisor starts the
/// stack after it).
pub const READY: &str = "bridge ready";

/// The key of the bridge's last message: what it sent per topic (JSON of [`Counts`]).
pub fn end_key(domain: &str) -> String {
    format!("qv/bridge/{domain}/end")
}

/// What the bridge did with one topic's samples.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    /// Published on Zenoh.
    pub sent: u64,
    /// Left out by the topic's `rates_hz`.
    pub thinned: u64,
    /// Ticks of a per-tick stream with no sample from its producer: lost before the bridge read
    /// them (iceoryx2 overwrote them: the bridge fell behind) or never published (a realtime
    /// stage's missing sample, which summary.json's deadlines count too).
    pub gaps: u64,
    /// Refused: not the run's own ports, not finite, or inconsistent.
    pub rejected: u64,
}

/// One topic: its reader, its Zenoh publisher and what it says to ROS 2.
trait Forward {
    fn topic(&self) -> &str;
    /// Publishes what came since the last call.
    fn forward(&mut self) -> Result<()>;
    fn counts(&self) -> Counts;
    /// Whether a remote subscriber reads it.
    fn matched(&self) -> Result<bool>;
}

struct Stream<T: WireBytes> {
    topic: String,
    inbox: Inbox<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    /// Every sample (None) or at most one per this much sim time, s.
    period_s: Option<f64>,
    next_s: f64,
    /// The last tick seen per producer (kind and instance): a gap is a tick without its sample.
    last_tick: std::collections::BTreeMap<(u32, u32), u64>,
    counts: Counts,
}

impl<T: WireBytes> Forward for Stream<T> {
    fn topic(&self) -> &str {
        &self.topic
    }

    fn forward(&mut self) -> Result<()> {
        while let Some(r) = self.inbox.receive()? {
            let sample = match r {
                Received::Valid(s) => s,
                _ => {
                    self.counts.rejected += 1;
                    continue;
                }
            };
            let h = sample.header();
            let producer = (h.producer.kind, h.producer.instance);
            if let Some(last) = self.last_tick.insert(producer, h.tick)
                && h.tick > last + 1
                && self.period_s.is_none()
                && per_tick(&self.topic)
            {
                self.counts.gaps += h.tick - last - 1;
            }
            if let Some(period) = self.period_s {
                if h.sim_time_s + 1e-9 < self.next_s {
                    self.counts.thinned += 1;
                    continue;
                }
                self.next_s = h.sim_time_s + period;
            }
            let bytes = sample.wire_bytes();
            let mut payload = Vec::with_capacity(CDR_LE.len() + bytes.len());
            payload.extend_from_slice(&CDR_LE);
            payload.extend_from_slice(bytes);
            self.sequence += 1;
            let now_ns = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as i64);
            self.publisher
                .put(payload)
                .attachment(ros2::attachment(self.sequence, now_ns, &self.gid))
                .wait()
                .map_err(|e| anyhow!("publishing {} on Zenoh: {e}", self.topic))?;
            self.counts.sent += 1;
        }
        Ok(())
    }

    fn counts(&self) -> Counts {
        self.counts.clone()
    }

    fn matched(&self) -> Result<bool> {
        Ok(self
            .publisher
            .matching_status()
            .wait()
            .map_err(|e| anyhow!("{}'s matching status: {e}", self.topic))?
            .matching())
    }
}

/// The streams with a sample every tick, where a gap in the ticks is a loss (plans, status and
/// the supervisor's orders come when they come).
fn per_tick(topic: &str) -> bool {
    matches!(
        topic,
        "/sim/sensors" | "/sim/ground_truth" | "/estimator/estimate" | "/vmc/command"
    )
}

/// Opens one topic's reader and publisher ([`Visit`]: its sample type from the contract).
struct Open<'a> {
    node: &'a Node<ipc::Service>,
    domain: &'a Domain,
    spec: &'a ServiceSpec,
    session: &'a zenoh::Session,
    settings: &'a BridgeSettings,
    entity_id: u32,
    zid: [u8; 16],
}

impl Visit for Open<'_> {
    type Out = Result<(Box<dyn Forward>, String)>;
    fn visit<T: WireBytes + serde::Serialize>(self) -> Self::Out {
        let topic = format!("/{}", self.spec.leaf);
        let ty = ros2::TypeId::of(self.spec.sample)
            .ok_or_else(|| anyhow!("{topic}: no ROS 2 type for {}", self.spec.sample))?;
        let key = ros2::topic_key(self.settings.ros_domain_id, &topic, &ty);
        // The largest buffer the service allows: the bridge drains in batches.
        let inbox = Inbox::<T>::polled(
            self.node,
            &self.domain.names().service(self.spec.leaf),
            self.spec.qos.watched(),
        )?;
        // The supervisor's orders from the supervisor only, the rest from the run's processes.
        let inbox = if self.spec.leaf.starts_with("supervisor/") {
            inbox.only_from(shm_types::ProducerKind::Supervisor)
        } else {
            inbox.from_stack()
        };
        let publisher = self
            .session
            .declare_publisher(key.clone())
            // Off the chain: a slow remote reader makes the bridge wait, never the robot.
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow!("declaring the Zenoh publisher {key}: {e}"))?;
        let token = ros2::publisher_token(
            self.settings.ros_domain_id,
            &self.session.zid().to_string(),
            0,
            self.entity_id,
            &topic,
            &ty,
        );
        let period_s = self.settings.rates_hz.get(&topic).map(|hz| 1.0 / hz);
        Ok((
            Box::new(Stream {
                topic,
                inbox,
                publisher,
                gid: ros2::gid(&self.zid, self.entity_id),
                sequence: 0,
                period_s,
                next_s: 0.0,
                last_tick: Default::default(),
                counts: Counts::default(),
            }),
            token,
        ))
    }
}

/// The Zenoh configuration of `settings`: its file (if any), then its `listen` endpoints; a peer
/// that neither scouts nor connects anywhere by itself (remote readers connect to it).
pub fn zenoh_config(settings: &BridgeSettings) -> Result<zenoh::Config> {
    let listen: Vec<&str> = settings.listen.iter().map(String::as_str).collect();
    remote::config_of(
        settings.zenoh_config.as_deref().map(std::path::Path::new),
        "bridge.zenoh_config",
        "peer",
        "listen/endpoints",
        &listen,
    )
}

/// The bridge process: `bridge --domain D --settings RON` (the supervisor starts it).
pub fn run(domain_name: &str, settings_ron: &str) -> Result<()> {
    let settings: BridgeSettings =
        ron::from_str(settings_ron).context("the --settings (a launch file's `bridge` block)")?;
    let domain = Domain::new(domain_name)?;
    let owner = domain
        .owner_pid()
        .ok_or_else(|| anyhow!("no run is going on in domain `{domain_name}`"))?;
    runtime::trust::set_supervisor(owner);
    let node = domain.node("bridge")?;
    let session = zenoh::open(zenoh_config(&settings)?)
        .wait()
        .map_err(|e| anyhow!("opening the Zenoh session on {:?}: {e}", settings.listen))?;
    let zid_text = session.zid().to_string();
    let zid: [u8; 16] = session.zid().to_le_bytes();
    let domain_id = settings.ros_domain_id;
    let mut tokens = vec![ros2::node_token(domain_id, &zid_text, 0)];
    let mut streams = Vec::new();
    for (k, spec) in SERVICES
        .iter()
        .filter(|s| supervisor::launch::bridge_topics().contains(&format!("/{}", s.leaf)))
        .enumerate()
    {
        let open = Open {
            node: &node,
            domain: &domain,
            spec,
            session: &session,
            settings: &settings,
            entity_id: k as u32 + 1,
            zid,
        };
        let (stream, token) = on_sample(spec.sample, open)
            .ok_or_else(|| anyhow!("{}: no reader for {}", spec.leaf, spec.sample))??;
        streams.push(stream);
        tokens.push(token);
    }
    let _tokens = tokens
        .iter()
        .map(|t| {
            session
                .liveliness()
                .declare_token(t.as_str())
                .wait()
                .map_err(|e| anyhow!("declaring the liveliness token {t}: {e}"))
        })
        .collect::<Result<Vec<_>>>()?;
    let ctl = remote::Server::new(&session, &domain, settings.remote_writes)?;
    if let Some(wait_s) = settings.wait_for_subscriber_s {
        let deadline = std::time::Instant::now() + Duration::from_secs_f64(wait_s);
        while !streams
            .iter()
            .try_fold(true, |all, s| Ok::<_, anyhow::Error>(all && s.matched()?))?
        {
            if std::time::Instant::now() > deadline {
                anyhow::bail!(
                    "no remote subscriber of every topic within bridge.wait_for_subscriber_s = {wait_s} s"
                );
            }
            // Off the chain, before the stack starts: a bounded poll of Zenoh's routing.
            if node.wait(POLL).is_err() {
                return Ok(());
            }
        }
    }
    println!("{READY}");
    use std::io::Write;
    std::io::stdout().flush()?;
    tracing::info!(
        "bridge: {} topics on Zenoh at {:?} (ROS domain {domain_id}, session {zid_text})",
        streams.len(),
        settings.listen
    );
    // Until the supervisor ends it (SIGTERM) or its run is gone.
    while node.wait(POLL).is_ok() {
        for s in &mut streams {
            s.forward()?;
        }
        ctl.serve()?;
        if domain.owner_pid() != Some(owner) {
            break;
        }
    }
    // What came before the end is sent too.
    for s in &mut streams {
        s.forward()?;
    }
    let counts: std::collections::BTreeMap<&str, Counts> =
        streams.iter().map(|s| (s.topic(), s.counts())).collect();
    // The end, after every message on the same lane (Zenoh keeps a session's messages of one
    // priority in order): a remote reader knows it has all the bridge sent.
    let end = end_key(domain_name);
    session
        .put(end.as_str(), serde_json::to_vec(&counts)?)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow!("publishing {end}: {e}"))?;
    // The last line: the supervisor writes it to the run's bridge.json.
    println!("{}", serde_json::to_string(&counts)?);
    // The end reaches the readers before the session closes (a bounded poll: SIGTERM has
    // come, the node's waits return at once).
    let linger_until = std::time::Instant::now() + END_LINGER;
    while std::time::Instant::now() < linger_until
        && streams.iter().any(|s| s.matched().unwrap_or(false))
    {
        std::thread::sleep(POLL);
    }
    Ok(())
}

/// The bridge's command line.
#[derive(clap::Parser, Debug)]
#[command(
    name = "bridge",
    about = "The run's services on Zenoh (started by the supervisor)"
)]
struct Args {
    /// The run's domain.
    #[arg(long)]
    domain: String,
    /// The launch file's `bridge` block, as RON.
    #[arg(long, default_value = "()")]
    settings: String,
}

/// `bridge --domain D --settings RON`.
pub fn main() -> std::process::ExitCode {
    use clap::Parser;
    let args = Args::parse();
    runtime::init_logging("bridge");
    match run(&args.domain, &args.settings) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bridge: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
