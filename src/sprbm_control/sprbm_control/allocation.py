"""Eq. (5): the five independent-joint torques u_I to the seven motors u_M, G_IM u_M = u_I.

G_IM (5 x 7) is derived from the kinematics: a motor's torque is a generalized force B_k u_k
(a tree motor on its own coordinate; a C motor as a torque pair across its cut joint, i.e. along
the rate of the cut angle), and its effect on the independent coordinates is G^T B_k (Eq. 27's
G, virtual work). The C motors act on theta_12B only (dtheta_C/dtheta_12B, -0.85 at flexion to
-1 at maximum extension 1), so the minimum-norm solution u_M = G_IM^+ u_I splits the theta_12B
torque evenly over the C motors that work.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.data import Data, motor_map
from sprbm_sim.plant import reduced_terms_kernel
from sprbm_sim.topology import topology


class AllocationError(ValueError):
    pass


def failed_motor_names(model, failed):
    """The failed motors as the model names them (a leading '#' dropped), each checked to be one
    of its motors (AllocationError: the first that is not)."""
    failed = tuple(str(f).lstrip("#") for f in (failed or ()))
    unknown = [f for f in failed if f not in model.motors]
    if unknown:
        raise AllocationError(f"unknown motor {unknown[0]!r}; motors are {', '.join(model.motors)}")
    return failed


def closure_terms(model, q, data=None):
    """(G, J_axis) at q in one compiled pass (views of data's workspace; data: Data(model),
    a new one when None)."""
    from sprbm_sim.closure import closure_at, independent_map_kernel
    data = Data(model) if data is None else data
    ws = data.ws
    closure_at(model.kd, data.support, np.ascontiguousarray(q, dtype=np.float64), ws)
    independent_map_kernel(ws.J, model.independent_v, model.dependent_v, ws.G)
    return ws.G, ws.J_axis


def motor_columns(model, q, J_axis=None):
    """B (nv x n_motors): the generalized force of a unit torque of each motor at q."""
    if J_axis is None:
        J_axis = closure_terms(model, q)[1]
    mv, mc = motor_map(model)
    B = np.zeros((model.nv, len(model.motors)))
    for k in range(len(model.motors)):
        if mv[k] >= 0:
            B[mv[k], k] = 1.0
        else:
            B[:, k] = J_axis[mc[k]]
    return B


def G_IM(model, q, G=None, data=None):
    """(nj x n_motors) of Eq. (5) at configuration q (independent joints in the order of Eq. (3))."""
    G_q, J_axis = closure_terms(model, q, data)
    G = G_q if G is None else G
    out = np.zeros((len(model.independent_v) - 6, len(model.motors)))
    G_IM_kernel(np.ascontiguousarray(G), J_axis, *motor_map(model), out)
    return out


@njit(borrow=True)
def G_IM_kernel(G, J_axis, motor_v, motor_c, out):
    """Eq. (5)'s G_IM = (G^T B)[6:] with B the generalized force of a unit torque of each motor:
    a tree motor on its own coordinate, a C motor along the rate of its cut angle (J_axis)."""
    nv, nI = G.shape
    for k in range(motor_v.shape[0]):
        for i in range(6, nI):
            if motor_v[k] >= 0:
                out[i - 6, k] = G[motor_v[k], i]
            else:
                acc = 0.0
                for r in range(nv):
                    acc += G[r, i] * J_axis[motor_c[k], r]
                out[i - 6, k] = acc


@njit
def allocate_kernel(A, alive, u_I, u_M):
    """u_M = A_alive^+ u_I over the working motors (failed ones get 0). Returns False when the
    working motors no longer span the five independent joints."""
    idx = np.nonzero(alive)[0]
    A_alive = np.empty((A.shape[0], idx.shape[0]))
    for c in range(idx.shape[0]):
        A_alive[:, c] = A[:, idx[c]]
    if idx.shape[0] < A.shape[0]:
        return False
    U, s, Vt = np.linalg.svd(A_alive, full_matrices=False)
    if s[-1] < 1e-9 * max(s[0], 1.0):
        return False
    x = Vt.T @ ((U.T @ u_I) / s)             # the pseudoinverse, full row rank
    u_M[:] = 0.0
    for c in range(idx.shape[0]):
        u_M[idx[c]] = x[c]
    return True


class Allocator:
    """u_M = G_IM^+ u_I over the working motors; failed motors get zero torque."""

    def __init__(self, model, failed=()):
        self.model = model
        self.data = Data(model)
        self.set_failed(failed)

    def set_failed(self, failed):
        failed = failed_motor_names(self.model, failed)
        self.failed = failed
        self.alive = np.array([m not in failed for m in self.model.motors])

    def matrix(self, q, G=None):
        return G_IM(self.model, q, G, self.data)

    def allocate(self, q, u_I, G=None):
        A = self.matrix(q, G)
        u_M = np.zeros(len(self.model.motors))
        if not allocate_kernel(A, self.alive, np.asarray(u_I, dtype=float), u_M):
            A_alive = A[:, self.alive]
            lost = [self.model.independent[1 + i] for i in range(A.shape[0]) if np.abs(A_alive[i]).max() < 1e-12]
            raise AllocationError(
                f"motors {', '.join(self.failed)} failed: independent joint(s) {', '.join(lost) or '?'} unactuated")
        return u_M


# --- Eq. (5) along the desired motion: the allocation of the distributed controllers ---------
#
# A distributed controller's joints know nothing of the whole state, so the allocator does not
# either: G_IM is taken at the desired configurations, tabulated before the run with its
# pseudoinverse over the working motors (recomputed when failed_motors changes).

class AllocationTable(NamedTuple):
    A: np.ndarray               # (n, 5, 7) G_IM at the desired configuration of each step
    P: np.ndarray               # (n, n_motors, nj) its pseudoinverse over the working motors


@njit
def g_im_along_kernel(pm, Q, d, A):
    """A[k] = G_IM at the closed configurations Q[k] (the kinematics alone). Returns (status, row)."""
    v = np.zeros(d.v.shape[0])
    for k in range(Q.shape[0]):
        st = reduced_terms_kernel(pm.kd, pm.support, pm.ind, pm.dep, Q[k], v, d)
        if st != 0:
            return st, k
        G_IM_kernel(d.G, d.J_axis, pm.motor_v, pm.motor_c, A[k])
    return 0, Q.shape[0] - 1


@njit
def pseudoinverse_table(A, alive, P):
    """P[k] = A[k]^+ over the working motors (rows of failed motors zero). False when the working
    motors no longer span the joints at some step."""
    nj, nm = A.shape[1], A.shape[2]
    e = np.zeros(nj)
    u = np.zeros(nm)
    for k in range(A.shape[0]):
        for i in range(nj):
            e[:] = 0.0
            e[i] = 1.0
            if not allocate_kernel(A[k], alive, e, u):
                return False
            for m in range(nm):
                P[k, m, i] = u[m]
    return True


def allocation_table(model, Q, alive=None):
    """The AllocationTable along the desired configurations Q (n, nq); alive: the working motors."""
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    n, nj, nm = Q.shape[0], len(model.independent_v) - 6, len(model.motors)
    A = np.zeros((n, nj, nm))
    data = Data(model)
    st, k = g_im_along_kernel(data.pm, Q, data.ws, A)
    if st != 0:
        raise AllocationError(f"the desired motion's kinematics failed at step {k}")
    return with_motors(AllocationTable(A, np.zeros((n, nm, nj))), np.ones(nm, dtype=bool) if alive is None else alive)


def with_motors(table, alive):
    """The table's pseudoinverse for the working motors `alive`; AllocationError when they no
    longer span the joints."""
    P = np.zeros_like(table.P)
    if not pseudoinverse_table(table.A, np.asarray(alive, dtype=np.bool_), P):
        raise AllocationError("the working motors no longer span the independent joints")
    return table._replace(P=P)


@njit(borrow=True, inner=True)
def allocate_from_table(P, k, u_I, u_M):
    """u_M = P[k] u_I (Eq. (5) with the tabulated pseudoinverse; held after the table's end)."""
    kk = min(k, P.shape[0] - 1)
    for m in range(u_M.shape[0]):
        acc = 0.0
        for i in range(u_I.shape[0]):
            acc += P[kk, m, i] * u_I[i]
        u_M[m] = acc


# --- one allocation for the offline loop and the graph's allocator ----------------------------
#
# A controller declares how its torques reach the motors (interface.ALLOCATIONS); allocate_into is
# that step, called by the closed loop (sprbm_bringup/closed_loop.py) and by the allocator node
# with the same data, so that offline and graph agree by construction.

MEASURED, DESIRED, RECURSION = 0, 1, 2
MODES = {"measured": MEASURED, "desired": DESIRED, "recursion": RECURSION}


class AllocationData(NamedTuple):
    """What Eq. (5) needs in each mode (allocation_data builds it from the nominal model)."""
    mode: int                   # MEASURED, DESIRED or RECURSION
    alive: np.ndarray           # (n_motors,) the working motors
    P: np.ndarray               # (n, n_motors, nj) DESIRED: the pseudoinverse along the desired motion
    motor_part: np.ndarray      # RECURSION: each motor's joint row among the subsystems (-1: a C motor)
    motor_cut: np.ndarray       # ... and its cut joint (-1: a tree motor)
    alive_cuts: np.ndarray      # (nc,) the cut joints whose C motor works
    passive: int                # the row of the passive joint (its part carries u_C)


def allocation_data(mode, model_nominal, failed_motors=(), desired_q=None, table=None):
    """The AllocationData of `mode` ("measured", "desired", "recursion") for the nominal model
    and the failed motors; for "desired" the desired motion desired_q (n, nq), or its
    AllocationTable `table` (allocation_table: a change of the failed motors redoes only the
    pseudoinverses)."""
    if mode not in MODES:
        raise ValueError(f"allocation {mode!r}: one of {', '.join(MODES)}")
    m = model_nominal
    topo = topology(m)
    alloc = Allocator(m, failed_motors)
    nm, nj = len(m.motors), len(topo.joints)
    P = np.zeros((1, nm, nj))
    if mode == "desired":
        if table is None and desired_q is None:
            raise ValueError("allocation 'desired' needs the desired motion (desired_q or its table)")
        P = (allocation_table(m, desired_q, alloc.alive) if table is None else with_motors(table, alloc.alive)).P
    part, cut = motor_sources(m)
    alive_cuts = np.ones(m.nc, dtype=np.bool_)
    passive = -1
    if mode == "recursion":
        alive_cuts = alive_cut_mask(m, alloc.failed)[1]
        if len(topo.passive) != 1:
            raise ValueError(f"the recursion's allocation needs one passive joint moved by the cut motors; the model "
                             f"has {len(topo.passive)}")
        passive = topo.joints.index(topo.passive[0])
    return AllocationData(MODES[mode], np.array(alloc.alive, dtype=np.bool_), np.ascontiguousarray(P), part, cut,
                          np.ascontiguousarray(alive_cuts, dtype=np.bool_), int(passive))


@njit(inline="always")
def combined_torque(parts, passive, row):
    """The recursion's torque of the motor joint of parts' row `row`: u0 + u_C u1, u_C the passive
    joint's part (Eq. (5) with the C motors where they act, docs/control-design.md)."""
    return parts[row, 0] + parts[passive, 0] * parts[row, 1]


@njit
def allocate_into(al, A, k, u_I, parts, u_M):
    """u_M of step k by the mode of al (AllocationData): MEASURED u_M = A_alive^+ u_I with A =
    G_IM at the measured state; DESIRED u_M = P[k] u_I; RECURSION the parts combined (u0 + u_C u1
    at a tree motor, u_C at a working C motor, 0 at a failed one). Returns False when the working
    motors no longer span the joints (MEASURED)."""
    if al.mode == RECURSION:
        u_C = parts[al.passive, 0]
        for m in range(u_M.shape[0]):
            if al.motor_part[m] >= 0:
                u_M[m] = combined_torque(parts, al.passive, al.motor_part[m])
            elif al.alive_cuts[al.motor_cut[m]]:
                u_M[m] = u_C
            else:
                u_M[m] = 0.0
        return True
    if al.mode == DESIRED:
        allocate_from_table(al.P, k, u_I, u_M)
        return True
    return allocate_kernel(A, al.alive, u_I, u_M)


def alive_cut_mask(model, failed):
    """(failed motor names, alive mask over the cut joints) after checking `failed` against the
    whole model (the allocator's check; a joint process checks only its own cuts)."""
    topo = topology(model)
    failed = failed_motor_names(model, failed)
    alive = np.array([c not in failed for c in model.cut_names])
    if topo.cut_motors and all(c in failed for c in topo.cut_motors):
        raise ValueError(f"every cut-joint motor ({', '.join(topo.cut_motors)}) failed: "
                         f"{', '.join(topo.passive) or 'the passive joint'} is unactuated")
    lost = [j for j in topo.joints if topo.actuated[j] and j in failed]
    if lost:
        raise ValueError(f"a failed motor at {', '.join(lost)} leaves its joint unactuated")
    return failed, alive


def motor_sources(model):
    """For each motor of u_M: the row of its joint among the subsystems (-1 for a C motor), and
    its cut index (-1 for a tree motor); allocation.AllocationData's tables."""
    joints = topology(model).joints
    part = np.array([joints.index(n) if n in joints else -1 for n in model.motors], dtype=np.int64)
    cut = np.array([model.cut_names.index(n) if n in model.cut_names else -1 for n in model.motors], dtype=np.int64)
    return part, cut


def combine_torques(model, parts, failed_motors=()):
    """The allocator's step for the bus-rooted controller: u_M from the joints' torque parts.
    parts: {joint: (u0, u1)} for the motor joints and {passive joint: (u_C, 0)}."""
    al = allocation_data("recursion", model, failed_motors)
    table = np.array([parts[j] for j in topology(model).joints], dtype=float)
    u_M = np.zeros(len(model.motors))
    allocate_into(al, np.zeros((table.shape[0], len(model.motors))), 0, np.zeros(table.shape[0]), table, u_M)
    return u_M
