"""The controllers' nodes (nodes.py): the only module of sprbm_control that is ROS node code (its
rclpy comes through sprbm_sim.ros.common). No compiled kernel lives here (the kernel cache's key
leaves it out: sprbm_sim/_jit.py)."""
