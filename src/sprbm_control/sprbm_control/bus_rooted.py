"""The bus-rooted recursion of ``rft`` and ``rpd`` (docs/control-design.md): the paper's
subsystems and Eq. (25) with the bus as the root subsystem and the C motors where they act, in
three passes (pass 1 twists root -> end, pass 2 articulated terms end -> root with each joint's
law, the bus root, pass 3 predicted accelerations root -> end), every term affine in the common
C-motor torque u_C. The joint processes run it subsystem by subsystem (distributed.py); the
offline controller runs the five subsystems' data stacked in one compiled call."""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import cholesky_into, cholesky_solve_into, crf_add, mv6, x_mv_into, x_tf_into, xt_i_x_add

from .laws import ft_acceleration_scalar
from .recursion import SCRATCH_SHAPE, ft_body_wrenches_kernel, inbound_kernel, local_transforms


#
# Same subsystems and the same Eq. (25) backward pass, with two changes justified against the
# paper's equations:
# 1. The bus is the root subsystem. A controlled joint is "locked" to its commanded acceleration
#    in the backward pass (its subtree's inertia passes unprojected, its bias carries
#    I_1 Gamma_T q_cmd), the bus's articulated equation I_1b V_b' = u_b - F_TXb gives the bus's
#    predicted recoil, and a root -> end pass carries the predicted accelerations; the coupling
#    term of Eq. (28) uses them instead of the desired ones (which assume the bus follows its
#    desired motion). Each joint torque is then Gamma_T^T (I_1 V' + F_TX) at its joint.
# 2. #12B is passive, as it is in the hardware: the C motors' torque pairs u_C (common to the
#    working motors, the minimum-norm split of Eq. 5) enter as external wrenches on the cut end
#    bodies, so F_TX and the accelerations are affine in u_C, carried as two parts (F0, F1),
#    (a0, a1); at #12B the predicted acceleration alpha + beta u_C is set equal to the commanded
#    one, which fixes u_C; every torque is u0 + u_C u1.


@njit(inline="always")
def _inv3(A, out):
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, k = A[2, 0], A[2, 1], A[2, 2]
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    out[0, 0] = (e * k - f * h) / det
    out[0, 1] = (c * h - b * k) / det
    out[0, 2] = (b * f - c * e) / det
    out[1, 0] = (f * g - d * k) / det
    out[1, 1] = (a * k - c * g) / det
    out[1, 2] = (c * d - a * f) / det
    out[2, 0] = (d * h - e * g) / det
    out[2, 1] = (b * g - a * h) / det
    out[2, 2] = (a * e - b * d) / det


@njit(inline="always")
def _joint_inertia(axis, I_1, o):
    """I_q = Gamma_T^T I_1 Gamma_T of body o's revolute joint (Eqs. 19, 24)."""
    Iq = 0.0
    for a in range(3):
        for b in range(3):
            Iq += axis[o, a] * I_1[o, a, b] * axis[o, b]
    return Iq


@njit(inline="always")
def _project(kd, o, I, PI, IS, Iqi, T):
    """PI = Gamma_q I (Eq. 20) for body o's joint; IS = I Gamma_T (6 x n), Iqi = I_q^-1; returns n."""
    jtype, axis = kd.jtype, kd.axis
    if jtype[o] == 1:
        for r in range(6):
            IS[r, 0] = I[r, 0] * axis[o, 0] + I[r, 1] * axis[o, 1] + I[r, 2] * axis[o, 2]
        Iq = IS[0, 0] * axis[o, 0] + IS[1, 0] * axis[o, 1] + IS[2, 0] * axis[o, 2]
        Iqi[0, 0] = 1.0 / Iq
        for r in range(6):
            for c in range(6):
                PI[r, c] = I[r, c] - IS[r, 0] * IS[c, 0] / Iq      # I symmetric: Gamma_T^T I = IS^T
        return 1
    for r in range(6):
        for c in range(3):
            IS[r, c] = I[r, c]
    _inv3(I[:3, :3], Iqi)
    # T = I Gamma_T I_q^-1
    for r in range(6):
        for b in range(3):
            T[r, b] = IS[r, 0] * Iqi[0, b] + IS[r, 1] * Iqi[1, b] + IS[r, 2] * Iqi[2, b]
    for r in range(6):
        for c in range(6):
            PI[r, c] = I[r, c] - (T[r, 0] * IS[c, 0] + T[r, 1] * IS[c, 1] + T[r, 2] * IS[c, 2])
    return 3


@njit(inline="always")
def _project_vec(n, IS, Iqi, kd, o, F, out):
    """out = Gamma_q F = F - I Gamma_T I_q^-1 Gamma_T^T F."""
    axis = kd.axis
    if n == 1:
        sF = axis[o, 0] * F[0] + axis[o, 1] * F[1] + axis[o, 2] * F[2]
        for r in range(6):
            out[r] = F[r] - IS[r, 0] * Iqi[0, 0] * sF
    else:
        y0 = Iqi[0, 0] * F[0] + Iqi[0, 1] * F[1] + Iqi[0, 2] * F[2]
        y1 = Iqi[1, 0] * F[0] + Iqi[1, 1] * F[1] + Iqi[1, 2] * F[2]
        y2 = Iqi[2, 0] * F[0] + Iqi[2, 1] * F[1] + Iqi[2, 2] * F[2]
        for r in range(6):
            out[r] = F[r] - (IS[r, 0] * y0 + IS[r, 1] * y1 + IS[r, 2] * y2)


@njit(borrow=True)
def hybrid_backward_kernel(kd, bodies, X, V, V_t, f_ext, motor_w, I_1, F0, F1, S):
    parent, I_body = kd.parent, kd.I_body
    IV = S[4, 0]
    IA = S[4, 1]
    for j in bodies:
        for r in range(6):
            for c in range(6):
                I_1[j, r, c] += I_body[j, r, c]
        mv6(I_body[j], V[j], IV)
        mv6(I_body[j], V_t[j], IA)
        crf_add(V[j], IV, F0[j])                                     # X_j = V x* (I V)
        for r in range(6):
            F0[j, r] += IA[r] - f_ext[j, r]
            F1[j, r] += -motor_w[j, r]
    PI, tmp, IS, Iqi, T = S[0], S[1], S[2, :, :3], S[3, :3, :3], S[6, :, :3]
    pf = S[4, 2]
    xf = S[4, 3]
    for k in range(len(bodies) - 1, 0, -1):
        o = bodies[k]
        n = _project(kd, o, I_1[o], PI, IS, Iqi, T)                   # Eq. (20)
        j = parent[o]
        xt_i_x_add(X[o], kd.p_place[o], PI, tmp, I_1[j])                   # Eq. (25)
        _project_vec(n, IS, Iqi, kd, o, F0[o], pf)
        x_tf_into(X[o], kd.p_place[o], pf, xf)
        for r in range(6):
            F0[j, r] += xf[r]
        _project_vec(n, IS, Iqi, kd, o, F1[o], pf)
        x_tf_into(X[o], kd.p_place[o], pf, xf)
        for r in range(6):
            F1[j, r] += xf[r]


@njit(borrow=True)
def hybrid_contribution_kernel(kd, j, X, I_1, F0, F1, qdd_cmd, active, I_c, F0_c, F1_c, S):
    """What subsystem top joint j hands to the body it hangs from (Eq. 25), added into I_c,
    F0_c, F1_c: an active joint with its commanded acceleration, the passive one projected."""
    tmp = S[1]
    v = S[4, 4]
    xf = S[4, 5]
    axis = kd.axis
    if active:
        xt_i_x_add(X[j], kd.p_place[j], I_1[j], tmp, I_c)
        for r in range(6):
            v[r] = F0[j, r] + (I_1[j, r, 0] * axis[j, 0] + I_1[j, r, 1] * axis[j, 1] + I_1[j, r, 2] * axis[j, 2]) * qdd_cmd
        x_tf_into(X[j], kd.p_place[j], v, xf)
        for r in range(6):
            F0_c[r] += xf[r]
        x_tf_into(X[j], kd.p_place[j], F1[j], xf)
        for r in range(6):
            F1_c[r] += xf[r]
    else:
        PI, IS, Iqi, T = S[0], S[2, :, :3], S[3, :3, :3], S[6, :, :3]
        n = _project(kd, j, I_1[j], PI, IS, Iqi, T)
        xt_i_x_add(X[j], kd.p_place[j], PI, tmp, I_c)
        _project_vec(n, IS, Iqi, kd, j, F0[j], v)
        x_tf_into(X[j], kd.p_place[j], v, xf)
        for r in range(6):
            F0_c[r] += xf[r]
        _project_vec(n, IS, Iqi, kd, j, F1[j], v)
        x_tf_into(X[j], kd.p_place[j], v, xf)
        for r in range(6):
            F1_c[r] += xf[r]


@njit(borrow=True)
def hybrid_forward_kernel(kd, bodies, X, I_1, F0, F1, a0, a1, qdd_cmd, active, S):
    """Root -> end: predicted accelerations (affine in u_C). For an active top joint returns its
    torque (u0, u1); for a passive one its predicted acceleration (alpha, beta)."""
    parent, jtype, axis = kd.parent, kd.jtype, kd.axis
    t = bodies[0]
    p = parent[t]
    b0, b1, h0, h1 = S[5, 0], S[5, 1], S[5, 2], S[5, 3]
    x_mv_into(X[t], kd.p_place[t], a0[p], b0)
    x_mv_into(X[t], kd.p_place[t], a1[p], b1)
    s0, s1, s2 = axis[t, 0], axis[t, 1], axis[t, 2]
    for r in range(6):                  # the parent's motion carried over; the joint's own below
        a0[t, r] = b0[r]
        a1[t, r] = b1[r]
    if active:
        a0[t, 0] += s0 * qdd_cmd
        a0[t, 1] += s1 * qdd_cmd
        a0[t, 2] += s2 * qdd_cmd
        mv6(I_1[t], a0[t], h0)
        mv6(I_1[t], a1[t], h1)
        r0 = s0 * (h0[0] + F0[t, 0]) + s1 * (h0[1] + F0[t, 1]) + s2 * (h0[2] + F0[t, 2])
        r1 = s0 * (h1[0] + F1[t, 0]) + s1 * (h1[1] + F1[t, 1]) + s2 * (h1[2] + F1[t, 2])
    else:
        mv6(I_1[t], b0, h0)
        mv6(I_1[t], b1, h1)
        Iq = _joint_inertia(axis, I_1, t)
        r0 = -(s0 * (h0[0] + F0[t, 0]) + s1 * (h0[1] + F0[t, 1]) + s2 * (h0[2] + F0[t, 2])) / Iq
        r1 = -(s0 * (h1[0] + F1[t, 0]) + s1 * (h1[1] + F1[t, 1]) + s2 * (h1[2] + F1[t, 2])) / Iq
        a0[t, 0] += s0 * r0
        a0[t, 1] += s1 * r0
        a0[t, 2] += s2 * r0
        a1[t, 0] += s0 * r1
        a1[t, 1] += s1 * r1
        a1[t, 2] += s2 * r1
    Iqi, qa, qb = S[3, :3, :3], S[3, 3, :3], S[3, 4, :3]
    for k in range(1, len(bodies)):
        o = bodies[k]
        lam = parent[o]
        x_mv_into(X[o], kd.p_place[o], a0[lam], b0)
        x_mv_into(X[o], kd.p_place[o], a1[lam], b1)
        mv6(I_1[o], b0, h0)
        mv6(I_1[o], b1, h1)
        for r in range(6):
            h0[r] += F0[o, r]
            h1[r] += F1[o, r]
        if jtype[o] == 1:                                          # Eq. (23), F_A = 0
            Iq = _joint_inertia(axis, I_1, o)
            q0 = -(axis[o, 0] * h0[0] + axis[o, 1] * h0[1] + axis[o, 2] * h0[2]) / Iq
            q1 = -(axis[o, 0] * h1[0] + axis[o, 1] * h1[1] + axis[o, 2] * h1[2]) / Iq
            for r in range(6):
                a0[o, r] = b0[r]
                a1[o, r] = b1[r]
            for a in range(3):
                a0[o, a] += axis[o, a] * q0
                a1[o, a] += axis[o, a] * q1
        else:
            _inv3(I_1[o, :3, :3], Iqi)
            for a in range(3):
                qa[a] = -(Iqi[a, 0] * h0[0] + Iqi[a, 1] * h0[1] + Iqi[a, 2] * h0[2])
                qb[a] = -(Iqi[a, 0] * h1[0] + Iqi[a, 1] * h1[1] + Iqi[a, 2] * h1[2])
            for r in range(6):
                a0[o, r] = b0[r]
                a1[o, r] = b1[r]
            for a in range(3):
                a0[o, a] += qa[a]
                a1[o, a] += qb[a]
    return r0, r1


@dataclass
class HybridOutbound:
    """Pass 2's message: a subtree as seen from the body it hangs from (Eq. 25), affine in u_C."""
    I_1: np.ndarray
    F0: np.ndarray
    F1: np.ndarray


@njit(borrow=True)
def subsystem_backward_with_children(kd, bodies, f_ext_all, motor_all, child_bodies, child_I, child_F0, child_F1, X, V,
                                     V_t, f_ext, motor_w, I_1, F0, F1, S, law_pd, g, x1, x2, qdd_d, active, I_c, F0_c,
                                     F1_c):
    """A joint process's pass 2 in one compiled call: its links' wrenches and the children's
    contributions (child_*[k] at body child_bodies[k]) put in place, then subsystem_backward."""
    for b in bodies:                    # element by element: a slice copy would allocate
        for r in range(6):
            F0[b, r] = 0.0
            F1[b, r] = 0.0
            f_ext[b, r] = f_ext_all[b, r]
            motor_w[b, r] = motor_all[b, r]
            for c in range(6):
                I_1[b, r, c] = 0.0
    for k in range(child_bodies.shape[0]):
        b = child_bodies[k]
        for r in range(6):
            F0[b, r] += child_F0[k, r]
            F1[b, r] += child_F1[k, r]
            for c in range(6):
                I_1[b, r, c] += child_I[k, r, c]
    return subsystem_backward(kd, bodies, X, V, V_t, f_ext, motor_w, I_1, F0, F1, S, law_pd, g, x1, x2, qdd_d, active,
                              I_c, F0_c, F1_c)


@njit(borrow=True, inline="always")     # the fused kernel's inner loop calls it
def subsystem_backward(kd, bodies, X, V, V_t, f_ext, motor_w, I_1, F0, F1, S, law_pd, g, x1, x2, qdd_d, active,
                       I_c, F0_c, F1_c):
    """One subsystem's pass 2, shared by the fused controller and the joint nodes: Eq. (25)
    over its links (the children's contributions already in I_1, F0, F1), its joint's law
    (Eq. 40, or Eq. 50 when law_pd; g: the gains row), and its contribution to the parent body,
    added to I_c, F0_c, F1_c. Returns the commanded joint acceleration."""
    hybrid_backward_kernel(kd, bodies, X, V, V_t, f_ext, motor_w, I_1, F0, F1, S)
    t = bodies[0]
    if law_pd:
        qdd_cmd = qdd_d - (g[0] * x1 + g[1] * x2) / _joint_inertia(kd.axis, I_1, t)        # Eq. (50)
    else:
        qdd_cmd = ft_acceleration_scalar(x1, x2, qdd_d, g[0], g[1], g[2], g[3], g[4], g[5], g[6])    # Eq. (40)
    hybrid_contribution_kernel(kd, t, X, I_1, F0, F1, qdd_cmd, active, I_c, F0_c, F1_c, S)
    return qdd_cmd


class BusRoot:
    """The bus as the root subsystem: I_1b V_b' = u_b - F_TXb (Eq. 21 at the root). I_b: the
    bus's own spatial inertia about its origin (Eq. 56), the only parameter it needs."""

    def __init__(self, I_b):
        self.I_b = np.ascontiguousarray(I_b, dtype=np.float64)
        self._ws = (np.zeros((6, 6)), np.zeros(6), np.zeros(6))

    def accelerations(self, V_b, u_b, children):
        """V_b: measured bus twist [w; v]; u_b: bus wrench [force; torque] (generalized, Eq. 45);
        children: the HybridOutbound messages of the subsystems on the bus. Returns (a0, a1)."""
        I_c, F0_c, F1_c = np.zeros((6, 6)), np.zeros(6), np.zeros(6)
        for msg in children:
            I_c += msg.I_1
            F0_c += msg.F0
            F1_c += msg.F1
        a0, a1 = np.zeros(6), np.zeros(6)
        bus_root_kernel(self.I_b, np.ascontiguousarray(V_b, dtype=np.float64), np.ascontiguousarray(u_b, dtype=np.float64),
                        I_c, F0_c, F1_c, *self._ws, a0, a1)
        return a0, a1


@njit(borrow=True, inline="always")     # the fused kernel's inner loop calls it
def bus_root_kernel(I_b, V_b, u_b, I_c, F0_c, F1_c, Lb, F0b, Wb, a0, a1):
    """The bus as the root: I_1b V_b' = u_b - F_TXb (Eq. 21 at the root), affine in u_C:
    V_b' = a0 + u_C a1. I_c, F0_c, F1_c: the children's contributions, overwritten (I_c becomes
    I_1b = I_b + I_c, Lb its Cholesky factor); F0b, Wb: scratch."""
    for r in range(6):
        for c in range(6):
            I_c[r, c] += I_b[r, c]
    mv6(I_b, V_b, Wb)
    F0b[:] = 0.0
    crf_add(V_b, Wb, F0b)               # V x* (I_b V)
    for r in range(3):                  # u_b is [force; torque], spatial wrenches [moment; force]
        Wb[r] = u_b[3 + r] - F0b[r] - F0_c[r]
        Wb[3 + r] = u_b[r] - F0b[3 + r] - F0_c[3 + r]
    cholesky_into(I_c, Lb)              # the bus's articulated inertia is SPD
    cholesky_solve_into(Lb, Wb, a0)
    for r in range(6):
        F1_c[r] = -F1_c[r]
    cholesky_solve_into(Lb, F1_c, a1)


# --- the whole bus-rooted step in one compiled call (offline runner) ------------------------
#
# The five subsystems' own kernel data stacked (sprbm_sim.subsystem.stack: each keeps its body 0,
# the body it hangs from), run in the node graph's order with the same per-body kernels as the
# joint processes: pass 1 root -> end, pass 2 end -> root, the bus root, pass 3 root -> end; what
# crosses from one subsystem to the next is copied from its parent's row into its body 0, as a
# message would be. The offline runner uses it because it removes the Python cost of ~50 small
# calls per step; the graph tests check that both orchestrations give the same torques.


class FusedWorkspace(NamedTuple):
    """fused_bus_rooted_kernel's arrays (nb: the stack's rows); it allocates nothing."""
    X: np.ndarray               # (nb, 6, 6) Eq. (8)
    V: np.ndarray               # (nb, 6) twists
    V_t: np.ndarray             # (nb, 6) Eq. (13)
    I_1: np.ndarray             # (nb, 6, 6) articulated inertias, Eq. (25)
    F0: np.ndarray              # (nb, 6) articulated bias, the part without u_C
    F1: np.ndarray              # (nb, 6) its part per unit u_C
    a0: np.ndarray              # (nb, 6) predicted accelerations, a0 + u_C a1
    a1: np.ndarray
    f_ext: np.ndarray           # (nb, 6) the F/T readings as body wrenches (Eq. 17)
    S: np.ndarray               # SCRATCH_SHAPE: the passes' scratch
    B: np.ndarray               # (2, 6, 6) the bus root: I_1b, its Cholesky factor
    b6: np.ndarray              # (7, 6) the bus root: F0_c, F1_c, two scratch rows, V_b, a0_b, a1_b
    js: np.ndarray              # (4, ns) per joint: x1, x2, q_d'', commanded q''
    zv: np.ndarray              # (nv_s,) zero joint accelerations
    angles: np.ndarray          # (ne,) each cut entry's encoder angle
    s3: np.ndarray              # (10, 3)
    all_cuts: np.ndarray        # (ne,) True: every F/T sensor is read, whichever motors work


def fused_workspace(st):
    """A FusedWorkspace for the Stack st (sprbm_sim.subsystem.stack)."""
    nb, ns = st.kd.parent.shape[0], st.n_bodies.shape[0]
    nv, ne = int(st.v_off[-1]), int(st.e_off[-1])
    z = np.zeros
    return FusedWorkspace(z((nb, 6, 6)), z((nb, 6)), z((nb, 6)), z((nb, 6, 6)), z((nb, 6)), z((nb, 6)), z((nb, 6)),
                          z((nb, 6)), z((nb, 6)), z(SCRATCH_SHAPE), z((2, 6, 6)), z((7, 6)), z((4, ns)), z(nv),
                          z(ne), z((10, 3)), np.ones(ne, dtype=np.bool_))


@njit(borrow=True)
def fused_bus_rooted_kernel(st, law_pd, gains, r, des, motor_w, u_b, I_b, w, out_parts):
    """out_parts[s] = (u0, u1) of subsystem s (for the passive one: (u_C, 0)). st: the Stack;
    law_pd (ns,): Eq. (50) instead of Eq. (40); gains (ns, 7): each law's gains row; r: the
    stacked SensorReadings (the F/T readings' constraint part, the Gamma_S directions, is taken
    here); des (ns, 3): each joint's desired angle, rate and acceleration; motor_w: the stacked
    wrenches per unit u_C; I_b: the bus's spatial inertia; w: a FusedWorkspace."""
    kd = st.kd
    ns = st.n_bodies.shape[0]
    X, V, V_t, I_1, F0, F1, a0, a1, S = w.X, w.V, w.V_t, w.I_1, w.F0, w.F1, w.a0, w.a1, w.S
    for s in range(ns):                 # every row the passes read: the subsystems' own links
        for i in range(st.n_bodies[s]):
            b = st.bodies[s, i]
            for a in range(6):
                w.f_ext[b, a] = 0.0
                F0[b, a] = 0.0
                F1[b, a] = 0.0
                for c in range(6):
                    I_1[b, a, c] = 0.0
    for e in range(st.cut_q.shape[0]):
        w.angles[e] = r.q[st.cut_q[e]]
    ft_body_wrenches_kernel(kd, r.ft, w.angles, w.all_cuts, w.f_ext, w.s3)
    x1, x2, qdd_d, qdd_cmd = w.js[0], w.js[1], w.js[2], w.js[3]
    for s in range(ns):
        x1[s] = r.q[st.joint_q[s]] - des[s, 0]
        x2[s] = r.v[st.joint_v[s]] - des[s, 1]
        qdd_d[s] = des[s, 2]
    Vb, a0b, a1b = w.b6[4], w.b6[5], w.b6[6]
    for k in range(3):                  # the bus's navigation twist, [omega; v]
        Vb[k] = r.bus_v[3 + k]
        Vb[3 + k] = r.bus_v[k]
    # pass 1, root -> end: twists (zv: zero joint accelerations); a0 as V_0,d's unused scratch
    for k in range(ns):
        s = st.order[k]
        g, pa = st.ghost[s], st.attach[s]
        for i in range(6):
            V[g, i] = Vb[i] if pa < 0 else V[pa, i]
            V_t[g, i] = 0.0 if pa < 0 else V_t[pa, i]
        bodies = st.bodies[s, :st.n_bodies[s]]
        local_transforms(kd, bodies, r.q, X, S)
        inbound_kernel(kd, bodies, X, r.v, w.zv, V, V_t, a0, S)
    # pass 2, end -> root; the subsystems on the bus hand their contributions to the bus root
    I_c, F0_c, F1_c = w.B[0], w.b6[0], w.b6[1]
    I_c[:, :] = 0.0
    F0_c[:] = 0.0
    F1_c[:] = 0.0
    for kk in range(ns - 1, -1, -1):
        s = st.order[kk]
        bodies = st.bodies[s, :st.n_bodies[s]]
        pa = st.attach[s]
        if pa >= 0:
            qdd_cmd[s] = subsystem_backward(kd, bodies, X, V, V_t, w.f_ext, motor_w, I_1, F0, F1, S, law_pd[s],
                                            gains[s], x1[s], x2[s], qdd_d[s], st.active[s], I_1[pa], F0[pa], F1[pa])
        else:
            qdd_cmd[s] = subsystem_backward(kd, bodies, X, V, V_t, w.f_ext, motor_w, I_1, F0, F1, S, law_pd[s],
                                            gains[s], x1[s], x2[s], qdd_d[s], st.active[s], I_c, F0_c, F1_c)
    bus_root_kernel(I_b, Vb, u_b, I_c, F0_c, F1_c, w.B[1], w.b6[2], w.b6[3], a0b, a1b)
    # pass 3, root -> end
    for k in range(ns):
        s = st.order[k]
        g, pa = st.ghost[s], st.attach[s]
        for i in range(6):
            a0[g, i] = a0b[i] if pa < 0 else a0[pa, i]
            a1[g, i] = a1b[i] if pa < 0 else a1[pa, i]
        bodies = st.bodies[s, :st.n_bodies[s]]
        r0, r1 = hybrid_forward_kernel(kd, bodies, X, I_1, F0, F1, a0, a1, qdd_cmd[s], st.active[s], S)
        if st.active[s]:
            out_parts[s, 0] = r0
            out_parts[s, 1] = r1
        else:
            out_parts[s, 0] = (qdd_cmd[s] - r0) / r1
            out_parts[s, 1] = 0.0
