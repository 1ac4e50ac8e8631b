# Tick and publish stamp of the inputs a sample was computed from. Fields of inputs a producer does not use stay zero. `sensor_*` is carried through every stage, so the end-to-end latency sensor → command is measurable at the command.
uint64 sensor_tick
# CLOCK_MONOTONIC at the sensor sample's publish, ns.
uint64 sensor_stamp_ns
uint64 estimate_tick
uint64 estimate_stamp_ns
uint64 plan_tick
uint64 plan_stamp_ns
# Instance of the planner whose plan was used (changes at a hot swap).
uint32 plan_instance
uint32 pad
