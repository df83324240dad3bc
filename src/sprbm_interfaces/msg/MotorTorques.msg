# The seven motor torques u_M of Eq. (5), after allocation, for one control step.
std_msgs/Header header       # stamp: simulation time of the step the torques are for
uint64 step                  # control-step index k
string[] names               # motor names, in order: 1, 11, 21, 31, C1, C2, C3
float64[] torque             # N m, positive in the direction of the joint angle
string[] failed              # motors treated as failed by the allocator (torque 0)
