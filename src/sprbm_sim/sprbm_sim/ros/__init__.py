"""The simulator's ROS 2 side, and what every node of the graph shares: the only modules of
sprbm_sim that import rclpy or message packages (the physics around them import none; a test
holds them to it). simulator.py is the node; common.py the QoS, declared parameters,
diagnostics, readiness and the one step synchronisation (StepInputs); topics.py the topic names;
robot_state.py /joint_states, /tf and robot_description; markers.py the sketch; cdr.py raw
message reads and writes; intra_process.py the composed graph's in-process delivery.

No compiled kernel lives here: the kernel cache's key leaves these files out (sprbm_sim/_jit.py),
so a change to a node does not recompile the plant."""
