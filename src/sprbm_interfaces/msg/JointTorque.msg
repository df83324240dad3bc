# A joint controller's torque for one step: u = torque + u_C * torque_per_uc for the motor joints
# #1, #11, #21, #31 under the bus-rooted recursion (rft, rpd); for #12B, torque is u_C itself.
# Under the Eq. (5) allocation (dft, cft) torque is the independent-joint torque u_I and
# torque_per_uc is 0. Paper: "control torques".
std_msgs/Header header
uint64 step
string joint                 # "1", "11", "21", "31" or "12B"
float64 torque
float64 torque_per_uc
