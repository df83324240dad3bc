"""The plant: constrained forward dynamics of the closed-loop, free-floating SPRBM.

The true model (Table I) is integrated in the 11 independent coordinates of Eq. (3) by
fixed-step RK4 (default 1 ms). At every stage the 14 dependent coordinates are re-solved
from the independent ones by the closure's Newton solver (coordinate partitioning), so the
closure residual stays at solver tolerance (1e-12), and the dependent speeds follow from
Eq. (27). Inputs: the seven motor torques u_M (#1, #11, #21, #31, C1, C2, C3), a bus wrench
and a disturbance wrench on the bus (both [force; torque] in the bus frame, acting on the
generalized speeds q_b = [v_b; omega_b] of Eq. (1)). Outputs: the state derivative, the
cut-joint wrenches that the six-axis F/T sensors at C1-C3 read, and the encoder readings.
"""
from __future__ import annotations

import numpy as np

from ._jit import njit
from .closure import (closure_bias_kernel, closure_kernel, cut_angles_kernel, independent_map_kernel,
                      min_norm_multipliers, solve_closure_kernel)
from .dynamics import bias_kernel, mass_matrix_kernel
from .kinematics import (body_jacobian_columns, body_twists, config_rate, forward_kinematics,
                         normalize_quaternions, support_matrix)

CLOSURE_TOL = 1e-12
ST_OK, ST_CLOSURE, ST_SINGULAR, ST_NONFINITE = 0, 1, 2, 3


class SimulationError(RuntimeError):
    """The state left the valid region; ``t`` and ``reason`` say when and why."""

    def __init__(self, t, reason):
        super().__init__(f"t = {t:.6f} s: {reason}")
        self.t = t
        self.reason = reason


class ClosureError(SimulationError):
    """The loops C1-C3 could not be closed at the given independent coordinates."""


class SingularConfigurationError(SimulationError):
    """The dependent-coordinate block lost rank: the independent joints no longer fix the pose."""


class NonFiniteStateError(SimulationError):
    """NaN or Inf in the state."""


def make_workspace(model):
    """Preallocated arrays for the kernels (Pinocchio's Data)."""
    nb, nv, nc = model.nb, model.nv, model.nc
    nI = len(model.independent_v)
    return dict(
        R=np.zeros((nb, 3, 3)), p=np.zeros((nb, 3)), Rrel=np.zeros((nb, 3, 3)),
        X=np.zeros((nb, 6, 6)), W=np.zeros((nv, 3)), L=np.zeros((nv, 3)),
        J=np.zeros((5 * nc, nv)), e=np.zeros(5 * nc), J_axis=np.zeros((nc, nv)),
        G=np.zeros((nv, nI)), V=np.zeros((nb, 6)), V_t=np.zeros((nb, 6)),
        gam=np.zeros(5 * nc), M=np.zeros((nv, nv)), h=np.zeros(nv), f_ext=np.zeros((nb, 6)),
        v=np.zeros(nv), vdot=np.zeros(nv), qdot=np.zeros(model.nq), tau=np.zeros(nv),
    )


def motor_map(model):
    """For each motor of u_M: (velocity index, -1) for a tree joint, (-1, cut index) for a cut."""
    mv, mc = [], []
    for name in model.motors:
        if name in model.cut_names:
            mv.append(-1)
            mc.append(model.cut_names.index(name))
        else:
            i = model.body(name)
            if model.nv_of(i) != 1:
                raise ValueError(f"motor at {name!r}: only single-axis joints can carry motors")
            mv.append(int(model.v_idx[i]))
            mc.append(-1)
    return np.array(mv, dtype=np.int64), np.array(mc, dtype=np.int64)


@njit
def generalized_force(J_axis, motor_v, motor_c, u_M, bus_wrench, dist, tau):
    """tau of Eq. (14) from the inputs: tree motors on their coordinate, cut motors through the
    rate of their cut angle (a torque pair on the two halves), bus wrenches on q_b."""
    tau[:] = 0.0
    for k in range(u_M.shape[0]):
        if motor_v[k] >= 0:
            tau[motor_v[k]] += u_M[k]
        else:
            tau += u_M[k] * J_axis[motor_c[k]]
    # bus: q_b = [v_b; omega_b], so [force; torque] in the bus frame are its generalized forces
    tau[:6] += bus_wrench + dist


@njit
def rhs_kernel(kd, support, ind, dep, motor_v, motor_c, q, vI, u_M, bus_wrench, dist, bus_held, a_bus,
               R, p, Rrel, X, W, L, J, e, J_axis, G, V, V_t, gam, M, h, f_ext, v, vdot,
               qdot, tau):
    """One evaluation of the constrained dynamics. q is updated in place (dependent
    coordinates re-solved); returns (status, vI', closure residual, sigma_min).
    bus_held: the bus's accelerations are prescribed (a_bus, its q_b'), a diagnostic plant in
    which the bus follows its desired motion exactly whatever the arm does."""
    nI = ind.shape[0]
    out = np.zeros(nI)
    for k in range(q.shape[0]):
        if not np.isfinite(q[k]):
            return ST_NONFINITE, out, 0.0, 0.0
    for k in range(nI):
        if not np.isfinite(vI[k]):
            return ST_NONFINITE, out, 0.0, 0.0
    it, res, sig = solve_closure_kernel(kd, support, dep, q, CLOSURE_TOL, 25, R, p, Rrel, X, W, L, J, e, J_axis)
    if sig < 1e-9:
        return ST_SINGULAR, out, res, sig
    if res > 1e-9:
        return ST_CLOSURE, out, res, sig
    JD = independent_map_kernel(J, ind, dep, G)
    v[:] = G @ vI
    Mr = np.empty((nI, nI))
    F = np.empty(nI)
    c = _reduced_dynamics(kd, dep, JD, G, R, p, X, v, V, V_t, gam, M, h, f_ext, Mr, F)
    generalized_force(J_axis, motor_v, motor_c, u_M, bus_wrench, dist, tau)
    rhs = G.T @ tau - F
    if bus_held:
        out[:6] = a_bus
        out[6:] = np.linalg.solve(np.ascontiguousarray(Mr[6:, 6:]), rhs[6:] - Mr[6:, :6] @ a_bus)
    else:
        out = np.linalg.solve(Mr, rhs)
    vdot[:] = G @ out + c
    config_rate(kd, q, v, qdot)
    for k in range(nI):
        if not np.isfinite(out[k]):
            return ST_NONFINITE, out, res, sig
    return ST_OK, out, res, sig


@njit
def _reduced_dynamics(kd, dep, JD, G, R, p, X, v, V, V_t, gam, M, h, f_ext, Mr, F):
    """From the closure's G onwards: Mr = G^T M G, F = G^T (F_t + M c); returns c, the
    velocity-product part of the dependent accelerations (J v' + J' v = 0)."""
    body_twists(kd, X, v, V, V_t)
    closure_bias_kernel(kd, R, p, V, V_t, gam)
    mass_matrix_kernel(kd, X, M)
    f_ext[:, :] = 0.0
    bias_kernel(kd, X, V, V_t, f_ext, h)
    c = np.zeros(v.shape[0])
    cD = -np.linalg.solve(JD.T @ JD, JD.T @ gam)
    for k in range(dep.shape[0]):
        c[dep[k]] = cD[k]
    Mr[:, :] = G.T @ M @ G
    F[:] = G.T @ (h + M @ c)
    return c


@njit
def reduced_terms_kernel(kd, support, ind, dep, q, v, R, p, Rrel, X, W, L, J, e, J_axis, G, V, V_t, gam, M, h,
                         f_ext, Mr, F):
    """The closed-loop dynamics in the independent coordinates at a closed configuration q and
    velocity v (Eq. 46's M_theta10 and F_t,theta1 for the whole system): Mr = G^T M G and
    F = G^T (F_t + M c), c the velocity-product part of the dependent accelerations."""
    forward_kinematics(kd, q, R, p, Rrel, X)
    body_jacobian_columns(kd, q, R, p, W, L)
    closure_kernel(kd, R, p, W, L, support, J, e, J_axis)
    JD = independent_map_kernel(J, ind, dep, G)
    _reduced_dynamics(kd, dep, JD, G, R, p, X, v, V, V_t, gam, M, h, f_ext, Mr, F)


@njit
def rk4_kernel(kd, support, ind, dep, motor_v, motor_c, q, vI, u_M, bus_wrench, d0, dmid, d1, dt,
               bus_held, ab0, abm, ab1,
               R, p, Rrel, X, W, L, J, e, J_axis, G, V, V_t, gam, M, h, f_ext, v, vdot, qdot, tau):
    """One RK4 step of length dt with u_M and the bus wrench held (zero-order hold) and the
    disturbance sampled at the stage times. Updates q and vI in place; returns (status,
    residual, sigma_min) of the last evaluation."""
    q0 = q.copy()
    v0 = vI.copy()
    kq = np.zeros((4, q.shape[0]))
    kv = np.zeros((4, vI.shape[0]))
    qs = q.copy()
    vs = vI.copy()
    coef = (0.0, 0.5, 0.5, 1.0)
    res = 0.0
    sig = 0.0
    for s in range(4):
        if s > 0:
            qs[:] = q0 + coef[s] * dt * kq[s - 1]
            normalize_quaternions(kd, qs)
            vs[:] = v0 + coef[s] * dt * kv[s - 1]
        dist = d0 if s == 0 else (dmid if s < 3 else d1)
        a_bus = ab0 if s == 0 else (abm if s < 3 else ab1)
        st, a, res, sig = rhs_kernel(kd, support, ind, dep, motor_v, motor_c, qs, vs, u_M, bus_wrench,
                                     dist, bus_held, a_bus, R, p, Rrel, X, W, L, J, e, J_axis, G, V, V_t,
                                     gam, M, h, f_ext, v, vdot, qdot, tau)
        if st != ST_OK:
            return st, res, sig
        kq[s] = qdot
        kv[s] = a
    q[:] = q0 + dt / 6.0 * (kq[0] + 2 * kq[1] + 2 * kq[2] + kq[3])
    normalize_quaternions(kd, q)
    vI[:] = v0 + dt / 6.0 * (kv[0] + 2 * kv[1] + 2 * kv[2] + kv[3])
    return ST_OK, res, sig


def _as_wrench(value, name):
    arr = np.zeros(6) if value is None else np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ValueError(f"{name}: expected 6 numbers [force(3); torque(3)] in the bus frame, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: non-finite value {arr}")
    return arr


class Plant:
    """The true free-floating SPRBM with its sensors.

    State: ``q`` (29: configuration, dependent part kept closed) and ``qI_dot`` (11: the
    independent speeds of Eq. 3). ``v`` (25) is the full velocity of Eqs. (1)-(2)."""

    def __init__(self, model, q, qI_dot=None, t=0.0, bus_motion=None):
        self.model = model
        self.kd = model.kd
        self.support = support_matrix(model)
        self.ind = model.independent_v
        self.dep = model.dependent_v
        self.motor_v, self.motor_c = motor_map(model)
        self.ws = make_workspace(model)
        self.q = np.array(q, dtype=float).copy()
        if self.q.shape != (model.nq,):
            raise ValueError(f"q: expected {model.nq} coordinates, got shape {self.q.shape}")
        self.qI_dot = np.zeros(len(self.ind)) if qI_dot is None else np.array(qI_dot, dtype=float).copy()
        if self.qI_dot.shape != (len(self.ind),):
            raise ValueError(f"qI_dot: expected {len(self.ind)} independent speeds, got shape {self.qI_dot.shape}")
        self.t = float(t)
        self.u_M = np.zeros(len(model.motors))
        self.bus_wrench = np.zeros(6)
        self.residual = 0.0
        self.sigma_min = 0.0
        self._qI_ddot = np.zeros(len(self.ind))
        # diagnostic: bus_motion(t) -> the bus's prescribed q_b' (6); None: free-floating
        self.bus_motion = bus_motion
        self.evaluate()

    # -- core ---------------------------------------------------------------------------
    def _ws_args(self):
        w = self.ws
        return (w["R"], w["p"], w["Rrel"], w["X"], w["W"], w["L"], w["J"], w["e"], w["J_axis"],
                w["G"], w["V"], w["V_t"], w["gam"], w["M"], w["h"], w["f_ext"], w["v"], w["vdot"],
                w["qdot"], w["tau"])

    def _bus_args(self, t):
        if self.bus_motion is None:
            return False, np.zeros(6)
        return True, np.asarray(self.bus_motion(t), dtype=float)

    def _check(self, st, res, sig):
        if st == ST_OK:
            return
        if st == ST_NONFINITE:
            raise NonFiniteStateError(self.t, "non-finite number in the state or its derivative")
        if st == ST_SINGULAR:
            raise SingularConfigurationError(
                self.t, f"singular configuration: smallest singular value of the dependent block {sig:.3e}")
        raise ClosureError(self.t, f"closure residual {res:.3e} above 1e-9 (Newton did not converge)")

    def evaluate(self, disturbance=None):
        """Re-solve the closure at the current state and fill the workspace (M, G, v, v', ...)."""
        dist = _as_wrench(disturbance, "disturbance")
        st, a, res, sig = rhs_kernel(self.kd, self.support, self.ind, self.dep, self.motor_v, self.motor_c,
                                     self.q, self.qI_dot, self.u_M, self.bus_wrench, dist, *self._bus_args(self.t),
                                     *self._ws_args())
        self._check(st, res, sig)
        self.residual, self.sigma_min = res, sig
        self._qI_ddot = a
        return a

    def step(self, dt, u_M=None, bus_wrench=None, disturbance=None):
        """Advance by dt with u_M and bus_wrench held; ``disturbance`` is a 6-vector or a
        function of t giving one (sampled at the RK4 stage times)."""
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"dt must be a positive number, got {dt}")
        self.u_M = np.zeros(len(self.model.motors)) if u_M is None else np.asarray(u_M, dtype=float).reshape(-1)
        if self.u_M.shape != (len(self.model.motors),):
            raise ValueError(f"u_M: expected {len(self.model.motors)} motor torques, got shape {self.u_M.shape}")
        self.bus_wrench = _as_wrench(bus_wrench, "bus_wrench")
        if callable(disturbance):
            d0, dm, d1 = (_as_wrench(disturbance(self.t + c * dt), "disturbance") for c in (0.0, 0.5, 1.0))
        else:
            d0 = dm = d1 = _as_wrench(disturbance, "disturbance")
        held, ab0 = self._bus_args(self.t)
        _, abm = self._bus_args(self.t + 0.5 * dt)
        _, ab1 = self._bus_args(self.t + dt)
        st, res, sig = rk4_kernel(self.kd, self.support, self.ind, self.dep, self.motor_v, self.motor_c,
                                  self.q, self.qI_dot, self.u_M, self.bus_wrench, d0, dm, d1, float(dt),
                                  held, ab0, abm, ab1, *self._ws_args())
        self._check(st, res, sig)
        self.t += dt
        self.evaluate(d1)

    def derivative(self, q, qI_dot, disturbance=None):
        """(q', qI'') at an arbitrary state with the held inputs, leaving the plant's state
        alone (q is closed first). For reference integrators such as solve_ivp."""
        qs = np.array(q, dtype=float).copy()
        vs = np.array(qI_dot, dtype=float).copy()
        dist = _as_wrench(disturbance, "disturbance")
        st, a, res, sig = rhs_kernel(self.kd, self.support, self.ind, self.dep, self.motor_v, self.motor_c,
                                     qs, vs, self.u_M, self.bus_wrench, dist, *self._bus_args(self.t),
                                     *self._ws_args())
        self._check(st, res, sig)
        qdot = self.ws["qdot"].copy()
        self.evaluate()  # restore the workspace to the plant's own state
        return qdot, a, qs

    # -- outputs ------------------------------------------------------------------------
    @property
    def v(self):
        return self.ws["v"].copy()

    @property
    def vdot(self):
        return self.ws["vdot"].copy()

    def cut_wrenches(self):
        """What the six-axis F/T sensors at C1-C3 read: the wrench that side a exerts on side
        b, at the joint, in the cut frame of side a, [moment(3); force(3)], (nc, 6). It is the
        constraint part (Gamma_S directions, the minimum-norm solution where the Bricard's
        redundancy leaves it open) plus the motor torque about the joint axis."""
        m = self.model
        lam = self.constraint_multipliers()
        out = np.zeros((m.nc, 6))
        for c in range(m.nc):
            t1, t2 = m.cut_t[c]
            out[c, :3] = lam[5 * c] * t1 + lam[5 * c + 1] * t2
            out[c, 3:] = lam[5 * c + 2:5 * c + 5]
            k = m.motors.index(m.cut_names[c]) if m.cut_names[c] in m.motors else -1
            if k >= 0:
                out[c, :3] += self.u_M[k] * m.cut_axis[c]
        return out

    def constraint_multipliers(self):
        """The 15 closure multipliers (minimum norm): M v' + F_t = tau + J^T lambda."""
        w = self.ws
        return min_norm_multipliers(w["J"], w["M"] @ w["vdot"] + w["h"] - w["tau"])

    def cut_angles(self):
        """The C1-C3 encoder angles (paper convention) at the current state."""
        out = np.zeros(self.model.nc)
        cut_angles_kernel(self.kd, self.ws["R"], out)
        return out

    def independent_forces(self, u_M):
        """u_I = G_IM u_M (Eq. 5) at the current state, from the plant's own G and cut axes."""
        w = self.ws
        tau = np.zeros(self.model.nv)
        generalized_force(w["J_axis"], self.motor_v, self.motor_c, np.asarray(u_M, dtype=float),
                          np.zeros(6), np.zeros(6), tau)
        return (w["G"].T @ tau)[6:]

    def encoders(self):
        """Angle and rate at each driven joint (order of u_M), from the current workspace."""
        cut = self.cut_angles()
        v = self.ws["v"]
        ang = np.empty(len(self.model.motors))
        rate = np.empty(len(self.model.motors))
        for k in range(len(self.model.motors)):
            if self.motor_v[k] >= 0:
                ang[k] = self.q[self.model.q_idx[self.model.body(self.model.motors[k])]]
                rate[k] = v[self.motor_v[k]]
            else:
                ang[k] = cut[self.motor_c[k]]
                rate[k] = self.ws["J_axis"][self.motor_c[k]] @ v
        return ang, rate

    @property
    def state(self):
        return self.q.copy(), self.qI_dot.copy()
