"""The node graph: in one executor, as separate processes, and under faults."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario
from sprbm_sim.ros import topics as T

BIN = os.path.dirname(sys.executable)
SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
PER_STEP = [T.CLOCK, T.MECHANISM, T.BUS_STATE, T.BUS_WRENCH, T.MOTOR_TORQUES, T.JOINT_STATES, T.TF] + \
    [T.sensors(j) for j in ("1", "11", "21", "31", "12B")] + \
    [T.inbound("11"), T.inbound("12B"), T.outbound("bus"), T.outbound("11"), T.forward("1"), T.forward("12B")]


@pytest.fixture(scope="module")
def offline_half_second():
    return run("rft", Scenario(duration=0.5), ss.load_model())


def test_stamps_are_exact_and_one_per_step():
    """stamp_of keeps the last step's Time for the next message of that step, and any other step
    (an earlier one too, as a late or stale message needs) gets its own exact stamp."""
    from sprbm_sim.ros.common import stamp_of, step_of
    a = stamp_of(1234, 1e-3)
    assert (a.sec, a.nanosec) == (1, 234_000_000)
    assert stamp_of(1234, 1e-3) is a
    b = stamp_of(7, 1e-3)
    assert (b.sec, b.nanosec) == (0, 7_000_000) and b is not a
    assert (stamp_of(1234, 1e-3).nanosec, stamp_of(1234, 2e-3).sec) == (234_000_000, 2)
    assert [step_of(stamp_of(k, 1e-3), 1e-3) for k in (0, 999, 1000, 20000, 5)] == [0, 999, 1000, 20000, 5]


def test_in_process_graph_equals_offline_rft(rclpy_context, offline_half_second, tmp_path):
    """The composed graph (data topics delivered in-process) gives the offline torques, and its
    recorder, served by the same in-process delivery, writes every step."""
    from sprbm_bringup.bag_report import read_bag
    from sprbm_bringup.composed import build_nodes, run_composed
    bag = tmp_path / "bag"
    sim, nodes = build_nodes("rft", duration=0.5, bag=str(bag))
    try:
        assert run_composed(sim, nodes, wall_limit=300) == 0
        import json
        (tmp_path / "stats.json").write_text(json.dumps(sim.stats()))
        u_graph = np.array([h[1] for h in sim.history])
        u_b = np.array([h[2] for h in sim.history])
        off = offline_half_second
        assert len(u_graph) == 501 == len(off.u_M)          # steps 0..500, as offline
        assert np.abs(u_graph - off.u_M).max() < 1e-9
        assert np.abs(u_b - off.u_b).max() < 1e-9
        assert not sim.diag.counts
        assert sim.pub_mech.hub.delivered > 501 * 25         # in-process, not through DDS (28 a step)
    finally:
        for n in [sim] + nodes:
            n.destroy_node()
    msgs = read_bag(str(bag))
    for topic in PER_STEP:
        assert len(msgs[topic]) == 501, topic
    assert [int(m.step) for m in msgs[T.MOTOR_TORQUES]] == list(range(501))
    assert np.abs(np.array([m.torque for m in msgs[T.MOTOR_TORQUES]]) - off.u_M).max() < 1e-9
    # the graph report from the bag: the offline run's errors; Table IV from the nodes' heartbeats
    from sprbm_bringup.bag_report import main as bag_report
    assert bag_report([str(bag), "--out", str(tmp_path / "report"), "--no-figures",
                       "--stats", str(tmp_path / "stats.json")]) == 0   # figures: make run
    res = json.loads((tmp_path / "report" / "results.json").read_text())["rft"]
    assert np.isclose(res["tracking_angle_err"], np.abs(off.x1).max(), rtol=1e-9)
    text = (tmp_path / "report" / "report.md").read_text()
    import re
    row = re.search(r"\| rft \| not measured \| ([0-9.]+) \|", text)        # Table IV: the controller nodes' sum
    nodes_said = re.search(r"the sum of the (\d) controller nodes' mean computation a step", text)
    assert row and 10 < float(row.group(1)) < 1e5 and nodes_said and nodes_said.group(1) == "7", text[:2000]
    cells = [line.split("|") for line in text.splitlines() if line.startswith("| /")]
    means = [float(c[5]) for c in cells if c[1].strip() not in ("/simulator", "/recorder")]   # compute_mean_us
    assert len(means) == 7 and np.isclose(float(row.group(1)), sum(means), rtol=1e-3), (row.group(1), means)
    # ... and the run's own figures: the simulator's stats, and every node's last heartbeat
    assert "The run: 501 steps of 0.5 s simulated" in text and "0 command timeouts" in text
    assert "Lockstep: from a step's sensors to its last command" in text
    assert "| /allocator | running | none |" in text and "| /simulator | running |" in text


@pytest.mark.parametrize("target", [{}, dict(target_spin=0.5, target_tumble=90.0, target_offset=0.01,
                                              clamp_squeeze=0.02)])
def test_the_graph_runs_the_capture_as_offline(rclpy_context, target):
    """Stage 3 in the composed graph with the default capture file's target thrown onto the
    links (first contact at 0.15 s), as the file has it or spun end over end, moved and gripped
    with preload as a study's draw sets it (the shared parameters of
    sprbm_sim.scenario.TARGET_SETTINGS): the simulator integrates the target and the contact,
    every node plans the same clamp, and the torques and the target's state equal the offline
    run's."""
    from sprbm_bringup.composed import build_nodes, run_composed
    from sprbm_sim import contact as ct
    sc = Scenario.of_stages((3,), t_track=1.0, duration=0.3, capture=ct.DEFAULT_CAPTURE, **target)
    off = run("rft", sc, ss.load_model())
    assert np.abs(off.extra["contact_force"]).max() > 1e-3                  # the contact acted
    if target:                                                              # the target spins at 0.5 rad/s
        assert abs(np.linalg.norm(off.extra["target"][0, 10:13]) - 0.5) < 1e-12
    sim, nodes = build_nodes("rft", duration=0.3, stages="3", t_track=1.0, capture=ct.DEFAULT_CAPTURE, target=target)
    try:
        assert run_composed(sim, nodes, wall_limit=300) == 0
        u_graph = np.array([h[1] for h in sim.history])
        assert len(u_graph) == len(off.u_M) == 301
        assert np.abs(u_graph - off.u_M).max() < 1e-9
        assert np.abs(sim.scene.y - off.extra["target"][-1]).max() < 1e-9
        assert not sim.diag.counts
    finally:
        for n in [sim] + nodes:
            n.destroy_node()


@pytest.mark.parametrize("law, dt, duration", [("rpd", 1e-3, 0.3), ("dft", 1e-4, 0.03), ("cft", 1e-3, 0.3)])
def test_in_process_graph_equals_offline(rclpy_context, law, dt, duration):
    """rpd, dft at its stable rate (docs/decentralized.md), and the centralized CFT (five
    JointTorque messages a step, one loaned message per joint, and the step's G_IM): the composed
    graph gives the offline torques at every step."""
    from sprbm_bringup.composed import build_nodes, run_composed
    off = run(law, Scenario(duration=duration, dt=dt), ss.load_model())
    sim, nodes = build_nodes(law, duration=duration, dt=dt)
    try:
        assert run_composed(sim, nodes, wall_limit=300) == 0
        u_graph = np.array([h[1] for h in sim.history])
        assert len(u_graph) == len(off.u_M) == 301
        assert np.abs(u_graph - off.u_M).max() < 1e-9
        assert np.abs(off.u_M).max() > 1e-4
        assert not sim.diag.counts
    finally:
        for n in [sim] + nodes:
            n.destroy_node()


def test_a_reader_that_matches_late_still_records_every_step(rclpy_context):
    """The data publishers keep their last RECORD_DEPTH samples (DATA_PUB_QOS): a recorder-side
    subscription (RECORD_QOS) created after steps were published gets them all, in order, while a
    controller-side one (DATA_QOS) gets none of the past (lockstep never sees stale steps)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sprbm_interfaces.msg import MechanismState
    from sprbm_sim.ros.common import DATA_PUB_QOS, DATA_QOS, RECORD_QOS
    node = rclpy.create_node("late_reader_test")
    pub = node.create_publisher(MechanismState, T.MECHANISM, DATA_PUB_QOS)
    ex = EventsExecutor()
    ex.add_node(node)
    try:
        for k in range(60):
            pub.publish(MechanismState(step=k, q=[0.0] * 29, v=[0.0] * 25))
        late, live = [], []
        node.create_subscription(MechanismState, T.MECHANISM, lambda m: late.append(int(m.step)), RECORD_QOS)
        node.create_subscription(MechanismState, T.MECHANISM, lambda m: live.append(int(m.step)), DATA_QOS)
        deadline = time.monotonic() + 20.0
        while len(late) < 60 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert late == list(range(60))
        assert live == []
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()


def test_malformed_messages_are_rejected_and_counted(rclpy_context):
    import rclpy
    from sprbm_bringup.composed import build_nodes
    from rclpy.experimental import EventsExecutor
    from sprbm_interfaces.msg import JointTorque, MotorTorques, SubsystemSensors
    from sprbm_sim.ros.common import DATA_QOS
    # an outside publisher reaches the nodes over DDS, as in the multi-process graph; the composed
    # graph's in-process delivery (intra_process.py) serves in-process publishers only
    sim, nodes = build_nodes("rft", duration=0.3, intra_process=False)
    bad = rclpy.create_node("bad_publisher")
    pub_sens = bad.create_publisher(SubsystemSensors, T.sensors("11"), DATA_QOS)
    pub_tau = bad.create_publisher(JointTorque, T.JOINT_TORQUE, DATA_QOS)
    pub_m = bad.create_publisher(MotorTorques, T.MOTOR_TORQUES, DATA_QOS)
    ex = EventsExecutor()
    for n in [sim, bad] + nodes:
        ex.add_node(n)
    sent = False
    try:
        t0 = time.monotonic()
        while not sim.finished and time.monotonic() - t0 < 120:
            ex.spin_once(timeout_sec=0.05)
            if sim.k >= 100 and not sent:
                good = dict(step=sim.k + 1, subsystem="11", spherical=["S1"], ft_sensors=["C3"],
                            orientation=[1.0, 0.0, 0.0, 0.0], angular_velocity=[0.0] * 3, ft=[0.0] * 6)
                m = SubsystemSensors(**good)                                                     # NaN
                m.joints.name, m.joints.position, m.joints.velocity = ["#11", "#12", "C3"], [np.nan] * 3, [0.0] * 3
                pub_sens.publish(m)
                m = SubsystemSensors(**good)                                                     # wrong size
                m.joints.name, m.joints.position, m.joints.velocity = ["#11", "#12", "C3"], [0.0] * 2, [0.0] * 3
                pub_sens.publish(m)
                m = SubsystemSensors(**good)                                                     # not its joints
                m.joints.name, m.joints.position, m.joints.velocity = ["#21", "#22", "C1"], [0.0] * 3, [0.0] * 3
                pub_sens.publish(m)
                pub_tau.publish(JointTorque(step=2, joint="11", torque=1.0))                     # stale step
                pub_tau.publish(JointTorque(step=sim.k, joint="99", torque=1.0))                 # unknown joint
                pub_m.publish(MotorTorques(step=3, torque=[0.0] * 7))                            # stale step
                sent = True
        assert sim.finished and sim.exit_code == 0 and sent
        jc = next(n for n in nodes if n.get_name() == "joint_controller_11")
        alloc = next(n for n in nodes if n.get_name() == "allocator")
        assert jc.diag.counts.get("bad message", 0) >= 3
        assert alloc.diag.counts.get("stale message", 0) >= 1 and alloc.diag.counts.get("bad message", 0) >= 1
        assert sim.diag.counts.get("stale command", 0) >= 1
        assert "command timeout" not in sim.diag.counts
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in [sim, bad] + nodes:
            n.destroy_node()


@pytest.mark.parametrize("how", [pytest.param(["--composed"], id="composed"),
                                 pytest.param([], id="multiprocess", marks=[pytest.mark.slow, pytest.mark.alone])])
def test_start_graph_runs_the_capture_with_a_bag(ros_domain, tmp_path, how):
    """start_graph.sh --stages 3 --capture with a bag, composed (make test) and one process per
    node (make test-slow): the motor torques equal the offline run's, and the bag has the
    target's state and the contact (ground truth) at every step, as the offline run has them."""
    from sprbm_bringup.bag_report import read_bag
    from sprbm_sim import contact as ct
    sc = Scenario.of_stages((3,), t_track=1.0, duration=0.25, capture=ct.DEFAULT_CAPTURE)
    off = run("rft", sc, ss.load_model())
    bag = tmp_path / "bag"
    r = subprocess.run(["bash", SCRIPT, "--stages", "3", "--t-track", "1", "--capture", ct.DEFAULT_CAPTURE,
                        "--duration", "0.25", "--bag", str(bag), "--log-dir", str(tmp_path / "logs"), "--timeout", "3.5"]
                       + how,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    msgs = read_bag(str(bag))
    u = np.array([m.torque for m in sorted(msgs[T.MOTOR_TORQUES], key=lambda m: m.step)])
    assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
    assert len(msgs[T.TARGET_STATE]) == len(msgs[T.CONTACT]) == 251
    last = msgs[T.TARGET_STATE][-1].pose.pose
    y = off.extra["target"][-1]
    assert np.abs(np.array([last.position.x, last.position.y, last.position.z, last.orientation.w,
                            last.orientation.x, last.orientation.y, last.orientation.z]) - y[:7]).max() < 1e-9
    force = np.array([np.reshape(m.force, (-1, 3)) for m in sorted(msgs[T.CONTACT], key=lambda m: m.step)])
    assert np.abs(force).max() > 1e-3 and np.abs(force - off.extra["contact_force"]).max() < 1e-9


@pytest.mark.alone
def test_start_graph_multiprocess_with_bag(paired_graph_run, offline_half_second):
    """make run's graph (--placement paired: the allocator in the simulator's process, the bus
    controller beside #1, every other joint controller alone) with a bag: every step recorded,
    the offline torques to 1e-9."""
    from sprbm_bringup.bag_report import read_bag
    run_, bag, logdir = paired_graph_run, paired_graph_run["bag"], paired_graph_run["logs"]
    assert run_["returncode"] == 0, run_["output"]
    assert (bag / "metadata.yaml").exists()
    logs = sorted(p.name for p in logdir.glob("*.log"))
    assert logs == ["bus_controller+joint_controller_1.log", "compile_once.log", "joint_controller_11.log",
                    "joint_controller_12B.log", "joint_controller_21.log", "joint_controller_31.log", "recorder.log",
                    "simulator+allocator.log"], logs
    # the script's values for the simulator outrank the parameter file's section for it
    assert "ready: starting (command timeout 3.5 s)" in (logdir / "simulator+allocator.log").read_text()
    assert run_["stats"].exists()
    msgs = read_bag(str(bag))
    for topic in PER_STEP:
        assert len(msgs[topic]) == 201, topic                  # steps 0..200, one message each
    assert len(msgs[T.MARKERS]) == 11                       # 50 Hz of simulated time: every 20th step
    _robot_state_matches_the_mechanism(msgs, k=120)
    _bag_is_on_sim_time(bag)
    # every node's heartbeat on /diagnostics (OK, once a second)
    beats = {st.name for m in msgs[T.DIAGNOSTICS] for st in m.status if st.level == 0 and st.message == "running"}
    assert beats >= {"/simulator", "/bus_controller", "/allocator", "/recorder"} | \
        {f"/joint_controller_{j}" for j in ("1", "11", "21", "31", "12B")}, beats
    assert sorted(m.joint for m in msgs[T.PARAMS]) == sorted(["1", "11", "21", "31", "12B", "bus"])
    steps = [int(m.step) for m in msgs[T.MOTOR_TORQUES]]
    assert steps == list(range(201))
    u = np.array([m.torque for m in msgs[T.MOTOR_TORQUES]])
    assert np.abs(u - offline_half_second.u_M[:201]).max() < 1e-9
    # every process stopped
    out = subprocess.run(["pgrep", "-f", f"bag_path:={bag}"], capture_output=True, text=True)
    assert out.stdout.strip() == ""


def _bag_is_on_sim_time(bag):
    """The bag's timeline is simulated time (each message logged at its stamp) and it keeps the
    offered QoS, so that a replay latches what the graph latched."""
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader
    with Reader(str(bag)) as reader:
        conns = {T.graph_name(c.topic, "/"): c for c in reader.connections}
        times = {}
        for c, t, _ in reader.messages(connections=[conns[T.MOTOR_TORQUES], conns[T.TF], conns[T.ROBOT_DESCRIPTION]]):
            times.setdefault(T.graph_name(c.topic, "/"), []).append(t)
    assert times[T.MOTOR_TORQUES] == [k * 1_000_000 for k in range(201)]      # dt 1 ms, steps 0..200
    assert times[T.TF] == times[T.MOTOR_TORQUES]
    assert times[T.ROBOT_DESCRIPTION] == [0]                                  # before the run: time 0
    for topic in (T.TF_STATIC, T.ROBOT_DESCRIPTION, T.PARAMS):
        assert [q.durability for q in conns[topic].ext.offered_qos_profiles] == [QosDurability.TRANSIENT_LOCAL], topic
    assert [q.durability for q in conns[T.TF].ext.offered_qos_profiles] != [QosDurability.SYSTEM_DEFAULT]


def test_every_node_on_sim_time_runs_the_graph_and_a_late_viewer_follows_the_clock(rclpy_context,
                                                                                     offline_half_second):
    """use_sim_time on every node (start-up on the steady clock): the offline torques; a node that
    joins with use_sim_time (as RViz would) has its clock at the run's last /clock."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sprbm_bringup.composed import build_nodes, run_composed
    sim, nodes = build_nodes("rft", duration=0.1, use_sim_time=True)
    viewer = Node("viewer", parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        assert all(n.get_parameter("use_sim_time").value for n in [sim] + nodes)
        assert run_composed(sim, nodes + [viewer], wall_limit=300) == 0
        u = np.array([h[1] for h in sim.history])
        assert len(u) == 101 and np.abs(u - offline_half_second.u_M[:101]).max() < 1e-9
        import rclpy
        t_end = time.monotonic() + 10.0                   # the last /clock messages still on their way
        while viewer.get_clock().now().nanoseconds < 100 * 1_000_000 and time.monotonic() < t_end:
            rclpy.spin_once(viewer, timeout_sec=0.05)
        assert viewer.get_clock().now().nanoseconds == 100 * 1_000_000        # step 100's /clock
    finally:
        for n in [sim, viewer] + nodes:
            n.destroy_node()


def _robot_state_matches_the_mechanism(msgs, k):
    """The bag's robot for ROS 2's tools: one /joint_states and one /tf a step, the URDF and the
    cut frames once; /tf at step k composes to the body poses of the mechanism state (1e-12)."""
    import sprbm_sim as ss
    from sprbm_sim.spatial import quat_to_rot
    from sprbm_sim.urdf import TreeState, to_urdf
    model = ss.load_model()
    assert len(msgs[T.ROBOT_DESCRIPTION]) == 1 and msgs[T.ROBOT_DESCRIPTION][0].data == to_urdf(model)
    assert len(msgs[T.TF_STATIC]) == 1
    js = msgs[T.JOINT_STATES][k]
    assert list(js.name) == TreeState(model).names and len(js.velocity) == len(js.name)
    q = np.array(msgs[T.MECHANISM][k].q)
    assert msgs[T.TF][k].transforms[0].header.stamp == msgs[T.MECHANISM][k].header.stamp
    pose = {"world": (np.eye(3), np.zeros(3))}
    for ts in list(msgs[T.TF][k].transforms) + list(msgs[T.TF_STATIC][0].transforms):
        R0, p0 = pose[ts.header.frame_id]
        t, r = ts.transform.translation, ts.transform.rotation
        pose[ts.child_frame_id] = (R0 @ quat_to_rot(np.array([r.w, r.x, r.y, r.z])), p0 + R0 @ [t.x, t.y, t.z])
    R, p, _ = ss.kinematics(model, q)
    for i, name in enumerate(model.body_names):
        assert np.abs(pose[name][0] - R[i]).max() < 1e-12 and np.abs(pose[name][1] - p[i]).max() < 1e-12, name


# (rft's multi-process run equals offline in test_start_graph_multiprocess_with_bag; these others
# are campaigns of make test-slow)
@pytest.mark.parametrize("law, dt, duration", [pytest.param("rpd", 1e-3, 0.2, marks=pytest.mark.slow),
                                               pytest.param("dft", 1e-4, 0.02, marks=pytest.mark.slow)])
def test_start_graph_multiprocess_equals_offline(ros_domain, tmp_path, law, dt, duration):
    """One process per node for rpd, and for dft at its stable rate: the recorded motor torques
    are the offline run's at every step."""
    from sprbm_bringup.bag_report import read_bag
    bag = tmp_path / "bag"
    r = subprocess.run(["bash", SCRIPT, "--controller", law, "--dt", str(dt), "--duration", str(duration),
                        "--bag", str(bag), "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    off = run(law, Scenario(duration=duration, dt=dt), ss.load_model())
    u = np.array([m.torque for m in read_bag(str(bag))[T.MOTOR_TORQUES]])
    assert u.shape == off.u_M.shape == (201, 7)
    assert np.abs(u - off.u_M).max() < 1e-9 and np.abs(off.u_M).max() > 1e-3


PARAMS_FILE = os.path.join(os.path.dirname(SCRIPT), "..", "config", "sprbm.yaml")


def test_by_hand_in_any_order_from_the_parameter_file(ros_domain, procs, tmp_path, offline_half_second):
    """Each node started alone, as ros2 run starts it, with the shipped parameter file (and a
    joint process's -r __node:=), in a shuffled order 0.3 s apart, the simulator among the
    first and the last held back until the simulator waits: it learns the graph's nodes from the
    allocator, says which it still waits for, starts when all are ready, and the run is
    start_graph.sh's (the offline torques to 1e-9)."""
    import random
    from sprbm_bringup.bag_report import read_bag
    from sprbm_control.graph import controller_nodes
    bag = tmp_path / "bag"
    run_args = ["--params-file", PARAMS_FILE, "-p", "duration:=0.2", "-p", "record:=true"]
    starts = [(n.name, [os.path.join(BIN, n.executable), "--ros-args"] + run_args +
               (["-r", f"__node:={n.name}"] if n.executable == "joint_controller" else []))
              for n in controller_nodes("rft", ss.load_model())]
    starts.append(("recorder", [os.path.join(BIN, "recorder"), "--ros-args"] + run_args + ["-p", f"bag_path:={bag}"]))
    random.Random(5).shuffle(starts)
    starts.insert(1, ("simulator", [os.path.join(BIN, "simulator"), "--ros-args"] + run_args))
    for name, argv in starts[:-1]:
        procs.start(name, argv)
        time.sleep(0.3)
    deadline = time.monotonic() + 120             # the last node held back until the simulator waits for it
    import re
    while not re.search(r"waiting for (?!the allocator)", open(tmp_path / "simulator.log").read()) and \
            time.monotonic() < deadline:
        time.sleep(0.2)
    procs.start(*starts[-1])
    sim = procs.p["simulator"]
    assert sim.wait(timeout=240) == 0
    procs.stop_all()                                 # SIGINT, as start_graph.sh ends the others
    log = open(tmp_path / "simulator.log").read()
    assert "announced by the allocator" in log and re.search(rf"waiting for [^\n]*{starts[-1][0]}", log) and \
        "ready: starting" in log, log
    u = np.array([m.torque for m in read_bag(str(bag))[T.MOTOR_TORQUES]])
    assert u.shape == (201, 7) and np.abs(u - offline_half_second.u_M[:201]).max() < 1e-9


def test_the_parameter_file_names_only_what_its_nodes_declare(rclpy_context, tmp_path):
    """config/sprbm.yaml: the /** section holds the graph's shared keys (sprbm_sim.ros.topics); every
    node section names a node of the graph and only parameters that node declares."""
    import yaml
    from sprbm_bringup.composed import build_nodes
    doc = yaml.safe_load(open(PARAMS_FILE))
    assert set(doc["/**"]["ros__parameters"]) <= set(T.SHARED_PARAMETERS)
    sim, nodes = build_nodes("rft", duration=0.01, bag=str(tmp_path / "bag"))
    try:
        by_name = {n.get_name(): n for n in nodes + [sim]}
        for section, body in doc.items():
            if section == "/**":
                continue
            node = by_name[section.split("/")[-1]]
            assert section == f"/**/{node.get_name()}"
            assert all(node.has_parameter(k) for k in body["ros__parameters"]), section
        assert {s.split("/")[-1] for s in doc} >= {"simulator", "recorder"}
    finally:
        by_name["recorder"].close()
        for n in nodes + [sim]:
            n.destroy_node()


def test_two_robots_share_a_domain_in_their_namespaces_and_a_remapping_is_honoured(ros_domain, tmp_path,
                                                                                   offline_half_second):
    """start_graph.sh --namespace r1 and --namespace r2 (composed graphs) at once in one domain:
    each robot's topics, clock and TF frames (in the one TF tree) are its own and each has the
    offline torques; r2's
    motor torques remapped (--ros-args -r motor_torques:=tau) reach its simulator under the new
    name only."""
    from rosbags.rosbag2 import Reader
    from sprbm_bringup.bag_report import read_bag
    procs = {}
    for ns, extra in (("r1", []), ("r2", ["--ros-args", "-r", "motor_torques:=tau"])):
        procs[ns] = subprocess.Popen(["bash", SCRIPT, "--composed", "--namespace", ns, "--duration", "0.2",
                                      "--bag", str(tmp_path / ns), "--log-dir", str(tmp_path / f"logs-{ns}")] + extra,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = {ns: p.communicate(timeout=300)[0] for ns, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    for ns, p in procs.items():
        assert p.returncode == 0, out[ns]
        with Reader(str(tmp_path / ns)) as reader:
            topics = {c.topic for c in reader.connections}
        assert f"/{ns}/mechanism_state" in topics and f"/{ns}/clock" in topics and "/mechanism_state" not in topics
        assert (f"/{ns}/tau" in topics) == (ns == "r2") and (f"/{ns}/motor_torques" in topics) == (ns == "r1")
        msgs = read_bag(str(tmp_path / ns))
        torques = msgs[T.MOTOR_TORQUES if ns == "r1" else "tau"]
        assert [int(m.step) for m in torques] == list(range(201)) and len(msgs[T.CLOCK]) == 201
        u = np.array([m.torque for m in torques])
        assert np.abs(u - offline_half_second.u_M[:201]).max() < 1e-9
        # one TF tree (/tf is global): each message is one robot's, its frames under its prefix
        prefixes = [{ts.child_frame_id.split("/")[0] for ts in m.transforms} for m in msgs[T.TF]]
        assert all(len(p) == 1 for p in prefixes) and {ns} in prefixes
        assert all(m.transforms[0].header.frame_id == "world" for m in msgs[T.TF])
        # /diagnostics is global too: each status named by its node's full name, so the robots' differ
        beats = {st.name for m in msgs[T.DIAGNOSTICS] for st in m.status if st.message == "running"}
        assert f"/{ns}/simulator" in beats and all(b.startswith(("/r1/", "/r2/")) for b in beats), beats
    r = subprocess.run(["bash", SCRIPT, "--namespace", "1bad"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--namespace" in r.stderr


def test_start_graph_rejects_bad_options(ros_domain, tmp_path):
    for args, words in ((["--controller", "xyz"], "unknown controller"), (["--duration", "-1"], "--duration"),
                        (["--bogus"], "unknown option"), (["--dds"], "--dds goes with --composed"),
                        (["--placement", "tidy"], "unknown placement 'tidy'"),
                        (["--group", "simulator,nobody"], "no node nobody in rft's graph"),
                        (["--placement", "paired", "--group", "allocator,joint_controller_11"], "allocator in two groups"),
                        (["--composed", "--placement", "paired"], "not with --composed"),
                        (["--recorder-nice", "40"], "--recorder-nice must be 0 to 19"),
                        (["--group", ""], "--group: no node named"),
                        (["--group", "joint.*"], "no node joint.* in rft's graph"),
                        (["--netns", "--placement", "paired"], "not with --group or --placement")):
        r = subprocess.run(["bash", SCRIPT] + args, capture_output=True, text=True, timeout=30)
        assert r.returncode == 2 and words in r.stderr, (args, r.stderr)


def test_a_node_whose_teardown_hangs_still_exits_with_its_status(ros_domain):
    """spin_node ends a process whose rclpy teardown hangs (here destroy_node never returns)
    about 3 s after it began, with the status it was going to have and the stacks on stderr,
    instead of waiting for start_graph.sh's SIGKILL."""
    code = ("import sys, time\n"
            "from rclpy.node import Node\n"
            "from sprbm_sim.ros.common import spin_node\n"
            "class Stuck(Node):\n"
            "    finished = True\n"
            "    exit_code = 3\n"
            "    def destroy_node(self):\n"
            "        time.sleep(60)\n"
            "sys.exit(spin_node(lambda: Stuck('stuck_teardown'), []))\n")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    took = time.monotonic() - t0
    assert r.returncode == 3, r.stderr
    assert "teardown still running after 3 s: exiting with status 3" in r.stderr and "destroy_node" in r.stderr
    assert took < 20


@pytest.mark.slow
def test_a_node_hung_after_its_work_is_a_warning_not_a_failed_run(ros_domain, tmp_path):
    """start_graph.sh with a bus controller that stops dead (SIGSTOP: nothing of it runs, its
    watchdog neither, as in the hang that held the GIL) once its work is done and its statistics
    printed: killed after the grace, said as a warning, the run a success. Stopped dead just
    before its statistics, the same kill is a failed run."""
    venv = os.path.dirname(sys.executable)
    stop = "os.kill(os.getpid(), signal.SIGSTOP)"
    cases = {"after": f"code = bus_controller_main()\n{stop}\nsys.exit(code)\n",
             # spin_node reads its resource usage just before printing the statistics
             "before": f"import resource\nresource.getrusage = lambda *a: {stop}\nsys.exit(bus_controller_main())\n"}
    for case, body in cases.items():
        bin_dir = tmp_path / f"bin-{case}"
        bin_dir.mkdir()
        (bin_dir / "python").write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n')
        for exe in ("simulator", "recorder", "joint_controller", "allocator", "centralized_controller",
                    "sprbm-graph-composed"):
            (bin_dir / exe).write_text(f'#!/bin/sh\nexec "{os.path.join(venv, exe)}" "$@"\n')
        (bin_dir / "bus_controller").write_text(f"#!{sys.executable}\nimport os, signal, sys\n"
                                                "from sprbm_control.ros.nodes import bus_controller_main\n" + body)
        for exe in bin_dir.iterdir():
            exe.chmod(0o755)
        r = subprocess.run(["bash", SCRIPT, "--duration", "0.1", "--log-dir", str(tmp_path / f"logs-{case}")],
                           capture_output=True, text=True, timeout=300, env=dict(os.environ, SPRBM_BIN=str(bin_dir)))
        log = (tmp_path / f"logs-{case}" / "bus_controller.log").read_text()
        if case == "after":
            assert r.returncode == 0 and "peak RSS" in log, r.stderr + r.stdout
            assert "warning: bus_controller hung in its teardown after its work was done; killed" in r.stderr, r.stderr
        else:
            assert "peak RSS" not in log, log
            assert "stats: steps 101" in (tmp_path / f"logs-{case}" / "simulator.log").read_text()     # the run ran
            assert r.returncode == 1 and "bus_controller exited with status 137" in r.stderr, r.stderr
            assert "warning" not in r.stderr, r.stderr


def test_bad_parameter_is_a_one_line_error(ros_domain):
    r = subprocess.run([os.path.join(BIN, "joint_controller"), "--ros-args", "-p", "joint:=42"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "joint" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([os.path.join(BIN, "simulator"), "--ros-args", "-p", "command_timeout:=-1.0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "command_timeout" in r.stderr


def _graph_argv(duration, timeout, bag):
    common = ["-p", f"duration:={duration}", "-p", "record:=true"]      # a recorder is part of it
    out = [("recorder", [os.path.join(BIN, "recorder"), "--ros-args", "-p", f"bag_path:={bag}"]),
           ("allocator", [os.path.join(BIN, "allocator"), "--ros-args"] + common),
           ("bus_controller", [os.path.join(BIN, "bus_controller"), "--ros-args"] + common)]
    for j in ("1", "11", "21", "31", "12B"):
        out.append((f"joint_controller_{j}", [os.path.join(BIN, "joint_controller"), "--ros-args", "-r",
                                               f"__node:=joint_controller_{j}", "-p", f"joint:={j}"] + common))
    names = [n for n, _ in out]
    out.append(("simulator", [os.path.join(BIN, "simulator"), "--ros-args"] + common +
                ["-p", f"command_timeout:={timeout}", "-p", f"expected_nodes:=[{','.join(repr(n) for n in names)}]"]))
    return out


@pytest.mark.slow
def test_killed_controller_safe_policy_and_rejoin(rclpy_context, procs, tmp_path):
    """#21 killed mid-run: the simulator times out, applies the safe policy and says so on
    /diagnostics; the other nodes keep running; restarted, #21 rejoins and control resumes."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from diagnostic_msgs.msg import DiagnosticArray
    from sprbm_interfaces.msg import MotorTorques
    from sprbm_sim.ros.common import DATA_QOS
    from sprbm_bringup.bag_report import read_bag
    bag = tmp_path / "bag"
    argv = dict(_graph_argv(3.0, 0.3, bag))
    for name, cmd in argv.items():
        procs.start(name, cmd)
    watch = rclpy.create_node("watcher")
    seen = {"step": -1, "timeouts": 0, "torque_steps": []}

    def on_diag(msg):
        for st in msg.status:
            if "command timeout" in st.name:
                seen["timeouts"] += 1
    watch.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, DATA_QOS)
    watch.create_subscription(MotorTorques, T.MOTOR_TORQUES, lambda m: seen["torque_steps"].append(int(m.step)), DATA_QOS)
    ex = EventsExecutor()
    ex.add_node(watch)

    def spin_until(cond, limit):
        t0 = time.monotonic()
        while not cond():
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() - t0 > limit:
                return False
        return True
    try:
        assert spin_until(lambda: len(seen["torque_steps"]) > 150, 120), "graph did not start"
        procs.kill("joint_controller_21")
        killed_at = seen["torque_steps"][-1]
        assert spin_until(lambda: seen["timeouts"] >= 3, 60), "no timeout reported"
        alive = [n for n, p in procs.p.items() if p.poll() is None]
        assert set(alive) == set(argv) - {"joint_controller_21"}
        procs.start("joint_controller_21", argv["joint_controller_21"])
        n_before = len(seen["torque_steps"])
        assert spin_until(lambda: len(seen["torque_steps"]) > n_before + 100, 120), "control did not resume"
        resumed = [s for s in seen["torque_steps"] if s > killed_at]
        assert len(resumed) > 100
        procs.kill("simulator", signal.SIGINT)
        procs.kill("recorder", signal.SIGINT)
        msgs = read_bag(str(bag))
        assert any("command timeout" in st.name for m in msgs[T.DIAGNOSTICS] for st in m.status)
        assert len(msgs[T.MECHANISM]) > killed_at + 100
    finally:
        ex.shutdown(timeout_sec=1.0)
        watch.destroy_node()


def test_a_recorder_says_so_when_the_publishers_keep_no_history(rclpy_context, tmp_path):
    """Without record:=true the data publishers are volatile, which a recorder's transient-local
    subscription cannot match: it must say so rather than write an empty bag quietly."""
    from rclpy.experimental import EventsExecutor
    from sprbm_bringup.recorder import RecorderNode
    from sprbm_interfaces.msg import MechanismState
    from sprbm_sim.ros.common import data_publisher
    import rclpy
    pub_node = rclpy.create_node("volatile_publisher")
    data_publisher(pub_node, MechanismState, T.MECHANISM)          # record defaults to false
    rec = RecorderNode(bag_path=str(tmp_path / "bag"))
    ex = EventsExecutor()
    for n in (pub_node, rec):
        ex.add_node(n)
    try:
        deadline = time.monotonic() + 20.0
        while T.resolve(T.MECHANISM) not in rec.warned and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert T.resolve(T.MECHANISM) in rec.warned
    finally:
        rec.close()
        ex.shutdown(timeout_sec=1.0)
        for n in (pub_node, rec):
            n.destroy_node()


def test_a_recorder_is_ready_once_it_has_matched_every_compatible_publisher(rclpy_context, tmp_path):
    """The recorder says ready only when each of its readers has matched every publisher the
    graph shows on its topic (so the first steps reach it live, not through TRANSIENT_LOCAL
    history), and a publisher it can never match (volatile) does not hold it back."""
    from rclpy.experimental import EventsExecutor
    from sprbm_bringup.recorder import RecorderNode
    from sprbm_interfaces.msg import MechanismState, MotorTorques
    from sprbm_sim.ros.common import DATA_PUB_QOS, data_publisher
    import rclpy
    pub_node = rclpy.create_node("recorded_publishers")
    for typ, topic in ((MechanismState, T.MECHANISM), (MotorTorques, T.MOTOR_TORQUES)):
        pub_node.create_publisher(typ, topic, DATA_PUB_QOS)
    volatile_node = rclpy.create_node("volatile_publisher")
    data_publisher(volatile_node, MechanismState, T.MECHANISM)     # record defaults to false
    rec = RecorderNode(bag_path=str(tmp_path / "bag"))
    ex = EventsExecutor()
    for n in (pub_node, volatile_node, rec):
        ex.add_node(n)
    try:
        deadline = time.monotonic() + 20.0
        while not rec.ready.done and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert rec.ready.done and T.resolve(T.MECHANISM) in rec.warned
        mech = next(s for s in rec.all_subs if s.topic_name == T.resolve(T.MECHANISM))
        assert rec.count_publishers(T.MECHANISM) == 2 and mech.get_publisher_count() == 1
        torques = next(s for s in rec.all_subs if s.topic_name == T.resolve(T.MOTOR_TORQUES))
        assert torques.get_publisher_count() == 1
    finally:
        rec.close()
        ex.shutdown(timeout_sec=1.0)
        for n in (pub_node, volatile_node, rec):
            n.destroy_node()


def _payloads(bag):
    """{topic (graph name): [raw CDR payload, in the order written]} of a bag."""
    from rosbags.rosbag2 import Reader
    out = {}
    with Reader(str(bag)) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(T.graph_name(conn.topic, "/"), []).append(bytes(raw))
    return out


def _diagnostics(bag):
    """The "name: message (level)" lines a bag's /diagnostics holds (what a failed rerun test shows)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(str(bag)) as reader:
        conns = [c for c in reader.connections if c.topic == T.DIAGNOSTICS]
        return [f"{st.name}: {st.message} ({'OK' if st.level == 0 else 'level %d' % st.level})"
                for c, _, raw in reader.messages(connections=conns) for st in store.deserialize_cdr(raw, c.msgtype).status]


@pytest.mark.slow
@pytest.mark.parametrize("composed", [False, True])
def test_identical_reruns_record_identical_payloads(ros_domain, tmp_path, composed):
    """Two lockstep runs with the same inputs record the same bytes on every topic but
    /diagnostics, whose heartbeats come once a wall second (there: every status OK, no fault). No
    other field carries wall-clock time (stamps are k dt). Compared as a multiset per topic: where several nodes
    publish on one topic (the joint torques, the outbound messages to #1, the announcements) the
    order in which their messages meet is DDS's, and every payload names its step and sender."""
    bags = []
    for n in range(2):
        bag = tmp_path / f"bag{n}"
        r = subprocess.run(["bash", SCRIPT, "--duration", "0.2", "--bag", str(bag), "--log-dir", str(tmp_path / f"logs{n}")]
                           + (["--composed"] if composed else []), capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr + r.stdout
        bags.append(_payloads(bag))
    a, b = bags
    for n in range(2):
        lines = _diagnostics(tmp_path / f"bag{n}")
        assert all(line.endswith(": running (OK)") for line in lines), lines
    a.pop(T.DIAGNOSTICS, None), b.pop(T.DIAGNOSTICS, None)
    assert sorted(a) == sorted(b) and len(a[T.MOTOR_TORQUES]) == 201
    for topic in a:
        assert sorted(a[topic]) == sorted(b[topic]), topic


@pytest.mark.parametrize("node, args, words", [
    ("simulator", ["-p", "no_such_parameter:=1"], "unknown parameter 'no_such_parameter'"),
    ("joint_controller", ["-p", "joint:=11", "-p", "gain:=2.0"], "unknown parameter 'gain'"),
    ("bus_controller", ["-p", "lawz:=rft"], "unknown parameter 'lawz'"),
    ("allocator", ["-p", "failed_motor:=[C2]"], "unknown parameter 'failed_motor'"),
    ("recorder", ["-p", "bag_path:=/nonexistent/x/bag"], "bag_path"),
    ("centralized_controller", ["-p", "law:=rft"], "law"),
    ("simulator", ["-p", "dt:=fast"], "dt"),                                # wrong type
    ("simulator", ["-p", "duration:=0.0"], "duration"),                     # out of range
    ("simulator", ["-p", "progress_every:=-1.0"], "progress_every"),        # outside its descriptor's range
    ("allocator", ["-p", "failed_motors:=[X9]"], "X9"),                      # out of range
    ("joint_controller", ["-p", "joint:=11", "-p", "law:=bogus"], "law"),
    ("simulator", ["-p", "target_tumble:=200.0"], "target_tumble"),          # outside its descriptor's range
    ("joint_controller", ["-p", "joint:=11", "-p", "clamp_squeeze:=0.02"], "clamp_squeeze"),   # no stage 3
])
def test_every_node_rejects_bad_parameters_in_one_line(ros_domain, node, args, words):
    """Wrong type, out of range, unknown name: exit status 2, one line naming it, no traceback."""
    r = subprocess.run([os.path.join(BIN, node), "--ros-args"] + args, capture_output=True, text=True, timeout=300)
    err = [ln for ln in r.stderr.strip().splitlines() if "peak RSS" not in ln]
    assert r.returncode == 2 and len(err) == 1 and words in err[0] and "Traceback" not in r.stderr, r.stderr


def test_a_set_of_several_dynamic_parameters_is_all_or_nothing(rclpy_context):
    """Two dynamic parameters set together, the second refused by its node: the first's effect
    is undone (rclpy keeps neither value), and a set that is accepted takes both."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sprbm_sim.ros.common import declare
    node = Node("atomic_params")
    seen = {}

    def refuse_odd(v):
        if int(v) % 2:
            raise ValueError(f"b = {v} is odd")
        seen["b"] = v
    try:
        declare(node, "a", 1.0, description="a", on_set=lambda v: seen.__setitem__("a", v))
        declare(node, "b", 2.0, description="b", on_set=refuse_odd)
        r = node.set_parameters_atomically([Parameter("a", value=5.0), Parameter("b", value=3.0)])
        assert not r.successful and "b = 3.0 is odd" in r.reason
        assert seen == {"a": 1.0} and node.get_parameter("a").value == 1.0      # a's effect undone
        r = node.set_parameters_atomically([Parameter("a", value=5.0), Parameter("b", value=4.0)])
        assert r.successful and seen == {"a": 5.0, "b": 4.0}
    finally:
        node.destroy_node()


def test_parameters_describe_themselves_and_a_set_is_refused_with_its_reason_or_takes_effect(rclpy_context):
    """Through rclpy's parameter client, as `ros2 param describe / set` does: every parameter of
    every node has a description; a read-only one (dt) and an unknown name are refused with their
    reason and change nothing; a dynamic one out of its range is refused; progress_every,
    command_timeout and the allocator's failed_motors take effect."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sprbm_bringup.composed import build_nodes
    sim, nodes = build_nodes("rft", duration=0.05)
    allocator = next(n for n in nodes if n.get_name() == "allocator")
    client = rclpy.create_node("parameter_client")
    ex = SingleThreadedExecutor()
    for n in [sim, client] + nodes:
        ex.add_node(n)

    def call(future):
        ex.spin_until_future_complete(future, timeout_sec=20.0)
        assert future.done()
        return future.result()

    def set_one(c, name, value):
        return call(c.set_parameters([Parameter(name, value=value)])).results[0]

    try:
        clients = {}
        for n in [sim] + nodes:
            c = clients[n.get_name()] = AsyncParameterClient(client, n.get_name())
            assert c.wait_for_services(timeout_sec=20.0), n.get_name()
            names = call(c.list_parameters()).result.names
            for d in call(c.describe_parameters(names)).descriptors:
                assert d.description or d.name in ("use_sim_time", "start_type_description_service"), (n.get_name(), d.name)
        c = clients["simulator"]
        d = {d.name: d for d in call(c.describe_parameters(["dt", "progress_every"])).descriptors}
        assert d["dt"].read_only and not d["progress_every"].read_only
        assert (d["progress_every"].floating_point_range[0].from_value, d["progress_every"].floating_point_range[0].to_value) == (0.0, 3600.0)
        r = set_one(c, "dt", 0.5)
        assert not r.successful and "read-only" in r.reason and sim.dt == 1e-3
        r = set_one(c, "no_such_parameter", 1.0)
        assert not r.successful and "undeclared" in r.reason        # (rclpy 7.1.6 leaves the name out)
        r = set_one(c, "progress_every", -2.0)
        assert not r.successful and sim.progress_every == 5.0
        assert set_one(c, "progress_every", 0.25).successful and sim.progress_every == 0.25
        assert set_one(c, "command_timeout", 7.0).successful and sim.timeout == 7.0
        c = clients["allocator"]
        r = set_one(c, "failed_motors", ["X9"])
        assert not r.successful and "X9" in r.reason and allocator.comp.failed == []
        assert set_one(c, "failed_motors", ["C2"]).successful and allocator.comp.failed == ["C2"]
        r = set_one(c, "failed_motors", list(allocator.motors))
        assert not r.successful and r.reason and allocator.comp.failed == ["C2"]
        r = set_one(clients["joint_controller_11"], "joint", "21")
        assert not r.successful and "read-only" in r.reason
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in [sim, client] + nodes:
            n.destroy_node()


def _hostile_variants(msg_type, k):
    """A message type's hostile variants: every float NaN, every sequence of floats one long,
    a stale step and a step far ahead (steps as `step` or as the header's stamp, k dt)."""
    import math
    from builtin_interfaces.msg import Time

    def stamped(m, step):
        if hasattr(m, "step"):
            m.step = step
        if hasattr(m, "header"):
            m.header.stamp = Time(sec=int(step * 1e-3), nanosec=int(round((step * 1e-3 % 1) * 1e9)))
        return m

    def fill(m, how):
        for name, kind in m.get_fields_and_field_types().items():
            v = getattr(m, name)
            if kind.startswith("double[") or kind == "sequence<double>":
                n = len(v) if kind.startswith("double[") else 3
                if how == "nan":
                    setattr(m, name, [math.nan] * n)
                elif how == "short" and kind == "sequence<double>":
                    setattr(m, name, [0.0])
            elif kind == "double" and how == "nan":
                setattr(m, name, math.nan)
            elif "/" in kind and not kind.startswith("sequence") and name != "header":
                fill(v, how)
        return m
    out = {"nan": stamped(fill(msg_type(), "nan"), k + 1), "stale": stamped(msg_type(), 1),
           "far ahead": stamped(msg_type(), k + 10 ** 6)}
    if "sequence<double>" in str(msg_type.get_fields_and_field_types()) or "sensor_msgs/JointState" in str(
            msg_type.get_fields_and_field_types()):
        out["short"] = stamped(fill(msg_type(), "short"), k + 1)
    return out


def test_a_hostile_publisher_on_every_subscribed_topic(rclpy_context, offline_half_second):
    """Every data topic a node subscribes to gets NaN, wrong sizes, stale steps and steps far
    ahead from an outside publisher mid-run: all are dropped and counted and the torques are the
    offline run's. Later, well-formed messages (zeros) for the next step on every topic: DDS
    cannot tell them from the real ones (docs/node-graph.md, "Threat model"); they cost
    steps of the safe policy, and the run still ends cleanly."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sprbm_bringup.composed import build_nodes
    from sprbm_sim.ros.common import DATA_QOS
    sim, nodes = build_nodes("rft", duration=0.5, intra_process=False)
    subscribed = {(s.topic_name, s.msg_type) for n in nodes + [sim] for s in n.subscriptions
                  if s.topic_name not in T.GLOBAL and s.topic_name not in {T.resolve(t) for t in (T.READY, T.FAILED_MOTORS, T.PARAMS)}
                  and not s.topic_name.startswith("/parameter_events")}
    bad = rclpy.create_node("hostile_publisher")
    pubs = [(bad.create_publisher(ty, t, DATA_QOS), ty) for t, ty in sorted(subscribed, key=lambda x: x[0])]
    ex = EventsExecutor()
    for n in [sim, bad] + nodes:
        ex.add_node(n)
    sent, k_clean, t_sent = 0, None, None
    try:
        t0 = time.monotonic()
        while not sim.finished and time.monotonic() - t0 < 180:
            ex.spin_once(timeout_sec=0.05)
            if sim.k >= 100 and not sent:
                for pub, ty in pubs:
                    for m in _hostile_variants(ty, sim.k).values():
                        pub.publish(m)
                        sent += 1
                t_sent = time.monotonic()
            if sent and k_clean is None and time.monotonic() - t_sent > 1.0:
                k_clean = sim.k                 # every invalid message has been handled by now
                dropped = sum(sum(n.diag.counts.values()) for n in nodes + [sim] if hasattr(n, "diag"))
                timeouts = sim.diag.counts.get("command timeout", 0)
                for pub, ty in pubs:
                    pub.publish(ty(**({"step": sim.k + 1} if "step" in ty.get_fields_and_field_types() else {})))
        assert sim.finished and sim.exit_code == 0 and sent >= 3 * len(pubs) and len(pubs) >= 15
        u = np.array([h[1] for h in sim.history])[:k_clean]
        assert np.abs(u - offline_half_second.u_M[:len(u)]).max() < 1e-9
        assert dropped >= len(pubs) and timeouts == 0
        assert all(len(n.ports.step.future) < 10 for n in nodes if hasattr(n, "ports"))
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in [sim, bad] + nodes:
            n.destroy_node()
