# The header every sample starts with.
# Simulation tick this sample belongs to (the control tick for commands).
uint64 tick
# Simulated time of that tick, s.
float64 sim_time_s
# CLOCK_MONOTONIC at publish, ns.
uint64 stamp_ns
qv_msgs/ProducerId producer
uint32 contract_version
# The producer's compute time for this sample, ns (saturating; 0 when not measured).
uint32 compute_ns
qv_msgs/Provenance inputs
# `header_flags`: what kind of sample this is.
uint32 flags
uint32 pad
# The tick of this producer's next output on this service (a sample or a withheld marker): lockstep consumers need not wait for this stream before it. tick + 1 for a stage that answers every tick (0 is read as that); a planner's next due tick (a plan must say it: `next_tick > tick`).
uint64 next_tick
