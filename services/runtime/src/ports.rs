//! Typed ports from the contract: a publish-subscribe service for the samples and an event
//! service of the same name that wakes the readers' WaitSets.

use anyhow::{Context, Result, anyhow};
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use node::Received;
use shm_types::{
    Control, FaultOrder, GroundTruth, Header, JointCommand, LockstepRelease, OperatorCommand,
    PlanSample, ProcessStatus, ProducerId, ProducerKind, Sample, SensorSample, StateEstimate,
    TerrainPatch, WireBytes, monotonic_ns,
};

/// Quality of service of one sample service. One function decides it for every opener, so all
/// processes agree on the service's settings.
#[derive(Clone, Copy, Debug)]
pub struct Qos {
    /// Samples a subscriber holds before the oldest is overwritten.
    pub buffer: usize,
    /// The largest buffer a subscriber of the service may ask for (the supervisor watches whole
    /// streams with it).
    pub max_buffer: usize,
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
}

impl Qos {
    /// The same service, read with the largest buffer it allows: a watcher that drains in
    /// batches and must see every sample.
    pub const fn watched(self) -> Qos {
        Qos {
            buffer: self.max_buffer,
            ..self
        }
    }

    /// The same settings, for a service whose publishers are capped at `n`: what its graph
    /// needs, so a stray process cannot even open one more.
    pub const fn publishers(self, n: usize) -> Qos {
        Qos {
            max_publishers: n,
            ..self
        }
    }

    /// The same service, read with a buffer of `buffer` samples (at most `max_buffer`).
    pub const fn with_buffer(self, buffer: usize) -> Qos {
        Qos { buffer, ..self }
    }

    /// Control-loop samples: a small buffer; readers want the newest.
    pub const CONTROL: Qos = Qos {
        buffer: 16,
        max_buffer: 256,
        history: 1,
        max_publishers: 4,
        // The estimates' readers: the VMC and its standby, the planner and a swap's candidate,
        // the supervisor, and a standby estimator (it takes the active one's state over). Every
        // reader costs each publisher max_buffer samples of shared memory.
        max_subscribers: 8,
    };
    /// Samples that are recorded whole (the ground truth): a large buffer, drained in batches
    /// by the supervisor. Few subscribers: every one costs the publisher 8192 samples of shared
    /// memory, which a process must also unmap when it dies.
    pub const RECORDED: Qos = Qos {
        buffer: 8192,
        max_buffer: 8192,
        history: 16,
        max_publishers: 16,
        max_subscribers: 4,
    };
    /// The sensor samples: read like control samples (a small buffer), and recorded whole by
    /// the supervisor's log with a buffer of 8192 (~8 s of ticks, as the ground truth).
    pub const SENSORS: Qos = Qos {
        buffer: 16,
        max_buffer: 8192,
        history: 1,
        max_publishers: 4,
        max_subscribers: 4,
    };
    /// The status heartbeats: a few a second per process, drained every few ms.
    pub const STATUS: Qos = Qos {
        buffer: 256,
        max_buffer: 256,
        history: 16,
        max_publishers: 16,
        max_subscribers: 4,
    };
}

/// Nodes a service may have at once (every process, a swap's candidate, standbys, the
/// supervisor and its `ctl` clients).
pub const MAX_NODES: usize = 32;
/// Samples a subscriber may hold borrowed at once (every reader here copies a sample out).
pub const MAX_BORROWED_SAMPLES: usize = 2;

/// One sample service of the contract: its name under the domain, what it carries, its QoS,
/// who publishes and who reads it. The single table the processes' ports follow, and the one
/// `docs/contract.md` prints.
#[derive(Clone, Copy, Debug)]
pub struct ServiceSpec {
    /// The name after `qv/<domain>/`.
    pub leaf: &'static str,
    /// Its sample type (`shm_types`).
    pub sample: &'static str,
    pub qos: Qos,
    pub publishers: &'static str,
    pub subscribers: &'static str,
}

/// Every sample service of a stack.
pub const SERVICES: &[ServiceSpec] = &[
    ServiceSpec {
        leaf: "sim/sensors",
        sample: "SensorSample",
        // Publishers: the sim; the supervisor's `Rogue` fault.
        qos: Qos::SENSORS.publishers(2),
        publishers: "sim",
        subscribers: "estimator (buffer 16), supervisor (8192, recorded)",
    },
    ServiceSpec {
        leaf: "sim/ground_truth",
        sample: "GroundTruth",
        // Publishers: the sim.
        qos: Qos::RECORDED.publishers(1),
        publishers: "sim",
        subscribers: "supervisor (recorded), estimator in truth mode (buffer 16)",
    },
    ServiceSpec {
        leaf: "sim/terrain_patch",
        sample: "TerrainPatch",
        // Publishers: the sim.
        qos: Qos::CONTROL.publishers(1),
        publishers: "sim",
        subscribers: "planner (latest value), supervisor (256)",
    },
    ServiceSpec {
        leaf: "estimator/estimate",
        sample: "StateEstimate",
        // Publishers: the estimator, its standby; the supervisor's `Rogue` fault.
        qos: Qos::CONTROL.publishers(3),
        publishers: "estimator (and its hot standby)",
        subscribers: "planner, vmc, a standby estimator, supervisor (256)",
    },
    ServiceSpec {
        leaf: "planner/plan",
        sample: "PlanSample",
        // Publishers: the planner, a swap's candidate; the supervisor's `Rogue` fault.
        qos: Qos::CONTROL.publishers(3),
        publishers: "planner (two during a hot swap)",
        subscribers: "vmc, supervisor (256)",
    },
    ServiceSpec {
        leaf: "vmc/command",
        sample: "JointCommand",
        // Publishers: the VMC, its standby; the supervisor's `Rogue` fault.
        qos: Qos::CONTROL.publishers(3),
        publishers: "vmc (and its hot standby)",
        subscribers: "sim, supervisor (256)",
    },
    ServiceSpec {
        leaf: "status",
        sample: "ProcessStatus",
        qos: Qos::STATUS,
        publishers: "every process",
        subscribers: "supervisor",
    },
    ServiceSpec {
        leaf: "supervisor/control",
        sample: "Control",
        // Publishers: the supervisor.
        qos: Qos::CONTROL.publishers(1),
        publishers: "supervisor",
        subscribers: "sim, estimator, vmc",
    },
    ServiceSpec {
        leaf: "supervisor/fault",
        sample: "FaultOrder",
        // Publishers: the supervisor.
        qos: Qos::CONTROL.publishers(1),
        publishers: "supervisor",
        subscribers: "estimator, planner, vmc (each applies the orders addressed to it)",
    },
    ServiceSpec {
        leaf: "supervisor/operator",
        sample: "OperatorCommand",
        // Publishers: the supervisor (`ctl drive`, `ctl teleop`, a recording's commands).
        qos: Qos::CONTROL.publishers(1),
        publishers: "supervisor (launch files with `operator`)",
        subscribers: "planner (and a swap's candidate)",
    },
    ServiceSpec {
        leaf: "supervisor/lockstep",
        sample: "LockstepRelease",
        // Publishers: the supervisor.
        qos: Qos::CONTROL.publishers(1),
        publishers: "supervisor (lockstep runs)",
        subscribers: "sim",
    },
];

/// Something done with the sample type of a service (`ctl echo`, the Zenoh bridge).
pub trait Visit {
    type Out;
    fn visit<T: WireBytes + serde::Serialize>(self) -> Self::Out;
}

/// `v` on the sample type named `sample` (a [`ServiceSpec::sample`]).
pub fn on_sample<V: Visit>(sample: &str, v: V) -> Option<V::Out> {
    Some(match sample {
        "SensorSample" => v.visit::<SensorSample>(),
        "GroundTruth" => v.visit::<GroundTruth>(),
        "TerrainPatch" => v.visit::<TerrainPatch>(),
        "StateEstimate" => v.visit::<StateEstimate>(),
        "PlanSample" => v.visit::<PlanSample>(),
        "JointCommand" => v.visit::<JointCommand>(),
        "ProcessStatus" => v.visit::<ProcessStatus>(),
        "Control" => v.visit::<Control>(),
        "FaultOrder" => v.visit::<FaultOrder>(),
        "LockstepRelease" => v.visit::<LockstepRelease>(),
        "OperatorCommand" => v.visit::<OperatorCommand>(),
        _ => return None,
    })
}

impl Qos {
    /// The QoS of the service named `service` in the [`SERVICES`] table (the control QoS for a
    /// service it does not list).
    pub fn of(names: &shm_types::ServiceNames, service: &str) -> Qos {
        SERVICES
            .iter()
            .find(|s| names.service(s.leaf) == service)
            .map_or(Qos::CONTROL, |s| s.qos)
    }
}

/// The publishers the contract's table allows the service `name` (`qv/<domain>/<leaf>`), else
/// `qos`'s: every opener asks for the same, as iceoryx2 refuses one that asks for more.
fn max_publishers(name: &str, qos: Qos) -> usize {
    let leaf = name.splitn(3, '/').nth(2).unwrap_or("");
    SERVICES
        .iter()
        .find(|s| s.leaf == leaf)
        .map_or(qos.max_publishers, |s| s.qos.max_publishers)
}

/// The sample service `name` as every opener asks for it ([`Qos`], the contract's caps).
fn service_builder<T: Sample>(
    node: &Node<ipc::Service>,
    name: &str,
    qos: Qos,
) -> Result<iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service>> {
    let qos = qos.publishers(max_publishers(name, qos));
    let service_name = ServiceName::new(name).map_err(|e| anyhow!("service name {name}: {e:?}"))?;
    Ok(node
        .service_builder(&service_name)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(qos.max_buffer)
        .history_size(qos.history)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
        .max_nodes(MAX_NODES))
}

fn service<T: Sample>(
    node: &Node<ipc::Service>,
    name: &str,
    qos: Qos,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>> {
    service_builder::<T>(node, name, qos)?
        .open_or_create()
        .map_err(|e| anyhow!("{e:?}"))
        .with_context(|| format!("opening sample service {name}"))
}

/// The nodes with a publisher and with a subscriber on the sample service `name`, if it exists
/// (`supervisor ctl graph`): opened, never created, so looking leaves nothing behind.
pub fn ports_of<T: Sample>(
    node: &Node<ipc::Service>,
    name: &str,
    qos: Qos,
) -> Result<Option<(Vec<UniqueNodeId>, Vec<UniqueNodeId>)>> {
    let service_name = ServiceName::new(name).map_err(|e| anyhow!("service name {name}: {e:?}"))?;
    let exists = ipc::Service::does_exist(
        &service_name,
        node.config(),
        MessagingPattern::PublishSubscribe,
    )
    .map_err(|e| anyhow!("looking for service {name}: {e:?}"))?;
    if !exists {
        return Ok(None);
    }
    let factory = service_builder::<T>(node, name, qos)?
        .open()
        .map_err(|e| anyhow!("{e:?}"))
        .with_context(|| format!("opening sample service {name}"))?;
    let (mut publishers, mut subscribers) = (Vec::new(), Vec::new());
    let dynamic = factory.dynamic_config();
    dynamic.list_publishers(|p| {
        publishers.push(p.node_id);
        CallbackProgression::Continue
    });
    dynamic.list_subscribers(|p| {
        subscribers.push(p.node_id);
        CallbackProgression::Continue
    });
    Ok(Some((publishers, subscribers)))
}

fn event(
    node: &Node<ipc::Service>,
    name: &str,
    qos: Qos,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    let qos = qos.publishers(max_publishers(name, qos));
    let service_name = ServiceName::new(name).map_err(|e| anyhow!("service name {name}: {e:?}"))?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(qos.max_publishers)
        .max_listeners(qos.max_subscribers)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| anyhow!("{e:?}"))
        .with_context(|| format!("opening event service {name}"))
}

/// Publishes samples of one type and wakes their readers.
pub struct Outbox<T: Sample> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    producer: ProducerId,
}

impl<T: Sample> Outbox<T> {
    pub fn new(
        node: &Node<ipc::Service>,
        name: &str,
        qos: Qos,
        producer: ProducerId,
    ) -> Result<Self> {
        let publisher = service::<T>(node, name, qos)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("{e:?}"))
            .with_context(|| format!("creating a publisher on {name}"))?;
        let notifier = event(node, name, qos)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("{e:?}"))
            .with_context(|| format!("creating a notifier on {name}"))?;
        Ok(Self {
            publisher,
            notifier,
            producer,
        })
    }

    pub fn producer(&self) -> ProducerId {
        self.producer
    }

    /// Connects readers that arrived since the last publish and hands them the service's
    /// history (iceoryx2 does this on a publish; a process that publishes rarely, like the
    /// planner, calls it in between so a restarted reader does not wait for the next sample).
    pub fn update_connections(&self) -> Result<()> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| anyhow!("update connections: {e:?}"))
    }

    /// A header for a sample of this outbox.
    pub fn header(&self, tick: u64, sim_time_s: f64, inputs: shm_types::Provenance) -> Header {
        Header::new(tick, sim_time_s, self.producer, inputs)
    }

    /// Lockstep: tells the readers of this service that nothing comes for `header`'s tick (a
    /// zeroed payload flagged [`shm_types::header_flags::WITHHELD`]; an [`Inbox`] hands it on
    /// as [`Received::Withheld`], never as a sample).
    pub fn publish_withheld(&self, mut header: Header) -> Result<u64> {
        header.flags |= shm_types::header_flags::WITHHELD;
        let mut sample = T::default();
        *sample.header_mut() = header;
        self.publish(sample)
    }

    /// Stamps `sample` (CLOCK_MONOTONIC, producer) and publishes it; returns its stamp.
    pub fn publish(&self, mut sample: T) -> Result<u64> {
        let stamp = monotonic_ns();
        {
            let h = sample.header_mut();
            h.stamp_ns = stamp;
            h.producer = self.producer;
            h.contract_version = shm_types::CONTRACT_VERSION;
        }
        let slot = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loan: {e:?}"))?;
        slot.write_payload(sample)
            .send()
            .map_err(|e| anyhow!("send: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("notify: {e:?}"))?;
        Ok(stamp)
    }
}

/// Receives samples of one type; its listener (if it has one) wakes a WaitSet when they arrive.
pub struct Inbox<T: Sample> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    /// None for a polled inbox ([`Inbox::polled`]).
    listener: Option<Listener<ipc::Service>>,
    /// The event service, held open by a polled inbox too: its opener decides its settings
    /// (the supervisor's open every service before a stage process can).
    _events: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    rejected: std::cell::Cell<u64>,
    /// Samples from any other kind of producer are rejected (a rogue publisher on the service).
    expected: Option<ProducerKind>,
    /// Whose ports it takes samples from ([`crate::trust`]); others are rejected and counted.
    admit: crate::trust::Admit,
    gatekeeper: std::cell::RefCell<crate::trust::Gatekeeper>,
    /// Samples refused for their port (a process the supervisor did not start), and the pids of
    /// the ports not yet reported ([`Inbox::take_rogues`]).
    rogue: std::cell::Cell<u64>,
    new_rogues: std::cell::RefCell<Vec<u32>>,
}

impl<T: Sample> Inbox<T> {
    /// An inbox whose samples wake the WaitSet its listener is attached to.
    pub fn new(node: &Node<ipc::Service>, name: &str, qos: Qos) -> Result<Self> {
        Self::open(node, name, qos, true)
    }

    /// An inbox read on a clock of its reader's own (the supervisor's poll, `ctl echo`),
    /// without a listener: every publish notifies each listener of its service with a datagram,
    /// and the supervisor's six unread ones cost each tick of a lockstep run six system calls
    /// and wake-ups for nothing.
    pub fn polled(node: &Node<ipc::Service>, name: &str, qos: Qos) -> Result<Self> {
        Self::open(node, name, qos, false)
    }

    fn open(node: &Node<ipc::Service>, name: &str, qos: Qos, wakes: bool) -> Result<Self> {
        let events = event(node, name, qos)?;
        let listener = if wakes {
            let listener = events
                .listener_builder()
                .create()
                .map_err(|e| anyhow!("{e:?}"))
                .with_context(|| format!("creating a listener on {name}"))?;
            Some(listener)
        } else {
            None
        };
        let subscriber = service::<T>(node, name, qos)?
            .subscriber_builder()
            .buffer_size(qos.buffer)
            .create()
            .map_err(|e| anyhow!("{e:?}"))
            .with_context(|| format!("creating a subscriber on {name}"))?;
        Ok(Self {
            subscriber,
            listener,
            _events: events,
            rejected: std::cell::Cell::new(0),
            expected: None,
            admit: crate::trust::Admit::Anyone,
            gatekeeper: Default::default(),
            rogue: std::cell::Cell::new(0),
            new_rogues: Default::default(),
        })
    }

    /// Accepts samples from producers of `kind` only, from the ports of the run's processes
    /// (the supervisor's, for its own kind); others are rejected and counted.
    pub fn only_from(mut self, kind: ProducerKind) -> Self {
        self.expected = Some(kind);
        self.admit = match kind {
            ProducerKind::Supervisor => crate::trust::Admit::Supervisor,
            _ => crate::trust::Admit::Stack,
        };
        self
    }

    /// Accepts samples of any kind of producer, from the ports of the run's processes only
    /// (the supervisor's status inbox).
    pub fn from_stack(mut self) -> Self {
        self.admit = crate::trust::Admit::Stack;
        self
    }

    /// Samples refused so far because their port is not the run's (also in [`Inbox::rejected`]).
    pub fn rogue(&self) -> u64 {
        self.rogue.get()
    }

    /// The pids of the rogue ports seen since the last call, each port once.
    pub fn take_rogues(&self) -> Vec<u32> {
        std::mem::take(&mut self.new_rogues.borrow_mut())
    }

    /// The listener to attach to a WaitSet; None for a polled inbox.
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }

    /// Consumes pending wake-ups (else the WaitSet would wake again at once).
    pub fn clear_events(&self) {
        if let Some(listener) = &self.listener {
            let _ = listener.try_wait(|_| {});
        }
    }

    /// Next sample in arrival order, copied out of shared memory and checked.
    pub fn receive(&self) -> Result<Option<Received<T>>> {
        let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("receive: {e:?}"))?
        else {
            return Ok(None);
        };
        let port = sample.origin().value();
        let mut gatekeeper = self.gatekeeper.borrow_mut();
        let known = gatekeeper.knows(port);
        if !gatekeeper.admits(self.admit, port) {
            self.rejected.set(self.rejected.get() + 1);
            self.rogue.set(self.rogue.get() + 1);
            if !known {
                self.new_rogues
                    .borrow_mut()
                    .push(crate::trust::pid_of_port(port));
            }
            return Ok(Some(Received::Rejected(None)));
        }
        drop(gatekeeper);
        let verdict = Received::of(*sample.payload(), self.expected);
        if let Received::Rejected(_) = verdict {
            self.rejected.set(self.rejected.get() + 1);
        }
        Ok(Some(verdict))
    }

    /// The samples pending that a stage acts on: in lockstep (`every_tick`) every one whose
    /// producer can be trusted, in order (a tick's sample, withheld marker or refused sample:
    /// every tick gets an output); in real time only the newest valid one.
    pub fn pending(&self, every_tick: bool) -> Result<Vec<Received<T>>> {
        let mut inputs = Vec::new();
        while let Some(r) = self.receive()? {
            match r {
                Received::Valid(_) if !every_tick => inputs = vec![r],
                Received::Rejected(None) => {}
                _ if every_tick => inputs.push(r),
                _ => {}
            }
        }
        Ok(inputs)
    }

    /// The newest valid sample among those pending, if any (older ones are dropped, invalid ones
    /// counted).
    pub fn latest(&self) -> Result<Option<T>> {
        let mut newest = None;
        while let Some(r) = self.receive()? {
            if let Received::Valid(v) = r {
                newest = Some(v);
            }
        }
        Ok(newest)
    }

    /// Samples rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.get()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sample_service_of_the_contract_is_in_the_table_once() {
        let n = shm_types::ServiceNames::new("d");
        let services = [
            n.sensors(),
            n.ground_truth(),
            n.terrain_patch(),
            n.estimate(),
            n.plan(),
            n.command(),
            n.status(),
            n.control(),
            n.fault(),
            n.operator(),
            n.lockstep(),
        ];
        for s in &services {
            let listed = SERVICES.iter().filter(|e| n.service(e.leaf) == *s).count();
            assert_eq!(listed, 1, "{s}");
        }
        assert_eq!(SERVICES.len(), services.len());
        assert_eq!(
            Qos::of(&n, &n.sensors()).max_buffer,
            Qos::SENSORS.max_buffer
        );
    }
}
