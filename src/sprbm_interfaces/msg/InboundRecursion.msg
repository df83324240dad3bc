# Pass 1, root -> end: the motion of the sender's body that the receiver hangs from.
# Paper: "relative motion states at the joints" (communicated information).
std_msgs/Header header       # stamp: simulation time of control step `step`
uint64 step                  # control-step index k
string from_joint            # "bus", "1" or "11"
string to_joint              # "1", "11", "21", "31" or "12B"
float64[6] twist             # V of the attach body, [omega; v], its own frame (Eq. 8)
float64[6] accel_nonlinear   # V_t of the attach body (Eq. 13), same frame
