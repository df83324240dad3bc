"""Topic names and types of the node graph (ROS-free, shared by every node, the recorder and the
bag report). README, "The node graph", and docs/decentralized.md document each one.

The robot's topics are relative, so that the node's namespace moves them (`__ns:=/r1` gives
/r1/mechanism_state: two robots share a domain) and remapping works as in any ROS 2 node. The four
of ROS 2's conventions stay global, as their tools expect them: /clock (rclpy's time source reads
it; start_graph.sh --namespace remaps it into the robot's namespace, a simulator per robot), /tf
and /tf_static (one TF tree; the simulator's frame_prefix parameter keeps two robots' frames
apart, as robot_state_publisher's does) and /diagnostics. joint_states and robot_description are
relative, as robot_state_publisher names them.
"""
from __future__ import annotations

from sprbm_sim.scenario import TARGET_SETTINGS

CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
MECHANISM = "mechanism_state"               # sprbm_interfaces/MechanismState: the plant's whole q, v
                                            # (ground truth: recorder, markers, reports, the centralized node)
BUS_STATE = "bus_state"                     # nav_msgs/Odometry: the bus's navigation sensors
BUS_WRENCH = "bus_wrench"                   # geometry_msgs/WrenchStamped (bus controller -> sim)
MOTOR_TORQUES = "motor_torques"             # sprbm_interfaces/MotorTorques (allocator -> sim)
JOINT_TORQUE = "joint_torque"               # sprbm_interfaces/JointTorque (controllers -> allocator)
MOTOR_MAP = "motor_map"                     # sprbm_interfaces/MotorMap (centralized controller -> allocator)
FAILED_MOTORS = "failed_motors"             # std_msgs/String, comma-separated, transient local
READY = "ready"                             # std_msgs/String: a node's name once matched
GRAPH = "graph_nodes"                       # std_msgs/String, transient local: the allocator's list of the
                                            # controller's nodes (sprbm_control/graph.py), for the simulator
PARAMS = "subsystem_parameters"             # sprbm_interfaces/SubsystemParameters, transient local
MARKERS = "markers"                         # visualization_msgs/MarkerArray
# a capture's (stage 3, or a capture file): the target and the contact, ground truth
TARGET_STATE = "target_state"               # nav_msgs/Odometry: the target's pose, twist in its own frame
CONTACT = "contact_state"                   # sprbm_interfaces/ContactState: each capsule's contact
# the robot for ROS 2's tools (robot_state.py): the names robot_state_publisher and RViz use
JOINT_STATES = "joint_states"               # sensor_msgs/JointState, every URDF joint that moves
TF = "/tf"                                  # tf2_msgs/TFMessage: world -> bus -> every body
TF_STATIC = "/tf_static"                    # tf2_msgs/TFMessage, transient local: the cut frames
ROBOT_DESCRIPTION = "robot_description"     # std_msgs/String, transient local: the URDF
LATCHED = (FAILED_MOTORS, READY, GRAPH, PARAMS, TF_STATIC, ROBOT_DESCRIPTION)   # transient local, sent once
# The parameters every node of the graph takes (the parameter file's /** section): a node that
# does not use one of them ignores it (sprbm_sim.ros.common.unknown_parameters); any other name a node
# does not declare ends it
SHARED_PARAMETERS = ("dt", "duration", "model_file", "law", "record", "failed_motors", "gains_file", "mass_ratio",
                     "realtime", "tick_log", "autostart", "use_sim_time", "stages", "t_track", "capture") + tuple(TARGET_SETTINGS)
GLOBAL = (CLOCK, DIAGNOSTICS, TF, TF_STATIC)


def resolve(name, namespace="/"):
    """The fully qualified topic of a graph name in a namespace (no remapping)."""
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name


def graph_name(topic, namespace):
    """The graph's name (this module's) of a fully qualified topic recorded in `namespace`:
    resolve's inverse, which also maps a global topic remapped into the namespace (/r1/clock,
    start_graph.sh --namespace) back to its global name."""
    prefix = namespace.rstrip("/") + "/"
    if topic in GLOBAL or not topic.startswith(prefix):
        return topic
    rel = topic[len(prefix):]
    return "/" + rel if "/" + rel in GLOBAL else rel


def namespace_of(topics):
    """The robot's namespace in a recording: that of its mechanism_state topic ("/" if none)."""
    for t in topics:
        if t == "/" + MECHANISM or t.endswith("/" + MECHANISM):
            return t[:-len(MECHANISM)].rstrip("/") or "/"
    return "/"


def sensors(joint):
    return f"j{joint}/sensors"         # sprbm_interfaces/SubsystemSensors: one subsystem's own sensors


def inbound(to):
    return f"in/j{to}"                 # sprbm_interfaces/InboundRecursion (pass 1)


def outbound(to):
    from ..topology import BUS
    return f"out/{BUS if to in (None, BUS) else 'j' + to}"     # OutboundRecursion (pass 2)


def forward(to):
    return f"fwd/j{to}"                # sprbm_interfaces/ForwardRecursion (pass 3)


def all_topics(model):
    """(topic, type name) of every topic the graph of `model` uses, for the recorder."""
    from ..topology import BUS, topology
    topo = topology(model)
    t = [(CLOCK, "rosgraph_msgs/msg/Clock"), (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
         (MECHANISM, "sprbm_interfaces/msg/MechanismState"), (BUS_STATE, "nav_msgs/msg/Odometry"),
         (BUS_WRENCH, "geometry_msgs/msg/WrenchStamped"), (MOTOR_TORQUES, "sprbm_interfaces/msg/MotorTorques"),
         (JOINT_TORQUE, "sprbm_interfaces/msg/JointTorque"), (MOTOR_MAP, "sprbm_interfaces/msg/MotorMap"),
         (MARKERS, "visualization_msgs/msg/MarkerArray"), (PARAMS, "sprbm_interfaces/msg/SubsystemParameters"),
         (JOINT_STATES, "sensor_msgs/msg/JointState"), (TF, "tf2_msgs/msg/TFMessage"),
         (TF_STATIC, "tf2_msgs/msg/TFMessage"), (ROBOT_DESCRIPTION, "std_msgs/msg/String"),
         (GRAPH, "std_msgs/msg/String"), (TARGET_STATE, "nav_msgs/msg/Odometry"),
         (CONTACT, "sprbm_interfaces/msg/ContactState")]
    t += [(sensors(j), "sprbm_interfaces/msg/SubsystemSensors") for j in topo.joints]
    t += [(inbound(j), "sprbm_interfaces/msg/InboundRecursion") for j in topo.joints if topo.parent[j] != BUS]
    t += [(outbound(p), "sprbm_interfaces/msg/OutboundRecursion") for p in (BUS,) + topo.joints if topo.children[p]]
    t += [(forward(j), "sprbm_interfaces/msg/ForwardRecursion") for j in topo.joints]
    return t
