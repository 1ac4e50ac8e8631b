# What the robot's hardware measures every tick. Service `ServiceNames::sensors`.
qv_msgs/Header header
qv_msgs/JointState joints
qv_msgs/Imu imu
# Contact normal force of each foot, N (foot force sensor).
float64[4] foot_force_n
