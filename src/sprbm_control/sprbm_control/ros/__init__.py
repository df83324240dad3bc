"""The controllers' nodes (nodes.py): the only module of sprbm_control that imports rclpy. No
compiled kernel lives here (the kernel cache's key leaves it out: sprbm_sim/_jit.py)."""
