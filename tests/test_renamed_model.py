"""Sizes and names from the model: a copy of the model file in which every body, joint, cut joint
and motor has another name runs the experiment and the node graph with no code change, and gives
the default model's numbers (only the names differ)."""
import json

import numpy as np
import pytest
import yaml

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_sim.model import DEFAULT_MODEL
from sprbm_sim.scenario import Scenario

from helpers import graph_run_on, run_cli

WORDS = ("hull", "turret", "thigh_x", "thigh_y", "thigh_z", "shin_x", "shin_y", "shin_z", "ball_x", "ball_y",
         "ball_z", "ring_x", "ring_y", "ring_z")


def renamed_model_file(path):
    """Write the default model file with new names for every body (WORDS, in body order), joint
    (<body>_pivot), cut joint (latch_<k>) and so every motor; returns the name map."""
    doc = yaml.safe_load(open(DEFAULT_MODEL))
    bodies = {b["name"]: w for b, w in zip(doc["bodies"], WORDS)}
    cuts = {c["name"]: f"latch_{k}" for k, c in enumerate(doc["cut_joints"])}
    for b in doc["bodies"]:
        b["name"] = bodies[b["name"]]
        b["parent"] = None if b["parent"] is None else bodies[str(b["parent"])]
        b["joint"]["name"] = f"{b['name']}_pivot"
    for c in doc["cut_joints"]:
        c["name"], c["body_a"], c["body_b"] = cuts[c["name"]], bodies[str(c["body_a"])], bodies[str(c["body_b"])]
    names = {**bodies, **cuts}
    doc["motors"] = [names[str(m)] for m in doc["motors"]]
    doc["ft_sensors"] = [cuts[str(c)] for c in doc["ft_sensors"]]
    doc["independent"] = [bodies[str(b)] for b in doc["independent"]]
    doc["states"] = {s: {bodies[str(j)]: v for j, v in st.items()} for s, st in doc["states"].items()}
    with open(path, "w") as fh:
        yaml.safe_dump(doc, fh, sort_keys=False)
    return names


@pytest.fixture(scope="module")
def renamed(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("renamed") / "renamed.yaml")
    names = renamed_model_file(path)
    return path, ss.load_model(path), names


def test_every_name_is_another(renamed, model):
    _, other, _ = renamed
    assert not set(other.body_names) & set(model.body_names)
    assert not set(other.joint_names) & set(model.joint_names)
    assert not set(other.cut_names) & set(model.cut_names) and not set(other.motors) & set(model.motors)


@pytest.mark.parametrize("name, dt, duration", [("rft", 1e-3, 0.3), ("cft", 1e-3, 0.3), ("dft", 1e-4, 0.02),
                                                ("jpd", 1e-3, 0.1), ("rft-paper", 1e-3, 0.05)])
def test_offline_runs_give_the_default_models_numbers(renamed, model, name, dt, duration):
    _, other, _ = renamed
    sc = Scenario(dt=dt, duration=duration)
    a, b = run(name, sc, other), run(name, sc, model)
    assert a.diverged_at is None and len(a.t) == len(b.t)
    for key in ("x1", "u_I", "u_M", "q"):
        assert np.abs(getattr(a, key) - getattr(b, key)).max() < 1e-12, key
    assert np.abs(a.u_M).max() > 1e-4


def test_table2_and_the_experiment_run_on_it(renamed, tmp_path):
    path, other, _ = renamed
    from sprbm_bringup.experiment import main as experiment_main
    from sprbm_sim.cli import main as cli_main
    rc, out, err = run_cli(cli_main, ["table2", "--config", path])
    assert rc == 0, err
    assert "| flexion | 0.2713 | 4.0226 |" in out
    rc, _, err = run_cli(experiment_main, ["paper", "--out", str(tmp_path / "p"), "--config", path, "--controller", "rft",
                                           "--duration", "0.3", "--quick", "--no-figures"])
    assert rc == 0, err
    res = json.loads((tmp_path / "p" / "results.json").read_text())["rft"]
    assert abs(res["tracking_angle_err"] - np.abs(run("rft", Scenario(duration=0.3), other).x1).max()) < 1e-12


@pytest.mark.parametrize("law", ["rft", "cft"])
def test_the_composed_graph_runs_on_it(rclpy_context, renamed, law):
    from sprbm_bringup.composed import build_nodes, run_composed
    path, other, _ = renamed
    off = run(law, Scenario(duration=0.2), other)
    sim, nodes = build_nodes(law, duration=0.2, model_file=path)
    try:
        assert run_composed(sim, nodes, wall_limit=300) == 0
        u = np.array([h[1] for h in sim.history])
        assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
        assert not sim.diag.counts
    finally:
        for n in [sim] + nodes:
            n.destroy_node()


@pytest.mark.slow
def test_the_multiprocess_graph_runs_on_it(ros_domain, renamed, tmp_path):
    path, other, _ = renamed
    _, u = graph_run_on(path, tmp_path)
    off = run("rft", Scenario(duration=0.2), other)
    assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
