# What the robot's hardware measures every tick. Service `ServiceNames::sensors`.
qv/Header header
qv/JointState joints
qv/Imu imu
# Contact normal force of each foot, N (foot force sensor).
float64[4] foot_force_n
