# Pass 3, root -> end: the predicted acceleration of the receiver's attach body, affine in the
# common C-motor torque u_C: a = accel + u_C accel_per_uc. Paper: "relative motion states".
std_msgs/Header header
uint64 step
string from_joint            # "bus", "1" or "11"
string to_joint
float64[6] accel             # [angular; linear], the attach body's frame
float64[6] accel_per_uc
