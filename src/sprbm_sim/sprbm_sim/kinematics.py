"""Recursive kinematics of the open tree, Eqs. (7)-(13), as numba kernels.

Every kernel takes ``kd`` (the model's arrays, ``Model.kd``) and writes into preallocated
arrays. Body-frame quantities use the paper's [omega; v] ordering (Appendix A).
Configuration q (29): bus position (inertial) and unit quaternion [w, x, y, z], the revolute
angles, the spherical quaternions (child relative to parent), in body order. Velocity (25):
bus [v_b; omega_b] in the bus frame (Eq. (1)), then the joint rates of Eq. (2).
"""
import numpy as np

from ._jit import njit
from .fastmath import (axis_angle_into, crf_add, crm_add, cross3, mm3, motion_transform_into, mv3, quat_apply,
                       quat_rot_into, x_mv_into)

FREE, REVOLUTE, SPHERICAL = 0, 1, 2


@njit(borrow=True, inner=True)
def joint_subspace(kd, i, S):
    """Gamma_T of body i's inboard joint (Eq. (59)) into S[:, :nv_i]; returns nv_i."""
    jtype, axis = kd.jtype, kd.axis
    S[:, :] = 0.0
    t = jtype[i]
    if t == FREE:
        # q_b = [v_b; omega_b] (Eq. (1)) against a twist [omega; v]: a permutation.
        for k in range(3):
            S[3 + k, k] = 1.0
            S[k, 3 + k] = 1.0
        return 6
    if t == REVOLUTE:
        S[0, 0] = axis[i, 0]
        S[1, 0] = axis[i, 1]
        S[2, 0] = axis[i, 2]
        return 1
    for k in range(3):
        S[k, k] = 1.0
    return 3


@njit(borrow=True)
def forward_kinematics(kd, q, R, p, Rrel, X):
    """Body poses: R[i] (body to inertial), p[i] (origin, inertial), Rrel[i] (body i in its
    parent's frame, A_{c(j),j}) and X[i] = A_bar^T r~^T of Eq. (8) (parent twist to body i)."""
    parent, jtype, q_idx, R_place, p_place, axis = kd.parent, kd.jtype, kd.q_idx, kd.R_place, kd.p_place, kd.axis
    nb = parent.shape[0]
    for i in range(nb):
        Rj = R[i]                # R[i] and p[i] are written last: until then, the joint's scratch
        tmp = p[i]
        qi = q_idx[i]
        t = jtype[i]
        if t == FREE:
            quat_rot_into(q[qi + 3:qi + 7], R[i])
            for a in range(3):
                p[i, a] = q[qi + a]
                for b in range(3):
                    Rrel[i, a, b] = R[i, a, b]
            X[i] = 0.0
            for k in range(6):
                X[i, k, k] = 1.0
            continue
        if t == REVOLUTE:
            axis_angle_into(axis[i], q[qi], Rj)
        else:
            quat_rot_into(q[qi:qi + 4], Rj)
        mm3(R_place[i], Rj, Rrel[i])
        lam = parent[i]
        mm3(R[lam], Rrel[i], R[i])
        mv3(R[lam], p_place[i], tmp)
        for k in range(3):                 # r_j = r_o(j) + A r_j,o(j): Eq. (6)
            p[i, k] += p[lam, k]
        motion_transform_into(Rrel[i], p_place[i], X[i])


@njit(borrow=True)
def body_twists(kd, X, v, V, V_t):
    """Eq. (8) forward: V_j = X_j V_c(j) + Gamma_Tj q_j (Eq. (7)'s V_j = J_Vj Gamma_T q, one body
    at a time), and the nonlinear acceleration part V_t of Eq. (13) (the body accelerations when
    every joint acceleration is zero: Eq. (10)'s split V_j' = V_j0' + V_jt', Eq. (11))."""
    parent, jtype, v_idx, p_place, axis = kd.parent, kd.jtype, kd.v_idx, kd.p_place, kd.axis
    nb = parent.shape[0]
    for i in range(nb):
        vi = v_idx[i]
        t = jtype[i]
        if t == FREE:                      # q_b = [v_b; omega_b] against [omega; v] (Eq. (58)'s q_j)
            vJ = (v[vi + 3], v[vi + 4], v[vi + 5], v[vi], v[vi + 1], v[vi + 2])
        elif t == REVOLUTE:
            vJ = (axis[i, 0] * v[vi], axis[i, 1] * v[vi], axis[i, 2] * v[vi], 0.0, 0.0, 0.0)
        else:
            vJ = (v[vi], v[vi + 1], v[vi + 2], 0.0, 0.0, 0.0)
        lam = parent[i]
        if lam < 0:
            for k in range(6):
                V[i, k] = vJ[k]
                V_t[i, k] = 0.0
        else:
            x_mv_into(X[i], p_place[i], V[lam], V[i])
            x_mv_into(X[i], p_place[i], V_t[lam], V_t[i])
            for r in range(6):
                V[i, r] += vJ[r]
            # Eq. (13): (A^T r~^T)' V_c(j) expressed as the spatial cross product V_j x (Gamma q)
            crm_add(V[i], vJ, V_t[i])


@njit(inner=True)
def crf_mul(V, f):
    """V x* f for wrenches, as a new array (fastmath.crf_add)."""
    out = np.zeros(6)
    crf_add(V, f, out)
    return out


@njit(borrow=True)
def body_jacobian_columns(kd, q, R, p, W, L):
    """Per velocity coordinate k: inertial angular direction W[k] and linear term L[k] such
    that the inertial velocity of a point P of any body it moves is (L[k] + W[k] x P) q_k.
    The columns of J_Vj of Eq. (9), in inertial coordinates."""
    parent, jtype, v_idx, axis = kd.parent, kd.jtype, kd.v_idx, kd.axis
    nb = parent.shape[0]
    for i in range(nb):
        vi = v_idx[i]
        t = jtype[i]
        if t == FREE:
            for k in range(3):
                for c in range(3):
                    W[vi + k, c] = 0.0
                    L[vi + k, c] = R[i, c, k]
                    W[vi + 3 + k, c] = R[i, c, k]
                cross3(p[i], W[vi + 3 + k], L[vi + 3 + k])
        elif t == REVOLUTE:
            mv3(R[i], axis[i], W[vi])
            cross3(p[i], W[vi], L[vi])
        else:
            for k in range(3):
                for c in range(3):
                    W[vi + k, c] = R[i, c, k]
                cross3(p[i], W[vi + k], L[vi + k])


def support_matrix(model):
    """support[i, k] is True when velocity coordinate k moves body i (k on the path root->i)."""
    sup = np.zeros((model.nb, model.nv), dtype=np.bool_)
    for i in range(model.nb):
        j = i
        while j >= 0:
            sup[i, model.v_idx[j]:model.v_idx[j] + model.nv_of(j)] = True
            j = model.parent[j]
    return sup


@njit(borrow=True)
def integrate_config(kd, q, dv, out):
    """out = q (+) dv: revolute angles add, quaternions turn by exp(dv) in the child frame
    (the bus: position by R_b dv_lin, attitude by exp(dv_ang) in the bus frame)."""
    parent, jtype, q_idx, v_idx = kd.parent, kd.jtype, kd.q_idx, kd.v_idx
    for k in range(q.shape[0]):
        out[k] = q[k]
    for i in range(parent.shape[0]):
        qi, vi, t = q_idx[i], v_idx[i], jtype[i]
        if t == REVOLUTE:
            out[qi] = q[qi] + dv[vi]
        elif t == SPHERICAL:
            _quat_step_into(q[qi:qi + 4], dv[vi:vi + 3], out[qi:qi + 4])
        else:
            x0, x1, x2 = quat_apply(q[qi + 3:qi + 7], dv[vi], dv[vi + 1], dv[vi + 2])
            out[qi] = q[qi] + x0
            out[qi + 1] = q[qi + 1] + x1
            out[qi + 2] = q[qi + 2] + x2
            _quat_step_into(q[qi + 3:qi + 7], dv[vi + 3:vi + 6], out[qi + 3:qi + 7])


@njit(inline="always")
def _quat_step_into(Q, phi, r):
    """r = Q (x) exp(phi / 2), normalized (r may not alias Q)."""
    angle = np.sqrt(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    if angle < 1e-12:
        b0, b1, b2, b3 = 1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]
    else:
        s = np.sin(0.5 * angle) / angle
        b0, b1, b2, b3 = np.cos(0.5 * angle), s * phi[0], s * phi[1], s * phi[2]
    a0, a1, a2, a3 = Q[0], Q[1], Q[2], Q[3]
    r0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    r1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    r2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    r3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    n = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    r[0], r[1], r[2], r[3] = r0 / n, r1 / n, r2 / n, r3 / n


@njit(borrow=True, inner=True)
def config_rate(kd, q, v, qdot):
    """Time derivative of the configuration vector for velocity v (quaternion kinematics
    Q' = Q (x) [0, w/2] with w in the child/bus frame; bus position rate R_b v_b)."""
    parent, jtype, q_idx, v_idx = kd.parent, kd.jtype, kd.q_idx, kd.v_idx
    for i in range(parent.shape[0]):
        qi, vi, t = q_idx[i], v_idx[i], jtype[i]
        if t == REVOLUTE:
            qdot[qi] = v[vi]
        elif t == SPHERICAL:
            _quat_rate_into(q[qi:qi + 4], v[vi:vi + 3], qdot[qi:qi + 4])
        else:
            qdot[qi], qdot[qi + 1], qdot[qi + 2] = quat_apply(q[qi + 3:qi + 7], v[vi], v[vi + 1], v[vi + 2])
            _quat_rate_into(q[qi + 3:qi + 7], v[vi + 3:vi + 6], qdot[qi + 3:qi + 7])


@njit(inline="always")
def _quat_rate_into(Q, w, r):
    r[0] = 0.5 * (-Q[1] * w[0] - Q[2] * w[1] - Q[3] * w[2])
    r[1] = 0.5 * (Q[0] * w[0] + Q[2] * w[2] - Q[3] * w[1])
    r[2] = 0.5 * (Q[0] * w[1] - Q[1] * w[2] + Q[3] * w[0])
    r[3] = 0.5 * (Q[0] * w[2] + Q[1] * w[1] - Q[2] * w[0])


@njit(borrow=True)
def normalize_quaternions(kd, q):
    jtype, q_idx = kd.jtype, kd.q_idx
    for i in range(jtype.shape[0]):
        qi = q_idx[i]
        if jtype[i] == SPHERICAL or jtype[i] == FREE:
            o = qi if jtype[i] == SPHERICAL else qi + 3
            n = np.sqrt(q[o] * q[o] + q[o + 1] * q[o + 1] + q[o + 2] * q[o + 2] + q[o + 3] * q[o + 3])
            for k in range(4):
                q[o + k] /= n
