# The simulator's ground truth, every tick. Service `ServiceNames::ground_truth`. For evaluation and the estimator's pass-through mode, never for control by default.
qv_msgs/Header header
# Trunk reference point in the world, m.
float64[3] trunk_position_m
# Trunk orientation, body → world, `[w, x, y, z]`.
float64[4] trunk_orientation_wxyz
# Trunk linear velocity in the world frame, m/s.
float64[3] trunk_linear_velocity_mps
# Trunk angular velocity in the world frame, rad/s.
float64[3] trunk_angular_velocity_rad_s
# Foot sphere centres in the world, m.
float64[12] foot_position_m
# The ground's normal force on each foot, world frame, N: along the contact normal, from the simulator's normal impulses over the step divided by the step. It has no friction (tangential) part.
float64[12] foot_normal_force_n
qv_msgs/JointState joints
# Height of the terrain under the trunk reference point, m.
float64 terrain_height_m
# `truth_flags`.
uint32 flags
uint32 pad
# Ticks so far at which no fresh command had arrived in time.
uint64 late_commands
# Ticks so far spent under the hardware watchdog.
uint64 watchdog_ticks
# The publish stamp of the command applied in the step that ended at this tick (0: none, or a held one), and CLOCK_MONOTONIC when that step began, ns: the command → applied hop.
uint64 applied_command_stamp_ns
uint64 applied_at_ns
