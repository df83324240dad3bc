# The whole mechanism's state at one control step, as the controllers get it (Section II-B):
# the driven joints measured by encoders, the other joints computed from them by kinematics
# (the closure), the bus pose and twist from its navigation sensors.
std_msgs/Header header
uint64 step
float64[] q                  # 29 configuration coordinates (README, "Coordinates")
float64[] v                  # 25 generalized speeds, Eqs. (1)-(2)
