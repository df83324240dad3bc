"""The bus-rooted recursion of ``rft`` and ``rpd`` (docs/control-design.md): the paper's
subsystems and Eq. (25) with the bus as the root subsystem and the C motors where they act, in
three passes (pass 1 twists root -> end, pass 2 articulated terms end -> root with each joint's
law, the bus root, pass 3 predicted accelerations root -> end), every term affine in the common
C-motor torque u_C. The joint processes run it subsystem by subsystem (distributed.py); the
offline controller runs the five subsystems' data stacked in one compiled call."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import cholesky_into, cholesky_solve_into, crf_add, mv6, x_mv_into, x_tf_into, xt_i_x_add

from .laws import ft_acceleration_scalar
from .recursion import FT_ROWS, PassWork, ft_body_wrenches_kernel, inbound_kernel, local_transforms, pass_slots, pass_work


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
#    working motors, the minimum-norm split of Eq. (5)) enter as external wrenches on the cut end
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
    """I_q = Gamma_T^T I_1 Gamma_T of body o's revolute joint (Eq. (19), 24)."""
    Iq = 0.0
    for a in range(3):
        for b in range(3):
            Iq += axis[o, a] * I_1[o, a, b] * axis[o, b]
    return Iq


@njit(inline="always")
def _project(kd, o, I, PI, IS, Iqi, T):
    """PI = Gamma_q I (Eq. (20)) for body o's joint; IS = I Gamma_T (6 x n), Iqi = I_q^-1; returns n."""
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


@njit(borrow=True, inner=True)
def hybrid_backward_kernel(kd, bodies, w):
    """End -> root over a subsystem's links (Eq. (25)) in w (a PassWork): each link's own inertia
    and bias (the F/T readings' constraint part and the C motors' wrenches per unit u_C as
    external wrenches, Eq. (17)), its passive joints projected out (Eq. (20)). The children's
    contributions are in w.I_1, w.F0, w.F1 on entry."""
    parent, I_body = kd.parent, kd.I_body
    X, V, V_t, f_ext, motor_w, I_1, F0, F1 = w.X, w.V, w.V_t, w.f_ext, w.motor_w, w.I_1, w.F0, w.F1
    sl = pass_slots(w.S)
    IV, IA = sl.IV, sl.IA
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
    PI, tmp, IS, Iqi, T, pf, xf = sl.PI, sl.prod, sl.IS, sl.Iqi, sl.T, sl.pf, sl.xf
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


class HybridOutbound(NamedTuple):
    """Pass 2's message: a subtree as seen from the body it hangs from (Eq. (25)), affine in u_C:
    its articulated inertia and the two parts of its bias (the kernels add into one)."""
    I_1: np.ndarray             # (6, 6)
    F0: np.ndarray              # (6,)
    F1: np.ndarray              # (6,)


def hybrid_outbound():
    return HybridOutbound(np.zeros((6, 6)), np.zeros(6), np.zeros(6))


@njit(borrow=True, inner=True)
def hybrid_contribution_kernel(kd, j, w, qdd_cmd, active, out):
    """What subsystem top joint j hands to the body it hangs from (Eq. (25)), added into out (a
    HybridOutbound): an active joint with its commanded acceleration, the passive one projected."""
    X, I_1, F0, F1 = w.X, w.I_1, w.F0, w.F1
    sl = pass_slots(w.S)
    tmp, v, xf = sl.prod, sl.cv, sl.cx
    axis = kd.axis
    if active:
        xt_i_x_add(X[j], kd.p_place[j], I_1[j], tmp, out.I_1)
        for r in range(6):
            v[r] = F0[j, r] + (I_1[j, r, 0] * axis[j, 0] + I_1[j, r, 1] * axis[j, 1] + I_1[j, r, 2] * axis[j, 2]) * qdd_cmd
        x_tf_into(X[j], kd.p_place[j], v, xf)
        for r in range(6):
            out.F0[r] += xf[r]
        x_tf_into(X[j], kd.p_place[j], F1[j], xf)
        for r in range(6):
            out.F1[r] += xf[r]
    else:
        PI, IS, Iqi, T = sl.PI, sl.IS, sl.Iqi, sl.T
        n = _project(kd, j, I_1[j], PI, IS, Iqi, T)
        xt_i_x_add(X[j], kd.p_place[j], PI, tmp, out.I_1)
        _project_vec(n, IS, Iqi, kd, j, F0[j], v)
        x_tf_into(X[j], kd.p_place[j], v, xf)
        for r in range(6):
            out.F0[r] += xf[r]
        _project_vec(n, IS, Iqi, kd, j, F1[j], v)
        x_tf_into(X[j], kd.p_place[j], v, xf)
        for r in range(6):
            out.F1[r] += xf[r]


@njit(borrow=True, inner=True)
def hybrid_forward_kernel(kd, bodies, w, qdd_cmd, active):
    """Root -> end: predicted accelerations (affine in u_C) into w.a0, w.a1, the parent body's
    rows holding the forward message. For an active top joint returns its torque (u0, u1); for a
    passive one its predicted acceleration (alpha, beta)."""
    parent, jtype, axis = kd.parent, kd.jtype, kd.axis
    X, I_1, F0, F1, a0, a1 = w.X, w.I_1, w.F0, w.F1, w.a0, w.a1
    sl = pass_slots(w.S)
    t = bodies[0]
    p = parent[t]
    b0, b1, h0, h1 = sl.b0, sl.b1, sl.h0, sl.h1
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
    Iqi, qa, qb = sl.Iqi, sl.qa, sl.qb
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


class ChildPasses(NamedTuple):
    """A joint process's children's pass-2 messages, stacked: child k hangs from body bodies[k]."""
    bodies: np.ndarray          # (n,)
    I_1: np.ndarray             # (n, 6, 6)
    F0: np.ndarray              # (n, 6)
    F1: np.ndarray              # (n, 6)


class JointLaw(NamedTuple):
    """One joint's law and its errors this step: Eq. (40), or Eq. (50) when pd; g: the gains row
    (distributed.gains_row)."""
    pd: bool
    g: np.ndarray               # (7,)
    x1: float
    x2: float
    qdd_d: float


@njit(borrow=True, inner=True)
def subsystem_backward_with_children(kd, bodies, w, ch, law, active, out):
    """A joint process's pass 2 in one compiled call: its links' rows cleared, the children's
    contributions (ChildPasses ch) put in place, then subsystem_backward into out."""
    I_1, F0, F1 = w.I_1, w.F0, w.F1
    for b in bodies:                    # element by element: a slice copy would allocate
        for r in range(6):
            F0[b, r] = 0.0
            F1[b, r] = 0.0
            for c in range(6):
                I_1[b, r, c] = 0.0
    for k in range(ch.bodies.shape[0]):
        b = ch.bodies[k]
        for r in range(6):
            F0[b, r] += ch.F0[k, r]
            F1[b, r] += ch.F1[k, r]
            for c in range(6):
                I_1[b, r, c] += ch.I_1[k, r, c]
    return subsystem_backward(kd, bodies, w, law, active, out)


@njit(borrow=True, inline="always")     # the fused kernel's inner loop calls it
def subsystem_backward(kd, bodies, w, law, active, out):
    """One subsystem's pass 2, shared by the fused controller and the joint nodes: Eq. (25)
    over its links (the children's contributions already in w.I_1, w.F0, w.F1), its joint's law
    (JointLaw: Eq. (40), or Eq. (50)), and its contribution to the parent body, added to out (a
    HybridOutbound). Returns the commanded joint acceleration."""
    hybrid_backward_kernel(kd, bodies, w)
    t = bodies[0]
    g = law.g
    if law.pd:
        qdd_cmd = law.qdd_d - (g[0] * law.x1 + g[1] * law.x2) / _joint_inertia(kd.axis, w.I_1, t)        # Eq. (50)
    else:
        qdd_cmd = ft_acceleration_scalar(law.x1, law.x2, law.qdd_d, g[0], g[1], g[2], g[3], g[4], g[5], g[6])  # Eq. (40)
    hybrid_contribution_kernel(kd, t, w, qdd_cmd, active, out)
    return qdd_cmd


class BusRoot:
    """The bus as the root subsystem: I_1b V_b' = u_b - F_TXb (Eq. (21) at the root). I_b: the
    bus's own spatial inertia about its origin (Eq. (56)), the only parameter it needs."""

    def __init__(self, I_b):
        self.I_b = np.ascontiguousarray(I_b, dtype=np.float64)
        self.work = root_work()

    def accelerations(self, V_b, u_b, children):
        """V_b: measured bus twist [w; v]; u_b: bus wrench [force; torque] (generalized, Eq. (45));
        children: the HybridOutbound messages of the subsystems on the bus. Returns (a0, a1)."""
        c = hybrid_outbound()
        for msg in children:
            c.I_1[:] += msg.I_1
            c.F0[:] += msg.F0
            c.F1[:] += msg.F1
        bus_root_kernel(self.I_b, np.ascontiguousarray(V_b, dtype=np.float64), np.ascontiguousarray(u_b, dtype=np.float64),
                        c, self.work)
        return self.work.a0.copy(), self.work.a1.copy()


class RootWork(NamedTuple):
    """bus_root_kernel's arrays: its result V_b' = a0 + u_C a1 and its scratch."""
    a0: np.ndarray              # (6,)
    a1: np.ndarray              # (6,)
    Lb: np.ndarray              # (6, 6) the Cholesky factor of I_1b
    F0b: np.ndarray             # (6,) V x* (I_b V)
    Wb: np.ndarray              # (6,) I_b V, then the right-hand side


def root_work():
    z = np.zeros
    return RootWork(z(6), z(6), z((6, 6)), z(6), z(6))


@njit(borrow=True, inline="always")     # the fused kernel's inner loop calls it
def bus_root_kernel(I_b, V_b, u_b, c, rw):
    """The bus as the root: I_1b V_b' = u_b - F_TXb (Eq. (21) at the root), affine in u_C:
    V_b' = rw.a0 + u_C rw.a1. c: the children's contributions (a HybridOutbound), overwritten
    (c.I_1 becomes I_1b = I_b + I_c); rw: a RootWork."""
    I_c, F0_c, F1_c, F0b, Wb = c.I_1, c.F0, c.F1, rw.F0b, rw.Wb
    for r in range(6):
        for cc in range(6):
            I_c[r, cc] += I_b[r, cc]
    mv6(I_b, V_b, Wb)
    F0b[:] = 0.0
    crf_add(V_b, Wb, F0b)               # V x* (I_b V)
    for r in range(3):                  # u_b is [force; torque], spatial wrenches [moment; force]
        Wb[r] = u_b[3 + r] - F0b[r] - F0_c[r]
        Wb[3 + r] = u_b[r] - F0b[3 + r] - F0_c[3 + r]
    cholesky_into(I_c, rw.Lb)           # the bus's articulated inertia is SPD
    cholesky_solve_into(rw.Lb, Wb, rw.a0)
    for r in range(6):
        F1_c[r] = -F1_c[r]
    cholesky_solve_into(rw.Lb, F1_c, rw.a1)


# --- the whole bus-rooted step in one compiled call (offline runner) ------------------------
#
# The subsystems' own kernel data stacked (sprbm_sim.subsystem.stack: each keeps its body 0,
# the body it hangs from), run in the node graph's order with the same per-body kernels as the
# joint processes: pass 1 root -> end, pass 2 end -> root, the bus root, pass 3 root -> end; what
# crosses from one subsystem to the next is copied from its parent's row into its body 0, as a
# message would be. The offline runner uses it because it removes the Python cost of ~50 small
# calls per step; the graph tests check that both orchestrations give the same torques.


class FusedWorkspace(NamedTuple):
    """fused_bus_rooted_kernel's arrays; it allocates nothing."""
    work: PassWork              # the stack's rows (motor_w: the stacked wrenches per unit u_C)
    root: RootWork              # the bus root
    bus: HybridOutbound         # the subsystems on the bus: their contributions, summed
    V_b: np.ndarray             # (6,) the bus's navigation twist, [omega; v]
    x1: np.ndarray              # (ns,) each joint's angle error,
    x2: np.ndarray              # rate error,
    qdd_d: np.ndarray           # desired and
    qdd_cmd: np.ndarray         # commanded acceleration
    zv: np.ndarray              # (nv_s,) zero joint accelerations
    angles: np.ndarray          # (ne,) each cut entry's encoder angle
    s3: np.ndarray              # (FT_ROWS, 3)
    all_cuts: np.ndarray        # (ne,) True: every F/T sensor is read, whichever motors work


def fused_workspace(st, motor_w):
    """A FusedWorkspace for the Stack st (sprbm_sim.subsystem.stack) and the stacked wrenches per
    unit u_C of the working C motors."""
    nb, ns = st.kd.parent.shape[0], st.n_bodies.shape[0]
    nv, ne = int(st.v_off[-1]), int(st.e_off[-1])
    z = np.zeros
    return FusedWorkspace(pass_work(nb, np.ascontiguousarray(motor_w, dtype=np.float64)), root_work(),
                          hybrid_outbound(), z(6), z(ns), z(ns), z(ns), z(ns), z(nv), z(ne), z((FT_ROWS, 3)),
                          np.ones(ne, dtype=np.bool_))


@njit(borrow=True, inner=True)
def fused_bus_rooted_kernel(st, law_pd, gains, r, des, u_b, I_b, fw, out_parts):
    """out_parts[s] = (u0, u1) of subsystem s (for the passive one: (u_C, 0)). st: the Stack;
    law_pd (ns,): Eq. (50) instead of Eq. (40); gains (ns, 7): each law's gains row; r: the
    stacked SensorReadings (the F/T readings' constraint part, the Gamma_S directions, is taken
    here); des (ns, 3): each joint's desired angle, rate and acceleration; I_b: the bus's spatial
    inertia; fw: a FusedWorkspace."""
    fused_inbound(st, r, fw)
    fused_outbound(st, law_pd, gains, r, des, u_b, I_b, fw, out_parts)


@njit(borrow=True)
def fused_inbound(st, r, fw):
    """Pass 1 of fused_bus_rooted_kernel, root -> end: the rows cleared, the F/T readings'
    constraint part as body wrenches, the twists from the bus's navigation twist and the
    subsystems' own encoders (fw.work's X, V, V_t: what the momentum observer reads too)."""
    kd = st.kd
    ns = st.n_bodies.shape[0]
    w = fw.work
    I_1, F0, F1 = w.I_1, w.F0, w.F1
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
        fw.angles[e] = r.q[st.cut_q[e]]
    ft_body_wrenches_kernel(kd, r.ft, fw.angles, fw.all_cuts, w.f_ext, fw.s3, bool(False))
    Vb = fw.V_b
    for k in range(3):                  # the bus's navigation twist, [omega; v]
        Vb[k] = r.bus_v[3 + k]
        Vb[3 + k] = r.bus_v[k]
    # pass 1, root -> end: twists (zv: zero joint accelerations)
    for k in range(ns):
        s = st.order[k]
        g, pa = st.ghost[s], st.attach[s]
        for i in range(6):
            w.V[g, i] = Vb[i] if pa < 0 else w.V[pa, i]
            w.V_t[g, i] = 0.0 if pa < 0 else w.V_t[pa, i]
        bodies = st.bodies[s, :st.n_bodies[s]]
        local_transforms(kd, bodies, r.q, w.X, w.S)
        inbound_kernel(kd, bodies, r.v, fw.zv, w)


@njit(borrow=True, inner=True)
def fused_outbound(st, law_pd, gains, r, des, u_b, I_b, fw, out_parts):
    """Passes 2 and 3 of fused_bus_rooted_kernel after fused_inbound: each joint's law on its
    errors to des (ns, 3), the articulated terms end -> root, the bus root, the predicted
    accelerations root -> end and the torque parts."""
    kd = st.kd
    ns = st.n_bodies.shape[0]
    w = fw.work
    I_1, F0, F1, a0, a1 = w.I_1, w.F0, w.F1, w.a0, w.a1
    Vb = fw.V_b
    x1, x2, qdd_d, qdd_cmd = fw.x1, fw.x2, fw.qdd_d, fw.qdd_cmd
    for s in range(ns):
        x1[s] = r.q[st.joint_q[s]] - des[s, 0]
        x2[s] = r.v[st.joint_v[s]] - des[s, 1]
        qdd_d[s] = des[s, 2]
    # pass 2, end -> root; the subsystems on the bus hand their contributions to the bus root
    bus = fw.bus
    bus.I_1[:, :] = 0.0
    bus.F0[:] = 0.0
    bus.F1[:] = 0.0
    for kk in range(ns - 1, -1, -1):
        s = st.order[kk]
        bodies = st.bodies[s, :st.n_bodies[s]]
        pa = st.attach[s]
        law = JointLaw(law_pd[s], gains[s], x1[s], x2[s], qdd_d[s])
        if pa >= 0:
            qdd_cmd[s] = subsystem_backward(kd, bodies, w, law, st.active[s], HybridOutbound(I_1[pa], F0[pa], F1[pa]))
        else:
            qdd_cmd[s] = subsystem_backward(kd, bodies, w, law, st.active[s], bus)
    bus_root_kernel(I_b, Vb, u_b, bus, fw.root)
    # pass 3, root -> end
    a0b, a1b = fw.root.a0, fw.root.a1
    for k in range(ns):
        s = st.order[k]
        g, pa = st.ghost[s], st.attach[s]
        for i in range(6):
            a0[g, i] = a0b[i] if pa < 0 else a0[pa, i]
            a1[g, i] = a1b[i] if pa < 0 else a1[pa, i]
        bodies = st.bodies[s, :st.n_bodies[s]]
        r0, r1 = hybrid_forward_kernel(kd, bodies, w, qdd_cmd[s], st.active[s])
        if st.active[s]:
            out_parts[s, 0] = r0
            out_parts[s, 1] = r1
        else:
            out_parts[s, 0] = (qdd_cmd[s] - r0) / r1
            out_parts[s, 1] = 0.0
