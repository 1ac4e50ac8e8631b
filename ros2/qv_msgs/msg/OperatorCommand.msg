# An operator's velocity command (`supervisor ctl drive`, `supervisor ctl teleop`), the supervisor → the planner. From tick `header.tick` on and while the sim time is below `header.sim_time_s + valid_for_s` (the deadman), the planner plans it in place of the scenario's commands; then it does as `after` says. Only the supervisor publishes it, so a launch file decides whether a run takes operator commands; in lockstep it names the first tick after a hold, so it lands at the same tick in every run of the same records. Service `ServiceNames::operator`.
# `tick` and `sim_time_s`: the tick the command holds from (the supervisor's stamp).
qv_msgs/Header header
# A `Gait` as `u32`: `Stand` stands still whatever the velocities say.
uint32 gait
# An `OperatorAfter` as `u32`.
uint32 after
# Forward velocity in the heading frame, m/s (the planner's speed limits apply).
float64 forward_mps
# Lateral velocity in the heading frame, m/s.
float64 lateral_mps
# Yaw rate, rad/s.
float64 yaw_rate_rad_s
# The deadman: how long after its sim time the command holds, s.
float64 valid_for_s
