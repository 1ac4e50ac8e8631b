# Lockstep's clock gate: the sim publishes tick `k` only once `through_tick ≥ k`. The supervisor keeps it a bounded window ahead of the samples it has taken in (so a stalled supervisor loses none) and holds it where it must act between two ticks (a scheduled fault, a restart, a swap). Service `ServiceNames::lockstep`.
qv_msgs/Header header
# The last tick the sim may publish.
uint64 through_tick
