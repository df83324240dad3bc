"""The closed-loop free-floating plant: conservation laws, drift, integrators, failures."""
import numpy as np
import pytest

import sprbm_sim as ss

U_INTERNAL = np.array([0.01, -0.02, 0.015, 0.01, 0.005, -0.004, 0.003])


def _start(model, q, seed, scale=0.05):
    rng = np.random.default_rng(seed)
    return ss.velocity_from_independent(model, q, scale * rng.standard_normal(11))


@pytest.mark.parametrize("u_M", [None, U_INTERNAL], ids=["no torques", "internal motor torques"])
def test_momentum_is_conserved(model, ext1, u_M):
    v0 = _start(model, ext1, 13)
    run = ss.simulate(model, ext1, v0, 2.0, motor_torques=u_M, record_every=500)
    p = np.array([ss.system_momentum(model, q, v) for q, v in zip(run.q, run.v)])
    scale = np.abs(p[0]).max()
    assert scale > 1e-2
    assert np.abs(p - p[0]).max() / scale < 1e-9
    assert run.residual.max() < 1e-9
    if u_M is not None:   # the torques did something
        assert np.abs(run.q[-1] - ss.simulate(model, ext1, v0, 2.0, record_every=2000).q[-1]).max() > 1e-3


def test_energy_is_conserved_without_torques(model, ext1):
    v0 = _start(model, ext1, 14, scale=0.1)
    run = ss.simulate(model, ext1, v0, 2.0, record_every=250)
    E = np.array([ss.kinetic_energy(model, q, v) for q, v in zip(run.q, run.v)])
    assert np.abs(E - E[0]).max() / E[0] < 1e-7


def test_rk4_agrees_with_solve_ivp(model, ext1):
    v0 = _start(model, ext1, 15, scale=0.2)
    dist = lambda t, q, v: np.array([5e-3 * np.sin(np.pi * t)] * 3 + [1e-3 * np.sin(2 * np.pi * t)] * 3)
    rk = ss.simulate(model, ext1, v0, 1.0, dt=1e-3, motor_torques=U_INTERNAL, disturbance=dist, record_every=1000)
    ref = ss.simulate(model, ext1, v0, 1.0, dt=0.05, motor_torques=U_INTERNAL, disturbance=dist,
                      method="solve_ivp")
    assert np.abs(rk.q[-1] - ref.q[-1]).max() < 1e-6
    assert np.abs(rk.v[-1] - ref.v[-1]).max() < 1e-6
    assert np.abs(rk.q[-1] - ext1).max() > 1e-2      # it moved


def test_cut_wrench_reading_contains_the_motor_torque(model, ext1):
    plant = ss.Plant(model, ext1)
    plant.step(1e-3, u_M=U_INTERNAL)
    W = plant.cut_wrenches()
    assert W.shape == (3, 6)
    for c in range(3):
        axis = model.cut_axis[c]
        assert np.isclose(W[c, :3] @ axis, U_INTERNAL[4 + c])
    # the constraint part satisfies M v' + F_t = tau + J^T lambda
    lam = plant.constraint_multipliers()
    ws = plant.ws
    assert np.allclose(ws.M @ ws.vdot + ws.h, ws.tau + ws.J.T @ lam, atol=1e-10)


def test_failures_are_reported_with_time_and_reason(model, ext1, flexion):
    plant = ss.Plant(model, ext1)
    with pytest.raises(ValueError, match="u_M"):
        plant.step(1e-3, u_M=np.zeros(5))
    with pytest.raises(ValueError, match="dt"):
        plant.step(-1e-3)
    plant.qI_dot[3] = np.nan
    with pytest.raises(ss.NonFiniteStateError) as exc:
        plant.step(1e-3)
    assert "t = 0.000000 s" in str(exc.value)
    # drive theta_12B into the singularity near 4.37 rad where the S centres meet on the axis
    q = ss.set_joint(model, flexion.copy(), "12B", 4.0226)
    vI = np.zeros(11)
    vI[10] = 2.0
    with pytest.raises(ss.SimulationError) as exc:
        ss.simulate(model, q, ss.velocity_from_independent(model, q, vI), 1.0)
    assert exc.value.t > 0 and ("singular" in exc.value.reason or "closure" in exc.value.reason)


def test_fast_sensor_kernels_match_the_reference_path(model, flexion):
    """The plant's compiled cut angles and minimum-norm multipliers against the slow path."""
    plant = ss.Plant(model, flexion)
    plant.step(1e-3, u_M=U_INTERNAL)
    ref = [ss.joint_angle(model, plant.q, c) for c in model.cut_names]
    assert np.allclose(plant.cut_angles(), ref, atol=1e-12)
    ws = plant.ws
    b = ws.M @ ws.vdot + ws.h - ws.tau
    lam_ref = np.linalg.lstsq(ws.J.T, b, rcond=1e-10)[0]
    assert np.allclose(plant.constraint_multipliers(), lam_ref, atol=1e-10)
    from sprbm_control.allocation import G_IM
    assert np.allclose(plant.independent_forces(U_INTERNAL), G_IM(model, plant.q) @ U_INTERNAL, atol=1e-12)


def test_encoders_match_the_api(model, ext1):
    plant = ss.Plant(model, ext1, 0.05 * np.random.default_rng(2).standard_normal(11))
    plant.step(1e-3, u_M=U_INTERNAL)
    ang, rate = plant.encoders()
    for k, name in enumerate(model.motors):
        assert np.isclose(ang[k], ss.joint_angle(model, plant.q, name), atol=1e-12)
        assert np.isclose(rate[k], ss.joint_rate(model, plant.q, plant.v, name), atol=1e-12)


def test_small_dense_kernels_against_numpy():
    """The Cholesky solves and the warm inverse iteration of fastmath.py against LAPACK."""
    from sprbm_sim.fastmath import cholesky_factor, cholesky_into, cholesky_solve_into, smallest_eigenvalue
    rng = np.random.default_rng(3)
    B = rng.standard_normal((15, 14))
    A = B.T @ B
    L = np.zeros_like(A)
    assert cholesky_into(A, L) > 0
    C = cholesky_factor(L)
    assert np.allclose(C @ C.T, A, atol=1e-12) and np.allclose(C, np.linalg.cholesky(A), atol=1e-12)
    b = rng.standard_normal(14)
    x = np.zeros(14)
    cholesky_solve_into(L, b, x)
    assert np.allclose(x, np.linalg.solve(A, b), atol=1e-10)
    u, y = np.ones(14) / np.sqrt(14), np.zeros(14)
    for _ in range(60):
        lam = smallest_eigenvalue(A, L, u, y)
    assert abs(lam - np.linalg.eigvalsh(A)[0]) < 1e-10 * np.linalg.eigvalsh(A)[-1]
    assert cholesky_into(-A, L) == -1.0                 # not positive definite: reported


def test_spatial_inertia_transform_against_numpy():
    """The (E, r) forms of X^T I X (Eq. 25's r~ I r~^T), X v and X^T f against the 6x6 products,
    for the transforms motion_transform_into builds."""
    from sprbm_sim.fastmath import motion_transform_into, x_mv_into, x_tf_into, xt_i_x_add
    from sprbm_sim.spatial import axis_angle
    rng = np.random.default_rng(4)
    for _ in range(5):
        axis = rng.standard_normal(3)
        R = axis_angle(axis / np.linalg.norm(axis), rng.uniform(-3, 3))
        r = rng.standard_normal(3)
        X = np.zeros((6, 6))
        motion_transform_into(R, r, X)
        B = rng.standard_normal((6, 6))
        I = B @ B.T
        out = rng.standard_normal((6, 6))
        ref = out + X.T @ I @ X
        xt_i_x_add(X, r, I, np.zeros((6, 6)), out)
        assert np.abs(out - ref).max() < 1e-12 * np.abs(ref).max()
        v, f, y = rng.standard_normal(6), rng.standard_normal(6), np.zeros(6)
        x_mv_into(X, r, v, y)                                  # twists by X, wrenches by X^T
        assert np.abs(y - X @ v).max() < 1e-13
        x_tf_into(X, r, f, y)
        assert np.abs(y - X.T @ f).max() < 1e-13
        x_tf_into(X, r, f, f)                                  # in place
        assert np.abs(f - y).max() == 0.0


def test_sigma_min_and_multipliers_along_a_run(model, ext1):
    """The plant's warm-started sigma_min and its one-solve multipliers, checked against SVD and
    least squares at every step of a short drift (the fast kernels against the slow path)."""
    plant = ss.Plant(model, ext1, 0.01 * np.random.default_rng(0).standard_normal(11))
    for _ in range(30):
        plant.step(1e-3, u_M=U_INTERNAL)
        ws = plant.ws
        JD = ws.J[:, model.dependent_v]
        assert abs(plant.sigma_min - np.linalg.svd(JD, compute_uv=False)[-1]) < 1e-10
        b = ws.M @ ws.vdot + ws.h - ws.tau
        lam_ref = np.linalg.lstsq(ws.J.T, b, rcond=1e-10)[0]
        assert np.allclose(plant.constraint_multipliers(), lam_ref, atol=1e-12)


def test_stage_zero_reuse_notices_a_state_changed_in_place(model, ext1):
    """RK4's first stage reuses the last evaluation only while the state is the one evaluated."""
    a = ss.Plant(model, ext1)
    a.step(1e-3, u_M=U_INTERNAL)
    a.qI_dot[7] += 0.05                      # changed in place: the workspace is now stale
    b = ss.Plant(model, a.q, a.qI_dot)
    a.step(1e-3, u_M=U_INTERNAL)
    b.step(1e-3, u_M=U_INTERNAL)
    assert np.abs(a.qI_dot - b.qI_dot).max() < 1e-14
    assert np.abs(a.q - b.q).max() < 1e-14
