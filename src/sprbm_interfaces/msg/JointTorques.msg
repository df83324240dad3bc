# Generalized torques u_I on the five independent joints (theta_1, theta_11, theta_21,
# theta_31, theta_12B) from the joint controllers, before allocation (Eq. 5).
std_msgs/Header header
uint64 step
string[] names
float64[] torque
