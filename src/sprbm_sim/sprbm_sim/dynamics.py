"""Open-tree dynamics: Eq. (14) M q'' = F_A - F_t, and the paper's recursive form, Eqs. (15)-(25).

``mass_matrix_kernel`` (composite bodies) and ``bias_kernel`` (Newton-Euler with zero joint
accelerations) give M and F_t of Eq. (14). ``articulated_pass`` is the recursion of
Eqs. (15)-(25) as the paper writes it, on the open tree (plain numpy: the reference that the
recursive controllers' per-subsystem passes and the tests check against): the end->root
pass builds I_1j (articulated inertia) and F_TXj (articulated nonlinear wrench) with the
projector Gamma_qj, the root->end pass gives the joint accelerations of Eq. (23).

Two readings of the printed equations, needed for the recursion to be the exact dynamics
(checked against M^-1 (F_A - F_t) to 1e-10 in the tests):
- In Eq. (25) the child's term is I_1,o(jm) (its articulated inertia), printed I_o(jm); for an
  end body (Eqs. (16)-(22)) the two coincide.
- The child's wrench is carried inward as r~°(Gamma_q I_1) r~°^T, i.e. the projector acts on
  the child's articulated inertia from the left, as in Eq. (20) (Gamma_q F_TX + ...).
"""
import numpy as np

from ._jit import njit
from .fastmath import crf_add, mv6, x_tf_into, xt_i_x_add
from .kinematics import FREE, REVOLUTE, SPHERICAL, joint_subspace
from .spatial import cross_force


@njit(inline="always")
def _inertia_times_subspace(jtype_i, axis_i, Ic, F):
    """F[:, :n] = Ic Gamma_T (Eq. (59)) for the joint's own subspace, without forming it; returns n."""
    if jtype_i == REVOLUTE:
        for r in range(6):
            F[r, 0] = Ic[r, 0] * axis_i[0] + Ic[r, 1] * axis_i[1] + Ic[r, 2] * axis_i[2]
        return 1
    if jtype_i == SPHERICAL:
        for r in range(6):
            for c in range(3):
                F[r, c] = Ic[r, c]
        return 3
    for r in range(6):                      # FREE: q_b = [v_b; omega_b] against [omega; v]
        for c in range(3):
            F[r, c] = Ic[r, 3 + c]
            F[r, 3 + c] = Ic[r, c]
    return 6


@njit(inline="always")
def _subspace_t_times(jtype_j, axis_j, F, n, M, vj, vi):
    """M[vj + r, vi + c] = M[vi + c, vj + r] = (Gamma_T,j^T F)[r, c] for the n columns of F."""
    for c in range(n):
        if jtype_j == REVOLUTE:
            acc = axis_j[0] * F[0, c] + axis_j[1] * F[1, c] + axis_j[2] * F[2, c]
            M[vj, vi + c] = acc
            M[vi + c, vj] = acc
        elif jtype_j == SPHERICAL:
            for r in range(3):
                M[vj + r, vi + c] = F[r, c]
                M[vi + c, vj + r] = F[r, c]
        else:
            for r in range(3):
                M[vj + r, vi + c] = F[3 + r, c]
                M[vi + c, vj + r] = F[3 + r, c]
                M[vj + 3 + r, vi + c] = F[r, c]
                M[vi + c, vj + 3 + r] = F[r, c]


@njit(borrow=True)
def mass_matrix_kernel(kd, X, M, Ic):
    """M of Eq. (14) by composite rigid bodies (order of Eqs. (1)-(2)): the composite inertias
    end -> root, then each joint's column F = I_c Gamma_T carried to the root by X^T.
    Ic: the caller's (nb + 3, 6, 6) scratch (the composite inertias, then 6 x 6 blocks)."""
    parent, jtype, v_idx, p_place, axis, I_body = kd.parent, kd.jtype, kd.v_idx, kd.p_place, kd.axis, kd.I_body
    nb = parent.shape[0]
    for i in range(nb):
        for r in range(6):
            for c in range(6):
                Ic[i, r, c] = I_body[i, r, c]
    tmp, F = Ic[nb], Ic[nb + 1]
    for i in range(nb - 1, 0, -1):
        xt_i_x_add(X[i], p_place[i], Ic[i], tmp, Ic[parent[i]])
    M[:, :] = 0.0                # entries between joints on different branches stay zero
    for i in range(nb):
        ni = _inertia_times_subspace(jtype[i], axis[i], Ic[i], F)
        vi = v_idx[i]
        _subspace_t_times(jtype[i], axis[i], F, ni, M, vi, vi)
        j = i
        while parent[j] >= 0:
            Xj = X[j]
            for c in range(ni):                       # F = X_j^T F, column by column
                x_tf_into(Xj, p_place[j], F[:, c], F[:, c])
            j = parent[j]
            _subspace_t_times(jtype[j], axis[j], F, ni, M, v_idx[j], vi)


@njit(borrow=True)
def bias_kernel(kd, X, V, V_t, f_ext, h, f):
    """F_t of Eq. (14): the generalized inertial force at zero joint accelerations,
    sum of X_j = V_j x* I_j V_j and I_j V_jt (Eq. (13)), minus external wrenches f_ext
    (body frame, at the body origin). f: the caller's (nb + 3, 6) scratch."""
    parent, jtype, v_idx, p_place, axis, I_body = kd.parent, kd.jtype, kd.v_idx, kd.p_place, kd.axis, kd.I_body
    nb = parent.shape[0]
    IV, IA, tmp = f[nb], f[nb + 1], f[nb + 2]
    for i in range(nb):
        mv6(I_body[i], V[i], IV)
        mv6(I_body[i], V_t[i], IA)
        for k in range(6):
            f[i, k] = IA[k] - f_ext[i, k]
        crf_add(V[i], IV, f[i])                # + V x* (I V)
    for i in range(nb - 1, -1, -1):
        vi = v_idx[i]
        if jtype[i] == REVOLUTE:               # Gamma_T^T f (Eq. (59))
            h[vi] = axis[i, 0] * f[i, 0] + axis[i, 1] * f[i, 1] + axis[i, 2] * f[i, 2]
        elif jtype[i] == SPHERICAL:
            for c in range(3):
                h[vi + c] = f[i, c]
        else:                                  # q_b = [v_b; omega_b] against [n; f]
            for c in range(3):
                h[vi + c] = f[i, 3 + c]
                h[vi + 3 + c] = f[i, c]
        lam = parent[i]
        if lam >= 0:
            x_tf_into(X[i], p_place[i], f[i], tmp)
            for k in range(6):
                f[lam, k] += tmp[k]


def articulated_pass(kd, X, V, V_t, F_A, f_ext, qdd, I_1, F_TX):
    """Eqs. (15)-(25). End->root: I_1j and F_TXj (Eq. (25)); root->end: Eq. (23).

    F_A: generalized active forces (order of Eqs. (1)-(2)); f_ext: external wrench on each body
    at its origin in its frame (for a cut end body, the measured cut wrench of Eq. (17)).
    Writes the accelerations qdd and leaves I_1, F_TX for inspection. Plain numpy: the open
    tree's reference (api.articulated_dynamics, the tests' check of the plant's recursions),
    called a few times per use, where compiling it cost ~18 s a process."""
    parent, v_idx, I_body = kd.parent, kd.v_idx, kd.I_body
    subspace = getattr(joint_subspace, "py_func", joint_subspace)    # the kernel's own Python
    nb = parent.shape[0]
    S = np.zeros((6, 6))
    for j in range(nb):
        # each body's Newton-Euler equation, Eq. (15); an end body's I_1, F_TX are its own, Eq. (16)-(17)
        I_1[j] = I_body[j]
        # X_j + I_j V_jt of Eq. (17) and Eq. (25); an external wrench enters with the opposite sign
        F_TX[j] = cross_force(V[j]) @ (I_body[j] @ V[j]) + I_body[j] @ V_t[j] - f_ext[j]
    for o in range(nb - 1, 0, -1):
        n = subspace(kd, o, S)
        G = S[:, :n]
        vo = v_idx[o]
        IG = I_1[o] @ G
        I_q = G.T @ IG                                   # Eq. (24) (for an end body, Eq. (19))
        I_q_inv = np.linalg.inv(I_q)
        Gamma_q = np.eye(6) - IG @ I_q_inv @ G.T         # Eq. (20)
        j = parent[o]
        I_1[j] += X[o].T @ (Gamma_q @ I_1[o]) @ X[o]     # Eq. (25), first line (one child: Eq. (22))
        F_TX[j] += X[o].T @ (Gamma_q @ F_TX[o] + IG @ (I_q_inv @ F_A[vo:vo + n]))  # Eq. (25)
    Vdot0 = np.zeros((nb, 6))
    for j in range(nb):
        n = subspace(kd, j, S)
        G = S[:, :n]
        vj = v_idx[j]
        lam = parent[j]
        a_in = np.zeros(6) if lam < 0 else X[j] @ Vdot0[lam]
        I_q = G.T @ I_1[j] @ G
        rhs = F_A[vj:vj + n] - G.T @ (I_1[j] @ a_in + F_TX[j])   # Eq. (23) (an end body: Eq. (18))
        qdd[vj:vj + n] = np.linalg.solve(I_q, rhs)
        Vdot0[j] = a_in + G @ qdd[vj:vj + n]                       # Eq. (12)
