//! What every process does before its loop: real-time set-up, its node in the run's domain,
//! its producer id and heartbeat.

use anyhow::{Result, anyhow};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetGuard, WaitSetRunResult};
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

/// The listeners a process loop waits on, in one WaitSet. A wait consumes the wake-ups of the
/// listeners that fired, and only theirs: consuming a listener's wake-ups costs two system
/// calls whether it fired or not, and a lockstep trot's sim made ten of them a tick, eight
/// finding nothing.
pub struct Wakers<'w, 'a> {
    waitset: &'w WaitSet<ipc::Service>,
    attached: Vec<(
        WaitSetGuard<'w, 'a, ipc::Service>,
        &'a iceoryx2::port::listener::Listener<ipc::Service>,
    )>,
}

impl<'w, 'a> Wakers<'w, 'a> {
    pub fn new(waitset: &'w WaitSet<ipc::Service>) -> Self {
        Self {
            waitset,
            attached: Vec::new(),
        }
    }

    /// `inbox`'s samples wake the loop.
    pub fn attach<T: Sample>(&mut self, inbox: &'a Inbox<T>) -> Result<()> {
        self.attach_listener(inbox.listener())
    }

    /// `listener` wakes the loop; a polled inbox has none to attach (a wiring error).
    pub(crate) fn attach_listener(
        &mut self,
        listener: Option<&'a iceoryx2::port::listener::Listener<ipc::Service>>,
    ) -> Result<()> {
        let guard = attach_listener(self.waitset, listener)?;
        let listener = listener.ok_or_else(|| anyhow!("attached a polled inbox"))?;
        self.attached.push((guard, listener));
        Ok(())
    }

    /// Waits at most `timeout` for a sample (or a signal), and consumes the wake-ups of the
    /// listeners that fired (left pending, they would end every later wait at once).
    pub fn wait(&self, timeout: std::time::Duration) -> Result<WaitSetRunResult> {
        self.waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    for (guard, listener) in &self.attached {
                        if id.has_event_from(guard) {
                            let _ = listener.try_wait(|_| {});
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| anyhow!("waiting on the WaitSet: {e:?}"))
    }
}
