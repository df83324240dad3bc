# Root -> end message of one control step (the coupling pass, Eq. 28): the desired motion of
# the sender's outboard body, so that the receiver can form its coupling term q_d^rd.
# Paper: "relative motion states at the joints" (communicated information).
std_msgs/Header header
uint64 step
string from_joint            # e.g. "1"
string to_joint              # e.g. "11"
float64[6] vdot0_desired     # desired linear-part acceleration V_0 of the sender's body at the
                             # receiver's joint, [angular; linear], receiver's joint frame
float64[6] twist             # measured twist V of that body, same frame
