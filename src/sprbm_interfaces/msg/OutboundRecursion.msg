# End -> root message of one control step (Eq. 25): what a subsystem hands to its inboard
# neighbour. Paper: "geometry and mass parameters" (articulated inertia) and "control torques".
std_msgs/Header header
uint64 step
string from_joint            # e.g. "12B"
string to_joint              # e.g. "11"
float64[36] i_1              # articulated inertia I_1 of the sender's subtree, row-major 6x6,
                             # at the sender's joint, parent-side coordinates (r~° I_1 r~°^T)
float64[6] f_tx              # articulated nonlinear wrench F_TX carried inward, same frame
float64 torque               # the sender's own control torque u (already inside f_tx)
