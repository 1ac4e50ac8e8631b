# Joint torques for one tick. Service `ServiceNames::command`.
qv_msgs/Header header
# A `ControlMode` as `u32`.
uint32 mode
uint32 pad
# Joint torques, N·m, contract joint order.
float64[12] torque_nm
