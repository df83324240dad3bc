"""Spatial vector algebra of the paper's Appendix A, Eqs. (51)-(59).

Conventions (the paper's): a twist is V = [omega; v], a wrench is F = [n; f], both
expressed in a body-fixed frame. All functions work on plain numpy arrays. The matrices of
Eqs. (51)-(57) (skew ... cross_force) are plain numpy, built in Python (the model's inertias at
load time: loading a model compiles or loads no kernel, so a process that only reads a model,
the graph's description, starts without numba's ~0.7 s target set-up); the rotations below
compile with numba (``njit``) for the kernels that call them in loops.
"""
import numpy as np

from ._jit import njit
from .fastmath import axis_angle_into, quat_rot_into


def skew(p):
    """p^x of Eq. (53)."""
    S = np.zeros((3, 3))
    S[0, 1] = -p[2]
    S[0, 2] = p[1]
    S[1, 0] = p[2]
    S[1, 2] = -p[0]
    S[2, 0] = -p[1]
    S[2, 1] = p[0]
    return S


def A_bar(A):
    """Extended coordinate transformation of Eq. (51): blockdiag(A, A)."""
    out = np.zeros((6, 6))
    out[:3, :3] = A
    out[3:, 3:] = A
    return out


def r_tilde(p):
    """Position transformation matrix of Eq. (52): [[U, p^x], [0, U]].

    r_tilde(p) moves a wrench from a point to the point -p from it (Eq. (57): F_j = r~ F_C),
    r_tilde(p).T moves a twist the other way (V_C = r~^T V_j). They compose as Eq. (54):
    r~(a) r~(b) = r~(a + b)."""
    out = np.eye(6)
    out[:3, 3:] = skew(p)
    return out


def inertia_at_com(m, J_C):
    """I_C of Eq. (55): blockdiag(J_C, m U)."""
    out = np.zeros((6, 6))
    out[:3, :3] = J_C
    for k in range(3):
        out[3 + k, 3 + k] = m
    return out


def inertia_at_origin(m, r_C, J_C):
    """I_j of Eq. (56): r~_C I_C r~_C^T = [[J_j, S^x], [-S^x, m U]] with S = m r_C."""
    rt = r_tilde(r_C)
    return rt @ inertia_at_com(m, J_C) @ rt.T


def motion_transform(A, r):
    """A_bar(A)^T r_tilde(r)^T of Eq. (8): maps a twist in F_c (at O_c) to F_j (at O_j),
    where A turns F_j coordinates into F_c coordinates and r is O_j relative to O_c in F_c."""
    return A_bar(A).T @ r_tilde(r).T


def cross_motion(V):
    """Spatial cross product for twists, V x (6x6), [omega; v] ordering."""
    out = np.zeros((6, 6))
    w = skew(V[:3])
    out[:3, :3] = w
    out[3:, 3:] = w
    out[3:, :3] = skew(V[3:])
    return out


def cross_force(V):
    """Spatial cross product for wrenches, V x* = -(V x)^T."""
    return -cross_motion(V).T


def Gamma_T_revolute(axis):
    """Gamma_T of Eq. (59) for a revolute joint about a unit axis: 6x1, [axis; 0]."""
    G = np.zeros((6, 1))
    G[:3, 0] = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return G


def Gamma_S_revolute(axis):
    """Gamma_S of Eq. (59) for the same joint: the 5 constrained directions, orthonormal."""
    n = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    t1, t2 = perpendicular_basis(n)
    G = np.zeros((6, 5))
    G[:3, 0] = t1
    G[:3, 1] = t2
    G[3:, 2:] = np.eye(3)
    return G


def Gamma_T_spherical():
    G = np.zeros((6, 3))
    G[:3, :] = np.eye(3)
    return G


def Gamma_S_spherical():
    G = np.zeros((6, 3))
    G[3:, :] = np.eye(3)
    return G


def perpendicular_basis(n):
    """Two unit vectors t1, t2 with (t1, t2, n) right-handed and orthonormal."""
    n = np.asarray(n, dtype=float)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(helper, n)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return t1, t2


# --- rotations and quaternions (w-first, [w, x, y, z]) ---------------------------------

@njit
def axis_angle(axis, theta):
    """Rotation matrix of angle theta about a unit axis (Rodrigues)."""
    R = np.empty((3, 3))
    axis_angle_into(axis, theta, R)
    return R


@njit
def quat_to_rot(Q):
    R = np.empty((3, 3))
    quat_rot_into(Q, R)
    return R


@njit
def quat_mul(a, b):
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


def quat_mul_many(a, b):
    """quat_mul row by row, for (n, 4) w-first quaternions (numpy: the URDF joint states'
    array passes)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


@njit
def quat_exp(phi):
    """Unit quaternion of the rotation vector phi."""
    angle = np.sqrt(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    out = np.empty(4)
    if angle < 1e-12:
        out[0] = 1.0
        out[1:] = 0.5 * phi
    else:
        s = np.sin(0.5 * angle) / angle
        out[0] = np.cos(0.5 * angle)
        out[1:] = s * phi
    return out / np.sqrt(np.sum(out * out))


def rot_to_quat(R):
    """w-first unit quaternion of a rotation matrix (Shepperd), w >= 0."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rpy_to_rot(rpy):
    """URDF roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rpy_to_rot_many(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in rpy))[0]


def rpy_to_rot_many(roll, pitch, yaw):
    """rpy_to_rot for arrays of angles: (n, 3, 3)."""
    n = roll.shape[0]
    cx, sx, cy, sy, cz, sz = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    Rx, Ry, Rz = np.zeros((n, 3, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1.0, cx, -sx, sx, cx
    Ry[:, 1, 1], Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 2, 0], Ry[:, 2, 2] = 1.0, cy, sy, -sy, cy
    Rz[:, 2, 2], Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = 1.0, cz, -sz, sz, cz
    return Rz @ Ry @ Rx


def euler_zyx_to_rot(euler):
    """Attitude from Euler angles [roll, pitch, yaw] (rotations about x, y, z), applied as
    R = Rz(yaw) Ry(pitch) Rx(roll): the aerospace z-y-x sequence. Used for the scenario's
    initial attitude [0, 0.2618, 0] (a pure pitch, where every common convention agrees)."""
    return rpy_to_rot(euler)
