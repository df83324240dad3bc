# What the sensors on one subsystem's own links read at control step `step` (docs/decentralized.md).
# Published by the simulator to that subsystem's joint controller only. Paper: the measured
# "relative motion states at the joints" and the F/T readings at the cut joints.
std_msgs/Header header
uint64 step
string subsystem                 # "1", "11", "21", "31" or "12B"
sensor_msgs/JointState joints    # its revolute joints ("#11", "#12": angle, rate), then the
                                 # C-motor encoders of its cut joints ("C1": cut angle, its rate)
string[] spherical               # its spherical joints ("S1")
float64[] orientation            # 4 per spherical joint: unit quaternion [w, x, y, z] of the
                                 # child link relative to its parent link
float64[] angular_velocity       # 3 per spherical joint: child relative to parent, child frame
string[] ft_sensors              # the cut joints whose six-axis F/T sensors it reads ("C1")
float64[] ft                     # 6 per sensor: [moment; force] that side a exerts on side b,
                                 # in side a's cut frame
