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

/// `supervisor ctl --zenoh ENDPOINT`'s end: asks every run behind `endpoint` (or the one of
/// `domain`) and returns their answers.
pub fn call(
    endpoint: &str,
    domain: Option<&str>,
    request: RemoteRequest,
    timeout: Duration,
) -> Result<Vec<Answer>> {
    let session = zenoh::open(client_config(endpoint, None)?)
        .wait()
        .map_err(|e| anyhow!("connecting to {endpoint}: {e}"))?;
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
