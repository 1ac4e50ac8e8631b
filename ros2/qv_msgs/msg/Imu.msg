# The trunk IMU.
# Trunk orientation, body → world, `[w, x, y, z]`.
float64[4] orientation_wxyz
# Angular velocity in the body frame, rad/s (gyro).
float64[3] angular_velocity_rad_s
# Specific force (acceleration minus gravity) in the body frame, m/s² (accelerometer). The simulator measures it at the trunk's reference point (its origin, not its centre of mass): the backward difference of that point's world velocity over the step, gravity taken off, rotated into the body frame, plus the scenario's bias and noise.
float64[3] linear_acceleration_mps2
