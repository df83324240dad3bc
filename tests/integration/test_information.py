"""What each node of the graph knows (docs/decentralized.md): its subscriptions read by
introspection against the allowed sets, the ground truth corrupted without effect on the
decentralized controllers, and no joint process holding the whole model."""
import time

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario
from sprbm_sim.ros import topics as T

S = ""                  # the namespace the graph runs in (start_graph.sh without --namespace)

# The allowed subscriptions of every node, per controller: its own sensor topic, the bus's
# navigation state where the law uses it, its neighbours' pass topics and the announcements.
ALLOWED = {
    "rft": {
        "joint_controller_1": {f"{S}/j1/sensors", f"{S}/bus_state", f"{S}/out/j1", f"{S}/fwd/j1"},
        "joint_controller_11": {f"{S}/j11/sensors", f"{S}/in/j11", f"{S}/out/j11", f"{S}/fwd/j11", f"{S}/failed_motors"},
        "joint_controller_21": {f"{S}/j21/sensors", f"{S}/in/j21", f"{S}/fwd/j21", f"{S}/failed_motors"},
        "joint_controller_31": {f"{S}/j31/sensors", f"{S}/in/j31", f"{S}/fwd/j31", f"{S}/failed_motors"},
        "joint_controller_12B": {f"{S}/j12B/sensors", f"{S}/in/j12B", f"{S}/fwd/j12B", f"{S}/failed_motors"},
        "bus_controller": {f"{S}/bus_state", f"{S}/out/bus"},
        "allocator": {f"{S}/joint_torque"},
        "simulator": {f"{S}/motor_torques", f"{S}/bus_wrench", f"{S}/ready", f"{S}/graph_nodes"},
    },
    "dft": {
        **{f"joint_controller_{j}": {f"{S}/j{j}/sensors"} for j in ("1", "11", "21", "31", "12B")},
        "bus_controller": {f"{S}/bus_state"},
        "allocator": {f"{S}/joint_torque"},
        "simulator": {f"{S}/motor_torques", f"{S}/bus_wrench", f"{S}/ready", f"{S}/graph_nodes"},
    },
    "cft": {
        # the one node that may read the ground truth, and says so; the fair cft also reads this
        # step's bus wrench (what rft's bus root has)
        "centralized_controller": {f"{S}/mechanism_state", f"{S}/bus_wrench"},
        "bus_controller": {f"{S}/bus_state"},
        "allocator": {f"{S}/joint_torque", f"{S}/motor_map"},
        "simulator": {f"{S}/motor_torques", f"{S}/bus_wrench", f"{S}/ready", f"{S}/graph_nodes"},
    },
}


def _subscriptions(observer, spin, names, want, limit=60.0):
    """Each node's subscribed topics as the graph shows them, once they match `want` (discovery
    takes a few seconds) or at the time limit."""
    seen = {}
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        spin()
        try:
            seen = {n: {t for t, _ in observer.get_subscriber_names_and_types_by_node(n, "/")} for n in names}
        except Exception:                       # a node not discovered yet
            continue
        if seen == want:
            break
    return seen


def _check(seen, law):
    want = ALLOWED[law]
    assert seen == want
    readers = [n for n, topics in seen.items() if T.resolve(T.MECHANISM) in topics]
    assert readers == (["centralized_controller"] if law == "cft" else [])


@pytest.mark.alone
def test_information_audit_multiprocess(paired_graph_run):
    """rft, multi-process (the main job's graph, --placement paired, the run that test_graph's bag
    test reads; subscriptions are a node's whatever process holds it): every node's
    subscriptions, all it subscribed over the run, are exactly its allowed set; no controller
    reads the ground truth."""
    assert paired_graph_run["returncode"] == 0, paired_graph_run["output"]
    seen = paired_graph_run["seen"]
    _check({n: seen.get(n, set()) for n in ALLOWED["rft"]}, "rft")


@pytest.mark.parametrize("law", ["dft", "cft"])
def test_information_audit_composed(rclpy_context, law):
    """dft and cft, the composed graph with its data topics through DDS (as between processes):
    the same audit; and no joint process keeps a whole model."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sprbm_bringup.composed import build_nodes
    from sprbm_sim.model import Model
    sim, nodes = build_nodes(law, duration=0.002, dt=1e-3, intra_process=False)
    obs = rclpy.create_node("information_audit")
    ex = EventsExecutor()
    for n in [sim, obs] + nodes:
        ex.add_node(n)
    try:
        seen = _subscriptions(obs, lambda: ex.spin_once(timeout_sec=0.05), list(ALLOWED[law]), ALLOWED[law])
        _check(seen, law)
        for n in nodes:
            if n.get_name().startswith("joint_controller"):
                comp = n.comp                   # its component (sprbm_control.components), its core
                held = list(vars(n).values()) + list(vars(comp).values()) + \
                    (list(vars(comp.core).values()) if comp.recursive else [])
                assert not any(isinstance(x, Model) for x in held), n.get_name()
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in [sim, obs] + nodes:
            n.destroy_node()


def _run_with_corrupted_ground_truth(law, duration, dt):
    """The composed graph, data topics through DDS, with a hostile node beside the simulator that
    publishes on /mechanism_state, for every step, the next step's state once with NaNs
    and once shifted by 0.1 rad in every joint. Returns the motor torques applied."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sprbm_bringup.composed import build_nodes
    from sprbm_interfaces.msg import MechanismState, SubsystemSensors
    from sprbm_sim.ros.common import DATA_QOS
    sim, nodes = build_nodes(law, duration=duration, dt=dt, intra_process=False)
    bad = rclpy.create_node("hostile_publisher")
    pub = bad.create_publisher(MechanismState, T.MECHANISM, DATA_QOS)
    sent = {"n": 0}

    def corrupt(msg):
        k = int(msg.step) + 1
        q, v = sim.plant.q.copy(), sim.plant.v.copy()
        pub.publish(MechanismState(step=k, q=[float("nan")] * len(q), v=v.tolist()))
        q[7:] += 0.1
        pub.publish(MechanismState(step=k, q=q.tolist(), v=(v + 0.1).tolist()))
        sent["n"] += 2
    bad.create_subscription(SubsystemSensors, T.sensors("1"), corrupt, DATA_QOS)
    ex = EventsExecutor()
    for n in [sim, bad] + nodes:
        ex.add_node(n)
    try:
        t0 = time.monotonic()
        while not sim.finished and time.monotonic() - t0 < 300:
            ex.spin_once(timeout_sec=0.05)
        assert sim.finished and sim.exit_code == 0
        assert sent["n"] >= 2 * int(round(duration / dt))
        return np.array([h[1] for h in sim.history])
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in [sim, bad] + nodes:
            n.destroy_node()


@pytest.mark.parametrize("law, dt, duration", [("rft", 1e-3, 0.2), ("dft", 1e-4, 0.02)])
def test_corrupted_ground_truth_does_not_change_the_torques(rclpy_context, law, dt, duration):
    """The perturbation test: the decentralized graph's torques are the offline run's, to 1e-9."""
    u = _run_with_corrupted_ground_truth(law, duration, dt)
    off = run(law, Scenario(duration=duration, dt=dt), ss.load_model())
    assert u.shape == off.u_M.shape
    assert np.abs(u - off.u_M).max() < 1e-9


def test_corrupted_ground_truth_reaches_the_centralized_controller(rclpy_context):
    """The same hostile publisher does change the centralized CFT's torques: it is the one node
    that reads the ground truth (so the test above would see a controller that did)."""
    u = _run_with_corrupted_ground_truth("cft", 0.05, 1e-3)
    off = run("cft", Scenario(duration=0.05), ss.load_model())
    assert np.abs(u - off.u_M).max() > 1e-4
