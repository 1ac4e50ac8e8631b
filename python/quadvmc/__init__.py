"""A process of the quadruped VMC stack, in Python.

- `quadvmc.contract`: the wire types as ctypes structs, the services and their QoS (generated
  from the Rust types by `tools contract`).
- `quadvmc.bus`: the run's domain, and `Outbox`/`Inbox` ports with the contract's QoS and
  events, checking every sample as the Rust side does.
- `quadvmc.status`: the heartbeat (`ProcessStatus`) every process publishes.
- `quadvmc.cli`: the command line every process takes, and `--check-config`.
- `quadvmc.task`: the loop of a processing node (a planner), as `node::Task` and its `Driver` in Rust.

The contract itself is `docs/contract.md`.
"""

from . import bus, cli, contract, status, task  # noqa: F401
