"""The per-body kernels both recursions run over one subsystem's links (Eqs. 8, 12, 13, 17).

A subsystem is an independent joint and the links it carries (sprbm_sim.topology):
  #1: link 1;  #11: 11, 12, 12A;  #21: 21, 22, 22A, 22B;  #31: 31, 32, 32A, 32B;  #12B: 12B.
The kernels take `kd`, the arrays of Model.kd: the whole model's (the paper's recursion,
paper_recursion.py), or a subsystem's own (sprbm_sim.subsystem: body 0 is the body it hangs from),
or several subsystems' stacked (the offline controller). The two recursions built on them:
paper_recursion.py (the paper's, Eqs. 25, 28) and bus_rooted.py (rft, rpd: docs/control-design.md).
Everything is computed with the controller's nominal model (masses x 5/6 in the paper).
"""
from __future__ import annotations

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import axis_angle_into, crm_add, mm3, motion_transform_into, mv3, quat_rot_into, x_mv_into


# The passes' scratch, one (8, 6, 6) array per caller so that no pass allocates: [0] Gamma_q I,
# [1] X^T I X's product, [2][:, :3] I Gamma_T, [3][:3, :3] I_q^-1 (rows 3-4: two 3-vectors),
# [4], [5] rows: 6-vectors, [6][:, :3] I Gamma_T I_q^-1, [7] two 3x3 rotations.
SCRATCH_SHAPE = (8, 6, 6)


@njit(borrow=True)
def local_transforms(kd, bodies, q, X, S):
    """X_j of Eq. (8) for the subsystem's bodies, from their own joint coordinates only.
    S: the caller's (8, 6, 6) scratch (no allocation in the passes; layout in SCRATCH_SHAPE)."""
    jtype, q_idx, R_place, p_place, axis = kd.jtype, kd.q_idx, kd.R_place, kd.p_place, kd.axis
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
    parent, jtype, v_idx, axis = kd.parent, kd.jtype, kd.v_idx, kd.axis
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
        r_j = kd.p_place[j]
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


@njit(borrow=True)
def ft_body_wrenches_kernel(kd, ft, cut_angles, cut_mask, out, s3):
    """The F/T readings of the cuts in cut_mask as external wrenches on the cut end bodies
    (Eq. 17), added into out (nb, 6): their constraint part only, i.e. minus the component about
    the joint axis (the motor's own torque; the five Gamma_S directions, docs/control-design.md).
    A side whose body is -1 is not in kd (a subsystem's own kd holds one side of each of its
    cuts). s3: the caller's (10, 3) scratch."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_R_b, cut_p_b, cut_axis = kd.cut_a, kd.cut_b, kd.cut_R_a, kd.cut_p_a, kd.cut_R_b, kd.cut_p_b, kd.cut_axis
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
