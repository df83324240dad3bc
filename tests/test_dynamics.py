"""Open-tree dynamics: Eq. (14), the recursion of Eqs. (15)-(25), and Pinocchio as reference."""
import numpy as np
import pytest

import sprbm_sim as ss
from helpers import random_configuration


@pytest.fixture(scope="module")
def pin_tree(model):
    pr = pytest.importorskip("pinocchio_ref")
    return pr.PinTree(model)


def test_mass_matrix_symmetric_positive_definite(model, flexion):
    rng = np.random.default_rng(8)
    for q in (flexion, random_configuration(model, rng), random_configuration(model, rng)):
        M = ss.mass_matrix(model, q)
        assert M.shape == (25, 25)
        assert np.abs(M - M.T).max() < 1e-14
        assert np.linalg.eigvalsh(M).min() > 1e-4


def test_recursive_form_equals_inverse_mass_matrix(model):
    """Eqs. (15)-(25) (end->root I_1, F_TX; root->end Eq. 23) against M^-1 (F_A - F_t)."""
    rng = np.random.default_rng(9)
    for _ in range(5):
        q = random_configuration(model, rng)
        v = rng.standard_normal(model.nv)
        tau = rng.standard_normal(model.nv)
        f_ext = rng.standard_normal((model.nb, 6))
        M = ss.mass_matrix(model, q)
        h = ss.bias_force(model, q, v, f_ext)
        art = ss.articulated_dynamics(model, q, v, tau, f_ext)
        assert np.abs(art.qdd - np.linalg.solve(M, tau - h)).max() < 1e-10
        # the root's articulated inertia is the whole tree's composite inertia when every
        # joint is... not locked: it is the free-floating articulated inertia, so it must be SPD
        assert np.linalg.eigvalsh(art.I_1[0]).min() > 0


def test_external_wrench_enters_like_a_generalized_force(model):
    rng = np.random.default_rng(10)
    q = random_configuration(model, rng)
    v = np.zeros(model.nv)
    f = np.zeros((model.nb, 6))
    f[0, 3:] = [1.0, 0, 0]          # a force along the bus x axis, at the bus origin
    h = ss.bias_force(model, q, v, f)
    expected = np.zeros(model.nv)
    expected[0] = -1.0               # q_b = [v_b; omega_b]: the force pairs with v_b,x
    assert np.allclose(h, expected, atol=1e-14)


def test_against_pinocchio(model, pin_tree):
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = random_configuration(model, rng)
        v = rng.standard_normal(model.nv)
        tau = rng.standard_normal(model.nv)
        assert np.abs(ss.mass_matrix(model, q) - pin_tree.mass_matrix(q)).max() < 1e-9
        assert np.abs(ss.bias_force(model, q, v) - pin_tree.bias(q, v)).max() < 1e-9
        assert np.abs(ss.articulated_dynamics(model, q, v, tau).qdd - pin_tree.aba(q, v, tau)).max() < 1e-9
