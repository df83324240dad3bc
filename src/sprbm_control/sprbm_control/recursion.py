"""The per-body kernels both recursions run over one subsystem's links (Eq. (8), 12, 13, 17).

A subsystem is an independent joint and the links it carries (sprbm_sim.topology):
  #1: link 1;  #11: 11, 12, 12A;  #21: 21, 22, 22A, 22B;  #31: 31, 32, 32A, 32B;  #12B: 12B.
The kernels take `kd`, the arrays of Model.kd: the whole model's (the paper's recursion,
paper_recursion.py), or a subsystem's own (sprbm_sim.subsystem: body 0 is the body it hangs from),
or several subsystems' stacked (the offline controller). The two recursions built on them:
paper_recursion.py (the paper's, Eq. (25), 28) and bus_rooted.py (rft, rpd: docs/control-design.md).
Everything is computed with the controller's nominal model (masses x 5/6 in the paper).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import axis_angle_into, crm_add, mm3, motion_transform_into, mv3, quat_rot_into, x_mv_into

# The passes allocate nothing: their blocks and vectors are named views (PassSlots) of one
# caller's scratch array of SCRATCH_SHAPE, and the arrays they read and write come in a PassWork.
SCRATCH_SHAPE = (8, 6, 6)


class PassSlots(NamedTuple):
    PI: np.ndarray              # (6, 6) Gamma_q I (Eq. (20))
    prod: np.ndarray            # (6, 6) X^T I X's product
    IS: np.ndarray              # (6, 3) I Gamma_T
    Iqi: np.ndarray             # (3, 3) I_q^-1
    qa: np.ndarray              # (3,) a spherical joint's accelerations, the part without u_C
    qb: np.ndarray              # (3,) ... its part per unit u_C
    T: np.ndarray               # (6, 3) I Gamma_T I_q^-1
    Rj: np.ndarray              # (3, 3) a joint's own rotation
    Rr: np.ndarray              # (3, 3) the placement times it
    IV: np.ndarray              # (6,) I V
    IA: np.ndarray              # (6,) I V_t
    pf: np.ndarray              # (6,) a projected wrench
    xf: np.ndarray              # (6,) ... carried to the parent
    cv: np.ndarray              # (6,) the contribution's bias
    cx: np.ndarray              # (6,) ... carried to the parent
    b0: np.ndarray              # (6,) the parent's acceleration carried over, both parts
    b1: np.ndarray
    h0: np.ndarray              # (6,) I_1 a + F, both parts
    h1: np.ndarray
    aJ: np.ndarray              # (6,) a joint's own desired acceleration and velocity
    vJ: np.ndarray


@njit(inline="always")
def pass_slots(S):
    return PassSlots(S[0], S[1], S[2, :, :3], S[3, :3, :3], S[3, 3, :3], S[3, 4, :3], S[6, :, :3], S[7, :3, :3],
                     S[7, 3:, :3], S[4, 0], S[4, 1], S[4, 2], S[4, 3], S[4, 4], S[4, 5], S[5, 0], S[5, 1], S[5, 2],
                     S[5, 3], S[5, 4], S[5, 5])


class PassWork(NamedTuple):
    """The arrays the passes read and write, a row per body of the kd they run on."""
    X: np.ndarray               # (nb, 6, 6) Eq. (8)
    V: np.ndarray               # (nb, 6) twists
    V_t: np.ndarray             # (nb, 6) Eq. (13)
    Vd0: np.ndarray             # (nb, 6) desired accelerations, Eq. (12)
    I_1: np.ndarray             # (nb, 6, 6) articulated inertias, Eq. (25)
    F0: np.ndarray              # (nb, 6) articulated bias, the part without u_C
    F1: np.ndarray              # (nb, 6) its part per unit u_C
    a0: np.ndarray              # (nb, 6) predicted accelerations, a0 + u_C a1
    a1: np.ndarray
    f_ext: np.ndarray           # (nb, 6) the F/T readings as body wrenches (Eq. (17))
    motor_w: np.ndarray         # (nb, 6) the working C motors' wrenches per unit u_C
    S: np.ndarray               # SCRATCH_SHAPE (PassSlots)


def pass_work(nb, motor_w=None):
    """A PassWork of zeros for nb bodies (motor_w: the wrenches per unit u_C, when known)."""
    z = np.zeros
    return PassWork(z((nb, 6, 6)), z((nb, 6)), z((nb, 6)), z((nb, 6)), z((nb, 6, 6)), z((nb, 6)), z((nb, 6)),
                    z((nb, 6)), z((nb, 6)), z((nb, 6)), z((nb, 6)) if motor_w is None else motor_w, z(SCRATCH_SHAPE))


@njit(borrow=True, inner=True)
def local_transforms(kd, bodies, q, X, S):
    """X_j of Eq. (8) for the subsystem's bodies, from their own joint coordinates only.
    S: the caller's scratch (SCRATCH_SHAPE; no allocation in the passes)."""
    jtype, q_idx, R_place, p_place, axis = kd.jtype, kd.q_idx, kd.R_place, kd.p_place, kd.axis
    w = pass_slots(S)
    Rj, Rr = w.Rj, w.Rr
    for j in bodies:
        qi = q_idx[j]
        if jtype[j] == 1:
            axis_angle_into(axis[j], q[qi], Rj)
        else:
            quat_rot_into(q[qi:qi + 4], Rj)
        mm3(R_place[j], Rj, Rr)
        motion_transform_into(Rr, p_place[j], X[j])


@njit(borrow=True, inner=True)
def inbound_kernel(kd, bodies, v, qdd_d, w):
    """Root -> end over the subsystem's bodies (tree order) into w (PassWork: its X already the
    bodies' Eq. (8)); the parent entries of the first body must hold the inbound message.
    Eq. (8), (12), (13)."""
    parent, jtype, v_idx, axis = kd.parent, kd.jtype, kd.v_idx, kd.axis
    X, V, V_t, Vd0 = w.X, w.V, w.V_t, w.Vd0
    sl = pass_slots(w.S)
    vJ, aJ = sl.vJ, sl.aJ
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
        r_j = kd.p_place[j]
        x_mv_into(X[j], r_j, V[lam], V[j])                          # Eq. (8)
        x_mv_into(X[j], r_j, V_t[lam], V_t[j])
        x_mv_into(X[j], r_j, Vd0[lam], Vd0[j])                      # Eq. (12), desired
        for r in range(6):
            V[j, r] += vJ[r]
            Vd0[j, r] += aJ[r]
        crm_add(V[j], vJ, V_t[j])                                    # Eq. (13): V x (Gamma q)


@njit(borrow=True)
def subsystem_inbound(kd, bodies, parent_body, V_p, V_t_p, Vd0_p, q, v, qdd_d, w):
    """Pass 1 over a subsystem in one compiled call: the inbound message (V, V_t, V_0,d of the
    parent body) put in place, the subsystem's X_j, then inbound_kernel (w: a PassWork)."""
    for r in range(6):
        w.V[parent_body, r] = V_p[r]
        w.V_t[parent_body, r] = V_t_p[r]
        w.Vd0[parent_body, r] = Vd0_p[r]
    local_transforms(kd, bodies, q, w.X, w.S)
    inbound_kernel(kd, bodies, v, qdd_d, w)


FT_ROWS = 10


class FtSlots(NamedTuple):
    R_ab: np.ndarray            # (3, 3) cut frame b in cut frame a
    Rw: np.ndarray              # (3, 3) a side's cut frame in its body's frame
    mw: np.ndarray              # the wrench on that side, in its body frame: moment, force
    fw: np.ndarray
    Wm: np.ndarray              # the reading's constraint part: moment, force
    Wf: np.ndarray


@njit(inline="always")
def ft_slots(s3):
    return FtSlots(s3[0:3], s3[3:6], s3[6], s3[7], s3[8], s3[9])


@njit(borrow=True)
def ft_body_wrenches_kernel(kd, ft, cut_angles, cut_mask, out, s3, whole):
    """The F/T readings of the cuts in cut_mask as external wrenches on the cut end bodies
    (Eq. (17)), added into out (nb, 6): their constraint part only, i.e. minus the component about
    the joint axis (the motor's own torque; the five Gamma_S directions, docs/control-design.md),
    or, `whole`, the whole reading (the observer's momentum balance, observer.py).
    A side whose body is -1 is not in kd (a subsystem's own kd holds one side of each of its
    cuts). s3: the caller's (FT_ROWS, 3) scratch (FtSlots)."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_R_b, cut_p_b, cut_axis = kd.cut_a, kd.cut_b, kd.cut_R_a, kd.cut_p_a, kd.cut_R_b, kd.cut_p_b, kd.cut_axis
    w = ft_slots(s3)
    R_ab, Rw, mw, fw, Wm, Wf = w.R_ab, w.Rw, w.mw, w.fw, w.Wm, w.Wf
    for c in range(cut_a.shape[0]):
        if not cut_mask[c]:
            continue
        mn = 0.0 if whole else ft[c, 0] * cut_axis[c, 0] + ft[c, 1] * cut_axis[c, 1] + ft[c, 2] * cut_axis[c, 2]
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
