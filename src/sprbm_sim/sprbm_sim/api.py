"""The public, ROS-free API of sprbm_sim (documented in the README)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .closure import closure_kernel, independent_map_kernel, solve_closure_kernel
from .dynamics import articulated_pass, bias_kernel, mass_matrix_kernel
from .kinematics import (FREE, REVOLUTE, SPHERICAL, body_jacobian_columns, body_twists,
                         forward_kinematics, support_matrix)
from .data import Data
from .model import ModelError
from .configuration import neutral_configuration, set_bus_pose, set_joint  # noqa: F401  (public API)
from .plant import ClosureError, Plant


# -- configuration helpers (configuration.py) ------------------------------------------

def reference_configuration(model, data=None):
    """The model file's assembled configuration (bus at the origin): the crown derived from its
    geometry (`reference_state: {crown: STATE}`, sprbm_sim/reference.py) or given joint by joint."""
    if not model.reference:
        raise ModelError(f"{model.path}: reference_state: missing (needed to find the assembly branch)")
    if "crown" in model.reference:
        from .reference import crown
        return solve_closure(model, crown(model, model.reference["crown"]), data=data)
    q = neutral_configuration(model)
    for name, val in model.reference.items():
        set_joint(model, q, name, val)
    return solve_closure(model, q, data=data)


# -- kinematics ----------------------------------------------------------------------------

# Every function below takes an optional `data` (Data(model), sprbm_sim/data.py): the
# workspace it computes in. Pass one to reuse it over many calls; without one each call makes its
# own. Results are copies, never views of the workspace.

def _data(model, data):
    return Data(model) if data is None else data


def _check_q(model, q):
    q = np.asarray(q, dtype=float)
    if q.shape != (model.nq,):
        raise ValueError(f"q: expected {model.nq} configuration coordinates, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q: non-finite value")
    return q


def _check_v(model, v):
    v = np.asarray(v, dtype=float)
    if v.shape != (model.nv,):
        raise ValueError(f"v: expected {model.nv} generalized speeds (Eqs. (1)-(2)), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("v: non-finite value")
    return v


def kinematics(model, q, data=None):
    """Body poses: (R (nb,3,3) body->inertial, p (nb,3) origins, X (nb,6,6) of Eq. (8))."""
    q = _check_q(model, q)
    ws = _data(model, data).ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    return ws.R.copy(), ws.p.copy(), ws.X.copy()


def body_velocities(model, q, v, data=None):
    """Body twists V_j (Eq. (8)) and nonlinear accelerations V_jt (Eq. (13)), body frames."""
    q, v = _check_q(model, q), _check_v(model, v)
    ws = _data(model, data).ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    body_twists(model.kd, ws.X, v, ws.V, ws.V_t)
    return ws.V.copy(), ws.V_t.copy()


def _cut_frames(model, q, data=None):
    R, p, _ = kinematics(model, q, data)
    out = []
    for c in range(model.nc):
        a, b = model.cut_a[c], model.cut_b[c]
        out.append((R[a] @ model.cut_R_a[c], p[a] + R[a] @ model.cut_p_a[c],
                    R[b] @ model.cut_R_b[c], p[b] + R[b] @ model.cut_p_b[c]))
    return out


def joint_angle(model, q, name, data=None):
    """A revolute joint's angle in the paper's convention (Table II): a tree joint's coordinate,
    or a cut joint's angle (side b relative to side a about the axis, in [0, 2 pi))."""
    q = _check_q(model, q)
    name = str(name).lstrip("#")
    if name in model.cut_names:
        c = model.cut_names.index(name)
        Ra, _, Rb, _ = _cut_frames(model, q, data)[c]
        n = model.cut_axis[c]
        t1 = model.cut_t[c, 0]
        Rrel = Ra.T @ Rb
        u = Rrel @ t1
        return float(np.mod(np.arctan2(np.cross(t1, u) @ n, t1 @ u), 2 * np.pi))
    i = model.body(name)
    if model.jtype[i] != REVOLUTE:
        raise ValueError(f"joint {name!r} is not revolute")
    return float(q[model.q_idx[i]])


def joint_rate(model, q, v, name, data=None):
    name = str(name).lstrip("#")
    v = _check_v(model, v)
    if name in model.cut_names:
        c = model.cut_names.index(name)
        _, _, J_axis = _closure(model, q, data)
        return float(J_axis[c] @ v)
    i = model.body(name)
    return float(v[model.v_idx[i]])


# -- dynamics ------------------------------------------------------------------------------

def mass_matrix(model, q, data=None):
    """M of Eq. (14), (25, 25), velocity order of Eqs. (1)-(2)."""
    q = _check_q(model, q)
    ws = _data(model, data).ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    mass_matrix_kernel(model.kd, ws.X, ws.M, ws.Ic)
    return ws.M.copy()


def bias_force(model, q, v, f_ext=None, data=None):
    """F_t of Eq. (14) (25,): Coriolis/centrifugal generalized forces (zero gravity), minus
    the generalized forces of optional external body wrenches f_ext (nb, 6)."""
    q, v = _check_q(model, q), _check_v(model, v)
    ws = _data(model, data).ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    body_twists(model.kd, ws.X, v, ws.V, ws.V_t)
    f = np.zeros((model.nb, 6)) if f_ext is None else np.asarray(f_ext, dtype=float)
    h = np.zeros(model.nv)
    bias_kernel(model.kd, ws.X, ws.V, ws.V_t, f, h, ws.fb)
    return h


@dataclass
class Articulated:
    qdd: np.ndarray     # accelerations of Eq. (23)
    I_1: np.ndarray     # (nb, 6, 6) articulated inertias of Eq. (25)
    F_TX: np.ndarray    # (nb, 6) articulated nonlinear wrenches of Eq. (25)


def articulated_dynamics(model, q, v, F_A, f_ext=None, data=None):
    """The open tree's accelerations by the recursion of Eqs. (15)-(25)."""
    q, v = _check_q(model, q), _check_v(model, v)
    F_A = np.asarray(F_A, dtype=float)
    ws = _data(model, data).ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    body_twists(model.kd, ws.X, v, ws.V, ws.V_t)
    f = np.zeros((model.nb, 6)) if f_ext is None else np.asarray(f_ext, dtype=float)
    qdd = np.zeros(model.nv)
    I_1 = np.zeros((model.nb, 6, 6))
    F_TX = np.zeros((model.nb, 6))
    articulated_pass(model.kd, ws.X, ws.V, ws.V_t, F_A, f, qdd, I_1, F_TX)
    return Articulated(qdd, I_1, F_TX)


def system_momentum(model, q, v, data=None):
    """(6,) total linear momentum and angular momentum about the inertial origin, inertial frame."""
    q, v = _check_q(model, q), _check_v(model, v)
    data = _data(model, data)
    R, p, _ = kinematics(model, q, data)
    V, _ = body_velocities(model, q, v, data)
    lin = np.zeros(3)
    ang = np.zeros(3)
    for i in range(model.nb):
        h = model.I_body[i] @ V[i]         # [angular about O_i; linear], body frame
        li = R[i] @ h[3:]
        lin += li
        ang += R[i] @ h[:3] + np.cross(p[i], li)
    return np.concatenate([lin, ang])


def mass_properties(model, q, data=None):
    """The whole robot's (mass, centre of mass (3,), inertia about it (3, 3)), inertial frame."""
    R, p, _ = kinematics(model, q, data)
    m = float(np.sum(model.mass))
    c_i = p + np.einsum("iab,ib->ia", R, model.com)          # each body's centre of mass
    com = model.mass @ c_i / m
    J = np.zeros((3, 3))
    for i in range(model.nb):
        d = c_i[i] - com
        J += R[i] @ model.J_C[i] @ R[i].T + model.mass[i] * (d @ d * np.eye(3) - np.outer(d, d))
    return m, com, J


def kinetic_energy(model, q, v, data=None):
    v = _check_v(model, v)
    return 0.5 * float(v @ mass_matrix(model, q, data) @ v)


# -- closure -------------------------------------------------------------------------------

def _closure(model, q, data=None):
    q = _check_q(model, q)
    data = _data(model, data)
    ws = data.ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    body_jacobian_columns(model.kd, q, ws.R, ws.p, ws.W, ws.L)
    closure_kernel(model.kd, data.support, ws)
    return ws.e.copy(), ws.J.copy(), ws.J_axis.copy()


def closure_residual(model, q, data=None):
    """(15,) position-level closure equations at C1-C3 (zero when the loops are closed)."""
    return _closure(model, q, data)[0]


def closure_jacobian(model, q, data=None):
    """(15, 25) velocity-level closure equations: J v = 0 on the constrained motion."""
    return _closure(model, q, data)[1]


def closure_rank(model, q, tol=1e-8, data=None):
    s = np.linalg.svd(closure_jacobian(model, q, data), compute_uv=False)
    return int(np.sum(s > tol * s[0])), s


def independent_map(model, q, data=None):
    """G (25 x 11): v = G q_I (Eq. (27), bus speeds included); rows of q_I are identity."""
    _, J, _ = _closure(model, q, data)
    G = np.zeros((model.nv, len(model.independent_v)))
    independent_map_kernel(J, model.independent_v, model.dependent_v, G)
    return G


def G_thetaI(model, q, data=None):
    """q_theta = G_thetaI q_thetaI of Eq. (27): the 19 joint rates from the 5 independent
    joint rates (bus speeds excluded; they do not enter the closure)."""
    G = independent_map(model, q, data)
    return G[6:, 6:]


def velocity_from_independent(model, q, qI_dot, data=None):
    qI_dot = np.asarray(qI_dot, dtype=float)
    n = len(model.independent_v)
    if qI_dot.shape != (n,):
        raise ValueError(f"qI_dot: expected the {n} independent speeds of Eq. (3), got shape {qI_dot.shape}")
    return independent_map(model, q, data) @ qI_dot


def solve_closure(model, q, tol=1e-12, max_iter=50, data=None):
    """Close the loops: Newton on the dependent coordinates, independent ones held.
    Raises ClosureError when no closed configuration is found near q (for instance a loop
    whose geometry is not a mobile Bricard) or SingularConfigurationError."""
    from .plant import SingularConfigurationError
    q = _check_q(model, q).copy()
    data = _data(model, data)
    it, res, sig = solve_closure_kernel(model.kd, data.support, model.dependent_v, q, tol, max_iter, data.ws)
    if sig < 1e-10:
        raise SingularConfigurationError(0.0, f"dependent block is singular (sigma_min {sig:.2e})")
    if res > max(tol, 1e-10):
        raise ClosureError(0.0, f"the loops do not close near this configuration: residual {res:.3e} "
                           f"after {it} Newton steps (least-squares minimum); is the loop a mobile Bricard?")
    for i in range(model.nb):
        if model.jtype[i] == SPHERICAL:
            qi = model.q_idx[i]
            q[qi:qi + 4] /= np.linalg.norm(q[qi:qi + 4])
    return q


def independent_values(model, q):
    """The independent joint angles of Eq. (3) (bus excluded), in model.independent order."""
    return np.array([q[model.q_idx[model.body(n)]] for n in model.independent[1:]])


def move_independent(model, q, target, steps=40, data=None):
    """Continuation from closed configuration q to the independent joint values ``target``
    (dict joint -> angle), re-closing at every step, so the assembly branch is kept."""
    data = _data(model, data)
    q = solve_closure(model, q, data=data)
    start = {n: q[model.q_idx[model.body(n)]] for n in target}
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        for n, val in target.items():
            q[model.q_idx[model.body(n)]] = (1 - s) * start[n] + s * float(val)
        q = solve_closure(model, q, data=data)
    return q


def table2_state(model, name, bus_position=(0.0, 0.0, 0.0), bus_quaternion=(1.0, 0.0, 0.0, 0.0), data=None):
    """The closed configuration (29,) at a Table II state: "flexion", "max_extension_1",
    "max_extension_2" (or any state of the model file's ``states``)."""
    if name not in model.states:
        raise KeyError(f"unknown state {name!r}; known: {', '.join(model.states)}")
    data = _data(model, data)
    q = reference_configuration(model, data)
    q = move_independent(model, q, model.states[name], data=data)
    return set_bus_pose(model, q, bus_position, bus_quaternion)


# -- simulation ----------------------------------------------------------------------------

@dataclass
class Run:
    t: np.ndarray            # (N,)
    q: np.ndarray            # (N, 29)
    v: np.ndarray            # (N, 25)
    ft_wrenches: np.ndarray  # (N, 3, 6) F/T readings at C1-C3 (see Plant.cut_wrenches)
    residual: np.ndarray     # (N,) closure residual


def _input(value, n, name):
    if value is None:
        return lambda t, q, v: np.zeros(n)
    if callable(value):
        return value
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers, got shape {arr.shape}")
    return lambda t, q, v: arr


def simulate(model, q, v, t_end, dt=1e-3, motor_torques=None, bus_wrench=None, disturbance=None,
             record_every=1, method="rk4", rtol=1e-11, atol=1e-12):
    """Integrate the closed-loop plant from (q, v) for t_end seconds by RK4.

    motor_torques (7), bus_wrench (6) and disturbance (6): constant arrays or functions
    f(t, q, v). Motor torques and the bus wrench are sampled at the start of each step and
    held (a digital controller); the disturbance is sampled at the RK4 stage times.
    v is the full velocity (25); only its independent part (Eq. (3)) is used, the rest follows.
    method="solve_ivp" is the reference mode: each step is integrated by scipy's DOP853 at
    rtol/atol (same held inputs; the disturbance is then evaluated continuously)."""
    if method not in ("rk4", "solve_ivp"):
        raise ValueError(f"method must be 'rk4' or 'solve_ivp', got {method!r}")
    if not (np.isfinite(t_end) and t_end >= 0):
        raise ValueError(f"t_end must be a non-negative number, got {t_end}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt}")
    v = _check_v(model, v)
    plant = Plant(model, q, v[model.independent_v])
    nm = len(model.motors)
    fu, fb, fd = _input(motor_torques, nm, "motor_torques"), _input(bus_wrench, 6, "bus_wrench"), \
        _input(disturbance, 6, "disturbance")
    n_steps = int(round(t_end / dt))
    T, Q, Vs, FT, RES = [], [], [], [], []

    def record():
        T.append(plant.t)
        Q.append(plant.q.copy())
        Vs.append(plant.v)
        FT.append(plant.cut_wrenches())
        RES.append(plant.residual)

    plant.u_M = np.asarray(fu(plant.t, plant.q, plant.v), dtype=float)
    plant.evaluate(fd(plant.t, plant.q, plant.v))
    record()
    for k in range(n_steps):
        qk, vk = plant.q.copy(), plant.v
        u = fu(plant.t, qk, vk)
        w = fb(plant.t, qk, vk)
        if method == "rk4":
            plant.step(dt, u, w, lambda t: fd(t, qk, vk))
        else:
            _reference_step(plant, dt, u, w, lambda t: fd(t, qk, vk), rtol, atol)
        if (k + 1) % record_every == 0 or k == n_steps - 1:
            record()
    return Run(np.array(T), np.array(Q), np.array(Vs), np.array(FT), np.array(RES))


def _reference_step(plant, dt, u_M, bus_wrench, dist_fn, rtol, atol):
    from scipy.integrate import solve_ivp
    from .kinematics import normalize_quaternions
    nq = plant.model.nq
    plant.u_M = np.asarray(u_M, dtype=float)
    plant.bus_wrench = np.asarray(bus_wrench, dtype=float)
    guess = plant.q.copy()

    def f(t, y):
        q = y[:nq].copy()
        normalize_quaternions(plant.kd, q)
        q[plant.model.dependent_q] = guess[plant.model.dependent_q]
        qdot, a, _ = plant.derivative(q, y[nq:], dist_fn(t))
        return np.concatenate([qdot, a])

    y0 = np.concatenate([plant.q, plant.qI_dot])
    sol = solve_ivp(f, (plant.t, plant.t + dt), y0, method="DOP853", rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed at t = {plant.t:.6f}: {sol.message}")
    q = sol.y[:nq, -1].copy()
    normalize_quaternions(plant.kd, q)
    plant.q = q
    plant.qI_dot = sol.y[nq:, -1].copy()
    plant.t += dt
    plant.evaluate(dist_fn(plant.t))


def warm_up(model, q0, dt, disturbance):
    """A throwaway plant's first step from q0, its cut wrenches and its sensor readings: every
    kernel the simulator's step calls, compiled or loaded from numba's cache, before the
    simulator's readiness handshake (and by compile_once's ROS-free part, beside the messages'
    build). Returns the model's SensorLayout."""
    from .sensors import SensorLayout
    warm = Plant(model, q0)
    warm.step(dt, np.zeros(len(model.motors)), np.zeros(6), disturbance)
    warm.cut_wrenches()
    layout = SensorLayout(model)
    layout.read(warm, layout.empty())
    return layout
