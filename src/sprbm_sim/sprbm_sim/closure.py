"""Loop closure at the cut joints C1-C3 (Section II-B): 15 constraint equations, their
Jacobian (15 x 25, rank 14 for the mobile Bricard), the partition into the 11 independent
speeds of Eq. (3) and the 14 dependent ones of Eq. (4), the map of Eq. (27)
q_theta = G_thetaI q_thetaI, and a position-level Newton solver (least squares through the
normal equations of the full-column-rank dependent block; never a blind inverse).

Each cut revolute joint gives 5 rows, in the cut frame on body a: the misalignment of the two
axes about t1 and t2 (perpendicular to the axis n), then the 3 components of the gap between
the two cut-frame origins. The matching velocity rows are the relative twist of body b's point
at the joint with respect to body a's, projected on Gamma_S (Eq. (59)): [t1.w, t2.w, v].
"""
from typing import NamedTuple

import numpy as np

from ._jit import njit
from .fastmath import cholesky_into, cholesky_solve_into, cross3, dot3, mm3, mtv3, mv3
from .kinematics import body_jacobian_columns, forward_kinematics, integrate_config

# The closure kernels allocate nothing (they compile with borrow=True, _jit.njit): their 3x3
# blocks and 3-vectors are named views (the *Slots below) of the caller's scratch s3
# (PlantData.s3, S3_ROWS x 3).
S3_ROWS = 24


class ClosureSlots(NamedTuple):
    Rca: np.ndarray             # (3, 3) the cut frame on side a, inertial
    Rcb: np.ndarray             # (3, 3) the cut frame on side b
    Pa: np.ndarray              # the cut frames' origins
    Pb: np.ndarray
    t3: np.ndarray              # a 3-vector of work
    nbw: np.ndarray             # side b's axis, inertial
    nba: np.ndarray             # side b's axis in side a's cut frame
    cr: np.ndarray              # the axes' misalignment n x n_b
    t1w: np.ndarray             # t1, t2, n of side a, inertial
    t2w: np.ndarray
    nw: np.ndarray
    vP: np.ndarray              # a column's velocity of the cut point, inertial and in side a's frame
    vPa: np.ndarray


@njit(inline="always")
def closure_slots(s3):
    return ClosureSlots(s3[0:3], s3[3:6], s3[6], s3[7], s3[8], s3[9], s3[10], s3[11], s3[12], s3[13], s3[14],
                        s3[15], s3[16])


class BiasSlots(NamedTuple):
    Rca: np.ndarray             # (3, 3) the cut frame on side a, inertial
    Pa: np.ndarray              # its origin
    va: np.ndarray              # side a's material point there: velocity, acceleration, the body's
    aa: np.ndarray              # angular velocity and acceleration (inertial)
    wa: np.ndarray
    ala: np.ndarray
    vb: np.ndarray              # side b's likewise
    ab: np.ndarray
    wb: np.ndarray
    alb: np.ndarray
    r: np.ndarray               # work 3-vectors
    tmp: np.ndarray
    tmp2: np.ndarray
    tw: np.ndarray              # t1 or t2, inertial
    d: np.ndarray               # the points' relative acceleration


@njit(inline="always")
def bias_slots(s3):
    return BiasSlots(s3[0:3], s3[3], s3[4], s3[5], s3[6], s3[7], s3[8], s3[9], s3[10], s3[11], s3[12], s3[13],
                     s3[14], s3[15], s3[16])


class AngleSlots(NamedTuple):
    Ra: np.ndarray              # (3, 3) the two cut frames, inertial
    Rb: np.ndarray
    tb: np.ndarray              # side b's t1, inertial
    u: np.ndarray               # ... in side a's cut frame
    cr: np.ndarray              # t1 x u


@njit(inline="always")
def angle_slots(s3):
    return AngleSlots(s3[0:3], s3[3:6], s3[6], s3[7], s3[8])


@njit(borrow=True)
def closure_kernel(kd, support, d):
    """Residual d.e (5 nc), Jacobian d.J (5 nc x nv), and d.J_axis (nc x nv), the rate of each
    cut joint's own angle (the direction in which a cut-joint motor acts), from the body poses
    and Jacobian columns of d (a PlantData)."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_R_b, cut_p_b, cut_axis, cut_t = (
        kd.cut_a, kd.cut_b, kd.cut_R_a, kd.cut_p_a, kd.cut_R_b, kd.cut_p_b, kd.cut_axis, kd.cut_t)
    R, p, W, L, J, e, J_axis = d.R, d.p, d.W, d.L, d.J, d.e, d.J_axis
    nc = cut_a.shape[0]
    nv = W.shape[0]
    w = closure_slots(d.s3)
    Rca, Rcb, Pa, Pb, t3, nbw, nba, cr, t1w, t2w, nw, vP, vPa = (w.Rca, w.Rcb, w.Pa, w.Pb, w.t3, w.nbw, w.nba, w.cr,
                                                                 w.t1w, w.t2w, w.nw, w.vP, w.vPa)
    for c in range(nc):
        a, b = cut_a[c], cut_b[c]
        mm3(R[a], cut_R_a[c], Rca)
        mv3(R[a], cut_p_a[c], t3)
        for k in range(3):
            Pa[k] = p[a, k] + t3[k]
        mm3(R[b], cut_R_b[c], Rcb)
        mv3(R[b], cut_p_b[c], t3)
        for k in range(3):
            Pb[k] = p[b, k] + t3[k]
        n = cut_axis[c]
        t1 = cut_t[c, 0]
        t2 = cut_t[c, 1]
        mv3(Rcb, n, nbw)
        mtv3(Rca, nbw, nba)
        cross3(n, nba, cr)
        r = 5 * c
        e[r] = dot3(cr, t1)
        e[r + 1] = dot3(cr, t2)
        for k in range(3):
            t3[k] = Pb[k] - Pa[k]
        mtv3(Rca, t3, vPa)
        e[r + 2] = vPa[0]
        e[r + 3] = vPa[1]
        e[r + 4] = vPa[2]
        mv3(Rca, t1, t1w)
        mv3(Rca, t2, t2w)
        mv3(Rca, n, nw)
        for k in range(nv):
            sb = support[b, k]
            sa = support[a, k]
            if sb == sa:
                for rr in range(5):
                    J[r + rr, k] = 0.0
                J_axis[c, k] = 0.0
                continue
            sgn = 1.0 if sb else -1.0
            w = W[k]
            cross3(w, Pa, t3)
            for kk in range(3):
                vP[kk] = L[k, kk] + t3[kk]
            mtv3(Rca, vP, vPa)
            J[r, k] = sgn * dot3(t1w, w)
            J[r + 1, k] = sgn * dot3(t2w, w)
            J[r + 2, k] = sgn * vPa[0]
            J[r + 3, k] = sgn * vPa[1]
            J[r + 4, k] = sgn * vPa[2]
            J_axis[c, k] = sgn * dot3(nw, w)


@njit(inline="always")
def _point_motion(R, p, V, V_t, P, vel_w, acc_w, w_w, al_w, r, tmp, tmp2):
    """Inertial velocity and (zero-joint-acceleration) acceleration of the material point of a
    body at inertial position P, and the body's angular velocity and acceleration (into the
    given arrays)."""
    for k in range(3):
        tmp[k] = P[k] - p[k]
    mtv3(R, tmp, r)
    cross3(V[:3], r, tmp)
    for k in range(3):
        tmp[k] += V[3 + k]                 # vel (body)
    mv3(R, tmp, vel_w)
    cross3(V[:3], tmp, tmp2)               # w x vel
    cross3(V_t[:3], r, tmp)                # alpha x r
    for k in range(3):
        tmp[k] += V_t[3 + k] + tmp2[k]
    mv3(R, tmp, acc_w)
    mv3(R, V[:3], w_w)
    mv3(R, V_t[:3], al_w)


@njit(borrow=True)
def closure_bias_kernel(kd, ws):
    """ws.gam = J' v, the velocity-product part of the constraint acceleration (for
    J v' + gamma = 0), valid on the constraint manifold (J v = 0), from the poses and twists of
    ws (a PlantData)."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_t = kd.cut_a, kd.cut_b, kd.cut_R_a, kd.cut_p_a, kd.cut_t
    R, p, V, V_t, gam = ws.R, ws.p, ws.V, ws.V_t, ws.gam
    w = bias_slots(ws.s3)
    Rca, Pa, va, aa, wa, ala, vb, ab, wb, alb = w.Rca, w.Pa, w.va, w.aa, w.wa, w.ala, w.vb, w.ab, w.wb, w.alb
    r, tmp, tmp2, tw, d = w.r, w.tmp, w.tmp2, w.tw, w.d
    for c in range(cut_a.shape[0]):
        a, b = cut_a[c], cut_b[c]
        mm3(R[a], cut_R_a[c], Rca)
        mv3(R[a], cut_p_a[c], tmp)
        for k in range(3):
            Pa[k] = p[a, k] + tmp[k]
        _point_motion(R[a], p[a], V[a], V_t[a], Pa, va, aa, wa, ala, r, tmp, tmp2)
        _point_motion(R[b], p[b], V[b], V_t[b], Pa, vb, ab, wb, alb, r, tmp, tmp2)
        row = 5 * c
        for k in range(2):
            mv3(Rca, cut_t[c, k], tw)
            cross3(wa, tw, tmp)
            g = 0.0
            for kk in range(3):
                g += tw[kk] * (alb[kk] - ala[kk]) + tmp[kk] * (wb[kk] - wa[kk])
            gam[row + k] = g
        for k in range(3):
            d[k] = ab[k] - aa[k]
        mtv3(Rca, d, tmp)
        gam[row + 2] = tmp[0]
        gam[row + 3] = tmp[1]
        gam[row + 4] = tmp[2]


@njit(borrow=True)
def closure_at(kd, support, q, d):
    """The kinematics at q and the closure's residual and Jacobians into d (a PlantData);
    returns max |e|."""
    forward_kinematics(kd, q, d.R, d.p, d.Rrel, d.X)
    body_jacobian_columns(kd, q, d.R, d.p, d.W, d.L)
    closure_kernel(kd, support, d)
    res = 0.0
    for k in range(d.e.shape[0]):
        res = max(res, abs(d.e[k]))
    return res


@njit(borrow=True, inner=True)
def factor_dependent(J, dep, JDT, N, LN):
    """JDT = J[:, dep]^T (14 x 15: the dependent block J_D stored by columns, so that its
    products run along rows), N = J_D^T J_D and its Cholesky factor LN: the normal equations of
    every least-squares solve with the dependent block. Returns the smallest pivot, <= 0 when
    J_D has lost column rank."""
    nd = dep.shape[0]
    nr = J.shape[0]
    for k in range(nd):
        for r in range(nr):
            JDT[k, r] = J[r, dep[k]]
    for a in range(nd):
        for b in range(a + 1):
            acc = 0.0
            for r in range(nr):
                acc += JDT[a, r] * JDT[b, r]
            N[a, b] = acc
            N[b, a] = acc
    return cholesky_into(N, LN)


@njit(borrow=True, inner=True)
def dependent_solve(JDT, LN, rhs, out, tmp):
    """out = -(J_D^T J_D)^-1 J_D^T rhs: the least-squares dependent part for a constraint
    right-hand side (the 15th, redundant row is consistent)."""
    nd = JDT.shape[0]
    for k in range(nd):
        acc = 0.0
        for r in range(JDT.shape[1]):
            acc += JDT[k, r] * rhs[r]
        tmp[k] = -acc
    cholesky_solve_into(LN, tmp, out)


@njit(borrow=True, inner=True)
def newton_closure(kd, support, dep, q, tol, max_iter, d):
    """Newton on the dependent coordinates with the independent ones held: least squares
    (J_D^T J_D) dx = -J_D^T e, with a backtracking line search; one kinematics pass per
    iteration, no allocation (d: a PlantData). On return d holds the kinematics and J at q (not
    yet factored). Returns (iterations, max |e|); iterations -1: J_D lost rank."""
    nd = dep.shape[0]
    J, e, JDT, N, LN, qn, dv, dx, tmp = d.J, d.e, d.JDT, d.N, d.LN, d.qn, d.dv, d.dx, d.tmp
    res = closure_at(kd, support, q, d)
    it = 0
    while res >= tol and it < max_iter:
        if factor_dependent(J, dep, JDT, N, LN) <= 0.0:
            return -1, res
        dependent_solve(JDT, LN, e, dx, tmp)
        step = 1.0
        while True:
            dv[:] = 0.0
            for k in range(nd):
                dv[dep[k]] = step * dx[k]
            integrate_config(kd, q, dv, qn)
            res_new = closure_at(kd, support, qn, d)
            if res_new < res or step < 1e-6:
                break
            step *= 0.5
        for k in range(q.shape[0]):
            q[k] = qn[k]
        it += 1
        if res_new >= res:       # no progress: a least-squares minimum, not a closed loop
            res = res_new
            break
        res = res_new
    return it, res


@njit(inner=True)
def closure_scratch(J, dep):
    nd = dep.shape[0]
    return np.empty((nd, J.shape[0])), np.empty((nd, nd)), np.zeros((nd, nd)), np.empty(nd), np.empty(nd)


@njit
def solve_closure_kernel(kd, support, dep, q, tol, max_iter, d):
    """newton_closure for one-off calls. Returns (iterations, max |e|, smallest singular value
    of J_D at the final q)."""
    it, res = newton_closure(kd, support, dep, q, tol, max_iter, d)
    factor_dependent(d.J, dep, d.JDT, d.N, d.LN)
    ev = np.linalg.eigvalsh(d.N)
    return it, res, np.sqrt(max(ev[0], 0.0))


@njit(borrow=True, inner=True)
def independent_map_factored(J, ind, dep, JDT, LN, G, col, tmp):
    """G (nv x nI) with v = G q_I (Eq. (27) with the bus included), from the factored dependent
    block: its dependent rows solve J_D q_D = -J_I q_I in the least-squares sense."""
    nd = dep.shape[0]
    nr = J.shape[0]
    G[:, :] = 0.0
    for k in range(ind.shape[0]):
        G[ind[k], k] = 1.0
        ik = ind[k]
        moves_loops = False      # the bus and #1 move both sides of every cut: zero columns
        for r in range(nr):
            if J[r, ik] != 0.0:
                moves_loops = True
                break
        if not moves_loops:
            continue
        for a in range(nd):
            acc = 0.0
            for r in range(nr):
                acc += JDT[a, r] * J[r, ik]
            tmp[a] = -acc
        cholesky_solve_into(LN, tmp, col)
        for r in range(nd):
            G[dep[r], k] = col[r]


@njit
def independent_map_kernel(J, ind, dep, G):
    """independent_map_factored with its own scratch."""
    JDT, N, LN, dx, tmp = closure_scratch(J, dep)
    factor_dependent(J, dep, JDT, N, LN)
    independent_map_factored(J, ind, dep, JDT, LN, G, dx, tmp)


@njit(borrow=True, inner=True)
def cut_angles_kernel(kd, R, out, s3):
    """Each cut joint's angle (side b's cut frame relative to side a's, about the axis, in
    [0, 2 pi)) from the body rotations of a forward-kinematics pass (s3: (S3_ROWS, 3) scratch)."""
    cut_a, cut_b, cut_R_a, cut_R_b, cut_axis, cut_t = kd.cut_a, kd.cut_b, kd.cut_R_a, kd.cut_R_b, kd.cut_axis, kd.cut_t
    w = angle_slots(s3)
    Ra, Rb, tb, u, cr = w.Ra, w.Rb, w.tb, w.u, w.cr
    for c in range(cut_a.shape[0]):
        mm3(R[cut_a[c]], cut_R_a[c], Ra)
        mm3(R[cut_b[c]], cut_R_b[c], Rb)
        t1 = cut_t[c, 0]
        mv3(Rb, t1, tb)                  # u = (Ra^T Rb) t1
        mtv3(Ra, tb, u)
        cross3(t1, u, cr)
        ang = np.arctan2(dot3(cr, cut_axis[c]), dot3(t1, u))
        out[c] = ang % (2 * np.pi)


@njit(inner=True)
def min_norm_multipliers(J, b):
    """The minimum-norm lambda with J^T lambda = b (b in the range of J^T): through the
    eigen-decomposition of J J^T, dropping the Bricard's redundant direction."""
    A = J @ J.T
    w, V = np.linalg.eigh(A)
    y = V.T @ (J @ b)
    tol = 1e-10 * w[-1]
    for k in range(w.shape[0]):
        y[k] = y[k] / w[k] if w[k] > tol else 0.0
    return V @ y
