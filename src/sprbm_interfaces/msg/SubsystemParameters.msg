# Geometry and mass parameters of one subsystem (published once, transient-local QoS).
std_msgs/Header header
string joint                 # the independent joint this subsystem controls
string[] bodies              # links it carries
float64[] mass               # kg, nominal (controller's model)
float64[] com                # 3 per body, body frame
float64[] inertia            # 9 per body, about the centre of mass, body frame
