"""The worked example of docs/controllers.md: `jpd`, added as one file, runs offline, in
sprbm-experiment and in the node graph, and does what its law says."""
import json
import subprocess
import sys

import numpy as np

import sprbm_sim as ss
from sprbm_bringup.runner import run
from sprbm_control.registry import graph_of, make_controller, names
from sprbm_sim.scenario import Scenario


def test_jpd_is_registered_and_centralized():
    assert "jpd" in names() and graph_of("jpd") == "centralized"


def test_jpd_law_at_one_state(model, flexion):
    """u_I = Mr_II (q_d'' - K_P x1 - K_D x2) + Mr_Ib q_b,d'' + F_I at a state with errors, against
    the reduced model's terms taken from the plant (the true model scaled like the nominal one)."""
    from helpers import controller_step, step_input_of
    from sprbm_sim.topology import topology
    nominal = ss.load_model(scale=5 / 6)
    ctrl = make_controller("jpd", nominal)
    rng = np.random.default_rng(2)
    plant = ss.Plant(nominal, flexion, 0.05 * rng.standard_normal(11))
    q, v = plant.q, plant.v
    qd, vd, ad = q.copy(), v.copy(), 0.1 * rng.standard_normal(nominal.nv)
    joints = topology(nominal).joints
    iq = [nominal.q_idx[nominal.body(j)] for j in joints]
    iv = [nominal.v_idx[nominal.body(j)] for j in joints]
    qd[iq] -= 0.01
    vd[iv] += 0.02
    u = controller_step(ctrl, step_input_of(nominal, q=q, v=v, des_q=qd, des_v=vd, des_a=ad)).u_I
    d = plant.ws                                     # Mr, F of the plant's own evaluation at (q, v)
    a = ad[iv] - 100.0 * 0.01 - 20.0 * (-0.02)
    expect = d.Mr[6:, 6:] @ a + d.Mr[6:, :6] @ ad[:6] + d.F[6:]
    assert np.abs(u - expect).max() < 1e-9 * np.abs(expect).max()
    assert np.abs(expect).max() > 1e-3


def test_jpd_tracks_offline(model):
    res = run("jpd", Scenario(duration=2.0), model)
    assert res.diverged_at is None
    assert np.abs(res.x1).max() < 1e-3 and np.abs(res.u_M).max() < 1.0


def test_jpd_in_the_experiment(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sprbm_bringup.experiment", "paper", "--out", str(tmp_path / "p"),
                        "--controller", "jpd", "--duration", "0.3", "--quick", "--no-figures"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "p" / "results.json").read_text())
    offline = run("jpd", Scenario(duration=0.3), ss.load_model(), compiled=False)
    assert abs(res["jpd"]["tracking_angle_err"] - np.abs(offline.x1).max()) < 1e-12


def test_jpd_in_the_composed_graph(rclpy_context):
    from sprbm_bringup.composed import build_nodes, run_composed
    off = run("jpd", Scenario(duration=0.2), ss.load_model())
    sim, nodes = build_nodes("jpd", duration=0.2)
    try:
        assert run_composed(sim, nodes, wall_limit=300) == 0
        u = np.array([h[1] for h in sim.history])
        assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
        assert np.abs(off.u_M).max() > 1e-4
    finally:
        for n in [sim] + nodes:
            n.destroy_node()
