# The centralized controller's G_IM of Eq. (5) at control step `step` (rows: independent joints,
# columns: motors of u_M), for the allocator's u_M = G_IM^+ u_I. Only the centralized CFT node,
# which reads the whole state, publishes it.
std_msgs/Header header
uint64 step
uint32 rows
uint32 cols
float64[] matrix             # row-major, rows x cols
