"""Topic names and types of the node graph (ROS-free, shared by every node, the recorder and the
bag report). README, "The node graph", and docs/decentralized.md document each one."""
from __future__ import annotations

NS = "/sprbm"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
MECHANISM = f"{NS}/mechanism_state"         # sprbm_interfaces/MechanismState: the plant's whole q, v
                                            # (ground truth: recorder, markers, reports, the centralized node)
BUS_STATE = f"{NS}/bus_state"               # nav_msgs/Odometry: the bus's navigation sensors
BUS_WRENCH = f"{NS}/bus_wrench"             # geometry_msgs/WrenchStamped (bus controller -> sim)
MOTOR_TORQUES = f"{NS}/motor_torques"       # sprbm_interfaces/MotorTorques (allocator -> sim)
JOINT_TORQUE = f"{NS}/joint_torque"         # sprbm_interfaces/JointTorque (controllers -> allocator)
MOTOR_MAP = f"{NS}/motor_map"               # sprbm_interfaces/MotorMap (centralized controller -> allocator)
FAILED_MOTORS = f"{NS}/failed_motors"       # std_msgs/String, comma-separated, transient local
READY = f"{NS}/ready"                       # std_msgs/String: a node's name once matched
PARAMS = f"{NS}/subsystem_parameters"       # sprbm_interfaces/SubsystemParameters, transient local
MARKERS = f"{NS}/markers"                   # visualization_msgs/MarkerArray
# the robot for ROS 2's tools (robot_state.py): the names robot_state_publisher and RViz use
JOINT_STATES = "/joint_states"              # sensor_msgs/JointState, every URDF joint that moves
TF = "/tf"                                  # tf2_msgs/TFMessage: world -> bus -> every body
TF_STATIC = "/tf_static"                    # tf2_msgs/TFMessage, transient local: the cut frames
ROBOT_DESCRIPTION = "/robot_description"    # std_msgs/String, transient local: the URDF
LATCHED = (FAILED_MOTORS, READY, PARAMS, TF_STATIC, ROBOT_DESCRIPTION)   # transient local, sent once


def sensors(joint):
    return f"{NS}/j{joint}/sensors"         # sprbm_interfaces/SubsystemSensors: one subsystem's own sensors


def inbound(to):
    return f"{NS}/in/j{to}"                 # sprbm_interfaces/InboundRecursion (pass 1)


def outbound(to):
    from .topology import BUS
    return f"{NS}/out/{BUS if to in (None, BUS) else 'j' + to}"     # OutboundRecursion (pass 2)


def forward(to):
    return f"{NS}/fwd/j{to}"                # sprbm_interfaces/ForwardRecursion (pass 3)


def all_topics(model):
    """(topic, type name) of every topic the graph of `model` uses, for the recorder."""
    from .topology import BUS, topology
    topo = topology(model)
    t = [(CLOCK, "rosgraph_msgs/msg/Clock"), (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
         (MECHANISM, "sprbm_interfaces/msg/MechanismState"), (BUS_STATE, "nav_msgs/msg/Odometry"),
         (BUS_WRENCH, "geometry_msgs/msg/WrenchStamped"), (MOTOR_TORQUES, "sprbm_interfaces/msg/MotorTorques"),
         (JOINT_TORQUE, "sprbm_interfaces/msg/JointTorque"), (MOTOR_MAP, "sprbm_interfaces/msg/MotorMap"),
         (MARKERS, "visualization_msgs/msg/MarkerArray"), (PARAMS, "sprbm_interfaces/msg/SubsystemParameters"),
         (JOINT_STATES, "sensor_msgs/msg/JointState"), (TF, "tf2_msgs/msg/TFMessage"),
         (TF_STATIC, "tf2_msgs/msg/TFMessage"), (ROBOT_DESCRIPTION, "std_msgs/msg/String")]
    t += [(sensors(j), "sprbm_interfaces/msg/SubsystemSensors") for j in topo.joints]
    t += [(inbound(j), "sprbm_interfaces/msg/InboundRecursion") for j in topo.joints if topo.parent[j] != BUS]
    t += [(outbound(p), "sprbm_interfaces/msg/OutboundRecursion") for p in (BUS,) + topo.joints if topo.children[p]]
    t += [(forward(j), "sprbm_interfaces/msg/ForwardRecursion") for j in topo.joints]
    return t
