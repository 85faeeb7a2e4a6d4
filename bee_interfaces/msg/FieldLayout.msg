# The blueberry field: a grid of square cells, which cells hold flowers of which row
# and cultivar, where the hive is, and how many visits each cell should get.
# Served by field_world_node (latched topic and GetFieldLayout service). Units (REP 103): length m.
# Every per-cell array has length nx*ny, row-major: index i = iy*nx + ix, cell 0 at the
# south-west corner (x grows east, y grows north).

float64 cell_size               # side length of one square cell [m]
uint32 nx                       # number of cells along x
uint32 ny                       # number of cells along y
float64 origin_x                # x of the south-west corner of cell 0 [m]
float64 origin_y                # y of the south-west corner of cell 0 [m]
uint16[] row_of_cell            # 1-based flower row of each cell, 0 = no flowers
uint16[] cultivar_of_cell       # 1-based cultivar of each cell, 0 = none
uint32[] hive_cells             # flat indices (iy*nx + ix) of the cells covered by the hive
float64[] target_visits_per_cell  # desired number of visits per cell over the experiment [visits]
uint32 row_count                # Q, number of flower rows
float64[] row_x_left            # x of the west edge of row q (index q-1), length Q [m]
float64[] row_x_right           # x of the east edge of row q (index q-1), length Q [m]
float64 hive_x_min              # west edge of the hive region [m]
float64 hive_x_max              # east edge of the hive region [m]
float64 hive_y_min              # south edge of the hive region [m]
float64 hive_y_max              # north edge of the hive region [m]
