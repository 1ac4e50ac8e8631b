//! `supervisor ctl list | echo | hz | graph`: looking at runs without changing them, as
//! `ros2 topic echo/hz`, `dora list` and `rqt_graph` do. Every one only reads: a subscriber of
//! its own (echo, hz), the runs' status (list), the services' port lists (graph).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use runtime::iceoryx2::identifiers::UniqueNodeId;
use runtime::iceoryx2::node::NodeView;
use runtime::iceoryx2::prelude::*;
use runtime::ports::{Qos, SERVICES, ServiceSpec, Visit, on_sample};
use runtime::{Domain, Inbox, Received};
use shm_types::{Sample, WireBytes};

use crate::ctl::{CtlClient, Request};

/// How long `list` waits for each run's status.
const LIST_TIMEOUT: Duration = Duration::from_secs(2);
/// How often `echo` and `hz` take in what came.
const POLL: Duration = Duration::from_millis(5);

/// The contract's service `name`: its leaf (`estimator/estimate`), its topic in run.mcap and
/// Foxglove (`/estimator/estimate`) or its full name (`qv/<domain>/estimator/estimate`).
pub fn find_service(domain: &Domain, name: &str) -> Result<&'static ServiceSpec> {
    let full = domain.names().service("");
    service_spec(name.strip_prefix(&full).unwrap_or(name))
}

/// The contract's service `name` (its leaf, `estimator/estimate` or `/estimator/estimate`).
pub fn service_spec(name: &str) -> Result<&'static ServiceSpec> {
    let leaf = name.trim_start_matches('/');
    SERVICES.iter().find(|s| s.leaf == leaf).ok_or_else(|| {
        anyhow!(
            "no service `{name}` in the contract; its services: {}",
            SERVICES
                .iter()
                .map(|s| s.leaf)
                .collect::<Vec<_>>()
                .join(", ")
        )
    })
}

/// A reader of `domain`'s service `spec` that takes the samples of the run's own processes only
/// (a rogue publisher's are refused, as the stack's readers refuse them).
fn reader<T: Sample>(
    node: &Node<ipc::Service>,
    domain: &Domain,
    spec: &ServiceSpec,
    qos: Qos,
) -> Result<Inbox<T>> {
    let Some(owner) = domain.owner_pid() else {
        bail!("no run is going on in domain `{}`", domain.names().domain());
    };
    runtime::trust::set_supervisor(owner);
    Ok(Inbox::<T>::polled(node, &domain.names().service(spec.leaf), qos)?.from_stack())
}

fn typed<V: Visit>(spec: &ServiceSpec, v: V) -> Result<V::Out> {
    on_sample(spec.sample, v)
        .ok_or_else(|| anyhow!("`{}`: no reader for {}", spec.leaf, spec.sample))
}

/// `ctl list`: the runs going on, a line each.
pub fn list() -> Result<()> {
    let live = runtime::domain::live_domains();
    if live.is_empty() {
        println!("no run is going on");
        return Ok(());
    }
    println!("{}", list_header());
    for d in live {
        let domain = Domain::new(&d)?;
        let status = CtlClient::connect(&domain)
            .and_then(|c| c.call(&Request::Status, LIST_TIMEOUT))
            .ok()
            .and_then(|(ok, text)| ok.then_some(text));
        println!("{}", list_row(&d, status.as_deref()));
    }
    Ok(())
}

/// The head of `ctl list`'s table.
pub fn list_header() -> String {
    format!(
        "{:<24} {:<9} {:>10} {:>10}  launch",
        "domain", "clock", "sim s", "wall s"
    )
}

/// `ctl list`'s line of run `domain` from its status (JSON), or says it did not answer.
pub fn list_row(domain: &str, status: Option<&str>) -> String {
    match status.and_then(|t| serde_json::from_str::<serde_json::Value>(t).ok()) {
        Some(s) => format!(
            "{:<24} {:<9} {:>10.2} {:>10.1}  {}",
            domain,
            s["clock"].as_str().unwrap_or("?"),
            s["sim_time_s"].as_f64().unwrap_or(f64::NAN),
            s["wall_s"].as_f64().unwrap_or(f64::NAN),
            s["launch"].as_str().unwrap_or("?"),
        ),
        None => format!("{domain:<24} (its supervisor did not answer)"),
    }
}

struct Echo<'a> {
    domain: &'a Domain,
    spec: &'a ServiceSpec,
    rate_hz: f64,
    count: Option<u64>,
}

impl Visit for Echo<'_> {
    type Out = Result<()>;
    fn visit<T: WireBytes + serde::Serialize>(self) -> Result<()> {
        let node = self
            .domain
            .node(&format!("ctl-echo{}", std::process::id()))?;
        let inbox = reader::<T>(&node, self.domain, self.spec, self.spec.qos)?;
        let period = Duration::from_secs_f64(1.0 / self.rate_hz);
        let mut next = Instant::now();
        let mut printed = 0u64;
        while self.count.is_none_or(|n| printed < n) {
            if node.wait(POLL).is_err() {
                break;
            }
            if Instant::now() < next {
                continue;
            }
            // The newest valid sample; older ones are skipped at this rate.
            if let Some(s) = inbox.latest()? {
                println!("{}", serde_json::to_string(&s)?);
                printed += 1;
                next = Instant::now() + period;
            }
        }
        Ok(())
    }
}

/// `ctl echo SERVICE`: its valid samples as JSON lines, at most `rate_hz` a second (the newest
/// each time), `count` of them (none: until Ctrl-C).
pub fn echo(domain: &Domain, service: &str, rate_hz: f64, count: Option<u64>) -> Result<()> {
    let spec = find_service(domain, service)?;
    typed(
        spec,
        Echo {
            domain,
            spec,
            rate_hz,
            count,
        },
    )?
}

/// One window of `hz`: the samples' rate from their publish stamps.
#[derive(Debug, PartialEq)]
pub struct Rate {
    pub samples: usize,
    pub mean_hz: f64,
    pub min_period_ms: f64,
    pub max_period_ms: f64,
    pub std_period_ms: f64,
}

/// The rate of samples published at `stamps_ns` (in order); `None` under two samples.
pub fn rate_of(stamps_ns: &[u64]) -> Option<Rate> {
    let periods: Vec<f64> = stamps_ns
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-6)
        .collect();
    if periods.is_empty() {
        return None;
    }
    let n = periods.len() as f64;
    let mean = periods.iter().sum::<f64>() / n;
    let var = periods.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / n;
    Some(Rate {
        samples: stamps_ns.len(),
        mean_hz: if mean > 0.0 {
            1e3 / mean
        } else {
            f64::INFINITY
        },
        min_period_ms: periods.iter().copied().fold(f64::INFINITY, f64::min),
        max_period_ms: periods.iter().copied().fold(0.0, f64::max),
        std_period_ms: var.sqrt(),
    })
}

/// `ctl hz`'s line of service `leaf` over one `window`, from its samples' publish stamps.
pub fn rate_line(leaf: &str, stamps_ns: &[u64], window: Duration) -> String {
    match rate_of(stamps_ns) {
        Some(r) => format!(
            "{leaf}: {:.1} Hz over {} samples (period min {:.3} ms, max {:.3} ms, std {:.3} ms)",
            r.mean_hz, r.samples, r.min_period_ms, r.max_period_ms, r.std_period_ms
        ),
        None => format!("{leaf}: no samples in {window:?}"),
    }
}

struct Hz<'a> {
    domain: &'a Domain,
    spec: &'a ServiceSpec,
    window: Duration,
    count: Option<u64>,
}

impl Visit for Hz<'_> {
    type Out = Result<()>;
    fn visit<T: WireBytes + serde::Serialize>(self) -> Result<()> {
        let node = self.domain.node(&format!("ctl-hz{}", std::process::id()))?;
        // Every sample counts: the largest buffer the service allows.
        let qos = self.spec.qos.with_buffer(self.spec.qos.max_buffer);
        let inbox = reader::<T>(&node, self.domain, self.spec, qos)?;
        let mut stamps = Vec::new();
        let mut started = Instant::now();
        let mut printed = 0u64;
        while self.count.is_none_or(|n| printed < n) {
            if node.wait(POLL).is_err() {
                break;
            }
            while let Some(r) = inbox.receive()? {
                if let Received::Valid(s) = r {
                    stamps.push(s.header().stamp_ns);
                }
            }
            if started.elapsed() < self.window {
                continue;
            }
            println!("{}", rate_line(self.spec.leaf, &stamps, self.window));
            printed += 1;
            // The window's last sample starts the next one.
            let last = stamps.last().copied();
            stamps.clear();
            stamps.extend(last);
            started = Instant::now();
        }
        Ok(())
    }
}

/// `ctl hz SERVICE`: its rate over each `window` (from the samples' publish stamps), `count`
/// windows (none: until Ctrl-C).
pub fn hz(domain: &Domain, service: &str, window: Duration, count: Option<u64>) -> Result<()> {
    let spec = find_service(domain, service)?;
    typed(
        spec,
        Hz {
            domain,
            spec,
            window,
            count,
        },
    )?
}

struct Ports<'a> {
    node: &'a Node<ipc::Service>,
    name: String,
    qos: Qos,
}

impl Visit for Ports<'_> {
    type Out = Result<Option<(Vec<UniqueNodeId>, Vec<UniqueNodeId>)>>;
    fn visit<T: WireBytes + serde::Serialize>(self) -> Self::Out {
        runtime::ports::ports_of::<T>(self.node, &self.name, self.qos)
    }
}

/// `ctl graph`: every process of the run and the services it publishes and reads, from the
/// services' own port lists (what is, not what the contract says should be).
pub fn graph(domain: &Domain) -> Result<()> {
    let node = domain.node(&format!("ctl-graph{}", std::process::id()))?;
    let mut names: BTreeMap<UniqueNodeId, String> = BTreeMap::new();
    let prefix = domain.names().node_name("");
    Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::Alive(v) = state
            && let Some(d) = v.details()
        {
            let n = d.name().as_str();
            names.insert(*v.id(), n.strip_prefix(&prefix).unwrap_or(n).to_owned());
        }
        CallbackProgression::Continue
    })
    .map_err(|e| {
        anyhow!(
            "listing the nodes of domain `{}`: {e:?}",
            domain.names().domain()
        )
    })?;
    let me = *node.id();
    // node → (publishes, reads)
    let mut by_node: BTreeMap<String, (Vec<&str>, Vec<&str>)> = BTreeMap::new();
    for spec in SERVICES {
        let ports = typed(
            spec,
            Ports {
                node: &node,
                name: domain.names().service(spec.leaf),
                qos: spec.qos,
            },
        )
        .with_context(|| format!("reading the ports of {}", spec.leaf))??;
        let Some((publishers, subscribers)) = ports else {
            continue;
        };
        let name = |id: &UniqueNodeId| names.get(id).cloned().unwrap_or_else(|| "?".into());
        for id in publishers.iter().filter(|id| **id != me) {
            by_node.entry(name(id)).or_default().0.push(spec.leaf);
        }
        for id in subscribers.iter().filter(|id| **id != me) {
            by_node.entry(name(id)).or_default().1.push(spec.leaf);
        }
    }
    if by_node.is_empty() {
        bail!(
            "no process of domain `{}` has a port",
            domain.names().domain()
        );
    }
    println!("run {}:", domain.names().domain());
    for (node, (publishes, reads)) in by_node {
        println!("  {node}");
        println!("    publishes: {}", list_or_none(&publishes));
        println!("    reads:     {}", list_or_none(&reads));
    }
    Ok(())
}

fn list_or_none(v: &[&str]) -> String {
    if v.is_empty() {
        "-".to_owned()
    } else {
        v.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_comes_from_the_publish_stamps() {
        let stamps: Vec<u64> = (0..11).map(|k| k * 1_000_000).collect();
        let r = rate_of(&stamps).unwrap();
        assert_eq!(r.samples, 11);
        assert!((r.mean_hz - 1000.0).abs() < 1e-9);
        assert_eq!((r.min_period_ms, r.max_period_ms), (1.0, 1.0));
        assert_eq!(r.std_period_ms, 0.0);
        assert_eq!(rate_of(&[5]), None);
    }

    #[test]
    fn a_service_is_found_by_its_leaf_topic_or_full_name_and_an_unknown_one_lists_them() {
        let d = Domain::new("inspecttest").unwrap();
        for name in [
            "estimator/estimate",
            "/estimator/estimate",
            "qv/inspecttest/estimator/estimate",
        ] {
            assert_eq!(find_service(&d, name).unwrap().sample, "StateEstimate");
        }
        let e = find_service(&d, "estimator/nothing")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sim/sensors") && e.contains("planner/plan"),
            "{e}"
        );
    }

    #[test]
    fn every_service_of_the_contract_has_a_reader() {
        struct Name;
        impl Visit for Name {
            type Out = &'static str;
            fn visit<T: WireBytes + serde::Serialize>(self) -> &'static str {
                std::any::type_name::<T>()
            }
        }
        for s in SERVICES {
            let t = on_sample(s.sample, Name).unwrap_or_else(|| panic!("{}", s.sample));
            assert!(t.ends_with(s.sample), "{t} for {}", s.sample);
        }
    }
}
