"""The graph's nodes as managed (lifecycle) nodes: driven through their states by a manager over
lifecycle_msgs' services, as `ros2 lifecycle set` or ros2_control's controller_manager would."""
import time

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario


class Manager:
    """A lifecycle manager: each node's change_state and get_state services, called from one
    executor that spins every node."""

    def __init__(self, ex, names):
        import rclpy
        from lifecycle_msgs.srv import ChangeState, GetState
        self.ex, self.node = ex, rclpy.create_node("lifecycle_manager")
        ex.add_node(self.node)
        self.change = {n: self.node.create_client(ChangeState, f"/{n}/change_state") for n in names}
        self.get = {n: self.node.create_client(GetState, f"/{n}/get_state") for n in names}
        for c in list(self.change.values()) + list(self.get.values()):
            t0 = time.monotonic()
            while not c.service_is_ready():
                ex.spin_once(timeout_sec=0.05)
                assert time.monotonic() - t0 < 20, f"no service {c.srv_name}"

    def _call(self, client, req):
        fut = client.call_async(req)
        t0 = time.monotonic()
        while not fut.done():
            self.ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() - t0 < 60, f"{client.srv_name}: no answer"
        return fut.result()

    def state(self, name):
        from lifecycle_msgs.srv import GetState
        return self._call(self.get[name], GetState.Request()).current_state.label

    def set(self, name, transition):
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        tid = getattr(Transition, f"TRANSITION_{transition.upper()}")
        return self._call(self.change[name], ChangeState.Request(transition=Transition(id=tid))).success

    def spin_for(self, seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.05)


def test_managed_nodes_run_the_graph_through_their_states(rclpy_context):
    """autostart:=false: every node waits unconfigured; configured, the graph does not start; a
    node cleaned up and configured again is whole; the simulator starts only once every node is
    active (the handshake: a node says ready once active and matched), and the run then equals
    the offline one to 1e-9; a deactivated node's inputs are not let through."""
    from rclpy.experimental import EventsExecutor
    from sprbm_bringup.composed import build_nodes
    sim, nodes = build_nodes("rft", duration=0.3, intra_process=False, autostart=False)
    ex = EventsExecutor()
    for n in [sim] + nodes:
        ex.add_node(n)
    names = [n.get_name() for n in [sim] + nodes]
    try:
        m = Manager(ex, names)
        assert {m.state(n) for n in names} == {"unconfigured"}
        assert all(n.ports is None for n in [sim] + nodes)
        for n in names:
            assert m.set(n, "configure"), n
        assert {m.state(n) for n in names} == {"inactive"}
        jc = next(n for n in nodes if n.get_name().startswith("joint_controller_"))
        made = len(list(jc.publishers)), len(list(jc.subscriptions))
        assert m.set(jc.get_name(), "cleanup") and m.state(jc.get_name()) == "unconfigured"
        assert len(list(jc.publishers)) < made[0] and jc.ports is None
        assert m.set(jc.get_name(), "configure") and m.state(jc.get_name()) == "inactive"
        assert (len(list(jc.publishers)), len(list(jc.subscriptions))) == made
        for t in ("cleanup", "configure"):     # the simulator too (its robot_description stays declared)
            assert m.set("simulator", t), t
        assert m.state("simulator") == "inactive" and sim.ports is not None
        assert m.set("simulator", "activate")
        for n in nodes:
            if n is not jc:
                assert m.set(n.get_name(), "activate")
        m.spin_for(2.0)
        assert not sim.started and jc.get_name() not in sim.ready_nodes
        assert {n.get_name() for n in nodes if n is not jc} <= sim.ready_nodes
        assert m.set(jc.get_name(), "activate") and m.state(jc.get_name()) == "active"
        t0 = time.monotonic()
        while not sim.finished:
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() - t0 < 120, f"the run did not end (step {sim.k})"
        assert sim.exit_code == 0 and sim.diag.counts.get("command timeout", 0) == 0
        off = run("rft", Scenario(duration=0.3), ss.load_model())
        u = np.array([h[1] for h in sim.history])
        assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
        assert m.set(jc.get_name(), "deactivate") and m.state(jc.get_name()) == "inactive"
        before = jc.ports.step.k
        jc.ports.inputs[0].callback(None)       # an inactive node drops its input before reading it
        assert jc.ports.step.k == before
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in [sim] + nodes:
            n.destroy_node()


def test_a_configure_that_fails_says_why_and_stays_unconfigured(rclpy_context):
    """A bad parameter under a manager: configure fails, the node stays unconfigured and keeps no
    half-built entity; with autostart the constructor raises it (a process exits with status 2)."""
    from rclpy.lifecycle import TransitionCallbackReturn
    from sprbm_control.ros.nodes import JointControllerNode
    from sprbm_sim.ros.common import ParameterError
    n = JointControllerNode(name="joint_controller_x", joint="no_such_joint", autostart=False)
    try:
        bare = len(list(n.publishers)), len(list(n.subscriptions)), len(list(n.timers))
        assert n.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert isinstance(n.configure_error, ParameterError) and "no_such_joint" in str(n.configure_error)
        assert (len(list(n.publishers)), len(list(n.subscriptions)), len(list(n.timers))) == bare
        assert n._state_machine.current_state[1] == "unconfigured"
    finally:
        n.destroy_node()
    with pytest.raises(ParameterError, match="no_such_joint"):
        JointControllerNode(name="joint_controller_y", joint="no_such_joint")


def test_no_node_registers_a_qos_event_callback(rclpy_context, tmp_path):
    """Under the EventsExecutor every registered QoS-status event is a path into the pinned
    rmw_fastrtps's lock-order deadlock (ManagedNode's QuietEvents): none of the graph's
    publishers and subscriptions (the recorder's too) has one, rclpy's own (/parameter_events,
    /clock) included; a
    plain rclpy node has rclpy's two defaults on each, which is what this removes."""
    import rclpy
    from sprbm_bringup.composed import build_nodes
    sim, nodes = build_nodes("rft", duration=0.1, bag=str(tmp_path / "bag"), use_sim_time=True)
    plain = rclpy.create_node("plain")
    try:
        from std_msgs.msg import String
        assert len(plain.create_publisher(String, "x", 1).event_handlers) == 2
        entities = [e for n in [sim] + nodes for e in list(n.publishers) + list(n.subscriptions)]
        names = {e.topic_name for e in entities}
        assert len(entities) > 40 and "/parameter_events" in names and "/clock" in names
        assert [e.topic_name for e in entities if e.event_handlers] == []
    finally:
        for n in [sim, plain] + nodes:
            n.destroy_node()
