"""The four packages as a real ROS 2 workspace: colcon builds them (tools/colcon_build.sh), the
nodes are installed where ros2 run looks, and start_graph.sh, installed with sprbm_bringup, runs
the graph from install/ on the sourced workspace, not from the source tree's .venv."""
import os
import shutil
import subprocess
import sys
import time

from sprbm_sim.ros import topics as T

import pytest

TOP = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def _sourced(ws, command, **env):
    """`command` in bash after sourcing the workspace, in an environment without the venv's."""
    base = dict(HOME=os.environ.get("HOME", "/tmp"), PATH="/usr/bin:/bin",
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"], **env)
    return subprocess.run(["bash", "-c", f"source install/setup.bash && {command}"], cwd=ws, env=base,
                          capture_output=True, text=True, timeout=300)


def _sourced_env(ws, **env):
    """The environment after sourcing the workspace (the venv's left out), for Popen."""
    r = _sourced(ws, "env -0", **env)
    assert r.returncode == 0, r.stderr
    return dict(kv.split("=", 1) for kv in r.stdout.split("\0") if "=" in kv)


@pytest.mark.slow
def test_colcon_workspace_installs_and_runs_the_graph(tmp_path, ros_domain, procs):
    if shutil.which("colcon", path=os.path.dirname(sys.executable)) is None:
        pytest.skip("colcon is not installed in the venv (requirements.txt has it)")
    ws = tmp_path / "ws"
    r = subprocess.run(["bash", os.path.join(TOP, "tools", "colcon_build.sh"), str(ws)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    for pkg, node in (("sprbm_sim", "simulator"), ("sprbm_control", "joint_controller"), ("sprbm_control", "allocator"),
                      ("sprbm_control", "bus_controller"), ("sprbm_bringup", "recorder"),
                      ("sprbm_bringup", "start_graph.sh")):
        assert os.access(ws / "install" / pkg / "lib" / pkg / node, os.X_OK), node
    # one node, as ros2 run would start it: it imports from install/ and validates its parameters
    r = _sourced(ws, "install/sprbm_control/lib/sprbm_control/joint_controller --ros-args -p joint:=99")
    assert r.returncode == 2 and "parameter 'joint'" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    py = open(ws / "install" / "sprbm_sim" / "lib" / "sprbm_sim" / "simulator").readline()[2:].strip()
    r = _sourced(ws, f"{py} -c 'import sprbm_control.ros.nodes as n; print(n.__file__)'")
    assert r.stdout.strip().startswith(str(ws / "install")), r.stdout + r.stderr
    # the script from install/ finds the nodes on the sourced workspace (numba off: the install
    # copies' kernels would need a cold compile of their own, numba caching by source path)
    r = _sourced(ws, f"bash install/sprbm_bringup/lib/sprbm_bringup/start_graph.sh --duration 0.02 "
                     f"--log-dir {tmp_path / 'logs'} --bag {tmp_path / 'bag'}", NUMBA_DISABLE_JIT="1")
    assert r.returncode == 0 and "done" in r.stdout, r.stdout + r.stderr
    from sprbm_bringup.bag_report import read_bag
    assert len(read_bag(str(tmp_path / "bag"))[T.MOTOR_TORQUES]) == 21
    # by hand from install/, each node as ros2 run starts it (its executable under
    # install/<pkg>/lib/<pkg>/, the installed parameter file), one by one in a shuffled order a
    # second apart: the run is the offline one
    import random
    import numpy as np
    import sprbm_sim as ss
    from sprbm_bringup.runner import run
    from sprbm_control.graph import controller_nodes
    from sprbm_sim.scenario import Scenario
    env = _sourced_env(ws, NUMBA_DISABLE_JIT="1")
    cfg = ws / "install" / "sprbm_bringup" / "share" / "sprbm_bringup" / "config" / "sprbm.yaml"
    bag = tmp_path / "bag-by-hand"
    run_args = ["--params-file", str(cfg), "-p", "duration:=0.02", "-p", "record:=true"]
    exe = lambda pkg, name: str(ws / "install" / pkg / "lib" / pkg / name)     # noqa: E731
    starts = [(n.name, [exe(n.package, n.executable), "--ros-args"] + run_args +
               (["-r", f"__node:={n.name}"] if n.executable == "joint_controller" else []))
              for n in controller_nodes("rft", ss.load_model())]
    starts.append(("recorder", [exe("sprbm_bringup", "recorder"), "--ros-args"] + run_args + ["-p", f"bag_path:={bag}"]))
    random.Random(7).shuffle(starts)
    starts.insert(2, ("simulator", [exe("sprbm_sim", "simulator"), "--ros-args"] + run_args))
    for name, argv in starts:
        procs.start(name, argv, env=env)
        time.sleep(1.0)
    assert procs.p["simulator"].wait(timeout=240) == 0, open(tmp_path / "simulator.log").read()[-2000:]
    procs.stop_all()
    assert "ready: starting" in open(tmp_path / "simulator.log").read()
    u = np.array([m.torque for m in read_bag(str(bag))[T.MOTOR_TORQUES]])
    off = run("rft", Scenario(duration=0.02, dt=1e-3), ss.load_model())
    assert u.shape == off.u_M.shape == (21, 7) and np.abs(u - off.u_M).max() < 1e-9
