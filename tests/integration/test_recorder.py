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


def test_the_bag_report_tables_each_nodes_last_heartbeat(rclpy_context, tmp_path):
    """Heartbeats recorded (a fault status between them): the report's node table has each node's
    last heartbeat, its counts and, free-running, its timing columns, and a controller node's own
    computation; a fault's own status is no row."""
    from rclpy.serialization import serialize_message
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sprbm_bringup.bag_report import controller_compute, node_status, status_lines
    from sprbm_bringup.recorder import RecorderNode
    from sprbm_sim.ros import topics as T
    rec = RecorderNode(bag_path=str(tmp_path / "bag"))

    def beat(name, message, **values):
        return serialize_message(DiagnosticArray(status=[DiagnosticStatus(
            name=name, message=message, values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])]))
    try:
        rec._on(T.DIAGNOSTICS, beat("/allocator", "running", ticks=10, misses=0))
        rec._on(T.DIAGNOSTICS, beat("/allocator: stale message", "joint torque for step 3 at step 4: dropped"))
        rec._on(T.DIAGNOSTICS, beat("/allocator", "running", **{"stale message": 1, "ticks": 250, "misses": 2,
                                                                "recent_compute_p99_ms": 0.06, "compute_steps": 250,
                                                                "compute_mean_us": 40.5, "recent_compute_p50_us": 38.0,
                                                                "recent_compute_p99_us": 80.0}))
        rec._on(T.DIAGNOSTICS, beat("/simulator", "running", compute_mean_us=9.0))
    finally:
        rec.close()
        rec.destroy_node()
    st = node_status(tmp_path / "bag")
    assert set(st) == {"/allocator", "/simulator"} and st["/allocator"][1]["ticks"] == "250"
    lines = status_lines(st)
    row = next(x for x in lines if x.startswith("| /allocator"))
    assert "stale message 1" in row and "| 250 | 2 | 0.06 |" in row and "| 250 | 40.5 | 38.0 | 80.0 |" in row
    assert controller_compute(st) == {"/allocator": 40.5}           # Table IV's: the controller nodes only
    assert any(x.startswith("| /simulator | running | none |") for x in lines)
    assert len({x.count("|") for x in lines if x.startswith("|")}) == 1           # one column count
    plain = status_lines({"/simulator": ("running", {})})
    assert plain[-1] == "| /simulator | running | none |" and plain[-2] == "|---|---|---|"


def test_a_nodes_compute_clock_leaves_its_messages_out_and_sums_a_step():
    """ComputeClock (the heartbeat's and Table IV's figure, the thread's CPU time): a call whose
    emit computes 30 ms and which computes nothing else counts under 5 ms; a step's two calls of
    10 ms of computation each count as one 20 ms step (lockstep), and a 50 ms sleep in a call
    adds nothing; a tick counts only when it stepped (not None)."""
    import time
    from sprbm_sim.ros.common import ComputeClock

    def busy(s):
        t = time.thread_time()
        while time.thread_time() - t < s:
            pass
    c = ComputeClock()
    c.run(lambda inp, emit: emit(), None, lambda: busy(0.03), k=0)
    c.run(lambda inp, emit: busy(0.01), None, None, k=1)
    c.run(lambda inp, emit: (busy(0.01), time.sleep(0.05)), None, None, k=1)
    s = c.summary()
    assert s["compute_steps"] == 2 and c.totals[0] < 5e-3 and 19e3 <= s["compute_max_us"] < 40e3, s
    t = ComputeClock()
    t.run(lambda inp, emit: None, None, None)
    t.run(lambda inp, emit: 0, None, None)
    assert len(t.totals) == 1 and t.recent()["compute_steps"] == 1
