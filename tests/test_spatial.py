"""Appendix A identities, Eqs. (51)-(59)."""
import numpy as np

from sprbm_sim import spatial as sp


def test_skew_is_cross_product():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(3), rng.standard_normal(3)
    assert np.allclose(sp.skew(a) @ b, np.cross(a, b), atol=1e-15)


def test_position_transform_composes_as_eq_54():
    rng = np.random.default_rng(1)
    r1, r2 = rng.standard_normal(3), rng.standard_normal(3)
    # Eq. (54): r~_{j,o(j)} r~_{Cj,o(j)} = r~_{Cj} with r_{j,o(j)} + r_{Cj,o(j)} = r_{Cj} (Eq. 6)
    assert np.allclose(sp.r_tilde(r1) @ sp.r_tilde(r2), sp.r_tilde(r1 + r2), atol=1e-15)
    assert np.allclose(np.linalg.inv(sp.r_tilde(r1)), sp.r_tilde(-r1), atol=1e-15)


def test_parallel_axis_form_of_eq_56():
    rng = np.random.default_rng(2)
    m, c = 0.6, rng.standard_normal(3)
    A = rng.standard_normal((3, 3))
    J_C = A @ A.T + np.eye(3)
    I = sp.inertia_at_origin(m, c, J_C)
    S = m * c
    J_O = J_C + m * (c @ c * np.eye(3) - np.outer(c, c))
    expected = np.block([[J_O, sp.skew(S)], [-sp.skew(S), m * np.eye(3)]])
    assert np.allclose(I, expected, atol=1e-13)
    # the kinetic energy of any twist is the same computed at O or at C (Eq. 57)
    V = rng.standard_normal(6)
    V_C = sp.r_tilde(c).T @ V
    assert np.isclose(V @ I @ V, V_C @ sp.inertia_at_com(m, J_C) @ V_C)


def test_projection_matrices_are_orthogonal_eq_59():
    axis = np.array([0.3, -0.5, 0.8])
    GT, GS = sp.Gamma_T_revolute(axis), sp.Gamma_S_revolute(axis)
    assert np.allclose(GT.T @ GT, np.eye(1))
    assert np.allclose(GS.T @ GS, np.eye(5))
    assert np.allclose(GS.T @ GT, 0)
    assert np.allclose(GT.T @ GS, 0)
    GT, GS = sp.Gamma_T_spherical(), sp.Gamma_S_spherical()
    assert np.allclose(GS.T @ GT, 0) and np.allclose(GT.T @ GT, np.eye(3)) and np.allclose(GS.T @ GS, np.eye(3))


def test_motion_transform_matches_rigid_body_velocity():
    rng = np.random.default_rng(3)
    A = sp.quat_to_rot(sp.quat_exp(rng.standard_normal(3)))   # F_j -> F_c
    r = rng.standard_normal(3)                                # O_j relative to O_c, in F_c
    V_c = rng.standard_normal(6)
    V_j = sp.motion_transform(A, r) @ V_c
    w_c, v_c = V_c[:3], V_c[3:]
    assert np.allclose(V_j[:3], A.T @ w_c)
    assert np.allclose(V_j[3:], A.T @ (v_c + np.cross(w_c, r)))


def test_quaternions():
    rng = np.random.default_rng(4)
    Q = sp.quat_exp(rng.standard_normal(3))
    R = sp.quat_to_rot(Q)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(R), 1.0)
    Q2 = sp.rot_to_quat(R)
    assert np.allclose(sp.quat_to_rot(Q2), R, atol=1e-14)
    P = sp.quat_exp(rng.standard_normal(3))
    assert np.allclose(sp.quat_to_rot(sp.quat_mul(Q, P)), R @ sp.quat_to_rot(P), atol=1e-14)
    assert np.allclose(sp.axis_angle(np.array([0, 0, 1.0]), 0.3), sp.rpy_to_rot([0, 0, 0.3]))


def test_the_array_quaternion_product_is_the_kernels_row_by_row():
    """quat_mul_many (numpy, the URDF joint states' passes) against the compiled quat_mul on each
    row."""
    rng = np.random.default_rng(5)
    A = np.array([sp.quat_exp(rng.standard_normal(3)) for _ in range(6)])
    B = np.array([sp.quat_exp(rng.standard_normal(3)) for _ in range(6)])
    AB = sp.quat_mul_many(A, B)
    assert AB.shape == (6, 4)
    for i in range(6):
        assert np.abs(AB[i] - sp.quat_mul(A[i], B[i])).max() < 1e-15
    assert np.abs(sp.quat_mul_many(A[0], B[0]) - sp.quat_mul(A[0], B[0])).max() < 1e-15    # one pair: (4,)
