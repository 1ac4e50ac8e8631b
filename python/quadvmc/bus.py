"""The run's domain and typed ports over iceoryx2, with the contract's QoS (docs/contract.md)."""

import ctypes
import math
import os
import re
import time

import iceoryx2 as iox2

from . import contract as c

# 1-39 characters: iceoryx2's listener sockets hold no longer a name (docs/contract.md, section 1).
_DOMAIN = re.compile(r"^[A-Za-z0-9-]{1,39}$")


def monotonic_ns():
    """CLOCK_MONOTONIC now, ns: the clock of every stamp in the contract."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class Domain:
    """The iceoryx2 world of one run: its file prefix, its names, its nodes."""

    def __init__(self, name):
        if not _DOMAIN.match(name):
            raise ValueError(f"domain `{name}`: use 1-39 letters, digits or `-`")
        self.name = name
        self.config = iox2.config.default()
        g = self.config.global_cfg
        g.prefix = iox2.FileName.new(c.FILE_PREFIX.format(domain=name))
        # Dead nodes are the supervisor's to clean.
        g.node.cleanup_dead_nodes_on_creation = False
        g.node.cleanup_dead_nodes_on_destruction = False

    def service(self, leaf):
        return c.SERVICE.format(domain=self.name, leaf=leaf)

    def node(self, role, instance):
        name = c.NODE.format(domain=self.name, role=role, instance=instance)
        return (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(self.config)
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )


def _open(node, domain, leaf, sample_type):
    spec = c.SERVICES[leaf]
    if spec[0] != sample_type.__name__:
        raise TypeError(f"service {leaf} carries {spec[0]}, not {sample_type.__name__}")
    _, _, max_buffer, history, max_pub, max_sub = spec
    name = iox2.ServiceName.new(domain.service(leaf))
    samples = (
        node.service_builder(name)
        .publish_subscribe(sample_type)
        .enable_safe_overflow(True)
        .subscriber_max_buffer_size(max_buffer)
        .history_size(history)
        .max_publishers(max_pub)
        .max_subscribers(max_sub)
        .subscriber_max_borrowed_samples(c.MAX_BORROWED_SAMPLES)
        .max_nodes(c.MAX_NODES)
        .open_or_create()
    )
    events = (
        node.service_builder(name)
        .event()
        .max_notifiers(max_pub)
        .max_listeners(max_sub)
        .max_nodes(c.MAX_NODES)
        .open_or_create()
    )
    return spec, samples, events


def producer_id(kind, instance):
    return c.ProducerId(kind=kind, instance=instance)


def header(tick, sim_time_s, inputs=None):
    """A header for an output of `tick`; producer, stamp and version are set at publish."""
    h = c.Header(
        tick=tick, sim_time_s=sim_time_s, contract_version=c.CONTRACT_VERSION, next_tick=tick + 1
    )
    if inputs is not None:
        h.inputs = inputs
    return h


def from_estimate(estimate):
    """The header of an output computed from `estimate`: its tick and time, and the provenance
    that carries the sensor sample's stamp on and adds the estimate's."""
    e = estimate.header
    inputs = c.Provenance(
        sensor_tick=e.inputs.sensor_tick,
        sensor_stamp_ns=e.inputs.sensor_stamp_ns,
        estimate_tick=e.tick,
        estimate_stamp_ns=e.stamp_ns,
    )
    return header(e.tick, e.sim_time_s, inputs)


class Outbox:
    """Publishes samples of one type and wakes their readers."""

    def __init__(self, node, domain, leaf, sample_type, producer):
        _, samples, events = _open(node, domain, leaf, sample_type)
        self.type = sample_type
        self.producer = producer
        self.publisher = samples.publisher_builder().create()
        self.notifier = events.notifier_builder().create()

    def publish(self, sample):
        """Stamps `sample` (CLOCK_MONOTONIC, producer, version), publishes it, notifies; returns
        its stamp."""
        stamp = monotonic_ns()
        sample.header.stamp_ns = stamp
        sample.header.producer = self.producer
        sample.header.contract_version = c.CONTRACT_VERSION
        self.publisher.loan_uninit().write_payload(sample).send()
        self.notifier.notify()
        return stamp

    def publish_withheld(self, hdr):
        """Lockstep: nothing comes for `hdr`'s tick (a zeroed payload flagged WITHHELD)."""
        sample = self.type()
        sample.header = hdr
        sample.header.flags |= c.header_flags.WITHHELD
        return self.publish(sample)

    def update_connections(self):
        """Hands a reader that connected since the last publish the service's history."""
        self.publisher.update_connections()


VALID, WITHHELD, REJECTED = "valid", "withheld", "rejected"

# Whom a reader takes samples from (docs/contract.md, section 3): the processes the run's
# supervisor started (its descendants), or the supervisor itself on its own services. An
# iceoryx2 port id is the creating process's (seconds, nanoseconds, pid, counter) as a u128.
SUPERVISOR_PID = int(os.environ.get("QV_SUPERVISOR_PID") or os.getppid())


def pid_of_port(port_id):
    return (port_id >> 64) & 0xFFFFFFFF


def _parent(pid):
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8", errors="replace") as f:
            stat = f.read()
        return int(stat[stat.rindex(")") + 1 :].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def descends_from(pid, ancestor):
    for _ in range(64):
        parent = _parent(pid)
        if parent == ancestor:
            return True
        if parent is None or parent <= 1 or parent == pid:
            return False
        pid = parent
    return False


def admitted(port_id, expected_kind, cache):
    """Whether a sample from port `port_id` may be taken by a reader of `expected_kind`'s
    samples (the supervisor's from the supervisor, anything else from its descendants)."""
    verdict = cache.get(port_id)
    if verdict is None:
        pid = pid_of_port(port_id)
        if expected_kind == c.ProducerKind.SUPERVISOR:
            verdict = pid == SUPERVISOR_PID
        else:
            verdict = descends_from(pid, SUPERVISOR_PID)
        cache[port_id] = verdict
    return verdict


def _floats(value):
    """Every float of a ctypes value (struct, array, scalar)."""
    if isinstance(value, float):
        yield value
    elif isinstance(value, ctypes.Structure):
        for name, _ in value._fields_:
            yield from _floats(getattr(value, name))
    elif isinstance(value, ctypes.Array):
        for v in value:
            yield from _floats(v)


def is_valid_payload(sample):
    """Finite, unit quaternions, enums in range, a plan's durations positive (section 3)."""
    if not all(math.isfinite(v) for v in _floats(sample)):
        return False
    for name, _ in sample._fields_:
        if name.endswith("orientation_wxyz"):
            q = getattr(sample, name)
            if abs(sum(v * v for v in q) - 1.0) >= 1e-3:
                return False
    if isinstance(sample, c.PlanSample):
        gaits = {c.Gait.STAND, c.Gait.TROT}
        positive = (sample.height_m, sample.stance_s, sample.swing_s, sample.valid_for_s)
        says_next = sample.header.next_tick > sample.header.tick
        return sample.gait in gaits and all(v > 0 for v in positive) and says_next
    return True


class Inbox:
    """Receives samples of one type from producers of one kind; its listener wakes a WaitSet.

    `receive` checks the header of every sample (version, producer, time) and, with
    `check_payload`, the payload too (every float finite, and the type's invariants)."""

    def __init__(self, node, domain, leaf, sample_type, expected_kind, buffer=None):
        spec, samples, events = _open(node, domain, leaf, sample_type)
        self.type = sample_type
        self.expected = expected_kind
        self.subscriber = samples.subscriber_builder().buffer_size(buffer or spec[1]).create()
        self.listener = events.listener_builder().create()
        self.rejected = 0
        self._admitted = {}

    def clear_events(self):
        self.listener.try_wait()

    def receive(self, check_payload=True):
        """The next sample as (VALID | WITHHELD | REJECTED, sample, trusted header), or None."""
        s = self.subscriber.receive()
        if s is None:
            return None
        port = s.header.publisher_id.value
        value = self.type()
        ctypes.memmove(ctypes.byref(value), s.payload_ptr, ctypes.sizeof(value))
        s.delete()
        if not admitted(port, self.expected, self._admitted):
            self.rejected += 1
            return REJECTED, value, None
        h = value.header
        trusted = (
            h.contract_version == c.CONTRACT_VERSION
            and h.producer.kind == self.expected
            and math.isfinite(h.sim_time_s)
        )
        if trusted and h.flags & c.header_flags.WITHHELD:
            return WITHHELD, value, h
        if trusted and (not check_payload or is_valid_payload(value)):
            return VALID, value, h
        self.rejected += 1
        return REJECTED, value, h if trusted else None

    def latest(self):
        """The newest valid sample pending, if any."""
        newest = None
        while (r := self.receive()) is not None:
            if r[0] == VALID:
                newest = r[1]
        return newest
