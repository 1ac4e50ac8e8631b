"""The heartbeat every process publishes (docs/contract.md, section 4)."""

import os
import time

from . import contract as c
from .bus import Outbox


class StatusReporter:
    """Counts a process's cycles and publishes its `ProcessStatus`: Ready, Running with the
    first output and then every REPORT_PERIOD_S (also while idle), Stopping at the end."""

    def __init__(self, node, domain, producer):
        self.outbox = Outbox(node, domain, "status", c.ProcessStatus, producer)
        self.status = c.ProcessStatus(pid=os.getpid())
        self.status.header.contract_version = c.CONTRACT_VERSION
        self.last_report = 0.0

    def set_state(self, state):
        self.status.state = state
        self._publish()

    def cycle(self, tick, sim_time_s, compute_ns):
        s = self.status
        s.cycles += 1
        s.total_compute_ns += compute_ns
        s.max_compute_ns = max(s.max_compute_ns, compute_ns)
        s.header.tick = tick
        s.header.sim_time_s = sim_time_s
        if s.state == c.ProcessState.READY:
            self.set_state(c.ProcessState.RUNNING)
        else:
            self.idle()

    def idle(self):
        """Reports when due, with or without a cycle since the last report."""
        running = self.status.state == c.ProcessState.RUNNING
        if running and time.monotonic() - self.last_report >= c.REPORT_PERIOD_S:
            self._publish()

    def set_awaits(self, awaits, tick):
        """Lockstep: what the process is blocked on (a `contract.Awaits`, the sample's tick)."""
        self.status.awaits = awaits
        self.status.awaits_tick = tick

    def set_input_counters(self, rejected, late):
        self.status.rejected_samples = rejected
        self.status.late_samples = late

    def stopping(self):
        self.set_state(c.ProcessState.STOPPING)

    def _publish(self):
        self.last_report = time.monotonic()
        self.outbox.publish(self.status)
