# A square patch of terrain heights around the trunk: the planner's "perception" for the terrain complexity index. Service `ServiceNames::terrain_patch`.
qv_msgs/Header header
# World x, y of the patch centre, m.
float64[2] center_m
# Cell size, m.
float64 cell_m
# Heights, row-major, row = y index, column = x index; cell (i, j) is at `center + ((j − N/2 + 0.5) cell, (i − N/2 + 0.5) cell)`.
float64[256] height_m
