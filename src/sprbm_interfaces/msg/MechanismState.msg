# The plant's whole exact state at one control step: the ground truth, for the recorder, the
# markers, the reports and the centralized controller. The decentralized controllers never read
# it: each gets its own subsystem's sensors (SubsystemSensors) and the bus's navigation state.
std_msgs/Header header
uint64 step
float64[] q                  # 29 configuration coordinates (docs/model.md, "Coordinates")
float64[] v                  # 25 generalized speeds, Eqs. (1)-(2)
