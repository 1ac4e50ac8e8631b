//! `supervisor ctl`: commands to a running supervisor over iceoryx2 request-response
//! (service [`shm_types::ServiceNames::ctl`] of the run's domain).

use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use runtime::Domain;
use runtime::iceoryx2::active_request::ActiveRequest;
use runtime::iceoryx2::port::client::Client;
use runtime::iceoryx2::port::server::Server;
use runtime::iceoryx2::prelude::*;
use shm_types::{
    CONTRACT_VERSION, CTL_ARG_BYTES, CTL_TEXT_BYTES, CtlCommand, CtlRequest, CtlResponse,
    OperatorCommand, Sample, WireEnum, get_text, put_text,
};

/// A request being answered (a swap is answered when it has completed or rolled back).
pub type Pending = ActiveRequest<ipc::Service, CtlRequest, (), CtlResponse, ()>;

/// A decoded request.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Status,
    Stop,
    Swap {
        process: String,
        config: String,
        program: Option<String>,
    },
    Inject {
        process: String,
        fault_ron: String,
    },
    /// An operator's command (its gait, velocities and deadman; the supervisor stamps it).
    Drive(OperatorCommand),
}

fn service(
    node: &Node<ipc::Service>,
    domain: &Domain,
) -> Result<
    runtime::iceoryx2::service::port_factory::request_response::PortFactory<
        ipc::Service,
        CtlRequest,
        (),
        CtlResponse,
        (),
    >,
> {
    let service = domain.names().ctl();
    let name = ServiceName::new(&service)
        .map_err(|e| anyhow!("the ctl service name `{service}`: {e:?}"))?;
    node.service_builder(&name)
        .request_response::<CtlRequest, CtlResponse>()
        .max_clients(8)
        .max_servers(1)
        .max_active_requests_per_client(4)
        .open_or_create()
        .map_err(|e| anyhow!("opening the ctl service: {e:?}"))
}

/// The supervisor's end.
pub struct CtlServer {
    server: Server<ipc::Service, CtlRequest, (), CtlResponse, ()>,
}

impl CtlServer {
    pub fn new(node: &Node<ipc::Service>, domain: &Domain) -> Result<Self> {
        let server = service(node, domain)?
            .server_builder()
            .create()
            .map_err(|e| anyhow!("creating the ctl server: {e:?}"))?;
        Ok(Self { server })
    }

    /// The next request, decoded; a malformed one is answered with the reason at once.
    pub fn next(&self) -> Result<Option<(Request, Pending)>> {
        loop {
            let Some(active) = self
                .server
                .receive()
                .map_err(|e| anyhow!("receiving a ctl request: {e:?}"))?
            else {
                return Ok(None);
            };
            match decode(active.payload()) {
                Ok(r) => return Ok(Some((r, active))),
                Err(e) => answer(active, false, &format!("{e:#}")),
            }
        }
    }
}

fn decode(r: &CtlRequest) -> Result<Request> {
    if r.contract_version != CONTRACT_VERSION {
        bail!(
            "contract version {} (this supervisor speaks {CONTRACT_VERSION})",
            r.contract_version
        );
    }
    let text = |f: &[u8], what: &str| {
        get_text(f)
            .map(str::to_owned)
            .with_context(|| format!("{what} is not UTF-8"))
    };
    let process = text(&r.process, "process")?;
    let path = text(&r.path, "path")?;
    let program = text(&r.program, "program")?;
    Ok(match CtlCommand::from_wire(r.command) {
        Some(CtlCommand::Status) => Request::Status,
        Some(CtlCommand::Stop) => Request::Stop,
        Some(CtlCommand::Swap) => Request::Swap {
            process,
            config: path,
            program: (!program.is_empty()).then_some(program),
        },
        Some(CtlCommand::Inject) => Request::Inject {
            process,
            fault_ron: path,
        },
        Some(CtlCommand::Drive) => {
            let d = r.drive;
            if !(d.is_finite() && d.is_consistent()) {
                bail!("the drive command is not valid (a gait, finite speeds, a deadman > 0 s)");
            }
            Request::Drive(d)
        }
        None => bail!("unknown command {}", r.command),
    })
}

/// Answers a request (and so ends it).
pub fn answer(request: Pending, ok: bool, text: &str) {
    let mut cut = text.len().min(CTL_TEXT_BYTES);
    while !text.is_char_boundary(cut) {
        cut -= 1;
    }
    let response = CtlResponse {
        ok: u32::from(ok),
        _pad: 0,
        text: put_text(&text[..cut]).unwrap_or([0; CTL_TEXT_BYTES]),
    };
    if let Err(e) = request.send_copy(response) {
        tracing::warn!("supervisor: ctl answer lost: {e:?}");
    }
}

/// The wire form of a request; a field too long for it is an error.
fn encode(request: &Request) -> Result<CtlRequest> {
    let field = |s: &str, what: &str| {
        put_text::<CTL_ARG_BYTES>(s)
            .with_context(|| format!("{what} is longer than {CTL_ARG_BYTES} bytes"))
    };
    let drive = match request {
        Request::Drive(d) => *d,
        _ => OperatorCommand::default(),
    };
    let (command, process, path, program) = match request {
        Request::Status => (CtlCommand::Status, "", "", ""),
        Request::Stop => (CtlCommand::Stop, "", "", ""),
        Request::Swap {
            process,
            config,
            program,
        } => (
            CtlCommand::Swap,
            process.as_str(),
            config.as_str(),
            program.as_deref().unwrap_or(""),
        ),
        Request::Inject { process, fault_ron } => {
            (CtlCommand::Inject, process.as_str(), fault_ron.as_str(), "")
        }
        Request::Drive(_) => (CtlCommand::Drive, "", "", ""),
    };
    Ok(CtlRequest {
        contract_version: CONTRACT_VERSION,
        command: command.to_wire(),
        process: field(process, "the process name")?,
        path: field(path, "the path")?,
        program: field(program, "the program")?,
        drive,
    })
}

/// `supervisor ctl`'s end of the service: one node and client for any number of requests (a
/// teleop's ten a second).
pub struct CtlClient {
    domain: Domain,
    _node: Node<ipc::Service>,
    client: Client<ipc::Service, CtlRequest, (), CtlResponse, ()>,
}

impl CtlClient {
    pub fn connect(domain: &Domain) -> Result<Self> {
        let node = domain.node(&format!("ctl{}", std::process::id()))?;
        let client = service(&node, domain)?
            .client_builder()
            .create()
            .map_err(|e| anyhow!("creating the ctl client: {e:?}"))?;
        Ok(Self {
            domain: domain.clone(),
            _node: node,
            client,
        })
    }

    /// `run D (launch L)`: the run this client talks to, from its status (or its domain alone).
    pub fn run_label(&self, timeout: Duration) -> String {
        let domain = self.domain.names().domain();
        let launch = self
            .call(&Request::Status, timeout)
            .ok()
            .filter(|(ok, _)| *ok)
            .and_then(|(_, text)| serde_json::from_str::<serde_json::Value>(&text).ok())
            .and_then(|s| s["launch"].as_str().map(str::to_owned));
        match launch {
            Some(l) => format!("run {domain} ({l})"),
            None => format!("run {domain}"),
        }
    }

    /// Sleeps `d`; false once a termination was asked for (Ctrl-C, SIGTERM).
    pub fn wait(&self, d: Duration) -> bool {
        self._node.wait(d).is_ok()
    }

    /// Sends `request` and waits up to `timeout` for the answer: (done, its text).
    pub fn call(&self, request: &Request, timeout: Duration) -> Result<(bool, String)> {
        let req = encode(request)?;
        let pending = self
            .client
            .send_copy(req)
            .map_err(|e| anyhow!("sending the request: {e:?}"))?;
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(r) = pending
                .receive()
                .map_err(|e| anyhow!("receiving the ctl response: {e:?}"))?
            {
                let text = get_text(&r.text).unwrap_or("(not UTF-8)").to_owned();
                return Ok((r.ok == 1, text));
            }
            if pending.number_of_server_connections() == 0 {
                bail!(
                    "the supervisor of domain `{}` is gone",
                    self.domain.names().domain()
                );
            }
            if Instant::now() > deadline {
                bail!("no answer within {} s", timeout.as_secs_f64());
            }
            // A CLI waiting for a person's command: polling is fine here.
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// `supervisor ctl`'s end: sends one request and waits for the answer.
pub fn call(domain: &Domain, request: &Request, timeout: Duration) -> Result<(bool, String)> {
    CtlClient::connect(domain)?.call(request, timeout)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_request_reads_back_as_sent() {
        for r in [
            Request::Status,
            Request::Stop,
            Request::Swap {
                process: "planner".into(),
                config: "/c/planner_slow.ron".into(),
                program: None,
            },
            Request::Swap {
                process: "planner".into(),
                config: "/c/p.ron".into(),
                program: Some("/bin/my_planner".into()),
            },
            Request::Inject {
                process: "vmc".into(),
                fault_ron: "Delay(delay_ms: 5.0, ticks: 10)".into(),
            },
            Request::Drive(OperatorCommand {
                gait: shm_types::Gait::Trot.to_wire(),
                forward_mps: 0.4,
                yaw_rate_rad_s: -0.3,
                valid_for_s: 5.0,
                ..Default::default()
            }),
        ] {
            assert_eq!(decode(&encode(&r).unwrap()).unwrap(), r);
        }
    }

    #[test]
    fn a_drive_without_a_deadman_or_with_a_nan_is_refused() {
        for bad in [
            OperatorCommand {
                gait: shm_types::Gait::Trot.to_wire(),
                ..Default::default()
            },
            OperatorCommand {
                gait: shm_types::Gait::Trot.to_wire(),
                forward_mps: f64::NAN,
                valid_for_s: 1.0,
                ..Default::default()
            },
        ] {
            let wire = encode(&Request::Drive(bad)).unwrap();
            assert!(decode(&wire).unwrap_err().to_string().contains("not valid"));
        }
    }

    #[test]
    fn another_contract_version_and_a_field_too_long_are_refused() {
        let mut wire = encode(&Request::Stop).unwrap();
        wire.contract_version += 1;
        assert!(
            decode(&wire)
                .unwrap_err()
                .to_string()
                .contains("contract version")
        );
        let long = Request::Swap {
            process: "planner".into(),
            config: "x".repeat(CTL_ARG_BYTES + 1),
            program: None,
        };
        assert!(
            encode(&long)
                .unwrap_err()
                .to_string()
                .contains("longer than")
        );
    }
}
