"""docs/controllers.md's promise: a controller written as that page says, in a file of its own
on SPRBM_CONTROLLER_PATH with nothing else edited, runs offline and in the node graph (composed,
and one process per node) with the same motor torques."""
import os
import re
import subprocess

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.ros import topics as T
from sprbm_sim.scenario import Scenario

DOC = os.path.join(os.path.dirname(__file__), "..", "docs", "controllers.md")
SCRIPT = os.path.join(os.path.dirname(__file__), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
DURATION = 0.2


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """The page's code blocks that register a controller, written to a folder of their own, and
    that folder on SPRBM_CONTROLLER_PATH (for this process and the ones it starts)."""
    blocks = re.findall(r"```python\n(.*?)```", open(DOC).read(), re.S)
    code = [b for b in blocks if "@register(" in b]
    assert len(code) == 2, "docs/controllers.md: expected a centralized and a distributed example"
    folder = tmp_path_factory.mktemp("controllers")
    for k, b in enumerate(code):
        (folder / f"doc_example_{k}.py").write_text(b)
    old = os.environ.get("SPRBM_CONTROLLER_PATH")
    os.environ["SPRBM_CONTROLLER_PATH"] = str(folder)
    try:
        yield folder
    finally:
        if old is None:
            del os.environ["SPRBM_CONTROLLER_PATH"]
        else:
            os.environ["SPRBM_CONTROLLER_PATH"] = old


@pytest.fixture(scope="module")
def offline(plugin):
    model = ss.load_model()
    return {name: run(name, Scenario(duration=DURATION), model) for name in ("mine", "mine-distributed")}


def test_the_documented_controllers_register_where_the_page_says(plugin):
    from sprbm_control.registry import graph_of, names
    assert {"mine", "mine-distributed"} <= set(names())
    assert graph_of("mine") == "centralized" and graph_of("mine-distributed") == "distributed"


@pytest.mark.parametrize("name", ["mine", "mine-distributed"])
def test_offline_runs_and_moves_the_motors(offline, name):
    res = offline[name]
    assert res.diverged_at is None, res.failure
    assert len(res.t) == int(round(DURATION / 1e-3)) + 1 and np.abs(res.u_M).max() > 1e-5


@pytest.mark.parametrize("name", ["mine", "mine-distributed"])
def test_composed_graph_equals_offline(rclpy_context, offline, name):
    from sprbm_bringup.composed import build_nodes, run_composed
    sim, nodes = build_nodes(name, duration=DURATION)
    try:
        assert run_composed(sim, nodes, wall_limit=300) == 0
        u = np.array([h[1] for h in sim.history])
        assert u.shape == offline[name].u_M.shape
        assert np.abs(u - offline[name].u_M).max() < 1e-9
        assert not sim.diag.counts
    finally:
        for n in [sim] + nodes:
            n.destroy_node()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mine", "mine-distributed"])
def test_multiprocess_graph_equals_offline(ros_domain, tmp_path, offline, name):
    from sprbm_bringup.bag_report import read_bag
    bag = tmp_path / "bag"
    r = subprocess.run(["bash", SCRIPT, "--controller", name, "--duration", str(DURATION), "--bag", str(bag),
                        "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True, timeout=300,
                       env=os.environ.copy())
    assert r.returncode == 0, r.stderr + r.stdout
    u = np.array([m.torque for m in read_bag(str(bag))[T.MOTOR_TORQUES]])
    assert u.shape == offline[name].u_M.shape
    assert np.abs(u - offline[name].u_M).max() < 1e-9
