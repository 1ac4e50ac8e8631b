"""The loop of a processing node, as `node::Task` and its `Driver` in Rust: woken by each sample
of its input, it answers the due ones (multiples of its period) with one output each; in
lockstep every due tick gets an output or a withheld marker (docs/contract.md, sections 5 and 6).

Of the Rust `Driver`'s decisions it keeps: the due ticks (a start mid-period answers at once),
lockstep's withheld markers (for a withheld or refused input on a due tick, the schedule not
taken; for a step that gives nothing, at the schedule's next tick), realtime's newest valid
input, the readiness and heartbeat, and the update of connections between outputs.

It leaves out, plainly: side inputs (a Python task reads no terrain patch, plans, ground
truth or operator commands beside its input: open an `Inbox` of your own; a Python planner
does not take `supervisor ctl drive`), lockstep's waits for them (`awaits`),
the supervisor's fault orders (a fault injected into a Python process is not applied: the
supervisor sees no `faults_applied`), hot standby (`ACTIVE_OF`: a Python stage is its stage's
one instance), the realtime silence bridge (`on_silence`) and the skipped-tick accounting of a
superseded input. It is a planner's loop; a stage that needs these is written in Rust."""

import time

import iceoryx2 as iox2

from . import contract as c
from .bus import REJECTED, VALID, WITHHELD, Domain, Inbox, Outbox, is_valid_payload, producer_id
from .status import StatusReporter

# Longest single wait, s: a termination signal between two waits is seen within it.
WAIT_SLICE_S = 0.05


class Task:
    """Override `step`; set the class attributes."""

    #: Its role: a `contract.ProducerKind` value and the name of its nodes.
    KIND = c.ProducerKind.PLANNER
    ROLE = "planner"
    #: Input service, its sample type and producer kind; output service and type.
    INPUT = ("estimator/estimate", c.StateEstimate, c.ProducerKind.ESTIMATOR)
    OUTPUT = ("planner/plan", c.PlanSample)

    def period_ticks(self):
        return 1

    def step(self, sample, tick, next_tick):
        """The output for `sample`, due at `tick`; the next is due at `next_tick` (the loop sets
        the output's `header.next_tick`). None: nothing usable (lockstep: a withheld marker)."""
        raise NotImplementedError


# What a stage waits for, by the kind of producer of its input.
_AWAITS_OUTPUT_OF = {
    c.ProducerKind.SIM: c.Awaits.SENSORS,
    c.ProducerKind.ESTIMATOR: c.Awaits.ESTIMATE,
    c.ProducerKind.PLANNER: c.Awaits.PLAN,
    c.ProducerKind.VMC: c.Awaits.COMMAND,
}


def _withheld(h, next_tick):
    """The header of a withheld marker for input header `h`'s tick; the next output comes at
    `next_tick`."""
    return c.Header(tick=h.tick, sim_time_s=h.sim_time_s, inputs=h.inputs, next_tick=next_tick)


def run(task, args):
    """Runs `task` until SIGTERM/SIGINT."""
    lockstep = args.mode == "lockstep"
    domain = Domain(args.domain)
    node = domain.node(task.ROLE, args.instance)
    me = producer_id(task.KIND, args.instance)
    status = StatusReporter(node, domain, me)
    leaf, in_type, in_from = task.INPUT
    inputs = Inbox(node, domain, leaf, in_type, in_from)
    out_leaf, out_type = task.OUTPUT
    outputs = Outbox(node, domain, out_leaf, out_type, me)
    period = max(1, task.period_ticks())
    next_tick = 0
    # Lockstep: the input tick the loop waits for next (the heartbeat says so).
    awaited = _AWAITS_OUTPUT_OF[in_from]
    next_input_tick = 0
    waitset = (
        iox2.WaitSetBuilder.new()
        .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
        .create(iox2.ServiceType.Ipc)
    )
    guard = waitset.attach_notification(inputs.listener)
    status.set_state(c.ProcessState.READY)
    try:
        while True:
            status.set_awaits(awaited, next_input_tick)
            _, result = waitset.wait_and_process_with_timeout(
                iox2.Duration.from_secs_f64(WAIT_SLICE_S)
            )
            if result == iox2.WaitSetRunResult.TerminationRequest:
                return
            inputs.clear_events()
            status.idle()
            pending = []
            while (r := inputs.receive(check_payload=False)) is not None:
                if r[2] is None:
                    continue  # untrusted: counted, no tick to answer
                if lockstep:
                    pending.append(r)
                elif r[0] == VALID:
                    pending = [r]
            published = False
            for kind, sample, h in pending:
                next_input_tick = max(next_input_tick, h.tick + 1)
                if h.tick < next_tick:
                    continue
                if kind == VALID and not is_valid_payload(sample):
                    inputs.rejected += 1
                    kind = REJECTED
                if kind == VALID:
                    started = time.perf_counter_ns()
                    next_tick = (h.tick // period + 1) * period
                    out = task.step(sample, h.tick, next_tick)
                    if out is None:
                        if lockstep:
                            # Nothing usable: the consumers waiting for this tick go on.
                            outputs.publish_withheld(_withheld(h, next_tick))
                            published = True
                        continue
                    out.header.next_tick = next_tick
                    compute_ns = time.perf_counter_ns() - started
                    out.header.compute_ns = min(compute_ns, 2**32 - 1)
                    outputs.publish(out)
                    status.cycle(out.header.tick, out.header.sim_time_s, compute_ns)
                    published = True
                elif lockstep and kind in (WITHHELD, REJECTED):
                    # Nothing comes for this tick: its consumers go on without it. The
                    # schedule is not taken: the next input is due at once (a planner plans on
                    # the first valid estimate after a withheld one, whatever its period).
                    outputs.publish_withheld(_withheld(h, h.tick + 1))
                    published = True
            if not published:
                outputs.update_connections()
            status.set_input_counters(inputs.rejected, 0)
    finally:
        del guard
        status.stopping()
