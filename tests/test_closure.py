"""Loop closure at C1-C3: Jacobian, rank, partition (3)-(4), Eq. (27), solver, Table II."""
import copy

import numpy as np
import pytest
import yaml

import sprbm_sim as ss
from sprbm_sim.kinematics import integrate_config

PAPER_THETA_I2 = {"flexion": 5.8795, "max_extension_1": 5.1731, "max_extension_2": 4.1101}


@pytest.mark.parametrize("state", list(PAPER_THETA_I2))
def test_table2_dependent_joints(model, state):
    q = ss.table2_state(model, state)
    assert np.abs(ss.closure_residual(model, q)).max() < 1e-12
    for leg in ("12", "22", "32"):
        assert abs(ss.joint_angle(model, q, leg) - PAPER_THETA_I2[state]) < 5e-3
    rank, s = ss.closure_rank(model, q)
    assert rank == 14 and s[14] < 1e-12 * s[0]


def test_jacobian_matches_residual_rate(model, ext1):
    """J v is the time derivative of the residual along any motion (at a closed state)."""
    rng = np.random.default_rng(12)
    v = rng.standard_normal(model.nv)
    eps = 1e-6
    qp, qm = np.empty_like(ext1), np.empty_like(ext1)
    integrate_config(model.kd, ext1, eps * v, qp)
    integrate_config(model.kd, ext1, -eps * v, qm)
    rate = (ss.closure_residual(model, qp) - ss.closure_residual(model, qm)) / (2 * eps)
    assert np.allclose(ss.closure_jacobian(model, ext1) @ v, rate, atol=1e-7)


def test_bus_and_base_rotation_do_not_enter_the_closure(model, ext1):
    J = ss.closure_jacobian(model, ext1)
    assert np.abs(J[:, :7]).max() == 0.0


def test_independent_map_eq_27(model, flexion):
    G = ss.independent_map(model, flexion)
    J = ss.closure_jacobian(model, flexion)
    assert G.shape == (25, 11)
    assert np.abs(J @ G).max() < 1e-11
    assert np.allclose(G[model.independent_v], np.eye(11))
    G_th = ss.G_thetaI(model, flexion)
    assert G_th.shape == (19, 5)
    # the cut-joint rates depend only on theta_12B: about -0.847 at flexion (geometry.md)
    J_axis = ss.api._closure(model, flexion)[2]
    dC = J_axis @ G
    assert np.allclose(dC[:, :10], 0, atol=1e-10)
    assert np.allclose(dC[:, 10], dC[0, 10]) and -0.9 < dC[0, 10] < -0.8


def test_closure_solver_moves_along_the_branch(model, ext1):
    q = ss.move_independent(model, ext1, {"11": 0.1, "21": 0.0, "31": -0.05, "12B": 2.5})
    assert np.abs(ss.closure_residual(model, q)).max() < 1e-12
    assert np.isclose(q[model.q_idx[model.body("21")]], 0.0)


def test_non_mobile_bricard_is_detected(tmp_path):
    """One twist of 31 deg makes the 6R loop rigid: no closed configuration at the given
    independent joints, and the solver says so instead of returning a 'solution'."""
    with open(ss.DEFAULT_MODEL) as fh:
        raw = yaml.safe_load(fh)
    raw = copy.deepcopy(raw)
    raw["cut_joints"][0]["origin_a"]["rpy"][0] = float(np.deg2rad(31.0))
    p = tmp_path / "rigid.yaml"
    p.write_text(yaml.safe_dump(raw))
    m = ss.load_model(p)
    with pytest.raises(ss.ClosureError, match="do not close"):
        ss.table2_state(m, "flexion")
