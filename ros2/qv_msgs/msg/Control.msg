# The supervisor's orders to the stack, published on every change and twice a second (a process that (re)starts gets the last one from the service's history). Service `ServiceNames::control`.
qv_msgs/Header header
# A `SystemMode` as `u32`.
uint32 mode
# The planner instance whose plans the VMC uses from tick `active_from_tick` on.
uint32 active_planner
# Tick boundary of a planner switch (0: from the start).
uint64 active_from_tick
# The planner instance used before `active_from_tick`.
uint32 previous_planner
# The VMC instance whose commands drive the robot; a hot standby computes every tick but publishes only when it is named here.
uint32 active_vmc
# The estimator instance whose estimates the planner and the VMC use; a hot standby estimates from every sensor sample but publishes only when it is named here.
uint32 active_estimator
# The stages that are down (dead, restarting): bit `1 << k` for `ProducerKind` `k` (`Control::is_down`). In lockstep nobody waits for the output of a stage that is down.
uint32 down
# This control applies to ticks from `from_tick` on; a consumer keeps the one before for older ticks (`ControlLatch`). 0: at once. In lockstep the supervisor changes the control only while the stack is held between two ticks, naming the first tick after the hold, so every consumer (a lagging standby too) applies it at the same tick.
uint64 from_tick
