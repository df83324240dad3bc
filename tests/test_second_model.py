"""A second model file (tests/data/sprbm_long_legs.yaml: other leg lengths, joint radius, masses
and inertias) runs the experiment and the node graph with no code change: the topology, the
reference configuration and every subsystem's parameters come from the file."""
import json
import os

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario

from helpers import graph_run_on, run_cli

VARIANT = os.path.join(os.path.dirname(__file__), "data", "sprbm_long_legs.yaml")


@pytest.fixture(scope="module")
def variant():
    return ss.load_model(VARIANT)


def test_the_variant_is_another_robot(variant, model):
    """Its Table II states close on its own geometry, with other dependent angles, and its
    subsystems announce its own parameters."""
    from sprbm_sim.subsystem import SubsystemModel
    for state in ("flexion", "max_extension_1", "max_extension_2"):
        q = ss.table2_state(variant, state)
        assert np.abs(ss.closure_residual(variant, q)).max() < 1e-12
        assert ss.closure_rank(variant, q)[0] == 14
    a, b = ss.table2_state(variant, "flexion"), ss.table2_state(model, "flexion")
    assert abs(ss.joint_angle(variant, a, "12") - ss.joint_angle(model, b, "12")) > 0.1
    sub = SubsystemModel.from_model(variant, "11")
    assert sub.mass.tolist() == [0.7, 0.7, 0.65] and np.allclose(sub.p_place[1], [0.52, 0, 0])


def test_the_experiment_runs_on_the_variant(tmp_path, variant):
    from sprbm_bringup.experiment import main as experiment_main
    rc, _, err = run_cli(experiment_main, ["paper", "--out", str(tmp_path / "p"), "--config", VARIANT, "--controller", "rft",
                                           "--duration", "1.0", "--quick", "--no-figures"])
    assert rc == 0, err
    res = json.loads((tmp_path / "p" / "results.json").read_text())["rft"]
    offline = run("rft", Scenario(duration=1.0), variant)
    default = run("rft", Scenario(duration=1.0), ss.load_model())
    assert res["diverged_at"] is None and res["tracking_angle_err"] < 1e-3
    assert abs(res["tracking_angle_err"] - np.abs(offline.x1).max()) < 1e-12
    assert abs(res["tracking_angle_err"] - np.abs(default.x1).max()) > 1e-9     # another robot's run


@pytest.mark.slow
def test_the_graph_runs_on_the_variant(ros_domain, tmp_path, variant):
    """One process per node, every node given the variant's file: the recorded motor torques are
    the offline run's on the variant."""
    from sprbm_sim.ros import topics as T
    msgs, u = graph_run_on(VARIANT, tmp_path)
    off = run("rft", Scenario(duration=0.2), variant)
    assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
    msgs = msgs[T.PARAMS]
    legs = [m.mass[0] for m in msgs if m.joint in ("11", "21", "31")]   # the nominal masses, x 5/6
    assert len(legs) == 3 and np.allclose(legs, 0.7 * 5 / 6)
