# The upper controller's plan, latched by the VMC. Service `ServiceNames::plan`.
qv_msgs/Header header
# A `Gait` as `u32`.
uint32 gait
uint32 pad
# Desired forward velocity in the heading frame, m/s.
float64 forward_mps
# Desired lateral velocity in the heading frame, m/s.
float64 lateral_mps
# Desired yaw rate, rad/s.
float64 yaw_rate_rad_s
# Desired trunk height above the terrain, m.
float64 height_m
# Swing foot lift height, m.
float64 step_height_m
# Stance duration of one leg pair, s.
float64 stance_s
# Swing duration of one leg pair, s.
float64 swing_s
# How long after its sim time this plan may be used before it is stale, s.
float64 valid_for_s
# 1: `yaw_rad` is the desired heading (path following); 0: integrate `yaw_rate_rad_s`.
uint32 yaw_absolute
# 1: exploratory swing, eq. (27) — end the swing on early touchdown.
uint32 exploratory
# Desired heading, rad (with `yaw_absolute`).
float64 yaw_rad
# Foothold offset of the attitude adjustment, eq. (28)–(29), heading frame (x, y), m.
float64[2] foothold_offset_m
# Slope feed-forward proportions of eq. (30), k_Fx, k_Fy ∈ [0, 1].
float64 k_fx
float64 k_fy
# Descent speed after a late touchdown, eq. (27), m/s.
float64 k_sw_mps
# Terrain complexity index of eq. (32) behind this plan, m.
float64 s_tci_m
# Planned speed of eq. (31), m/s.
float64 planned_speed_mps
