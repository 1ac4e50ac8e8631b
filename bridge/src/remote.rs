//! `supervisor ctl --zenoh ENDPOINT …`: the bridge answers a run's ctl requests from another
//! host on the Zenoh key `qv/ctl/<domain>`. A request is JSON (`{"request": "status"}`); the
//! answer is JSON (`{"domain": …, "ok": …, "text": …}`). `status` is always answered; what
//! changes the run (`stop`, `drive`) only where the launch file's `bridge.remote_writes`
//! allows it.

use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use runtime::Domain;
use serde::{Deserialize, Serialize};
use supervisor::ctl::{CtlClient, Request};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{Query, Queryable};

/// The key of a run's ctl; a client asks `qv/ctl/*` (every run behind the endpoint).
pub fn ctl_key(domain: &str) -> String {
    format!("qv/ctl/{domain}")
}

/// How long the bridge waits for its supervisor's answer.
const SUPERVISOR_TIMEOUT: Duration = Duration::from_secs(2);

/// A remote request.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RemoteRequest {
    Status,
    Stop,
    /// An operator command (a launch file with `operator`): trot at these heading-frame
    /// velocities, or stand, for `for_s` of sim time (its deadman), as `ctl drive --for` does.
    Drive {
        forward_mps: f64,
        lateral_mps: f64,
        yaw_rate_rad_s: f64,
        stand: bool,
        for_s: f64,
    },
}

impl RemoteRequest {
    fn changes_the_run(self) -> bool {
        !matches!(self, RemoteRequest::Status)
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct Asked {
    request: RemoteRequest,
}

/// A run's answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    pub domain: String,
    pub ok: bool,
    pub text: String,
}

/// The bridge's end.
pub struct Server {
    queryable: Queryable<FifoChannelHandler<Query>>,
    client: CtlClient,
    domain: String,
    writes: bool,
}

impl Server {
    pub fn new(session: &zenoh::Session, domain: &Domain, writes: bool) -> Result<Self> {
        let name = domain.names().domain().to_owned();
        let key = ctl_key(&name);
        let queryable = session
            .declare_queryable(key.clone())
            .wait()
            .map_err(|e| anyhow!("declaring the Zenoh queryable {key}: {e}"))?;
        Ok(Self {
            queryable,
            client: CtlClient::connect(domain)?,
            domain: name,
            writes,
        })
    }

    /// Answers the requests that came.
    pub fn serve(&self) -> Result<()> {
        while let Some(query) = self
            .queryable
            .try_recv()
            .map_err(|e| anyhow!("the ctl queryable: {e}"))?
        {
            let (ok, text) = self.answer(&query);
            let answer = Answer {
                domain: self.domain.clone(),
                ok,
                text,
            };
            let key = ctl_key(&self.domain);
            if let Err(e) = query.reply(key, serde_json::to_vec(&answer)?).wait() {
                tracing::warn!("bridge: answering a remote ctl: {e}");
            }
        }
        Ok(())
    }

    fn answer(&self, query: &Query) -> (bool, String) {
        let asked: Asked = match query
            .payload()
            .map(|p| serde_json::from_slice(&p.to_bytes()))
        {
            Some(Ok(a)) => a,
            Some(Err(e)) => return (false, format!("not a ctl request: {e}")),
            None => return (false, "a ctl request has a payload".into()),
        };
        if asked.request.changes_the_run() && !self.writes {
            return (
                false,
                "refused: remote commands that change the run are off (the launch file's \
                 bridge.remote_writes)"
                    .into(),
            );
        }
        let request = match asked.request {
            RemoteRequest::Status => Request::Status,
            RemoteRequest::Stop => Request::Stop,
            RemoteRequest::Drive {
                forward_mps,
                lateral_mps,
                yaw_rate_rad_s,
                stand,
                for_s,
            } => {
                let ask =
                    supervisor::teleop::Ask::drive(stand, forward_mps, lateral_mps, yaw_rate_rad_s);
                // The supervisor checks it as a local drive's (finite, a deadman > 0).
                Request::Drive(ask.command(for_s))
            }
        };
        match self.client.call(&request, SUPERVISOR_TIMEOUT) {
            Ok(r) => r,
            Err(e) => (false, format!("{e:#}")),
        }
    }
}

/// A run's bridge as a client reaches it: its endpoint (`tcp/HOST:7447`, `tls/HOST:7447`) and
/// the client's Zenoh config file, if any (JSON5: TLS, user and password as Zenoh configures them).
#[derive(Clone, Copy, Debug)]
pub struct Endpoint<'a> {
    pub at: &'a str,
    pub config: Option<&'a std::path::Path>,
}

impl Endpoint<'_> {
    fn session(&self) -> Result<zenoh::Session> {
        zenoh::open(client_config(self.at, self.config)?)
            .wait()
            .map_err(|e| anyhow!("connecting to {}: {e}", self.at))
    }
}

/// `supervisor ctl --zenoh ENDPOINT`'s end: asks every run behind `endpoint` (or the one of
/// `domain`) and returns their answers.
pub fn call(
    endpoint: Endpoint,
    domain: Option<&str>,
    request: RemoteRequest,
    timeout: Duration,
) -> Result<Vec<Answer>> {
    let session = endpoint.session()?;
    let endpoint = endpoint.at;
    let key = ctl_key(domain.unwrap_or("*"));
    let replies = session
        .get(key.as_str())
        .payload(serde_json::to_vec(&Asked { request })?)
        .timeout(timeout)
        .wait()
        .map_err(|e| anyhow!("asking {key} at {endpoint}: {e}"))?;
    let mut answers = Vec::new();
    while let Ok(reply) = replies.recv() {
        match reply.result() {
            Ok(sample) => answers.push(serde_json::from_slice(&sample.payload().to_bytes())?),
            Err(e) => bail!("{key} at {endpoint}: {:?}", e.payload().to_bytes()),
        }
    }
    if answers.is_empty() {
        bail!(
            "no run answered at {endpoint} within {} s (is a bridge running there?)",
            timeout.as_secs_f64()
        );
    }
    Ok(answers)
}

/// `ctl --zenoh ENDPOINT list`: the runs behind `endpoint`, a line each, as `ctl list` prints
/// this machine's.
pub fn list(endpoint: Endpoint, timeout: Duration) -> Result<()> {
    let answers = call(endpoint, None, RemoteRequest::Status, timeout)?;
    println!("{}", supervisor::inspect::list_header());
    for a in &answers {
        let status = a.ok.then_some(a.text.as_str());
        println!("{}", supervisor::inspect::list_row(&a.domain, status));
    }
    Ok(())
}

/// What `ctl --zenoh … echo|hz` prints of a service's samples.
#[derive(Clone, Copy, Debug)]
pub enum Watch {
    /// Its samples as JSON lines, the newest at most `rate_hz` times a second, `count` lines.
    Echo { rate_hz: f64, count: Option<u64> },
    /// Its rate over each `window` (from the samples' publish stamps), `count` windows.
    Hz {
        window: Duration,
        count: Option<u64>,
    },
}

/// How long a remote watch waits for a sample before it looks at its clock again.
const WATCH_POLL: Duration = Duration::from_millis(20);
/// The samples a remote watch queues (a 1 kHz stream for a second): Zenoh drops beyond it.
const WATCH_QUEUE: usize = 1024;

/// `ctl --zenoh ENDPOINT echo|hz SERVICE`: the contract's service as the bridge at `endpoint`
/// publishes it (its key under any ROS domain id), every sample checked as a port checks one (a
/// refused one is counted on stderr, never printed), printed as `ctl echo|hz` prints it here.
pub fn watch(endpoint: Endpoint, service: &str, what: Watch) -> Result<()> {
    let spec = supervisor::inspect::service_spec(service)?;
    let session = endpoint.session()?;
    let endpoint = endpoint.at;
    let key = format!("*/{}/*/*", spec.leaf);
    let subscriber = session
        .declare_subscriber(key.as_str())
        .with(zenoh::handlers::FifoChannel::new(WATCH_QUEUE))
        .wait()
        .map_err(|e| anyhow!("subscribing to {key} at {endpoint}: {e}"))?;
    runtime::ports::on_sample(
        spec.sample,
        Watcher {
            leaf: spec.leaf,
            subscriber,
            what,
        },
    )
    .ok_or_else(|| anyhow!("`{}`: no reader for {}", spec.leaf, spec.sample))?
}

struct Watcher {
    leaf: &'static str,
    subscriber: zenoh::pubsub::Subscriber<FifoChannelHandler<zenoh::sample::Sample>>,
    what: Watch,
}

impl runtime::ports::Visit for Watcher {
    type Out = Result<()>;
    fn visit<T: shm_types::WireBytes + serde::Serialize>(self) -> Result<()> {
        let mut rejected = 0u64;
        let mut newest: Option<T> = None;
        let mut stamps = Vec::new();
        let mut printed = 0u64;
        let (count, mut next) = match self.what {
            Watch::Echo { count, .. } => (count, std::time::Instant::now()),
            Watch::Hz { count, window } => (count, std::time::Instant::now() + window),
        };
        while count.is_none_or(|n| printed < n) {
            match self.subscriber.recv_timeout(WATCH_POLL) {
                Ok(Some(sample)) => {
                    let bytes = sample.payload().to_bytes();
                    // CDR's 4-byte encapsulation header, then the sample's own bytes.
                    match crate::remote_task::sample_of::<T>(bytes.get(4..).unwrap_or(&[])) {
                        Ok(s) => match self.what {
                            Watch::Echo { .. } => newest = Some(s),
                            Watch::Hz { .. } => stamps.push(s.header().stamp_ns),
                        },
                        Err(e) => {
                            rejected += 1;
                            eprintln!("{}: refused a sample ({rejected} so far): {e:#}", self.leaf);
                        }
                    }
                }
                Ok(None) => {}
                Err(e) => bail!("{}: the bridge's subscription ended: {e}", self.leaf),
            }
            if std::time::Instant::now() < next {
                continue;
            }
            match self.what {
                Watch::Echo { rate_hz, .. } => {
                    if let Some(s) = newest.take() {
                        println!("{}", serde_json::to_string(&s)?);
                        printed += 1;
                        next = std::time::Instant::now() + Duration::from_secs_f64(1.0 / rate_hz);
                    }
                }
                Watch::Hz { window, .. } => {
                    println!(
                        "{}",
                        supervisor::inspect::rate_line(self.leaf, &stamps, window)
                    );
                    printed += 1;
                    // The window's last sample starts the next one.
                    let last = stamps.last().copied();
                    stamps.clear();
                    stamps.extend(last);
                    next = std::time::Instant::now() + window;
                }
            }
        }
        Ok(())
    }
}

/// A Zenoh client of `endpoint` (a run's bridge) that scouts nowhere, from `file` (JSON5: TLS,
/// user and password as Zenoh configures them) if given.
pub fn client_config(endpoint: &str, file: Option<&std::path::Path>) -> Result<zenoh::Config> {
    config_of(
        file,
        "Zenoh config",
        "client",
        "connect/endpoints",
        &[endpoint],
    )
}

/// The Zenoh config of `file` (named `file_field` in errors) if given, else the default, in
/// `mode` with `endpoints` under `key` (`listen/endpoints`, `connect/endpoints`), scouting
/// nowhere.
pub(crate) fn config_of(
    file: Option<&std::path::Path>,
    file_field: &str,
    mode: &str,
    key: &str,
    endpoints: &[&str],
) -> Result<zenoh::Config> {
    let mut config = match file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("{file_field} `{}`: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow!("Zenoh setting {key} = {value}: {e}"))
    };
    set("mode", format!("\"{mode}\""))?;
    set(key, serde_json::to_string(endpoints)?)?;
    set("scouting/multicast/enabled", "false".into())?;
    Ok(config)
}
