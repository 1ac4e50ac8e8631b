# An order to one process: apply `kind` to its outputs of ticks `from_tick` up to `from_tick + ticks` (exclusive). Service `ServiceNames::fault`.
qv_msgs/Header header
# Who applies it.
qv_msgs/ProducerId target
# A `FaultKind` as `u32`.
uint32 kind
# For `FaultKind::Corrupt`, a `Corruption` as `u32`.
uint32 corruption
uint64 from_tick
uint64 ticks
# For `FaultKind::Delay`, µs.
uint64 delay_us
