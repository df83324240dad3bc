"""The plant: constrained forward dynamics of the closed-loop, free-floating SPRBM.

The true model (Table I) is integrated in the 11 independent coordinates of Eq. (3) by
fixed-step RK4 (default 1 ms), by coordinate partitioning with projection: the stages are
evaluated at the predicted configuration, and the end of every step is closed by the closure's
Newton solver, so the closure residual at every step is at solver tolerance (1e-12); the
dependent speeds always follow from Eq. (27) (rk4_kernel). Inputs: the seven motor torques u_M (#1, #11, #21, #31, C1, C2, C3), a bus wrench
and a disturbance wrench on the bus (both [force; torque] in the bus frame, acting on the
generalized speeds q_b = [v_b; omega_b] of Eq. (1)). Outputs: the state derivative, the
cut-joint wrenches that the six-axis F/T sensors at C1-C3 read, and the encoder readings.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._jit import njit
from .closure import (closure_at, closure_bias_kernel, cut_angles_kernel, dependent_solve, factor_dependent,
                      independent_map_factored, newton_closure)
from .dynamics import bias_kernel, mass_matrix_kernel
from .fastmath import cholesky_into, cholesky_solve_into, smallest_eigenvalue
from .kinematics import body_twists, config_rate, normalize_quaternions, support_matrix
from .data import Data, PlantData, PlantModel
from .model import KernelData

CLOSURE_TOL = 1e-12
# Below this smallest singular value of the dependent block J_D the dependent speeds amplify
# the independent ones more than ~1000-fold (the paper's scenario stays above 0.1), and a fixed
# step can jump between assembly branches: the plant stops with SingularConfigurationError.
SINGULAR_TOL = 1e-3
ST_OK, ST_CLOSURE, ST_SINGULAR, ST_NONFINITE = 0, 1, 2, 3


class SimulationError(RuntimeError):
    """The state left the valid region; ``t`` and ``reason`` say when and why."""

    def __init__(self, t, reason):
        super().__init__(f"t = {t:.6f} s: {reason}")
        self.t = t
        self.reason = reason

    def __reduce__(self):           # picklable (a Monte Carlo worker hands it to the parent)
        return type(self), (self.t, self.reason)


class ClosureError(SimulationError):
    """The loops C1-C3 could not be closed at the given independent coordinates."""


class SingularConfigurationError(SimulationError):
    """The dependent-coordinate block lost rank: the independent joints no longer fix the pose."""


class NonFiniteStateError(SimulationError):
    """NaN or Inf in the state."""


@njit(borrow=True)
def generalized_force(J_axis, motor_v, motor_c, u_M, bus_wrench, dist, tau):
    """tau of Eq. (14) from the inputs: tree motors on their coordinate, cut motors through the
    rate of their cut angle (a torque pair on the two halves), bus wrenches on q_b, and the
    disturbance: its first 6 entries a wrench on the bus, any more a generalized force on the
    coordinates after them (a disturbance on the joints)."""
    tau[:] = 0.0
    for k in range(u_M.shape[0]):
        if motor_v[k] >= 0:
            tau[motor_v[k]] += u_M[k]
        else:
            row = J_axis[motor_c[k]]
            for r in range(tau.shape[0]):
                tau[r] += u_M[k] * row[r]
    # bus: q_b = [v_b; omega_b], so [force; torque] in the bus frame are its generalized forces
    for r in range(6):
        tau[r] += bus_wrench[r]
    for r in range(dist.shape[0]):
        tau[r] += dist[r]


@njit(borrow=True, inner=True)
def _all_finite(x):
    for k in range(x.shape[0]):
        if not np.isfinite(x[k]):
            return False
    return True


@njit(borrow=True, inner=True)
def dynamics_terms(kd, support, ind, dep, q, vI, project, d):
    """Everything of one evaluation that does not depend on the inputs, into d: the closure
    (Newton on the dependent coordinates when project, else the kinematics at q as it is), G of
    Eq. (27), v = G vI, M and F_t of Eq. (14), c (the velocity-product part of the dependent
    accelerations, J v' + J' v = 0), and the reduced dynamics Mr = G^T M G (factored) and
    F = G^T (F_t + M c). Returns (status, closure residual, sigma_min of J_D; NaN unless
    project: the singularity check belongs to closed states)."""
    d.q_eval[0] = np.nan         # d is being overwritten: it holds no closed state until success
    if not (_all_finite(q) and _all_finite(vI)):
        return ST_NONFINITE, 0.0, 0.0
    if project:
        it, res = newton_closure(kd, support, dep, q, CLOSURE_TOL, np.int64(25), d)   # a value: _jit.njit
        if it < 0:
            return ST_SINGULAR, res, 0.0
    else:
        res = closure_at(kd, support, q, d)
    if factor_dependent(d.J, dep, d.JDT, d.N, d.LN) <= 0.0:
        return ST_SINGULAR, res, 0.0
    sig = np.nan                 # checked where the state is closed; RK4's stages lie between
    if project:
        if d.warm[0] == 0.0:     # a cold start of the inverse iteration: converge it once
            for _ in range(20):
                smallest_eigenvalue(d.N, d.LN, d.sv, d.sy)
            d.warm[0] = 1.0
        sig = np.sqrt(max(smallest_eigenvalue(d.N, d.LN, d.sv, d.sy), 0.0))
        if sig < SINGULAR_TOL:
            return ST_SINGULAR, res, sig
        if res > 1e-9:
            return ST_CLOSURE, res, sig
    independent_map_factored(d.J, ind, dep, d.JDT, d.LN, d.G, d.col, d.tmp)
    nv, nI = d.G.shape
    for r in range(nv):
        acc = 0.0
        for k in range(nI):
            acc += d.G[r, k] * vI[k]
        d.v[r] = acc
    body_twists(kd, d.X, d.v, d.V, d.V_t)
    closure_bias_kernel(kd, d)
    mass_matrix_kernel(kd, d.X, d.M, d.Ic)
    d.f_ext[:, :] = 0.0
    bias_kernel(kd, d.X, d.V, d.V_t, d.f_ext, d.h, d.fb)
    dependent_solve(d.JDT, d.LN, d.gam, d.col, d.tmp)
    d.c[:] = 0.0
    for k in range(dep.shape[0]):
        d.c[dep[k]] = d.col[k]
    # columns of G that are unit vectors (the bus and #1 move no loop): M G and G^T M G read M.
    # G^T and (M G)^T are stored row by row, so that every product below runs along contiguous
    # rows (M is symmetric: (M G)^T's row k is M's row ind[k] plus G-weighted rows dep[s]).
    for k in range(nI):
        d.trivial[k] = 1.0
        for r in range(dep.shape[0]):
            if d.G[dep[r], k] != 0.0:
                d.trivial[k] = 0.0
                break
        for r in range(nv):
            d.GT[k, r] = d.G[r, k]
    for k in range(nI):                    # MGT = (M G)^T
        ik = ind[k]
        for r in range(nv):
            d.MGT[k, r] = d.M[ik, r]
        if d.trivial[k] == 0.0:
            for s in range(dep.shape[0]):
                g = d.G[dep[s], k]
                ds = dep[s]
                for r in range(nv):
                    d.MGT[k, r] += g * d.M[ds, r]
    for a in range(nI):                    # Mr = G^T M G, F = G^T (F_t + M c)
        for b in range(a + 1):
            if d.trivial[a] == 1.0:
                acc = d.MGT[b, ind[a]]
            else:
                acc = 0.0
                for r in range(nv):
                    acc += d.GT[a, r] * d.MGT[b, r]
            d.Mr[a, b] = acc
            d.Mr[b, a] = acc
        acc = 0.0
        for r in range(nv):
            acc += d.GT[a, r] * d.h[r] + d.MGT[a, r] * d.c[r]
        d.F[a] = acc
    if cholesky_into(d.Mr, d.LM) <= 0.0:
        return ST_SINGULAR, res, sig
    config_rate(kd, q, d.v, d.qdot)
    if project:                  # the closed state d now describes (RK4's stage 0 may reuse it)
        for k in range(q.shape[0]):
            d.q_eval[k] = q[k]
        for k in range(vI.shape[0]):
            d.v_eval[k] = vI[k]
    return ST_OK, res, sig


class PlantInputs(NamedTuple):
    """What acts on the plant over one step (rk4_kernel): u_M and the bus wrench held
    (zero-order hold), the disturbance and the bus-held diagnostic's prescribed bus accelerations
    at the step's start, middle and end."""
    u_M: np.ndarray             # (n_motors,)
    bus_wrench: np.ndarray      # (6,) [force; torque], bus frame
    dist: np.ndarray            # (3, 6 or nv) the disturbance at t, t + dt/2, t + dt (generalized_force)
    bus_held: bool              # the bus's accelerations prescribed (a diagnostic plant)
    a_bus: np.ndarray           # (3, 6) its q_b' at t, t + dt/2, t + dt


@njit(borrow=True)
def accelerations(pm, u_M, bus_wrench, dist, bus_held, a_bus, d):
    """The input-dependent rest of an evaluation: tau of Eq. (14), then Mr q_I'' = G^T tau - F
    into d.aI and v' = G q_I'' + c into d.vdot. Returns a status."""
    generalized_force(d.J_axis, pm.motor_v, pm.motor_c, u_M, bus_wrench, dist, d.tau)
    nv, nI = d.G.shape
    for a in range(nI):
        acc = -d.F[a]
        for r in range(nv):
            acc += d.GT[a, r] * d.tau[r]
        d.rhs[a] = acc
    if bus_held:                 # the arm's rows with the bus's accelerations given
        for k in range(6):
            d.aI[k] = a_bus[k]
        n = nI - 6
        for a in range(n):
            acc = d.rhs[6 + a]
            for k in range(6):
                acc -= d.Mr[6 + a, k] * a_bus[k]
            d.rb[a] = acc
        if cholesky_into(d.Mr[6:, 6:], d.LC) <= 0.0:
            return ST_SINGULAR
        cholesky_solve_into(d.LC, d.rb[:n], d.aI[6:])
    else:
        cholesky_solve_into(d.LM, d.rhs, d.aI)
    for r in range(nv):
        acc = d.c[r]
        for k in range(nI):
            acc += d.G[r, k] * d.aI[k]
        d.vdot[r] = acc
    return ST_OK if _all_finite(d.aI) else ST_NONFINITE


@njit(borrow=True)
def rhs_kernel(pm, q, vI, u_M, bus_wrench, dist, bus_held, a_bus, d):
    """One evaluation of the constrained dynamics at (q, vI); q is closed in place. Leaves
    q_I'' in d.aI, v' in d.vdot, q' in d.qdot; returns (status, residual, sigma_min).
    bus_held: the bus's accelerations are prescribed (a_bus, its q_b'), a diagnostic plant in
    which the bus follows its desired motion exactly whatever the arm does."""
    st, res, sig = dynamics_terms(pm.kd, pm.support, pm.ind, pm.dep, q, vI, bool(True), d)
    if st != ST_OK:
        return st, res, sig
    return accelerations(pm, u_M, bus_wrench, dist, bus_held, a_bus, d), res, sig


@njit(borrow=True)
def reduced_terms_kernel(kd, support, ind, dep, q, v, d):
    """The closed-loop dynamics in the independent coordinates at a closed configuration q and
    velocity v (Eq. 46's M_theta10 and F_t,theta1 for the whole system) into d.Mr and d.F, from
    v's independent part. Returns the status."""
    for k in range(ind.shape[0]):
        d.vr[k] = v[ind[k]]
    st, _, _ = dynamics_terms(kd, support, ind, dep, q, d.vr, bool(False), d)
    return st


RK4_COEF = (0.0, 0.5, 0.5, 1.0)         # each stage's offset, in steps
RK4_SAMPLE = (0, 1, 1, 2)               # each stage's row of PlantInputs.dist and a_bus (its time)


@njit(borrow=True, inner=True)
def rk4_begin(pm, q, vI, d):
    """Stage 0 of an RK4 step from (q, vI): its input-independent terms (d's own when d's last
    closed evaluation was at (q, vI) exactly: dynamics_terms records it; an in-place edit of the
    state or a failed evaluation voids it), and q0, v0 kept. Returns (status, residual, sigma_min)."""
    for k in range(q.shape[0]):
        d.q0[k] = q[k]
    for k in range(vI.shape[0]):
        d.v0[k] = vI[k]
    fresh = True                 # d holds the closed evaluation at (q, vI) (NaN never equal)
    for k in range(q.shape[0]):
        if q[k] != d.q_eval[k]:
            fresh = False
    for k in range(vI.shape[0]):
        if vI[k] != d.v_eval[k]:
            fresh = False
    if not fresh:
        st, res, sig = dynamics_terms(pm.kd, pm.support, pm.ind, pm.dep, q, vI, bool(True), d)
        if st != ST_OK:
            return st, res, sig
        for k in range(q.shape[0]):
            d.q0[k] = q[k]
    return ST_OK, 0.0, 0.0


@njit(borrow=True, inner=True)
def rk4_stage(pm, s, dt, d):
    """Stage s >= 1: its state from stage s - 1's slope (d.qs, d.vs, the configuration as predicted:
    its closure error is second order in the stage length, ~1e-9; the speeds are consistent,
    v = G vI) and its input-independent terms. Returns (status, residual, sigma_min)."""
    h = RK4_COEF[s] * dt
    for k in range(d.qs.shape[0]):
        d.qs[k] = d.q0[k] + h * d.kq[s - 1, k]
    normalize_quaternions(pm.kd, d.qs)
    for k in range(d.vs.shape[0]):
        d.vs[k] = d.v0[k] + h * d.kv[s - 1, k]
    return dynamics_terms(pm.kd, pm.support, pm.ind, pm.dep, d.qs, d.vs, bool(False), d)


@njit(borrow=True, inner=True)
def rk4_slope(pm, s, inp, d):
    """Stage s's slope with the inputs inp (PlantInputs: its u_M and bus wrench, the disturbance
    and bus-held rows of its time) into d.kq[s], d.kv[s]. Returns a status."""
    st = accelerations(pm, inp.u_M, inp.bus_wrench, inp.dist[RK4_SAMPLE[s]], inp.bus_held, inp.a_bus[RK4_SAMPLE[s]], d)
    if st != ST_OK:
        return st
    for k in range(d.qdot.shape[0]):
        d.kq[s, k] = d.qdot[k]
    for k in range(d.aI.shape[0]):
        d.kv[s, k] = d.aI[k]
    return ST_OK


@njit(borrow=True, inner=True)
def rk4_combine(pm, q, vI, dt, d):
    """The step's end from the four slopes, into q and vI (not yet closed)."""
    for k in range(q.shape[0]):
        q[k] = d.q0[k] + dt / 6.0 * (d.kq[0, k] + 2 * d.kq[1, k] + 2 * d.kq[2, k] + d.kq[3, k])
    normalize_quaternions(pm.kd, q)
    for k in range(vI.shape[0]):
        vI[k] = d.v0[k] + dt / 6.0 * (d.kv[0, k] + 2 * d.kv[1, k] + 2 * d.kv[2, k] + d.kv[3, k])


@njit(borrow=True, inner=True)
def rk4_end(pm, q, vI, inp, dt, d):
    """The step's end from the four slopes (into q, vI), closed by Newton, and the full evaluation
    there with inp and its end-of-step rows: what the sensors read, and a fresh stage 0 for the
    next step. Returns (status, residual, sigma_min)."""
    rk4_combine(pm, q, vI, dt, d)
    return rhs_kernel(pm, q, vI, inp.u_M, inp.bus_wrench, inp.dist[2], inp.bus_held, inp.a_bus[2], d)


@njit(borrow=True, inner=True)
def rk4_kernel(pm, q, vI, inp, dt, d):
    """One RK4 step of length dt with the inputs inp (PlantInputs: u_M and the bus wrench held,
    the disturbance sampled at the stage times): rk4_begin, the four stages' slopes, rk4_end.
    Updates q and vI in place; returns (status, residual, sigma_min) of the end point.

    Coordinate partitioning with projection: the stages are evaluated at the predicted
    configuration as it is, and the end point is closed by Newton (rk4_stage, rk4_end)."""
    st, res, sig = rk4_begin(pm, q, vI, d)
    if st != ST_OK:
        return st, res, sig
    for s in range(4):
        if s > 0:
            st, res, sig = rk4_stage(pm, s, dt, d)
            if st != ST_OK:
                return st, res, sig
        st = rk4_slope(pm, s, inp, d)
        if st != ST_OK:
            return st, 0.0, 0.0
    return rk4_end(pm, q, vI, inp, dt, d)


@njit(borrow=True)
def constraint_multipliers_kernel(JDT, LN, dep, b, out, tmp):
    """The minimum-norm lambda with J^T lambda = b for b in the range of J^T (the constraint
    forces): lambda lies in range(J) = range(J_D), lambda = J_D (J_D^T J_D)^-1 b_D, one solve
    with the factor the evaluation already has (J_D has the rank of J)."""
    for k in range(dep.shape[0]):
        tmp[k] = b[dep[k]]
    cholesky_solve_into(LN, tmp, tmp)
    for r in range(JDT.shape[1]):
        acc = 0.0
        for k in range(JDT.shape[0]):
            acc += JDT[k, r] * tmp[k]
        out[r] = acc


@njit(borrow=True, inner=True)
def sensor_wrenches_kernel(kd, dep, motor_c, u_M, d, out):
    """The F/T readings at C1-C3 from the evaluation in d (see Plant.cut_wrenches) into out
    (nc, 6): the constraint wrench [t1 l1 + t2 l2; l3..l5] plus each C motor's torque about its
    axis."""
    cut_axis, cut_t = kd.cut_axis, kd.cut_t
    nv = d.M.shape[0]
    b = d.bs
    for r in range(nv):
        acc = d.h[r] - d.tau[r]
        for k in range(nv):
            acc += d.M[r, k] * d.vdot[k]
        b[r] = acc
    lam = d.lam
    constraint_multipliers_kernel(d.JDT, d.LN, dep, b, lam, d.tmp)
    for c in range(out.shape[0]):
        for k in range(3):
            out[c, k] = lam[5 * c] * cut_t[c, 0, k] + lam[5 * c + 1] * cut_t[c, 1, k]
            out[c, 3 + k] = lam[5 * c + 2 + k]
    for m in range(motor_c.shape[0]):
        c = motor_c[m]
        if c >= 0:
            for k in range(3):
                out[c, k] += u_M[m] * cut_axis[c, k]


# Python's entry points to the kernels the plant calls every step. numba unboxes a NamedTuple
# argument (the model's KernelData, the PlantData) about twice as slowly as a plain tuple of the
# same arrays, so the Plant passes plain tuples (Plant._kdt, _mt, _dt) and these rebuild the
# named ones inside.

@njit(borrow=True)
def rhs_entry(kdt, mt, q, vI, u_M, bus_wrench, dist, bus_held, a_bus, dt_):
    """rhs_kernel from plain tuples: kdt KernelData's arrays, mt the rest of the PlantModel."""
    return rhs_kernel(PlantModel(KernelData(*kdt), *mt), q, vI, u_M, bus_wrench, dist, bus_held, a_bus,
                      PlantData(*dt_))


@njit(borrow=True)
def rk4_entry(kdt, mt, q, vI, u_M, bus_wrench, dist, bus_held, a_bus, dt, dt_):
    """rk4_kernel from plain tuples (rhs_entry)."""
    return rk4_kernel(PlantModel(KernelData(*kdt), *mt), q, vI, PlantInputs(u_M, bus_wrench, dist, bus_held, a_bus),
                      dt, PlantData(*dt_))


@njit(borrow=True)
def sensor_wrenches_entry(kdt, dep, motor_c, u_M, dt_, out):
    sensor_wrenches_kernel(KernelData(*kdt), dep, motor_c, u_M, PlantData(*dt_), out)


@njit(borrow=True)
def cut_angles_entry(kdt, R, out, s3):
    cut_angles_kernel(KernelData(*kdt), R, out, s3)


_ZERO6 = np.zeros(6)


def _as_wrench(value, name):
    arr = np.zeros(6) if value is None else np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ValueError(f"{name}: expected 6 numbers [force(3); torque(3)] in the bus frame, got shape {arr.shape}")
    if not math.isfinite(arr @ arr) and not np.all(np.isfinite(arr)):     # a finite norm: all finite
        raise ValueError(f"{name}: non-finite value {arr}")
    return arr


class Plant:
    """The true free-floating SPRBM with its sensors.

    State: ``q`` (29: configuration, dependent part kept closed) and ``qI_dot`` (11: the
    independent speeds of Eq. (3)). ``v`` (25) is the full velocity of Eqs. (1)-(2)."""

    def __init__(self, model, q, qI_dot=None, t=0.0, bus_motion=None, data=None):
        self.model = model
        self.data = Data(model) if data is None else data        # Pinocchio's Data (sprbm_sim/data.py)
        self.pm = self.data.pm
        self.kd, self.support, self.ind, self.dep, self.motor_v, self.motor_c = self.pm
        self.ws = self.data.ws                   # the evaluation's arrays (PlantData), by name
        # the entry points' plain tuples
        self._kdt, self._dt = tuple(self.kd), tuple(self.ws)
        self._mt = tuple(self.pm)[1:]
        q = np.array(q, dtype=float).copy()
        if q.shape != (model.nq,):
            raise ValueError(f"q: expected {model.nq} coordinates, got shape {q.shape}")
        qI_dot = np.zeros(len(self.ind)) if qI_dot is None else np.array(qI_dot, dtype=float).copy()
        if qI_dot.shape != (len(self.ind),):
            raise ValueError(f"qI_dot: expected {len(self.ind)} independent speeds, got shape {qI_dot.shape}")
        self._q, self._qI_dot = q, qI_dot
        self.t = float(t)
        self.u_M = np.zeros(len(model.motors))
        self.bus_wrench = np.zeros(6)
        self.residual = 0.0
        self.sigma_min = 0.0
        # diagnostic: bus_motion(t) -> the bus's prescribed q_b' (6); None: free-floating
        self.bus_motion = bus_motion
        self.evaluate()

    # the state, kept float64 and owned by the plant (the kernels update it in place)
    @property
    def q(self):
        return self._q

    @q.setter
    def q(self, value):
        self._q = np.array(value, dtype=float).copy()

    @property
    def qI_dot(self):
        return self._qI_dot

    @qI_dot.setter
    def qI_dot(self, value):
        self._qI_dot = np.array(value, dtype=float).copy()

    # -- core ---------------------------------------------------------------------------
    def _bus_args(self, t):
        if self.bus_motion is None:
            return False, _ZERO6
        return True, np.asarray(self.bus_motion(t), dtype=float)

    def check_status(self, st, res, sig):
        """Raise the SimulationError that a kernel status (st, residual, sigma_min) stands for."""
        if st == ST_OK:
            return
        if st == ST_NONFINITE:
            raise NonFiniteStateError(self.t, "non-finite number in the state or its derivative")
        if st == ST_SINGULAR:
            raise SingularConfigurationError(
                self.t, f"singular configuration: smallest singular value of the dependent block {sig:.3e} "
                f"(below {SINGULAR_TOL:g})")
        raise ClosureError(self.t, f"closure residual {res:.3e} above 1e-9 (Newton did not converge)")

    def evaluate(self, disturbance=None):
        """Re-solve the closure at the current state and fill the workspace (M, G, v, v', ...)."""
        dist = _ZERO6 if disturbance is None else _as_wrench(disturbance, "disturbance")
        held, a_bus = self._bus_args(self.t)
        st, res, sig = rhs_entry(self._kdt, self._mt, self._q, self._qI_dot, self.u_M, self.bus_wrench, dist, held, a_bus,
                                 self._dt)
        self.check_status(st, res, sig)
        self.residual, self.sigma_min = res, sig
        return self.ws.aI.copy()

    def step(self, dt, u_M=None, bus_wrench=None, disturbance=None):
        """Advance by dt with u_M and bus_wrench held; ``disturbance`` is a 6-vector or a
        function of t giving one (sampled at the RK4 stage times)."""
        u_M, bus_wrench, dist, held, a_bus = self._step_inputs(dt, u_M, bus_wrench, disturbance)
        st, res, sig = rk4_entry(self._kdt, self._mt, self._q, self._qI_dot, u_M, bus_wrench, dist, held, a_bus,
                                 float(dt), self._dt)
        self._stepped(dt, st, res, sig)

    def _stepped(self, dt, st, res, sig):
        """After a step's kernel (its status st, residual, sigma_min): raise its error, or advance t."""
        self.check_status(st, res, sig)
        self.t += dt
        self.residual, self.sigma_min = res, sig

    def _step_inputs(self, dt, u_M, bus_wrench, disturbance):
        """A step's checked inputs (PlantInputs' fields), held as the plant's u_M and bus wrench."""
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"dt must be a positive number, got {dt}")
        u_M = np.zeros(len(self.model.motors)) if u_M is None else np.asarray(u_M, dtype=float).reshape(-1)
        if u_M.shape != (len(self.model.motors),):
            raise ValueError(f"u_M: expected {len(self.model.motors)} motor torques, got shape {u_M.shape}")
        if not np.all(np.isfinite(u_M)):
            raise ValueError(f"u_M: non-finite value {u_M}")
        self.u_M = u_M
        self.bus_wrench = _as_wrench(bus_wrench, "bus_wrench")
        if callable(disturbance):
            d0, dm, d1 = (_as_wrench(disturbance(self.t + c * dt), "disturbance") for c in (0.0, 0.5, 1.0))
        else:
            d0 = dm = d1 = _as_wrench(disturbance, "disturbance")
        held, ab0 = self._bus_args(self.t)
        _, abm = self._bus_args(self.t + 0.5 * dt)
        _, ab1 = self._bus_args(self.t + dt)
        return self.u_M, self.bus_wrench, np.array([d0, dm, d1]), held, np.array([ab0, abm, ab1])

    def derivative(self, q, qI_dot, disturbance=None):
        """(q', qI'') at an arbitrary state with the held inputs, leaving the plant's state
        alone (q is closed first). For reference integrators such as solve_ivp."""
        qs = np.array(q, dtype=float).copy()
        vs = np.array(qI_dot, dtype=float).copy()
        dist = _as_wrench(disturbance, "disturbance")
        st, res, sig = rhs_kernel(self.pm, qs, vs, self.u_M, self.bus_wrench, dist, *self._bus_args(self.t), self.ws)
        self.check_status(st, res, sig)
        qdot, a = self.ws.qdot.copy(), self.ws.aI.copy()
        self.evaluate()  # restore the workspace to the plant's own state
        return qdot, a, qs

    # -- outputs ------------------------------------------------------------------------
    @property
    def v(self):
        return self.ws.v.copy()

    @property
    def vdot(self):
        return self.ws.vdot.copy()

    def cut_wrenches(self):
        """What the six-axis F/T sensors at C1-C3 read: the wrench that side a exerts on side
        b, at the joint, in the cut frame of side a, [moment(3); force(3)], (nc, 6). It is the
        constraint part (Gamma_S directions, the minimum-norm solution where the Bricard's
        redundancy leaves it open) plus the motor torque about the joint axis."""
        out = np.zeros((self.model.nc, 6))
        sensor_wrenches_entry(self._kdt, self.dep, self.motor_c, self.u_M, self._dt, out)
        return out

    def constraint_multipliers(self):
        """The 15 closure multipliers (minimum norm): M v' + F_t = tau + J^T lambda."""
        d = self.ws
        lam = np.zeros(d.J.shape[0])
        constraint_multipliers_kernel(d.JDT, d.LN, self.dep, d.M @ d.vdot + d.h - d.tau, lam, np.zeros(len(self.dep)))
        return lam

    def cut_angles(self):
        """The C1-C3 encoder angles (paper convention) at the current state."""
        out = np.zeros(self.model.nc)
        cut_angles_entry(self._kdt, self.ws.R, out, self.ws.s3)
        return out

    def independent_forces(self, u_M):
        """u_I = G_IM u_M (Eq. (5)) at the current state, from the plant's own G and cut axes."""
        d = self.ws
        tau = np.zeros(self.model.nv)
        generalized_force(d.J_axis, self.motor_v, self.motor_c, np.asarray(u_M, dtype=float),
                          np.zeros(6), np.zeros(6), tau)
        return (d.G.T @ tau)[6:]

    def encoders(self):
        """Angle and rate at each driven joint (order of u_M), from the current workspace."""
        cut = self.cut_angles()
        v = self.ws.v
        ang = np.empty(len(self.model.motors))
        rate = np.empty(len(self.model.motors))
        for k in range(len(self.model.motors)):
            if self.motor_v[k] >= 0:
                ang[k] = self._q[self.model.q_idx[self.model.body(self.model.motors[k])]]
                rate[k] = v[self.motor_v[k]]
            else:
                ang[k] = cut[self.motor_c[k]]
                rate[k] = self.ws.J_axis[self.motor_c[k]] @ v
        return ang, rate

    @property
    def state(self):
        return self._q.copy(), self._qI_dot.copy()
