# Heartbeat and counters of one process, published at readiness, a few times a second while running, and at shutdown. Service `ServiceNames::status` (one service, many publishers).
qv_msgs/Header header
# A `ProcessState` as `u32`.
uint32 state
# Lockstep: an `Awaits` as `u32`, what the process is blocked on as it reports.
uint32 awaits
# The tick of the awaited sample (with `awaits`).
uint64 awaits_tick
# Operating-system process id.
uint64 pid
# Cycles (samples produced) so far.
uint64 cycles
# Input samples rejected so far (non-finite, wrong contract version, out of range).
uint64 rejected_samples
# Input samples that arrived too late to be used.
uint64 late_samples
# Worst compute time of one cycle so far, ns.
uint64 max_compute_ns
# Sum of compute times, ns (mean = sum / cycles).
uint64 total_compute_ns
# Outputs an injected fault (`FaultOrder`) was applied to; for a drop also the ticks of its window a realtime process skipped for a newer input (they carry nothing either).
uint64 faults_applied
# Periods overrun (the realtime sim: a step that ended after the next step was due slips the clock by the overrun).
uint64 overruns
# Sum and worst of the compute time of up to two stages of a cycle that a process times apart (the leg test: its VMC law and its inverse-dynamics law), ns; 0 when unused.
uint64[2] stage_total_compute_ns
# The worst compute time of each of those stages, ns.
uint64[2] stage_max_compute_ns
