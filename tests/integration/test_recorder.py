"""The recorder against a publisher's history delivered twice."""


def test_a_stamped_message_delivered_twice_is_recorded_once(rclpy_context, tmp_path):
    """A DDS writer that matches the recorder again resends its history: the same stamped bytes
    twice on a topic are recorded once and counted; the same content at another step, and an
    unstamped message repeated (an announcement said twice), are recorded each time."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from sprbm_bringup.bag_report import read_bag
    from sprbm_bringup.recorder import RecorderNode
    from sprbm_interfaces.msg import JointTorque
    from sprbm_sim.ros import topics as T
    from sprbm_sim.ros.common import stamp_of
    rec = RecorderNode(bag_path=str(tmp_path / "bag"))
    try:
        def torque(k):
            m = JointTorque(step=k, joint="11", torque=0.5)
            m.header.stamp = stamp_of(k, 1e-3)
            return serialize_message(m)
        for k in (0, 1, 0, 1, 2):               # steps 0 and 1 sent again, as a history is
            rec._on(T.JOINT_TORQUE, torque(k))
        for _ in range(2):
            rec._on(T.FAILED_MOTORS, serialize_message(String(data="C2")))
        assert rec.duplicates == 2 and rec.diag.counts.get("duplicate dropped") == 2
    finally:
        rec.close()
        rec.destroy_node()
    msgs = read_bag(tmp_path / "bag")
    assert [m.step for m in msgs[T.JOINT_TORQUE]] == [0, 1, 2]
    assert [m.data for m in msgs[T.FAILED_MOTORS]] == ["C2", "C2"]
