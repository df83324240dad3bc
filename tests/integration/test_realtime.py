"""The free-running graph (realtime:=true): the simulator on the wall clock, every controller on
its own timer on the newest messages; misses counted, the safe policy when commands grow old."""
import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario

DT = 0.004
pytestmark = pytest.mark.alone          # on the wall clock: the cores to itself


@pytest.fixture
def free_running(rclpy_context):
    """run(duration, law="rft", **build_nodes options): a free-running composed graph run to its
    end; (simulator, nodes, stats); the nodes destroyed after the test."""
    from sprbm_bringup.composed import build_nodes, run_composed
    made = []

    def run_graph(duration, law="rft", **kw):
        sim, nodes = build_nodes(law, duration=duration, dt=DT, realtime=True, **kw)
        made.extend([sim] + nodes)
        assert run_composed(sim, nodes, wall_limit=60 + 5 * duration) == 0
        return sim, nodes, sim.stats()
    yield run_graph
    for n in made:
        n.destroy_node()


def test_the_free_running_simulator_keeps_the_wall_clock_and_the_controllers_track(free_running):
    """cft, 1 s at a 4 ms period: simulated time within 1 % of the wall time since the start, every
    step integrated with a command once the first has come (its age a few steps at most), every
    node ticking and its inputs' ages counted, and the robot where the lockstep run at the same
    period puts it within 1e-4 rad after 1 s (measured: 3.4e-6, its commands one step old). (cft bears 4 steps of delay on every message;
    rft's tracking here depends on the run's timing, as docs/delay.md measures: a steady command
    age of 2 steps makes it diverge, and 1 run in 7 here ended 0.12 rad off. Its free-running
    run is checked through the replay below, exact whatever the timing.)"""
    sim, nodes, st = free_running(1.0, law="cft", timeout=0.1)
    assert st["mode"] == "realtime" and st["steps"] == 251
    assert 0.99 <= st["rtf"] <= 1.01, st
    assert st["no_command_steps"] < 25 and st["command_age_max"] <= 10, st
    off = run("cft", Scenario(duration=1.0, dt=DT), ss.load_model())
    u = np.array([h[1] for h in sim.history])
    assert u.shape == off.u_M.shape and np.isfinite(u).all()
    assert np.abs(sim.plant.q - off.q[-1]).max() < 1e-4
    assert np.abs(sim.plant.q - off.q[0]).max() > 1e-2         # ... and it has moved
    for n in nodes:
        t = n.ticks.summary()
        assert t["ticks"] > 200 and 0 <= t["input_age_p50"] <= t["input_age_max"] <= 50, (n.get_name(), t)


def test_the_delay_model_replays_a_free_running_run_to_its_torques(free_running, tmp_path):
    """1 s at 4 ms with every node's tick log (tick_log): the delay model's recorded schedule (the
    same components, the ticks in their order, each on the steps it saw; sprbm_bringup.delayed)
    applies the run's motor torques at every step to 1e-6 (measured: identical), though the run
    is not lockstep's; a log that lost the allocator's later ticks is refused, naming the step."""
    from sprbm_bringup.delayed import replay
    sim, nodes, st = free_running(1.0, timeout=0.1, tick_log=str(tmp_path))
    r = replay(str(tmp_path), "rft", Scenario(duration=1.0, dt=DT))
    assert r["u_M"].shape == r["u_M_run"].shape == (251, 7) and np.isfinite(r["u_M"]).all()
    assert np.abs(r["u_M"] - r["u_M_run"]).max() < 1e-6
    off = run("rft", Scenario(duration=1.0, dt=DT), ss.load_model())
    assert np.abs(r["u_M_run"] - off.u_M).max() > 1e-3          # the pipelined passes: not lockstep
    # every tick that stepped is in its node's log, with its input age; the bag report's table
    # and histograms of them
    from sprbm_bringup.bag_report import tick_lines
    from sprbm_sim.ticklog import read_tick_timing
    for n in nodes:
        compute, age = read_tick_timing(str(tmp_path), n.get_name())
        # (of 251 steps a node steps on most: the allocator on 199 in one run, once per new joint step)
        assert list(age) == n.ticks.ages and len(age) > 125 and (compute > 0).all(), n.get_name()
    lines = tick_lines(str(tmp_path), str(tmp_path))
    assert sum(line.startswith("| joint_controller_") for line in lines) == 5 and (tmp_path / "tick_histograms.png").exists()
    z = dict(np.load(tmp_path / "allocator.npz"))
    np.savez(tmp_path / "allocator.npz", keys=z["keys"], t=z["t"][:100], steps=z["steps"][:100])
    with pytest.raises(ValueError, match="applied u_M of step .* which no replayed tick sent"):
        replay(str(tmp_path), "rft", Scenario(duration=1.0, dt=DT))


def test_a_node_slower_than_its_period_counts_misses_and_the_simulator_falls_back(free_running, monkeypatch):
    """The allocator made three periods slow at every tick: it counts its deadline misses, the
    simulator's motor commands grow older than command_timeout (5 ms) and the safe policy takes
    those steps (counted), and the run still ends on the wall clock: no hang. (In one executor
    the slow node delays every node's ticks: the composed graph's nature.)"""
    import time
    from sprbm_control.ros.nodes import AllocatorNode
    tick = AllocatorNode.tick

    def slow(self):
        time.sleep(3 * DT)
        return tick(self)
    monkeypatch.setattr(AllocatorNode, "tick", slow)
    sim, nodes, st = free_running(0.5, timeout=0.005)
    alloc = next(n for n in nodes if n.get_name() == "allocator")
    t = alloc.ticks.summary()
    assert t["misses"] >= 10 and t["misses"] >= 0.8 * t["ticks"], t        # every tick outlasts the period
    assert alloc.diag.counts.get("deadline miss", 0) == t["misses"]
    assert sim.diag.counts.get("command timeout", 0) > 10
    assert st["steps"] == 126 and st["rtf"] > 0.9, st


@pytest.mark.slow
def test_a_killed_controller_leaves_the_free_running_rest_on_time(rclpy_context, procs, tmp_path):
    """Multi-process, free-running at 8 ms (the rate that holds here, docs/performance.md): #21
    killed 1 s into a 4 s run. The simulator stays on the wall clock to the end, the allocator
    goes on sending (with #21's last torque held), and the other nodes keep their period."""
    import json
    import os
    import sys
    import time
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sprbm_interfaces.msg import MotorTorques
    from sprbm_sim.ros import topics as T
    from sprbm_sim.ros.common import DATA_QOS
    b = os.path.dirname(sys.executable)
    common = ["-p", "duration:=4.0", "-p", "dt:=0.008", "-p", "realtime:=true"]
    names = ["allocator", "bus_controller"] + [f"joint_controller_{j}" for j in ("1", "11", "21", "31", "12B")]
    for n in names:
        exe = "joint_controller" if n.startswith("joint_") else n
        procs.start(n, [os.path.join(b, exe), "--ros-args", "-r", f"__node:={n}"] + common)
    stats = tmp_path / "stats.json"
    procs.start("simulator", [os.path.join(b, "simulator"), "--ros-args"] + common +
                ["-p", "command_timeout:=0.1", "-p", f"stats_file:={stats}",
                 "-p", f"expected_nodes:=[{','.join(repr(n) for n in names)}]"])
    watch = rclpy.create_node("watcher")
    steps = []
    watch.create_subscription(MotorTorques, T.MOTOR_TORQUES, lambda m: steps.append(int(m.step)), DATA_QOS)
    ex = EventsExecutor()
    ex.add_node(watch)
    try:
        t0 = time.monotonic()
        while len(steps) < 125:                 # 1 s of commands
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() - t0 < 120, "the graph did not start"
        procs.kill("joint_controller_21")
        killed_at = steps[-1]
        while procs.p["simulator"].poll() is None:
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() - t0 < 180, "the run did not end"
        st = json.load(open(stats))
        assert procs.p["simulator"].returncode == 0 and st["steps"] == 501
        assert 0.99 <= st["rtf"] <= 1.01, st
        assert max(steps) > killed_at + 300 and st["command_age_max"] <= 10, st
    finally:
        ex.shutdown(timeout_sec=1.0)
        watch.destroy_node()


@pytest.mark.slow
def test_the_delay_model_replays_a_multiprocess_free_running_run(ros_domain, tmp_path):
    """start_graph.sh --realtime --tick-log at 8 ms for 2 s, eight processes on their own
    timers: the replay applies the run's motor torques at every step to 1e-6 (measured:
    identical), though eight clocks, not one executor, ordered the ticks."""
    import subprocess
    from helpers import GRAPH_SCRIPT
    from sprbm_bringup.delayed import replay
    r = subprocess.run(["bash", GRAPH_SCRIPT, "--realtime", "--dt", "0.008", "--duration", "2", "--tick-log",
                        str(tmp_path / "ticks"), "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    rep = replay(str(tmp_path / "ticks"), "rft", Scenario(duration=2.0, dt=0.008))
    assert rep["u_M"].shape == (251, 7) and np.isfinite(rep["u_M"]).all()
    assert np.abs(rep["u_M"] - rep["u_M_run"]).max() < 1e-6 and np.abs(rep["u_M_run"]).max() > 1e-2
