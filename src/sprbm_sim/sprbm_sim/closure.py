"""Loop closure at the cut joints C1-C3 (Section II-B): 15 constraint equations, their
Jacobian (15 x 25, rank 14 for the mobile Bricard), the partition into the 11 independent
speeds of Eq. (3) and the 14 dependent ones of Eq. (4), the map of Eq. (27)
q_theta = G_thetaI q_thetaI, and a position-level Newton solver (least squares through the
normal equations of the full-column-rank dependent block; never a blind inverse).

Each cut revolute joint gives 5 rows, in the cut frame on body a: the misalignment of the two
axes about t1 and t2 (perpendicular to the axis n), then the 3 components of the gap between
the two cut-frame origins. The matching velocity rows are the relative twist of body b's point
at the joint with respect to body a's, projected on Gamma_S (Eq. 59): [t1.w, t2.w, v].
"""
import numpy as np

from ._jit import njit
from .kinematics import body_jacobian_columns, forward_kinematics, integrate_config


@njit
def closure_kernel(kd, R, p, W, L, support, J, e, J_axis):
    """Residual e (5 nc), Jacobian J (5 nc x nv), and J_axis (nc x nv), the rate of each cut
    joint's own angle (the direction in which a cut-joint motor acts)."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_R_b, cut_p_b, cut_axis, cut_t = (
        kd[8], kd[9], kd[10], kd[11], kd[12], kd[13], kd[14], kd[15])
    nc = cut_a.shape[0]
    nv = W.shape[0]
    for c in range(nc):
        a, b = cut_a[c], cut_b[c]
        Rca = R[a] @ cut_R_a[c]
        Pa = p[a] + R[a] @ cut_p_a[c]
        Rcb = R[b] @ cut_R_b[c]
        Pb = p[b] + R[b] @ cut_p_b[c]
        n = cut_axis[c]
        t1 = cut_t[c, 0]
        t2 = cut_t[c, 1]
        nb_in_a = Rca.T @ (Rcb @ n)
        cr = np.cross(n, nb_in_a)
        r = 5 * c
        e[r] = cr @ t1
        e[r + 1] = cr @ t2
        e[r + 2:r + 5] = Rca.T @ (Pb - Pa)
        t1w = Rca @ t1
        t2w = Rca @ t2
        nw = Rca @ n
        for k in range(nv):
            sb = support[b, k]
            sa = support[a, k]
            if sb == sa:
                J[r:r + 5, k] = 0.0
                J_axis[c, k] = 0.0
                continue
            sgn = 1.0 if sb else -1.0
            w = W[k]
            vP = L[k] + np.cross(w, Pa)
            J[r, k] = sgn * (t1w @ w)
            J[r + 1, k] = sgn * (t2w @ w)
            J[r + 2:r + 5, k] = sgn * (Rca.T @ vP)
            J_axis[c, k] = sgn * (nw @ w)


@njit
def _point_motion(R, p, V, V_t, P):
    """Inertial velocity and (zero-joint-acceleration) acceleration of the material point of a
    body at inertial position P, and the body's angular velocity and acceleration."""
    r = R.T @ (P - p)
    w = V[:3]
    vel = V[3:] + np.cross(w, r)
    acc = V_t[3:] + np.cross(V_t[:3], r) + np.cross(w, vel)
    return R @ vel, R @ acc, R @ w, R @ V_t[:3]


@njit
def closure_bias_kernel(kd, R, p, V, V_t, gam):
    """gamma = J' v, the velocity-product part of the constraint acceleration (for
    J v' + gamma = 0), valid on the constraint manifold (J v = 0)."""
    cut_a, cut_b, cut_R_a, cut_p_a, cut_t = kd[8], kd[9], kd[10], kd[11], kd[15]
    for c in range(cut_a.shape[0]):
        a, b = cut_a[c], cut_b[c]
        Rca = R[a] @ cut_R_a[c]
        Pa = p[a] + R[a] @ cut_p_a[c]
        _, acc_a, w_a, al_a = _point_motion(R[a], p[a], V[a], V_t[a], Pa)
        _, acc_b, w_b, al_b = _point_motion(R[b], p[b], V[b], V_t[b], Pa)
        r = 5 * c
        for k in range(2):
            tw = Rca @ cut_t[c, k]
            gam[r + k] = tw @ (al_b - al_a) + np.cross(w_a, tw) @ (w_b - w_a)
        gam[r + 2:r + 5] = Rca.T @ (acc_b - acc_a)


@njit
def solve_closure_kernel(kd, support, dep, q, tol, max_iter, R, p, Rrel, X, W, L, J, e, J_axis):
    """Newton on the dependent coordinates with the independent ones held: least squares
    (J_D^T J_D) dx = -J_D^T e, with a backtracking line search. Returns (iterations,
    max |e|, smallest singular value of J_D)."""
    nv = W.shape[0]
    nd = dep.shape[0]
    qn = q.copy()
    dv = np.zeros(nv)
    res = 1e300
    sig_min = 0.0
    for it in range(max_iter + 1):
        forward_kinematics(kd, q, R, p, Rrel, X)
        body_jacobian_columns(kd, q, R, p, W, L)
        closure_kernel(kd, R, p, W, L, support, J, e, J_axis)
        res = np.max(np.abs(e))
        JD = np.empty((e.shape[0], nd))
        for k in range(nd):
            JD[:, k] = J[:, dep[k]]
        N = JD.T @ JD
        ev = np.linalg.eigvalsh(N)
        sig_min = np.sqrt(max(ev[0], 0.0))
        if res < tol or it == max_iter:
            return it, res, sig_min
        if sig_min < 1e-10:
            return it, res, sig_min
        dx = -np.linalg.solve(N, JD.T @ e)
        step = 1.0
        for _ in range(30):
            dv[:] = 0.0
            for k in range(nd):
                dv[dep[k]] = step * dx[k]
            integrate_config(kd, q, dv, qn)
            forward_kinematics(kd, qn, R, p, Rrel, X)
            body_jacobian_columns(kd, qn, R, p, W, L)
            closure_kernel(kd, R, p, W, L, support, J, e, J_axis)
            if np.max(np.abs(e)) < res or step < 1e-6:
                break
            step *= 0.5
        q[:] = qn
    return max_iter, res, sig_min


@njit
def independent_map_kernel(J, ind, dep, G):
    """G (nv x nI) with v = G q_I (Eq. 27 with the bus included): the dependent rows solve
    J_D q_D = -J_I q_I in the least-squares sense (J_D has full column rank, the 15th row is
    the Bricard's redundant constraint and is consistent)."""
    nd = dep.shape[0]
    ni = ind.shape[0]
    JD = np.empty((J.shape[0], nd))
    JI = np.empty((J.shape[0], ni))
    for k in range(nd):
        JD[:, k] = J[:, dep[k]]
    for k in range(ni):
        JI[:, k] = J[:, ind[k]]
    GD = -np.linalg.solve(JD.T @ JD, JD.T @ JI)
    G[:, :] = 0.0
    for k in range(ni):
        G[ind[k], k] = 1.0
    for k in range(nd):
        G[dep[k], :] = GD[k]
    return JD
