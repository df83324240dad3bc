# The capture's contact at one control step, from the simulator's contact model (sprbm_sim.contact):
# ground truth for the recorder, the markers and the reports. No controller reads it: each estimates
# the contact on its own joint from its own sensors (docs/control-design.md, "Contact estimation").
std_msgs/Header header
uint64 step
string[] body                # each capsule's link
float64[] depth              # its overlap with the target, m (> 0: touching)
float64[] point              # 3 per capsule: the contact point, world frame, m
float64[] force              # 3 per capsule: its force on the target, world frame, N
float64[] generalized_force  # the robot's generalized contact force J^T f_c (docs/model.md, "Coordinates")
