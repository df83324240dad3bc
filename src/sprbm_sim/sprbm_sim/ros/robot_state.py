"""The robot for ROS 2's tools, published by the simulator (docs/model.md, "URDF export"):
robot_description (the URDF of sprbm_sim.urdf, latched, and the simulator's read-only parameter
of the same name, as robot_state_publisher offers it), /tf_static (each cut's two frames, once,
latched) and, every step, /joint_states (sensor_msgs/JointState: every URDF joint that moves, a
spherical joint as its three axes) and /tf (world -> bus and every URDF joint). RViz's RobotModel
and TF displays and Foxglove's 3D panel show the mechanism from these alone; frame_prefix puts a
prefix on every frame (two robots in one TF tree), as robot_state_publisher's parameter does.
"""
from __future__ import annotations

import numpy as np

from . import cdr
from . import topics as T
from .. import urdf


def _set_transform(ts, t, quat):
    tr, ro = ts.transform.translation, ts.transform.rotation
    tr.x, tr.y, tr.z = (float(x) for x in t)
    ro.w, ro.x, ro.y, ro.z = (float(x) for x in quat)


class RobotStatePublisher:
    """The simulator's share of the robot's standard topics (module docstring)."""

    def __init__(self, node, model, frame_prefix=""):
        from geometry_msgs.msg import TransformStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage
        from rcl_interfaces.msg import ParameterDescriptor
        from .common import LATCHED_QOS, data_publisher, wanted
        self.prefix, self.wanted = frame_prefix, wanted
        self.description = urdf.to_urdf(model)
        if not node.has_parameter("robot_description"):     # (a managed node configured again: declared)
            node.declare_parameter("robot_description", self.description, ParameterDescriptor(
                description="the URDF of the model's spanning tree (sprbm-sim export --urdf)", read_only=True))
        self.pub_description = node.create_publisher(String, T.ROBOT_DESCRIPTION, LATCHED_QOS)
        self.pub_description.publish(String(data=self.description))
        self.pub_static = node.create_publisher(TFMessage, T.TF_STATIC, LATCHED_QOS)
        static = TFMessage()
        for parent, child, t, quat in urdf.static_transforms(model):
            ts = TransformStamped()
            ts.header.frame_id, ts.child_frame_id = self.prefix + parent, self.prefix + child
            _set_transform(ts, t, quat)
            static.transforms.append(ts)
        self.pub_static.publish(static)
        self.pub_joints = data_publisher(node, JointState, T.JOINT_STATES)
        self.pub_tf = data_publisher(node, TFMessage, T.TF)
        # the per-step messages, written once and rewritten in place (cdr.Patched): ~0.14 ms a
        # step for both, where building them as message objects took ~0.8 ms
        self.tree = urdf.TreeState(model)
        self.joints = cdr.joint_state(self.tree.names)
        self.tf = cdr.tf_message([(parent if parent == "world" else self.prefix + parent, self.prefix + child)
                                  for parent, child in self.tree.frames])

    def publish(self, q, v, stamp):
        """Step's /joint_states and /tf at (q, v), stamped `stamp`."""
        pos = self.tree.positions(q)
        if self.wanted(self.pub_joints):
            vel = self.tree.velocities(q, v, pos)
            self.pub_joints.publish(self.joints.fill(stamp.sec, stamp.nanosec, np.concatenate([pos, vel])))
        if self.wanted(self.pub_tf):
            t, quat = self.tree.transforms(q, pos)
            values = np.concatenate([t, quat[:, 1:], quat[:, :1]], axis=1)       # TF: x y z w
            self.pub_tf.publish(self.tf.fill(stamp.sec, stamp.nanosec, values.ravel()))
