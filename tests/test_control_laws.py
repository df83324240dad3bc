"""Sections IV-V laws against cases worked by hand; the trajectory; the bus law; allocation."""
import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_control.allocation import AllocationError, Allocator, G_IM, motor_columns
from sprbm_control.bus import BusController, attitude_error
from sprbm_control.laws import FiniteTimeGains, finite_time_acceleration
from sprbm_control.trajectory import Poly434
from sprbm_sim.spatial import axis_angle


def _double_integrator(x0, gains, T, dt=1e-4):
    x, v = np.array([x0]), np.array([0.0])
    xs, Vd = [], []
    for _ in range(int(T / dt)):
        a = finite_time_acceleration(x, v, np.zeros(1), gains)
        v = v + dt * a
        x = x + dt * v
        alpha = -gains.K_a1 * x - gains.K_a2 * np.sign(x) * np.abs(x) ** gains.nu     # Eq. (32)
        xs.append(abs(x[0]))
        Vd.append(0.5 * x[0] ** 2 + 0.5 * (v[0] - alpha[0]) ** 2)
    return np.array(xs), np.array(Vd)


def test_finite_time_law_on_a_double_integrator():
    """x'' = a_cmd (a unit-inertia joint with the paper's gains): V_d of Section IV decreases, and
    x1 reaches the lambda_sig neighbourhood in finite time (4.1 s from 0.3 rad) and stays in it."""
    g = FiniteTimeGains.paper(1)
    xs, Vd = _double_integrator(0.3, g, 8.0)
    hit = int(np.argmax(xs < g.lam_sig))
    assert xs[hit] < g.lam_sig and hit * 1e-4 < 5.0
    assert np.all(xs[hit:] < g.lam_sig)
    assert xs[-1] < 1e-9
    outside = xs >= g.lam_sig
    assert np.all(np.diff(Vd[outside]) <= 1e-12)


def test_finite_time_law_settles_faster_from_small_errors():
    """The finite-time bound T <= V0^(1-p) / (c (1-p)) shrinks with the initial error: from
    0.01 rad the neighbourhood is reached in well under half the time needed from 0.3 rad."""
    g = FiniteTimeGains.paper(1)
    t_big = np.argmax(_double_integrator(0.3, g, 6.0)[0] < g.lam_sig)
    t_small = np.argmax(_double_integrator(0.01, g, 6.0)[0] < g.lam_sig)
    assert 0 < t_small < 0.5 * t_big


def test_pd_on_a_known_system(model):
    """rpd-paper's Eq. (50) (the project's law of joint #1) on I q'' = u - F_Tx with I = I_q0 = 1:
    K_P = 30, K_D = 20 give the characteristic roots of s^2 + 20 s + 30 (both real, slowest
    -1.633); the law's F_Tx cancels the bias."""
    from sprbm_control.controllers.paper import PaperRPD
    ctrl = PaperRPD(model)
    x, v, dt, I, F_Tx = 1.0, 0.0, 1e-4, 1.0, 0.37
    for _ in range(int(3.0 / dt)):
        u = ctrl.joint_law(0, x, v, 0.0)(I, F_Tx, 0.0)
        v += dt * (u - F_Tx) / I
        x += dt * v
    slow = -10 + np.sqrt(70)
    assert abs(x - np.exp(slow * 3.0) * 1.0 * (10 + np.sqrt(70)) / (2 * np.sqrt(70))) < 2e-3


def test_poly434_continuity_and_end_conditions():
    p = Poly434(4.0226, 2.0534, 10.0, n_segments=5)
    assert p(0.0) == (4.0226, 0.0, 0.0) and p(10.0) == (2.0534, 0.0, 0.0)
    for kt in p.knots[1:-1]:
        before, after = np.array(p(kt - 1e-9)), np.array(p(kt + 1e-9))
        assert np.allclose(before, after, atol=1e-6)
    x0, v0, a0 = p(1e-9)
    x1, v1, a1 = p(10 - 1e-9)
    assert abs(v0) < 1e-6 and abs(a0) < 1e-6 and abs(v1) < 1e-6 and abs(a1) < 1e-6
    # the velocity is the derivative of the position everywhere
    t = np.linspace(0.1, 9.9, 50)
    for tt in t:
        assert abs((p(tt + 1e-6)[0] - p(tt - 1e-6)[0]) / 2e-6 - p(tt)[1]) < 1e-6
        assert abs((p(tt + 1e-6)[1] - p(tt - 1e-6)[1]) / 2e-6 - p(tt)[2]) < 1e-5
    # quartic ends, cubic middle
    assert [len(c) for c in p.coef] == [5, 4, 4, 4, 5]


def test_attitude_error_properties():
    R = axis_angle(np.array([0.0, 1.0, 0.0]), 0.4)
    Psi, T, _ = attitude_error(R, R)
    assert np.allclose(Psi, 0) and np.allclose(T, 0.5 * np.eye(3))
    phi = np.array([1e-4, -2e-4, 3e-4])
    Psi, _, _ = attitude_error(np.eye(3), axis_angle(phi / np.linalg.norm(phi), np.linalg.norm(phi)))
    assert np.allclose(Psi, phi / 2, rtol=1e-6)          # small-angle limit: half the rotation vector
    # Psi' = T_Psi omega_e (Eq. 44), by finite differences
    A_ed = axis_angle(np.array([0, 1.0, 0]), 0.2)
    A_eb = axis_angle(np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8]), 0.7)
    w = np.array([0.1, -0.2, 0.3])
    dt = 1e-6
    Psi0, T0, _ = attitude_error(A_ed, A_eb)
    Psi1, _, _ = attitude_error(A_ed, A_eb @ axis_angle(w / np.linalg.norm(w), np.linalg.norm(w) * dt))
    assert np.allclose((Psi1 - Psi0) / dt, T0 @ w, atol=1e-5)


def test_bus_law_drives_a_rigid_bus_to_its_target():
    """Eq. (45) on the bus alone (exact inertia): position and attitude errors vanish."""
    bus = BusController(12.5, np.diag([1.2, 1.2, 0.8]))
    r, R, v, w, dt = np.array([0.05, -0.02, 0.01]), axis_angle(np.array([0, 1.0, 0]), 0.2), np.zeros(3), np.zeros(3), 1e-3
    des = (np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    J = np.diag([1.2, 1.2, 0.8])
    for _ in range(4000):
        u = bus.update(r, R, v, w, des)
        vdot = u[:3] / 12.5 - np.cross(w, v)
        wdot = np.linalg.solve(J, u[3:] - np.cross(w, J @ w))
        r = r + dt * (R @ v)
        v = v + dt * vdot
        R = R @ axis_angle(w / (np.linalg.norm(w) + 1e-300), np.linalg.norm(w) * dt) if np.linalg.norm(w) > 0 else R
        w = w + dt * wdot
    assert np.abs(r).max() < 1e-3 and np.abs(attitude_error(np.eye(3), R)[0]).max() < 1e-4


def _bus_law_reference(m_b0, J_b0, M_b, K_b1, K_b2, beta_b, gamma_b, lam, delta, r_b, A_eb, v_b, w_b,
                       A_ed, Om_d, Om_d_dot, r_d, V_d, V_d_dot):
    """Eqs. (44)-(45) written with numpy, term by term as printed (the slow reference)."""
    A_db = A_ed.T @ A_eb
    tr = np.trace(A_db)
    k = 1.0 / (2.0 * np.sqrt(1.0 + tr))
    S = A_db - A_db.T
    Psi = k * np.array([S[2, 1], S[0, 2], S[1, 0]])
    T_Psi = k * (tr * np.eye(3) - A_db.T + 2.0 * np.outer(Psi, Psi))
    A_be = A_eb.T
    x1 = np.concatenate((r_b - r_d, Psi))
    x2 = np.concatenate((v_b - A_be @ V_d, w_b - A_db.T @ Om_d))
    w_e = x2[3:]
    F_tb = np.concatenate((-m_b0 * (A_be @ V_d_dot + np.cross(w_b, v_b) - np.cross(w_b, A_be @ V_d)),
                           -np.cross(w_b, J_b0 @ w_b) - J_b0 @ np.cross(w_b, w_e) - J_b0 @ (A_db.T @ Om_d_dot)))
    x1_dot = np.concatenate((A_eb @ x2[:3], T_Psi @ x2[3:]))
    s = x2 + beta_b * np.sign(x1) * np.abs(x1) ** gamma_b
    fd = np.where(np.abs(x1) >= lam, np.abs(x1), abs(delta))
    return -F_tb - K_b1 * np.sign(s) - K_b2 * s - gamma_b * M_b @ (beta_b * fd ** (gamma_b - 1) * x1_dot)


def test_compiled_bus_law_against_the_numpy_reference():
    """bus_law_into (allocation-free, used by the compiled loop and the bus node) equals Eq. (45)
    written with numpy, over random states, including errors below lambda_sig."""
    from sprbm_control.bus import BusDesired, BusGains, BusLaw, BusLawState, bus_law
    rng = np.random.default_rng(7)
    g = BusGains()
    J = np.diag([1.2, 1.1, 0.8]) + 0.05
    M_b = np.zeros((6, 6))
    M_b[:3, :3], M_b[3:, 3:] = 12.5 * np.eye(3), J
    for scale in (1.0, 1e-4):
        for _ in range(20):
            n1, n2 = rng.standard_normal(3), rng.standard_normal(3)
            A_eb = axis_angle(n1 / np.linalg.norm(n1), rng.uniform(-1, 1))
            A_ed = A_eb @ axis_angle(n2 / np.linalg.norm(n2), scale * rng.uniform(-1, 1))
            args = (12.5, J, M_b, g.K_b1, g.K_b2, g.beta_b, g.gamma_b, g.lam_sig, g.delta_sig,
                    scale * rng.standard_normal(3), A_eb, rng.standard_normal(3), rng.standard_normal(3), A_ed,
                    rng.standard_normal(3), rng.standard_normal(3), np.zeros(3), rng.standard_normal(3),
                    rng.standard_normal(3))
            ref = _bus_law_reference(*args)
            law = BusLaw(*args[:9])
            assert np.abs(bus_law(law, BusLawState(*args[9:13]), BusDesired(*args[13:])) - ref).max() < \
                1e-10 * max(1.0, np.abs(ref).max())
    with pytest.raises(ValueError, match="180 deg"):
        bus_law(law, BusLawState(args[9], np.diag([1.0, -1.0, -1.0]), *args[11:13]), BusDesired(np.eye(3), *args[14:]))


def test_allocation_without_and_with_failures(model, flexion):
    A = G_IM(model, flexion)
    assert A.shape == (5, 7)
    assert np.allclose(A[:4, :4], np.eye(4)) and np.allclose(A[:4, 4:], 0) and np.allclose(A[4, :4], 0)
    g = A[4, 4]
    assert np.allclose(A[4, 4:], g) and -0.9 < g < -0.8        # dtheta_C / dtheta_12B at flexion
    G = ss.independent_map(model, flexion)
    B = motor_columns(model, flexion)
    u_I = np.array([0.02, 0.15, -0.11, 0.11, 0.17])
    for failed in ((), ("C2",), ("C1", "C3")):
        alloc = Allocator(model, failed)
        u_M = alloc.allocate(flexion, u_I)
        for f in failed:
            assert u_M[model.motors.index(f)] == 0.0
        # the generalized forces on the independent joints equal u_I (virtual work through G)
        assert np.allclose((G.T @ B @ u_M)[6:], u_I, atol=1e-12)
        alive = [u_M[model.motors.index(c)] for c in model.cut_names if c not in failed]
        assert np.allclose(alive, alive[0])                       # shared evenly
    with pytest.raises(AllocationError, match="12B"):
        Allocator(model, ("C1", "C2", "C3")).allocate(flexion, u_I)
    with pytest.raises(AllocationError, match="unknown motor"):
        Allocator(model, ("C4",))


def test_poly434_table_equals_the_scalar_profile():
    from sprbm_control.trajectory import Poly434
    p = Poly434(0.3, -0.7, 10.0, t0=1.0)
    ts = np.linspace(-1.0, 13.0, 701)
    P = p.table(ts)
    ref = np.array([p(t) for t in ts]).T
    assert np.allclose(np.array(P), ref, atol=1e-14)


def test_desired_motion_table_against_the_slow_path(model):
    """The compiled desired-motion builder (closure, Eq. 27, J v' + J' v = 0) against the
    one-off API at sample instants, and the bus table against the scalar profiles."""
    import sprbm_sim as ss
    from sprbm_sim.api import _closure
    from sprbm_control.trajectory import DesiredTrajectory, _constraint_bias
    from sprbm_sim.scenario import Scenario
    sc = Scenario(duration=11.0)
    tr = DesiredTrajectory(model, sc)
    for k in (0, 1, 2500, 5000, 9999, 10000, 11000):
        t = tr.t[k]
        th, thd, thdd = tr.independent(min(t, sc.t_track))
        q = tr.q[max(k - 1, 0)].copy()
        q[tr.ind_q] = th
        q = ss.solve_closure(model, q)
        G = ss.independent_map(model, q)
        vI, aI = np.zeros(11), np.zeros(11)
        vI[6:], aI[6:] = thd, thdd
        v = G @ vI
        JD = _closure(model, q)[1][:, model.dependent_v]
        a = G @ aI
        a[model.dependent_v] -= np.linalg.lstsq(JD, _constraint_bias(model, q, v), rcond=None)[0]
        assert np.allclose(tr.q[k], q, atol=1e-10)
        assert np.allclose(tr.v[k], v, atol=1e-10)
        assert np.allclose(tr.a[k], a, atol=1e-9)
        # the bus table against the scalar profiles and euler_zyx_to_rot
        from sprbm_sim.spatial import euler_zyx_to_rot
        e = np.array([p(t) for p in tr.att])
        ref = (euler_zyx_to_rot(e[:, 0]), [0.0, e[1, 1], 0.0], [0.0, e[1, 2], 0.0], np.zeros(3), np.zeros(3),
               np.zeros(3))
        for x, y, z in zip(tr.bus_at(k), tr.bus(t), ref):
            assert np.allclose(x, z, atol=1e-14) and np.allclose(y, z, atol=1e-14)
