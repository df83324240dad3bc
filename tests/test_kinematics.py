"""Recursive kinematics, Eqs. (7)-(13), against finite differences."""
import numpy as np

import sprbm_sim as ss
from sprbm_sim.kinematics import integrate_config
from helpers import random_configuration


def _pose_rate(model, q, v, eps=1e-6):
    """Body twists from finite differences of the body poses along v (body frames)."""
    qp, qm = np.empty_like(q), np.empty_like(q)
    integrate_config(model.kd, q, eps * v, qp)
    integrate_config(model.kd, q, -eps * v, qm)
    Rp, pp, _ = ss.kinematics(model, qp)
    Rm, pm, _ = ss.kinematics(model, qm)
    R, p, _ = ss.kinematics(model, q)
    out = np.zeros((model.nb, 6))
    for i in range(model.nb):
        Rdot = (Rp[i] - Rm[i]) / (2 * eps)
        W = R[i].T @ Rdot
        out[i, :3] = [W[2, 1], W[0, 2], W[1, 0]]
        out[i, 3:] = R[i].T @ (pp[i] - pm[i]) / (2 * eps)
    return out


def test_body_twists_match_finite_differences(model):
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = random_configuration(model, rng)
        v = rng.standard_normal(model.nv)
        V, _ = ss.body_velocities(model, q, v)
        assert np.allclose(V, _pose_rate(model, q, v), atol=1e-7)


def test_nonlinear_acceleration_part_eq_13(model):
    """With constant generalized speeds the body accelerations are the nonlinear part V_t
    alone (Eq. 10: V' = J_V Gamma_T q' + J_V' Gamma_T q, the first term zero)."""
    rng = np.random.default_rng(6)
    q = random_configuration(model, rng)
    v = rng.standard_normal(model.nv)
    eps = 1e-6
    qp, qm = np.empty_like(q), np.empty_like(q)
    # q(t +- eps) along the motion with constant v: second-order accurate midpoint states
    integrate_config(model.kd, q, eps * v, qp)
    integrate_config(model.kd, q, -eps * v, qm)
    Vp, _ = ss.body_velocities(model, qp, v)
    Vm, _ = ss.body_velocities(model, qm, v)
    _, V_t = ss.body_velocities(model, q, v)
    # body-frame twists do not depend on the bus pose, and the joint coordinates move linearly
    # (quaternions by exp, exact to the order that matters here)
    assert np.allclose((Vp - Vm) / (2 * eps), V_t, atol=1e-6)


def test_acceleration_split_eq_10(model):
    """V' = V_0 + V_t (Eq. 10): along a motion with joint accelerations a, the body
    accelerations are J_V a (the linear part, Eq. 12) plus the nonlinear part V_t (Eq. 13)."""
    rng = np.random.default_rng(7)
    q = random_configuration(model, rng)
    v, a = rng.standard_normal(model.nv), rng.standard_normal(model.nv)
    eps = 1e-5
    qp, qm = np.empty_like(q), np.empty_like(q)
    integrate_config(model.kd, q, eps * v + 0.5 * eps ** 2 * a, qp)
    integrate_config(model.kd, q, -eps * v + 0.5 * eps ** 2 * a, qm)
    Vp, _ = ss.body_velocities(model, qp, v + eps * a)
    Vm, _ = ss.body_velocities(model, qm, v - eps * a)
    V_0, _ = ss.body_velocities(model, q, a)     # J_V a: the twist map applied to a
    _, V_t = ss.body_velocities(model, q, v)
    assert np.allclose((Vp - Vm) / (2 * eps), V_0 + V_t, atol=1e-6)
