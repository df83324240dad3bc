# Pass 2, end -> root: the sender's subtree as seen from the body it hangs from (Eq. 25).
# Paper: "geometry and mass parameters" (articulated inertia) and "control torques" (inside
# f_tx: a controlled joint's commanded acceleration, Eq. 40, enters through I_1 Gamma_T q_cmd).
std_msgs/Header header
uint64 step
string from_joint            # "12B", "11", "21", "31" or "1"
string to_joint              # "11", "1" or "bus"
float64[36] i_1              # r~° I_1 r~°^T, row-major 6x6, the attach body's frame
float64[6] f_tx              # r~° F_TX (the part independent of the C-motor torque u_C)
float64[6] f_tx_per_uc       # d(r~° F_TX)/d u_C
