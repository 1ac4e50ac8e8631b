# The estimated trunk state. Service `ServiceNames::estimate`.
qv_msgs/Header header
# Trunk reference point in the world, m.
float64[3] position_m
# Trunk orientation, body → world, `[w, x, y, z]`.
float64[4] orientation_wxyz
# Trunk linear velocity in the world frame, m/s.
float64[3] linear_velocity_mps
# Trunk angular velocity in the body frame, rad/s.
float64[3] angular_velocity_rad_s
# Foot positions relative to the trunk in the body frame, m.
float64[12] foot_position_body_m
# Foot positions in the world, m.
float64[12] foot_position_world_m
# Joint state, copied from the sensor sample it was computed from.
qv_msgs/JointState joints
# Contact normal force of each foot, N, copied from the sensor sample.
float64[4] foot_force_n
# Contact state per leg: 1 in contact, 0 not.
uint8[4] contact
# `estimate_flags`.
uint32 flags
