"""One subsystem's share of the recursion of Eqs. (25) and (28), as the joint controllers run it.

A subsystem is an independent joint and the links it carries (sprbm_sim.topology):
  #1: link 1;  #11: 11, 12, 12A;  #21: 21, 22, 22A, 22B;  #31: 31, 32, 32A, 32B;  #12B: 12B.
The passive joints inside a subsystem (#i2, S_i, #22B, #32B) are projected out by Gamma_q, as in
the articulated-body algorithm. The kernels take `kd`, the arrays of Model.kd: the whole model's
(the paper's recursion, `Subsystem`), or a subsystem's own (sprbm_sim.subsystem: body 0 is the
body it hangs from), or several subsystems' stacked (the offline controller).

The paper's recursion (``Subsystem``, the ``*-paper`` controllers), two passes:
- inbound, root -> end: from the parent body's measured twist V, nonlinear acceleration V_t
  (Eq. 13) and desired linear-part acceleration V_0,d (Eq. 12 with the desired joint
  accelerations), the same for the subsystem's own bodies. This carries the paper's "relative
  motion states at the joints".
- outbound, end -> root: the articulated inertia I_1 and nonlinear wrench F_TX of the
  subsystem's links (Eq. 25; the cut end bodies carry the measured C1-C3 wrench, Eq. 17), the
  control torque of its joint from the law, and the contribution handed to the parent,
  r~° (Gamma_q I_1) r~°^T and r~° (Gamma_q F_TX + I_1 Gamma_T I_q^-1 u). This carries the
  "geometry and mass parameters" (articulated inertia) and the "control torques".
The bus-rooted recursion of `rft` / `rpd` (below, "the bus-rooted recursion") adds a third pass.

Everything is computed with the controller's nominal model (masses x 5/6 in the paper).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import (axis_angle_into, cholesky_into, cholesky_solve_into, crf_add, crm_add, mm3,
                               motion_transform_into, mv3, mv6, quat_rot_into, x_mv_into, x_tf_into, xt_i_x_add)
from sprbm_sim.kinematics import _crf_mul, joint_subspace
from sprbm_sim.topology import topology

from .laws import ft_acceleration_scalar


# The passes' scratch, one (8, 6, 6) array per caller so that no pass allocates: [0] Gamma_q I,
# [1] X^T I X's product, [2][:, :3] I Gamma_T, [3][:3, :3] I_q^-1 (rows 3-4: two 3-vectors),
# [4], [5] rows: 6-vectors, [6][:, :3] I Gamma_T I_q^-1, [7] two 3x3 rotations.
SCRATCH_SHAPE = (8, 6, 6)


@njit(borrow=True)
def local_transforms(kd, bodies, q, X, S):
    """X_j of Eq. (8) for the subsystem's bodies, from their own joint coordinates only.
    S: the caller's (8, 6, 6) scratch (no allocation in the passes; layout in SCRATCH_SHAPE)."""
    jtype, q_idx, R_place, p_place, axis = kd[1], kd[2], kd[4], kd[5], kd[6]
    Rj = S[7, :3, :3]
    Rr = S[7, 3:, :3]
    for j in bodies:
        qi = q_idx[j]
        if jtype[j] == 1:
            axis_angle_into(axis[j], q[qi], Rj)
        else:
            quat_rot_into(q[qi:qi + 4], Rj)
        mm3(R_place[j], Rj, Rr)
        motion_transform_into(Rr, p_place[j], X[j])


@njit(borrow=True)
def inbound_kernel(kd, bodies, X, v, qdd_d, V, V_t, Vd0, S):
    """Root -> end over the subsystem's bodies (tree order); the parent entries of the first
    body must hold the inbound message. Eqs. (8), (12), (13)."""
    parent, jtype, v_idx, axis = kd[0], kd[1], kd[3], kd[6]
    vJ = S[5, 5]
    aJ = S[5, 4]
    for j in bodies:
        vi = v_idx[j]
        for k in range(6):
            vJ[k] = 0.0
            aJ[k] = 0.0
        if jtype[j] == 1:
            for k in range(3):
                vJ[k] = axis[j, k] * v[vi]
                aJ[k] = axis[j, k] * qdd_d[vi]
        else:
            for k in range(3):
                vJ[k] = v[vi + k]
                aJ[k] = qdd_d[vi + k]
        lam = parent[j]
        r_j = kd[5][j]
        x_mv_into(X[j], r_j, V[lam], V[j])                          # Eq. (8)
        x_mv_into(X[j], r_j, V_t[lam], V_t[j])
        x_mv_into(X[j], r_j, Vd0[lam], Vd0[j])                      # Eq. (12), desired
        for r in range(6):
            V[j, r] += vJ[r]
            Vd0[j, r] += aJ[r]
        crm_add(V[j], vJ, V_t[j])                                    # Eq. (13): V x (Gamma q)


@njit(borrow=True)
def subsystem_inbound(kd, bodies, parent_body, V_p, V_t_p, Vd0_p, q, v, qdd_d, X, V, V_t, Vd0, S):
    """Pass 1 over a subsystem in one compiled call: the inbound message (V, V_t, V_0,d of the
    parent body) put in place, the subsystem's X_j, then inbound_kernel."""
    for r in range(6):
        V[parent_body, r] = V_p[r]
        V_t[parent_body, r] = V_t_p[r]
        Vd0[parent_body, r] = Vd0_p[r]
    local_transforms(kd, bodies, q, X, S)
    inbound_kernel(kd, bodies, X, v, qdd_d, V, V_t, Vd0, S)


@njit
def outbound_kernel(kd, bodies, X, V, V_t, f_ext, I_1, F_TX):
    """End -> root inside the subsystem, Eq. (25). On entry I_1[j], F_TX[j] hold the children's
    contributions (from other subsystems); on exit the top body's entries are complete.
    Passive joints inside (F_A = 0) are projected out with Gamma_q (Eq. 20)."""
    parent, I_body = kd[0], kd[7]
    for j in bodies:
        I_1[j] += I_body[j]
        F_TX[j] += _crf_mul(V[j], I_body[j] @ V[j]) + I_body[j] @ V_t[j] - f_ext[j]   # X_j + I_j V_jt
    S = np.zeros((6, 6))
    for k in range(len(bodies) - 1, 0, -1):
        o = bodies[k]
        n = joint_subspace(kd, o, S)
        G = np.ascontiguousarray(S[:, :n])
        IG = I_1[o] @ G
        I_q_inv = np.linalg.inv(G.T @ IG)                           # Eq. (19)/(24)
        Gamma_q = np.eye(6) - IG @ I_q_inv @ G.T                    # Eq. (20)
        j = parent[o]
        I_1[j] += X[o].T @ (Gamma_q @ I_1[o]) @ X[o]                # Eq. (25)
        F_TX[j] += X[o].T @ (Gamma_q @ F_TX[o])                     # Eq. (25), F_A = 0 (passive)


@njit
def joint_terms(kd, j, X, I_1, F_TX, Vd0_parent):
    """At the subsystem's own (revolute) joint: I_q0 (Eq. 24), F_Tx = Gamma_T^T F_TX (Eq. 28)
    and the desired-acceleration coupling q_d^rd = Gamma_T^T I_1 r~°^T V_0,d(parent) (Eq. 28)."""
    s = np.zeros(6)
    s[:3] = kd[6][j]
    Is = I_1[j] @ s
    return s @ Is, s @ F_TX[j], Is @ (X[j] @ Vd0_parent)


@njit
def contribution_kernel(kd, j, X, I_1, F_TX, u):
    """What the subsystem hands to its parent's body (Eq. 25 with F_A = u at its joint)."""
    s = np.zeros(6)
    s[:3] = kd[6][j]
    Is = I_1[j] @ s
    I_q = s @ Is
    Gamma_q = np.eye(6) - np.outer(Is, s) / I_q
    I_c = X[j].T @ (Gamma_q @ I_1[j]) @ X[j]
    F_c = X[j].T @ (Gamma_q @ F_TX[j] + Is * (u / I_q))
    return I_c, F_c


@njit(borrow=True)
def ft_body_wrenches_kernel(kd, ft, cut_angles, cut_mask, out, s3):
    """The F/T readings of the cuts in cut_mask as external wrenches on the cut end bodies
    (Eq. 17), added into out (nb, 6): their constraint part only, i.e. minus the component about
    the joint axis (the motor's own torque; the five Gamma_S directions, docs/control-design.md).
    A side whose body is -1 is not in kd (a subsystem's own kd holds one side of each of its
    cuts). s3: the caller's (10, 3) scratch."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_R_b, cut_p_b, cut_axis = kd[8], kd[9], kd[10], kd[11], kd[12], kd[13], kd[14]
    R_ab, Rw = s3[0:3], s3[3:6]
    mw, fw, Wm, Wf = s3[6], s3[7], s3[8], s3[9]
    for c in range(cut_a.shape[0]):
        if not cut_mask[c]:
            continue
        mn = ft[c, 0] * cut_axis[c, 0] + ft[c, 1] * cut_axis[c, 1] + ft[c, 2] * cut_axis[c, 2]
        for k in range(3):
            Wm[k] = ft[c, k] - mn * cut_axis[c, k]
            Wf[k] = ft[c, 3 + k]
        if cut_b[c] >= 0:
            axis_angle_into(cut_axis[c], cut_angles[c], R_ab)     # cut frame b in cut frame a
        for side in range(2):
            if (cut_a[c] if side == 0 else cut_b[c]) < 0:
                continue
            if side == 0:
                sign, pp, body = -1.0, cut_p_a[c], cut_a[c]
                for i in range(3):
                    for j in range(3):
                        Rw[i, j] = cut_R_a[c, i, j]
            else:
                sign, pp, body = 1.0, cut_p_b[c], cut_b[c]
                for i in range(3):                                 # cut_R_b R_ab^T
                    for j in range(3):
                        Rw[i, j] = (cut_R_b[c, i, 0] * R_ab[j, 0] + cut_R_b[c, i, 1] * R_ab[j, 1]
                                    + cut_R_b[c, i, 2] * R_ab[j, 2])
            mv3(Rw, Wm, mw)
            mv3(Rw, Wf, fw)
            for i in range(3):
                mw[i] *= sign
                fw[i] *= sign
            out[body, 0] += mw[0] + pp[1] * fw[2] - pp[2] * fw[1]
            out[body, 1] += mw[1] + pp[2] * fw[0] - pp[0] * fw[2]
            out[body, 2] += mw[2] + pp[0] * fw[1] - pp[1] * fw[0]
            for i in range(3):
                out[body, 3 + i] += fw[i]


@dataclass
class Inbound:
    """Root -> end message: the attach body's V, V_t and V_0,d, in that body's frame."""
    V: np.ndarray
    V_t: np.ndarray
    Vd0: np.ndarray


@dataclass
class Outbound:
    """End -> root message: contribution to the parent body's I_1 and F_TX, and the torque."""
    I_1: np.ndarray
    F_TX: np.ndarray
    torque: float


class Subsystem:
    """The links of one independent joint and their terms of the recursion (nominal model)."""

    def __init__(self, model_nominal, joint, bodies=None):
        m = model_nominal
        self.model = m
        self.joint = str(joint)
        names = topology(m).bodies[self.joint] if bodies is None else tuple(bodies)
        self.body_names = names
        self.bodies = np.array([m.body(n) for n in names], dtype=np.int64)
        self.top = int(self.bodies[0])
        if m.body_names[self.top] != self.joint:
            raise ValueError(f"subsystem {joint}: its first body must be the joint's own link")
        if m.jtype[self.top] != 1:
            raise ValueError(f"subsystem {joint}: the controlled joint must be revolute")
        self.parent_body = int(m.parent[self.top])
        members = set(self.bodies.tolist())
        for b in self.bodies[1:]:
            if int(m.parent[b]) not in members:
                raise ValueError(f"subsystem {joint}: body {m.body_names[b]} is not connected inside it")
        self.cut_bodies = [b for b in self.bodies if b in set(m.cut_a.tolist()) | set(m.cut_b.tolist())]
        nb = m.nb
        self.X = np.zeros((nb, 6, 6))
        self.S = np.zeros(SCRATCH_SHAPE)
        self.V = np.zeros((nb, 6))
        self.V_t = np.zeros((nb, 6))
        self.Vd0 = np.zeros((nb, 6))
        self.I_1 = np.zeros((nb, 6, 6))
        self.F_TX = np.zeros((nb, 6))
        self.f_ext = np.zeros((nb, 6))
        self.kd = m.kd

    def inbound(self, q, v, qdd_d, msg: Inbound):
        """Root -> end pass over this subsystem's links; returns the triple of every own body."""
        self.inbound_arrays(q, v, qdd_d, msg.V, msg.V_t, msg.Vd0)

    def inbound_arrays(self, q, v, qdd_d, V_p, V_t_p, Vd0_p):
        """inbound() with the message's three 6-vectors as arguments (float64, contiguous)."""
        subsystem_inbound(self.kd, self.bodies, self.parent_body, V_p, V_t_p, Vd0_p, q, v, qdd_d, self.X, self.V,
                          self.V_t, self.Vd0, self.S)

    def message_for(self, body):
        b = int(body)
        return Inbound(self.V[b].copy(), self.V_t[b].copy(), self.Vd0[b].copy())

    def outbound(self, body_wrenches, children, law):
        """End -> root: Eq. (25) over the links, then u = law(I_q0, F_Tx, q_d^rd) at the joint.
        children: list of (attach body index, Outbound). Returns (u, Outbound for the parent)."""
        for b in self.bodies:
            self.I_1[b] = 0.0
            self.F_TX[b] = 0.0
            self.f_ext[b] = body_wrenches.get(int(b), 0.0)
        for body, msg in children:
            self.I_1[body] += msg.I_1
            self.F_TX[body] += msg.F_TX
        outbound_kernel(self.kd, self.bodies, self.X, self.V, self.V_t, self.f_ext, self.I_1, self.F_TX)
        I_q0, F_Tx, q_rd = joint_terms(self.kd, self.top, self.X, self.I_1, self.F_TX, self.Vd0[self.parent_body])
        u = float(law(I_q0, F_Tx, q_rd))
        I_c, F_c = contribution_kernel(self.kd, self.top, self.X, self.I_1, self.F_TX, u)
        return u, Outbound(I_c, F_c, u)


# --- the bus-rooted recursion with the C motors where they act (docs/control-design.md) ----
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
def _project(kd, o, I, PI, IS, Iqi, T):
    """PI = Gamma_q I (Eq. 20) for body o's joint; IS = I Gamma_T (6 x n), Iqi = I_q^-1; returns n."""
    jtype, axis = kd[1], kd[6]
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
    axis = kd[6]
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
    parent, I_body = kd[0], kd[7]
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
        xt_i_x_add(X[o], kd[5][o], PI, tmp, I_1[j])                   # Eq. (25)
        _project_vec(n, IS, Iqi, kd, o, F0[o], pf)
        x_tf_into(X[o], kd[5][o], pf, xf)
        for r in range(6):
            F0[j, r] += xf[r]
        _project_vec(n, IS, Iqi, kd, o, F1[o], pf)
        x_tf_into(X[o], kd[5][o], pf, xf)
        for r in range(6):
            F1[j, r] += xf[r]


@njit(borrow=True)
def hybrid_contribution_kernel(kd, j, X, I_1, F0, F1, qdd_cmd, active, I_c, F0_c, F1_c, S):
    """What subsystem top joint j hands to the body it hangs from (Eq. 25), added into I_c,
    F0_c, F1_c: an active joint with its commanded acceleration, the passive one projected."""
    tmp = S[1]
    v = S[4, 4]
    xf = S[4, 5]
    axis = kd[6]
    if active:
        xt_i_x_add(X[j], kd[5][j], I_1[j], tmp, I_c)
        for r in range(6):
            v[r] = F0[j, r] + (I_1[j, r, 0] * axis[j, 0] + I_1[j, r, 1] * axis[j, 1] + I_1[j, r, 2] * axis[j, 2]) * qdd_cmd
        x_tf_into(X[j], kd[5][j], v, xf)
        for r in range(6):
            F0_c[r] += xf[r]
        x_tf_into(X[j], kd[5][j], F1[j], xf)
        for r in range(6):
            F1_c[r] += xf[r]
    else:
        PI, IS, Iqi, T = S[0], S[2, :, :3], S[3, :3, :3], S[6, :, :3]
        n = _project(kd, j, I_1[j], PI, IS, Iqi, T)
        xt_i_x_add(X[j], kd[5][j], PI, tmp, I_c)
        _project_vec(n, IS, Iqi, kd, j, F0[j], v)
        x_tf_into(X[j], kd[5][j], v, xf)
        for r in range(6):
            F0_c[r] += xf[r]
        _project_vec(n, IS, Iqi, kd, j, F1[j], v)
        x_tf_into(X[j], kd[5][j], v, xf)
        for r in range(6):
            F1_c[r] += xf[r]


@njit(borrow=True)
def hybrid_forward_kernel(kd, bodies, X, I_1, F0, F1, a0, a1, qdd_cmd, active, S):
    """Root -> end: predicted accelerations (affine in u_C). For an active top joint returns its
    torque (u0, u1); for a passive one its predicted acceleration (alpha, beta)."""
    parent, jtype, axis = kd[0], kd[1], kd[6]
    t = bodies[0]
    p = parent[t]
    b0, b1, h0, h1 = S[5, 0], S[5, 1], S[5, 2], S[5, 3]
    x_mv_into(X[t], kd[5][t], a0[p], b0)
    x_mv_into(X[t], kd[5][t], a1[p], b1)
    s0, s1, s2 = axis[t, 0], axis[t, 1], axis[t, 2]
    if active:
        for r in range(6):
            a0[t, r] = b0[r]
            a1[t, r] = b1[r]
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
        Iq = 0.0
        for a in range(3):
            for b in range(3):
                Iq += axis[t, a] * I_1[t, a, b] * axis[t, b]
        r0 = -(s0 * (h0[0] + F0[t, 0]) + s1 * (h0[1] + F0[t, 1]) + s2 * (h0[2] + F0[t, 2])) / Iq
        r1 = -(s0 * (h1[0] + F1[t, 0]) + s1 * (h1[1] + F1[t, 1]) + s2 * (h1[2] + F1[t, 2])) / Iq
        for r in range(6):
            a0[t, r] = b0[r]
            a1[t, r] = b1[r]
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
        x_mv_into(X[o], kd[5][o], a0[lam], b0)
        x_mv_into(X[o], kd[5][o], a1[lam], b1)
        mv6(I_1[o], b0, h0)
        mv6(I_1[o], b1, h1)
        for r in range(6):
            h0[r] += F0[o, r]
            h1[r] += F1[o, r]
        if jtype[o] == 1:                                          # Eq. (23), F_A = 0
            Iq = 0.0
            for a in range(3):
                for b in range(3):
                    Iq += axis[o, a] * I_1[o, a, b] * axis[o, b]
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
    axis = kd[6]
    I_q0 = 0.0
    for a in range(3):
        for b in range(3):
            I_q0 += axis[t, a] * I_1[t, a, b] * axis[t, b]
    if law_pd:
        qdd_cmd = qdd_d - (g[0] * x1 + g[1] * x2) / I_q0                         # Eq. (50)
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
