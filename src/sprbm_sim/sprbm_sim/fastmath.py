"""Allocation-free small-matrix helpers for the hot kernels (3x3, 6x6, 6-vectors). numba turns
every `@` on a small array into a heap allocation; these write into arrays the caller owns."""
import numpy as np

from ._jit import njit


@njit(inline="always")
def mm3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(inline="always")
def mv3(A, x, out):
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(inline="always")
def mtv3(A, x, out):
    for i in range(3):
        out[i] = A[0, i] * x[0] + A[1, i] * x[1] + A[2, i] * x[2]


@njit(inline="always")
def cross3(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(inline="always")
def dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(inline="always")
def axis_angle_into(axis, th, out):
    c = np.cos(th)
    s = np.sin(th)
    C = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = c + x * x * C
    out[0, 1] = x * y * C - z * s
    out[0, 2] = x * z * C + y * s
    out[1, 0] = y * x * C + z * s
    out[1, 1] = c + y * y * C
    out[1, 2] = y * z * C - x * s
    out[2, 0] = z * x * C - y * s
    out[2, 1] = z * y * C + x * s
    out[2, 2] = c + z * z * C


@njit(inline="always")
def quat_rot_into(Q, out):
    w, x, y, z = Q[0], Q[1], Q[2], Q[3]
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w * z)
    out[0, 2] = 2 * (x * z + w * y)
    out[1, 0] = 2 * (x * y + w * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w * x)
    out[2, 0] = 2 * (x * z - w * y)
    out[2, 1] = 2 * (y * z + w * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)


@njit(inline="always")
def quat_apply(Q, x0, x1, x2):
    """R(Q) x for a unit quaternion Q = [w, x, y, z], as three scalars (no array)."""
    w, a, b, c = Q[0], Q[1], Q[2], Q[3]
    return ((1 - 2 * (b * b + c * c)) * x0 + 2 * (a * b - w * c) * x1 + 2 * (a * c + w * b) * x2,
            2 * (a * b + w * c) * x0 + (1 - 2 * (a * a + c * c)) * x1 + 2 * (b * c - w * a) * x2,
            2 * (a * c - w * b) * x0 + 2 * (b * c + w * a) * x1 + (1 - 2 * (a * a + b * b)) * x2)


@njit(inline="always")
def crm_add(V, u, out):
    """out += V x u for twists [omega; v] (Eq. 13's velocity product): [w x u_w; w x u_v + v x u_w]."""
    w0, w1, w2, v0, v1, v2 = V[0], V[1], V[2], V[3], V[4], V[5]
    out[0] += w1 * u[2] - w2 * u[1]
    out[1] += w2 * u[0] - w0 * u[2]
    out[2] += w0 * u[1] - w1 * u[0]
    out[3] += w1 * u[5] - w2 * u[4] + v1 * u[2] - v2 * u[1]
    out[4] += w2 * u[3] - w0 * u[5] + v2 * u[0] - v0 * u[2]
    out[5] += w0 * u[4] - w1 * u[3] + v0 * u[1] - v1 * u[0]


@njit(inline="always")
def crf_add(V, f, out):
    """out += V x* f for a wrench f [n; f]: [w x n + v x f; w x f]."""
    w0, w1, w2, v0, v1, v2 = V[0], V[1], V[2], V[3], V[4], V[5]
    out[0] += w1 * f[2] - w2 * f[1] + v1 * f[5] - v2 * f[4]
    out[1] += w2 * f[0] - w0 * f[2] + v2 * f[3] - v0 * f[5]
    out[2] += w0 * f[1] - w1 * f[0] + v0 * f[4] - v1 * f[3]
    out[3] += w1 * f[5] - w2 * f[4]
    out[4] += w2 * f[3] - w0 * f[5]
    out[5] += w0 * f[4] - w1 * f[3]


@njit(inline="always")
def mv6(A, x, out):
    for i in range(6):
        acc = 0.0
        for k in range(6):
            acc += A[i, k] * x[k]
        out[i] = acc


@njit(inline="always")
def _rx_col(r, M, j):
    """Column j of r~ M (r~ the cross-product matrix of r), as three scalars."""
    return (r[1] * M[2, j] - r[2] * M[1, j], r[2] * M[0, j] - r[0] * M[2, j], r[0] * M[1, j] - r[1] * M[0, j])


@njit(inline="always")
def _m_rx(M, r, i, j):
    """Entry (i, j) of M r~."""
    if j == 0:
        return M[i, 1] * r[2] - M[i, 2] * r[1]
    if j == 1:
        return M[i, 2] * r[0] - M[i, 0] * r[2]
    return M[i, 0] * r[1] - M[i, 1] * r[0]


@njit(inline="always")
def xt_i_x_add(X, r, I, tmp, out):
    """out += X^T I X for a motion transform X = [[E, 0], [-E r~, E]] of Eq. (8) (as built by
    motion_transform_into from Rrel and r: E is X's top-left block) and a symmetric 6x6 I.
    X = diag(E, E) P with P = [[1, 0], [-r~, 1]]: first the rotation J = diag(E, E)^T I diag(E, E)
    blockwise, then the shift P^T J P, whose cross products cost two products per entry; about
    200 products instead of 350 (tmp: 6x6 scratch)."""
    E = X[:3, :3]
    W = tmp[3:, :3]                      # work block
    J11, J12, J22 = tmp[:3, :3], tmp[:3, 3:], tmp[3:, 3:]
    for blk in range(3):                 # J11 = E^T A E, J12 = E^T C E, J22 = E^T D E
        r0 = 0 if blk < 2 else 3
        c0 = 0 if blk == 0 else 3
        for i in range(3):
            for j in range(3):
                W[i, j] = I[r0 + i, c0] * E[0, j] + I[r0 + i, c0 + 1] * E[1, j] + I[r0 + i, c0 + 2] * E[2, j]
        T = J11 if blk == 0 else (J12 if blk == 1 else J22)
        for i in range(3):
            for j in range(3):
                T[i, j] = E[0, i] * W[0, j] + E[1, i] * W[1, j] + E[2, i] * W[2, j]
    for j in range(3):                   # W = r~ J22
        a, b, c = _rx_col(r, J22, j)
        W[0, j] = a
        W[1, j] = b
        W[2, j] = c
    for i in range(3):
        for j in range(3):
            out[i, 3 + j] += J12[i, j] + W[i, j]              # J12 + r~ J22
            out[3 + j, i] += J12[i, j] + W[i, j]
            out[3 + i, 3 + j] += J22[i, j]
            out[i, j] += J11[i, j] - _m_rx(J12, r, i, j) - _m_rx(J12, r, j, i) - _m_rx(W, r, i, j)


@njit(inline="always")
def x_mv_into(X, r, v, out):
    """out = X v for a motion transform X = [[E, 0], [-E r~, E]] (motion_transform_into), from E
    (X's top-left block) and r: [E w; E (u - r x w)], 24 products instead of 36 (out may be v)."""
    w0, w1, w2 = v[0], v[1], v[2]
    u0 = v[3] - (r[1] * w2 - r[2] * w1)
    u1 = v[4] - (r[2] * w0 - r[0] * w2)
    u2 = v[5] - (r[0] * w1 - r[1] * w0)
    for i in range(3):
        out[i] = X[i, 0] * w0 + X[i, 1] * w1 + X[i, 2] * w2
        out[3 + i] = X[i, 0] * u0 + X[i, 1] * u1 + X[i, 2] * u2


@njit(inline="always")
def x_tf_into(X, r, f, out):
    """out = X^T f for a wrench f = [n; g] and X as in x_mv_into: [E^T n + r x (E^T g); E^T g]
    (out may be f)."""
    h0 = X[0, 0] * f[3] + X[1, 0] * f[4] + X[2, 0] * f[5]
    h1 = X[0, 1] * f[3] + X[1, 1] * f[4] + X[2, 1] * f[5]
    h2 = X[0, 2] * f[3] + X[1, 2] * f[4] + X[2, 2] * f[5]
    n0 = X[0, 0] * f[0] + X[1, 0] * f[1] + X[2, 0] * f[2]
    n1 = X[0, 1] * f[0] + X[1, 1] * f[1] + X[2, 1] * f[2]
    n2 = X[0, 2] * f[0] + X[1, 2] * f[1] + X[2, 2] * f[2]
    out[0] = n0 + r[1] * h2 - r[2] * h1
    out[1] = n1 + r[2] * h0 - r[0] * h2
    out[2] = n2 + r[0] * h1 - r[1] * h0
    out[3] = h0
    out[4] = h1
    out[5] = h2


@njit(inline="always")
def motion_transform_into(Rrel, r, X):
    """X = A_bar^T r~^T of Eq. (8) = [[E, 0], [-E r^x, E]] with E = Rrel^T (Rrel: the child's
    frame in its parent's; r: the child's origin in the parent's frame)."""
    for a in range(3):
        for b in range(3):
            X[a, b] = Rrel[b, a]
            X[3 + a, 3 + b] = Rrel[b, a]
            X[a, 3 + b] = 0.0
    for a in range(3):
        E0, E1, E2 = Rrel[0, a], Rrel[1, a], Rrel[2, a]
        X[3 + a, 0] = -(E1 * r[2] - E2 * r[1])
        X[3 + a, 1] = -(E2 * r[0] - E0 * r[2])
        X[3 + a, 2] = -(E0 * r[1] - E1 * r[0])


# -- small dense SPD systems (the closure's normal equations, the reduced mass matrix) ----------
# numba's np.linalg.solve allocates and goes through LAPACK's general LU; the systems here are
# symmetric positive definite and at most 14 x 14, where a plain Cholesky is several times faster.

@njit(inline="always")
def cholesky_into(A, L):
    """The Cholesky factor of A = C C^T, stored as L: C's strict lower part, and on the diagonal
    the reciprocals 1 / C_kk (the triangular solves then multiply instead of divide, which is on
    their critical path; cholesky_factor recovers C). Returns the smallest pivot C_kk^2, or -1.0
    when A is not positive definite (L is then incomplete)."""
    n = A.shape[0]
    dmin = np.inf
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return -1.0
        dmin = min(dmin, s)
        dinv = 1.0 / np.sqrt(s)
        L[j, j] = dinv
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * dinv
        for i in range(j):
            L[i, j] = 0.0
    return dmin


@njit(inline="always")
def cholesky_solve_into(L, b, x):
    """x = A^-1 b for A factored by cholesky_into (x may be b)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s * L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s * L[i, i]


def cholesky_factor(L):
    """The lower-triangular C with C C^T = A from cholesky_into's L."""
    C = np.tril(L, -1)
    C[np.diag_indices_from(C)] = 1.0 / np.diag(L)
    return C


@njit(inline="always")
def smallest_eigenvalue(A, L, u, y):
    """The smallest eigenvalue of the SPD matrix A (Cholesky factor L) by inverse iteration
    from u, which is updated in place: the caller keeps it, so that from one call to the next
    (a slowly moving A) two iterations reach a Rayleigh quotient accurate to rounding."""
    n = A.shape[0]
    for _ in range(2):
        cholesky_solve_into(L, u, y)
        s = 0.0
        for k in range(n):
            s += y[k] * y[k]
        s = 1.0 / np.sqrt(s)
        for k in range(n):
            u[k] = y[k] * s
    lam = 0.0
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += A[i, k] * u[k]
        lam += u[i] * acc
    return lam


@njit(borrow=True, inner=True)
def lu_solve_into(A, b, piv):
    """Solve A x = b in place (A overwritten by its LU factors with partial pivoting, b by x, piv
    the row order); no allocation. Returns False when A is singular to working precision."""
    n = A.shape[0]
    for i in range(n):
        piv[i] = i
    for c in range(n):
        p = c
        big = abs(A[c, c])
        for r in range(c + 1, n):
            if abs(A[r, c]) > big:
                big, p = abs(A[r, c]), r
        if big == 0.0:
            return False
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            b[c], b[p] = b[p], b[c]
            piv[c], piv[p] = piv[p], piv[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            A[r, c] = f
            for j in range(c + 1, n):
                A[r, j] -= f * A[c, j]
            b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for j in range(r + 1, n):
            acc -= A[r, j] * b[j]
        b[r] = acc / A[r, r]
    return True
