# Joint state as measured by the encoders, in contract joint order.
# Joint angles, rad (zero: the robot description's zero pose).
float64[12] position_rad
# Joint velocities, rad/s.
float64[12] velocity_rad_s
# Torque applied during the step that ended at this tick, N·m.
float64[12] torque_nm
