//! What every process does before its loop: real-time set-up, its node in the run's domain,
//! its producer id and heartbeat.

use anyhow::{Result, anyhow};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetGuard;
use shm_types::{ProducerId, ProducerKind, Sample};

use crate::{Domain, Inbox, ProcessArgs, StatusReporter};

/// A started process of the stack.
pub struct Process {
    // Declared first so the heartbeat's ports are dropped before the node.
    pub status: StatusReporter,
    pub me: ProducerId,
    pub node: Node<ipc::Service>,
    pub domain: Domain,
}

impl Process {
    /// Applies the real-time settings of `args` (a refused step is a logged warning), opens the
    /// node `node_name` in the run's domain and the heartbeat of a `kind` producer.
    pub fn start(args: &ProcessArgs, node_name: &str, kind: ProducerKind) -> Result<Self> {
        for w in crate::realtime::apply(args) {
            tracing::warn!("{node_name}: {w}");
        }
        let domain = Domain::new(&args.domain)?;
        let node = domain.node(node_name)?;
        let me = ProducerId::new(kind, args.instance);
        let status = StatusReporter::new(&node, domain.names(), me)?;
        Ok(Self {
            status,
            me,
            node,
            domain,
        })
    }
}

/// Attaches `inbox`'s listener to `waitset`: its samples wake the loop.
pub fn attach<'w, 'a, T: Sample>(
    waitset: &'w WaitSet<ipc::Service>,
    inbox: &'a Inbox<T>,
) -> Result<WaitSetGuard<'w, 'a, ipc::Service>> {
    attach_listener(waitset, inbox.listener())
}

/// Attaches `listener` to `waitset`; a polled inbox has none to attach (a wiring error).
pub(crate) fn attach_listener<'w, 'a>(
    waitset: &'w WaitSet<ipc::Service>,
    listener: Option<&'a iceoryx2::port::listener::Listener<ipc::Service>>,
) -> Result<WaitSetGuard<'w, 'a, ipc::Service>> {
    let listener =
        listener.ok_or_else(|| anyhow!("a polled inbox has no listener to attach to a WaitSet"))?;
    waitset
        .attach_notification(listener)
        .map_err(|e| anyhow!("attaching a listener to the WaitSet: {e:?}"))
}
