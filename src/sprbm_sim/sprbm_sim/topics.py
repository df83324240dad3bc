"""Topic names and types of the node graph (ROS-free constants, shared by every node, the
recorder and the bag report). README, "The node graph", documents each one."""

NS = "/sprbm"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
ENCODERS = f"{NS}/encoders"                 # sensor_msgs/JointState: the 7 driven joints
MECHANISM = f"{NS}/mechanism_state"         # sprbm_interfaces/MechanismState: q, v
BUS_STATE = f"{NS}/bus_state"               # nav_msgs/Odometry
BUS_WRENCH = f"{NS}/bus_wrench"             # geometry_msgs/WrenchStamped (bus controller -> sim)
MOTOR_TORQUES = f"{NS}/motor_torques"       # sprbm_interfaces/MotorTorques (allocator -> sim)
JOINT_TORQUE = f"{NS}/joint_torque"         # sprbm_interfaces/JointTorque (controllers -> allocator)
FAILED_MOTORS = f"{NS}/failed_motors"       # std_msgs/String, comma-separated, transient local
READY = f"{NS}/ready"                       # std_msgs/String: a node's name once matched
PARAMS = f"{NS}/subsystem_parameters"       # sprbm_interfaces/SubsystemParameters, transient local
MARKERS = f"{NS}/markers"                   # visualization_msgs/MarkerArray


def ft(cut):
    return f"{NS}/ft/{cut}"                 # geometry_msgs/WrenchStamped, one per cut joint


def inbound(to):
    return f"{NS}/in/j{to}"                 # sprbm_interfaces/InboundRecursion (pass 1)


def outbound(to):
    return f"{NS}/out/{'bus' if to in (None, 'bus') else 'j' + to}"   # OutboundRecursion (pass 2)


def forward(to):
    return f"{NS}/fwd/j{to}"                # sprbm_interfaces/ForwardRecursion (pass 3)


JOINTS = ("1", "11", "21", "31", "12B")
CUTS = ("C1", "C2", "C3")


def all_topics():
    """(topic, type name) of every topic the graph uses, for the recorder."""
    t = [(CLOCK, "rosgraph_msgs/msg/Clock"), (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
         (ENCODERS, "sensor_msgs/msg/JointState"), (MECHANISM, "sprbm_interfaces/msg/MechanismState"),
         (BUS_STATE, "nav_msgs/msg/Odometry"), (BUS_WRENCH, "geometry_msgs/msg/WrenchStamped"),
         (MOTOR_TORQUES, "sprbm_interfaces/msg/MotorTorques"), (JOINT_TORQUE, "sprbm_interfaces/msg/JointTorque"),
         (MARKERS, "visualization_msgs/msg/MarkerArray"), (PARAMS, "sprbm_interfaces/msg/SubsystemParameters")]
    t += [(ft(c), "geometry_msgs/msg/WrenchStamped") for c in CUTS]
    t += [(inbound(j), "sprbm_interfaces/msg/InboundRecursion") for j in ("11", "21", "31", "12B")]
    t += [(outbound(j), "sprbm_interfaces/msg/OutboundRecursion") for j in ("bus", "1", "11")]
    t += [(forward(j), "sprbm_interfaces/msg/ForwardRecursion") for j in ("1", "11", "21", "31", "12B")]
    return t
