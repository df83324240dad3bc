# One subsystem's own geometry and mass parameters (the nominal model the controller uses),
# published once by its controller, transient-local QoS. A joint core is built from exactly
# this (sprbm_sim.subsystem.SubsystemModel). Paper: "geometry and mass parameters".
std_msgs/Header header
string joint                 # the independent joint at its top ("11"), or "bus"
bool actuated                # a motor sits on that joint (false for #12B: the C motors move it)
string parent_joint          # the subsystem it hangs from ("" = the bus; "" for the bus itself)
string parent_body           # the parent's link it hangs from
string[] bodies              # its links, parents before children
string[] joint_names         # each link's inboard joint ("#11", "#12", "S1")
uint8[] joint_type           # 0 free (the bus), 1 revolute, 2 spherical
int32[] parent               # each link's parent: 0 = parent_body, k = bodies[k-1]
float64[] axis               # 3 per link: the revolute axis in its joint frame (0 otherwise)
float64[] origin             # 12 per link: its joint frame in the parent link's frame, rotation
                             # (9, row-major) then position (3)
float64[] mass               # kg, one per link
float64[] com                # 3 per link, link frame
float64[] inertia            # 9 per link, about the centre of mass, link frame
string[] children            # the subsystems hanging from its links
int32[] child_attach         # for each child: the link it hangs from, 1-based index into bodies
string[] cuts                # the cut joints at its links ("C1")
bool[] cut_side_a            # its link is side a of the cut (the F/T sensor's frame)
int32[] cut_body             # 1-based index into bodies
float64[] cut_origin         # 12 per cut: the cut frame on its link, rotation (9) then position (3)
float64[] cut_axis           # 3 per cut: the joint axis in the cut frame
bool[] cut_motor             # a C motor drives the cut joint
