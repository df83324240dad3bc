"""Contact between the robot's links and a free-floating target: the capture's plant (Fig. 6's
third stage, which the paper leaves out; docs/model.md, "Contact").

The target is a rigid cylinder, free-floating. For contact, every body whose shape in the model
file is a cylinder (the links) is a capsule: the segment of its axis and its radius; the target
is the capsule of its own axis and radius (its flat ends rounded: a clamp touches its side).
A pair touches where the closest points of the two axes lie nearer than the sum of the radii;
with the overlap delta and its rate delta' (positive closing), at one point, the middle of the
overlap:

    f_n = k delta^n (1 + c delta'), never pulling              (Hunt and Crossley, 1975)
    f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_s^2)                  (regularized Coulomb)

f_n along the normal from the link to the target, v_t the target's material point's sliding
velocity over the link's. The force acts on the target and its opposite on the link at the same
point, so that the pair exchanges no momentum with the outside; the link's force enters the robot
as the generalized force J_P^T f (J_P the point's Jacobian: Eq. (9)'s columns, body_jacobian_
columns), beside the motors' tau of Eq. (14). With c = 0 and mu = 0 the contact is conservative,
its potential k delta^(n+1) / (n+1).

Integration (capture_rk4_kernel): the robot's RK4 (the plant's own stages, plant.rk4_stage,
rk4_slope) and the target's in one step, the contact evaluated at every stage from the stage's
kinematics; a step that starts with a pair within `margin` of touching is split into `substeps`
(capture_step_kernel): a contact lasts tens of milliseconds at these stiffnesses, a few 1 ms
steps, which RK4 would resolve with errors of a few per cent in the exchanged impulse.

Model/Data as the plant's: ContactModel (the capsules, the target's inertia and size, the law's
constants) read once from a capture file (load_capture), ContactData made by the caller.
"""
from __future__ import annotations

import math
import os
from collections import namedtuple
from typing import NamedTuple

import numpy as np

from ._jit import njit
from .fastmath import quat_rot_into
from .data import PlantData, PlantModel
from .model import KernelData, cylinder_ends
from .plant import (RK4_COEF, RK4_SAMPLE, ST_OK, Plant, PlantInputs, accelerations, dynamics_terms, rk4_begin,
                    rk4_combine, rk4_slope, rk4_stage)

DEFAULT_CAPTURE = os.path.join(os.path.dirname(__file__), "scenarios", "capture.yaml")
# Fig. 6's third stage: the target waiting at the clamp's pose (placement: clamp)
STAGE3_CAPTURE = os.path.join(os.path.dirname(__file__), "scenarios", "stage3.yaml")

# the links' bearing limit: the contact force one capsule may take, N (the compliant capture's
# limiter, controllers/compliant.py, and the capture's success, report.capture_metrics)
LINK_FORCE_LIMIT = 20.0

# the target's state y: position (inertial), attitude quaternion (w-first, target to inertial),
# velocity of its centre (inertial), angular velocity (target frame)
Y_P, Y_Q, Y_V, Y_W, NY = 0, 3, 7, 10, 13


class ContactModel(NamedTuple):
    """The contact's immutable side (contact_model): the robot's capsules, the target, the law."""
    body: np.ndarray            # (nk,) each capsule's body index
    a: np.ndarray               # (nk, 3) its axis's start, body frame
    b: np.ndarray               # (nk, 3) its end
    r: np.ndarray               # (nk,) its radius
    mass: float                 # the target's mass, kg
    J: np.ndarray               # (3, 3) its inertia about its centre, target frame
    J_inv: np.ndarray
    radius: float               # its radius and half length (its axis: the target frame's z), m
    half_length: float
    stiffness: float            # k, N / m^n
    exponent: float             # n
    damping: float              # c, s / m
    friction: float             # mu
    slip_speed: float           # v_s, m / s
    substeps: int               # the RK4 steps a step is split into near contact
    margin: float               # m: the gap under which it is (a pair closing faster than margin / dt,
                                # 10 m/s at the defaults, could pass it within one step unsplit)


# what the contact kernels write (contact_data): per capsule the overlap, the contact point and
# the force on the target; the robot's generalized contact force, the target's wrench, RK4's
# target stages
CONTACT_FIELDS = ("depth", "point", "force", "tau_c", "wrench", "dist3", "y0", "ys", "ky", "Rt", "w3",
                  "sub_dist", "sub_abus", "nsub")
ContactData = namedtuple("ContactData", CONTACT_FIELDS)


def contact_data(model, cm):
    nk = cm.body.shape[0]
    shapes = dict(depth=nk, point=(nk, 3), force=(nk, 3), tau_c=model.nv, wrench=6, dist3=(3, model.nv), y0=NY,
                  ys=NY, ky=(4, NY), Rt=(3, 3), w3=(6, 3), sub_dist=(3, model.nv), sub_abus=(3, 6), nsub=1)
    return ContactData(**{k: np.zeros(shapes[k]) for k in CONTACT_FIELDS})


@njit(inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@njit(borrow=True)
def closest_points(p1, q1, p2, q2):
    """(s, t): the closest points p1 + s (q1 - p1) and p2 + t (q2 - p2) of two segments
    (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    c = d1x * rx + d1y * ry + d1z * rz
    b = d1x * d2x + d1y * d2y + d1z * d2z
    den = a * e - b * b
    s = _clamp01((b * f - c * e) / den) if den > 1e-14 * a * e else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = _clamp01(-c / a)
    elif t > 1.0:
        t = 1.0
        s = _clamp01((b - c) / a)
    return s, t


@njit(inline="always")
def _point_column(d, k, P):
    """Column k of the point P's Jacobian, inertial: L[k] + W[k] x P (Eq. (9)'s columns,
    kinematics.body_jacobian_columns), as three scalars."""
    return (d.L[k, 0] + d.W[k, 1] * P[2] - d.W[k, 2] * P[1],
            d.L[k, 1] + d.W[k, 2] * P[0] - d.W[k, 0] * P[2],
            d.L[k, 2] + d.W[k, 0] * P[1] - d.W[k, 1] * P[0])


@njit(borrow=True, inner=True)
def contact_kernel(cm, support, d, y, cd):
    """The contact forces at the robot's evaluation d (its kinematics d.R, d.p, Jacobian columns
    d.W, d.L and velocity d.v, as the plant's dynamics_terms leaves them) and the target's state
    y, into cd: per capsule its overlap, point and force on the target (module docstring), the
    robot's generalized contact force tau_c = -sum J_P^T f, and the target's wrench [force;
    torque about its centre], both inertial. Returns the number of pairs in contact."""
    Rt, w3 = cd.Rt, cd.w3
    quat_rot_into(y[Y_Q:Y_Q + 4], Rt)
    pt = y[Y_P:Y_P + 3]
    wt = w3[2]                                  # the target's angular velocity, inertial
    for k in range(3):
        wt[k] = Rt[k, 0] * y[Y_W] + Rt[k, 1] * y[Y_W + 1] + Rt[k, 2] * y[Y_W + 2]
    c0, c1 = w3[0], w3[1]                       # the target's axis, inertial
    for k in range(3):
        c0[k] = pt[k] - cm.half_length * Rt[k, 2]
        c1[k] = pt[k] + cm.half_length * Rt[k, 2]
    cd.tau_c[:] = 0.0
    cd.wrench[:] = 0.0
    n_touch = 0
    for j in range(cm.body.shape[0]):
        i = cm.body[j]
        a0, a1 = w3[3], w3[4]
        for k in range(3):
            a0[k] = d.p[i, k] + d.R[i, k, 0] * cm.a[j, 0] + d.R[i, k, 1] * cm.a[j, 1] + d.R[i, k, 2] * cm.a[j, 2]
            a1[k] = d.p[i, k] + d.R[i, k, 0] * cm.b[j, 0] + d.R[i, k, 1] * cm.b[j, 1] + d.R[i, k, 2] * cm.b[j, 2]
        s, t = closest_points(a0, a1, c0, c1)
        nx = c0[0] + t * (c1[0] - c0[0]) - a0[0] - s * (a1[0] - a0[0])
        ny = c0[1] + t * (c1[1] - c0[1]) - a0[1] - s * (a1[1] - a0[1])
        nz = c0[2] + t * (c1[2] - c0[2]) - a0[2] - s * (a1[2] - a0[2])
        dist = math.sqrt(nx * nx + ny * ny + nz * nz)
        depth = cm.r[j] + cm.radius - dist
        cd.depth[j] = depth
        cd.force[j, :] = 0.0
        if depth <= 0.0 or dist < 1e-12:
            continue
        n_touch += 1
        nx, ny, nz = nx / dist, ny / dist, nz / dist
        P = cd.point[j]                         # the middle of the overlap
        off = cm.r[j] - 0.5 * depth
        P[0] = a0[0] + s * (a1[0] - a0[0]) + off * nx
        P[1] = a0[1] + s * (a1[1] - a0[1]) + off * ny
        P[2] = a0[2] + s * (a1[2] - a0[2]) + off * nz
        # the material points' velocities at P: the target's v + w x (P - p_t); the link's
        # sum_k (L[k] + W[k] x P) v_k over the speeds that move it (Eq. (9)'s columns)
        vr = w3[5]
        vr[0] = y[Y_V] + wt[1] * (P[2] - pt[2]) - wt[2] * (P[1] - pt[1])
        vr[1] = y[Y_V + 1] + wt[2] * (P[0] - pt[0]) - wt[0] * (P[2] - pt[2])
        vr[2] = y[Y_V + 2] + wt[0] * (P[1] - pt[1]) - wt[1] * (P[0] - pt[0])
        for k in range(d.v.shape[0]):
            if support[i, k]:
                vk = d.v[k]
                j0, j1, j2 = _point_column(d, k, P)
                vr[0] -= j0 * vk
                vr[1] -= j1 * vk
                vr[2] -= j2 * vk
        vn = vr[0] * nx + vr[1] * ny + vr[2] * nz          # -delta'
        fn = cm.stiffness * depth ** cm.exponent * (1.0 - cm.damping * vn)
        if fn < 0.0:
            fn = 0.0
        tx, ty, tz = vr[0] - vn * nx, vr[1] - vn * ny, vr[2] - vn * nz
        g = cm.friction * fn / math.sqrt(tx * tx + ty * ty + tz * tz + cm.slip_speed * cm.slip_speed)
        F = cd.force[j]
        F[0] = fn * nx - g * tx
        F[1] = fn * ny - g * ty
        F[2] = fn * nz - g * tz
        for k in range(3):
            cd.wrench[k] += F[k]
        cd.wrench[3] += (P[1] - pt[1]) * F[2] - (P[2] - pt[2]) * F[1]
        cd.wrench[4] += (P[2] - pt[2]) * F[0] - (P[0] - pt[0]) * F[2]
        cd.wrench[5] += (P[0] - pt[0]) * F[1] - (P[1] - pt[1]) * F[0]
        for k in range(d.v.shape[0]):          # tau_c = J_P^T (-F)
            if support[i, k]:
                j0, j1, j2 = _point_column(d, k, P)
                cd.tau_c[k] -= j0 * F[0] + j1 * F[1] + j2 * F[2]
    return n_touch


@njit(borrow=True, inner=True)
def target_rate(cm, y, wrench, Rt, out):
    """The target's state rate (Newton-Euler of a free rigid body; Rt its attitude's matrix):
    p' = v, Q' = Q (x) [0, w] / 2, m v' = f, J w' = Rt^T n - w x J w."""
    Q = y[Y_Q:Y_Q + 4]
    w0, w1, w2 = y[Y_W], y[Y_W + 1], y[Y_W + 2]
    for k in range(3):
        out[Y_P + k] = y[Y_V + k]
        out[Y_V + k] = wrench[k] / cm.mass
    out[Y_Q] = 0.5 * (-Q[1] * w0 - Q[2] * w1 - Q[3] * w2)
    out[Y_Q + 1] = 0.5 * (Q[0] * w0 + Q[2] * w2 - Q[3] * w1)
    out[Y_Q + 2] = 0.5 * (Q[0] * w1 - Q[1] * w2 + Q[3] * w0)
    out[Y_Q + 3] = 0.5 * (Q[0] * w2 + Q[1] * w1 - Q[2] * w0)
    J = cm.J
    h0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    h1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    h2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    m0 = Rt[0, 0] * wrench[3] + Rt[1, 0] * wrench[4] + Rt[2, 0] * wrench[5] - (w1 * h2 - w2 * h1)
    m1 = Rt[0, 1] * wrench[3] + Rt[1, 1] * wrench[4] + Rt[2, 1] * wrench[5] - (w2 * h0 - w0 * h2)
    m2 = Rt[0, 2] * wrench[3] + Rt[1, 2] * wrench[4] + Rt[2, 2] * wrench[5] - (w0 * h1 - w1 * h0)
    for k in range(3):
        out[Y_W + k] = cm.J_inv[k, 0] * m0 + cm.J_inv[k, 1] * m1 + cm.J_inv[k, 2] * m2


@njit(inline="always")
def _normalize_target(y):
    n = math.sqrt(y[Y_Q] ** 2 + y[Y_Q + 1] ** 2 + y[Y_Q + 2] ** 2 + y[Y_Q + 3] ** 2)
    for k in range(4):
        y[Y_Q + k] /= n


@njit(borrow=True, inner=True)
def _with_contact(dist, tau_c, out):
    """out = the disturbance row dist (a bus wrench, or a generalized force on the first
    coordinates: plant.generalized_force) plus the generalized contact force."""
    for k in range(out.shape[0]):
        out[k] = tau_c[k]
    for k in range(dist.shape[0]):
        out[k] += dist[k]


@njit(borrow=True, inner=True)
def capture_rhs_kernel(pm, cm, q, vI, y, inp, row, d, cd):
    """One evaluation of robot and target with contact at (q, vI, y), q closed in place, with
    inp's row `row` of the disturbance and bus-held rows (plant.rhs_kernel with the contact's
    generalized force beside the disturbance). Leaves the robot's rates in d, the contact in cd
    and the target's rate in cd.ky[0]; returns (status, residual, sigma_min, pairs in contact)."""
    st, res, sig = dynamics_terms(pm.kd, pm.support, pm.ind, pm.dep, q, vI, bool(True), d)
    if st != ST_OK:
        return st, res, sig, 0
    n = contact_kernel(cm, pm.support, d, y, cd)
    _with_contact(inp.dist[row], cd.tau_c, cd.dist3[row])
    st = accelerations(pm, inp.u_M, inp.bus_wrench, cd.dist3[row], inp.bus_held, inp.a_bus[row], d)
    target_rate(cm, y, cd.wrench, cd.Rt, cd.ky[0])
    return st, res, sig, n


@njit(borrow=True, inner=True)
def capture_rk4_kernel(pm, cm, q, vI, y, inp, dt, d, cd):
    """One RK4 step of robot and target (plant.rk4_kernel's stages, the target's beside them),
    the contact evaluated at every stage's kinematics; q, vI, y updated in place. Returns
    (status, residual, sigma_min, pairs in contact at the end)."""
    st, res, sig = rk4_begin(pm, q, vI, d)
    if st != ST_OK:
        return st, res, sig, 0
    for k in range(NY):
        cd.y0[k] = y[k]
        cd.ys[k] = y[k]
    inp_c = PlantInputs(inp.u_M, inp.bus_wrench, cd.dist3, inp.bus_held, inp.a_bus)
    for s in range(4):
        if s > 0:
            st, res, sig = rk4_stage(pm, s, dt, d)
            if st != ST_OK:
                return st, res, sig, 0
            h = RK4_COEF[s] * dt
            for k in range(NY):
                cd.ys[k] = cd.y0[k] + h * cd.ky[s - 1, k]
            _normalize_target(cd.ys)
        contact_kernel(cm, pm.support, d, cd.ys, cd)
        _with_contact(inp.dist[RK4_SAMPLE[s]], cd.tau_c, cd.dist3[RK4_SAMPLE[s]])
        st = rk4_slope(pm, s, inp_c, d)
        if st != ST_OK:
            return st, 0.0, 0.0, 0
        target_rate(cm, cd.ys, cd.wrench, cd.Rt, cd.ky[s])
    rk4_combine(pm, q, vI, dt, d)
    for k in range(NY):
        y[k] = cd.y0[k] + dt / 6.0 * (cd.ky[0, k] + 2 * cd.ky[1, k] + 2 * cd.ky[2, k] + cd.ky[3, k])
    _normalize_target(y)
    return capture_rhs_kernel(pm, cm, q, vI, y, inp, 2, d, cd)


@njit(borrow=True, inner=True)
def capture_step_kernel(pm, cm, q, vI, y, inp, dt, d, cd):
    """One step of robot and target of length dt with inp (PlantInputs: u_M and the bus wrench
    held, the disturbance (3, nv) and bus-held rows at the step's start, middle and end): one
    capture_rk4_kernel, or cm.substeps of them when the last evaluation (cd) has a pair within
    cm.margin of touching, each with the disturbance's rows at its own times (the quadratic through
    the step's three). Leaves the number of steps taken in cd.nsub; returns capture_rk4_kernel's
    (status, residual, sigma_min, pairs in contact)."""
    gap = 1e300
    for j in range(cd.depth.shape[0]):
        gap = min(gap, -cd.depth[j])
    n = cm.substeps if gap < cm.margin else 1
    cd.nsub[0] = n
    if n == 1:
        return capture_rk4_kernel(pm, cm, q, vI, y, inp, dt, d, cd)
    sub = PlantInputs(inp.u_M, inp.bus_wrench, cd.sub_dist, inp.bus_held, cd.sub_abus)
    st, res, sig, touching = 0, 0.0, 0.0, 0
    for j in range(n):
        for c in range(3):                      # the sub-step's start, middle and end
            tau = (j + 0.5 * c) / n
            L0, L1, L2 = 2.0 * (tau - 0.5) * (tau - 1.0), -4.0 * tau * (tau - 1.0), 2.0 * tau * (tau - 0.5)
            for r in range(cd.sub_dist.shape[1]):
                cd.sub_dist[c, r] = L0 * inp.dist[0, r] + L1 * inp.dist[1, r] + L2 * inp.dist[2, r]
            for r in range(6):
                cd.sub_abus[c, r] = L0 * inp.a_bus[0, r] + L1 * inp.a_bus[1, r] + L2 * inp.a_bus[2, r]
        st, res, sig, touching = capture_rk4_kernel(pm, cm, q, vI, y, sub, dt / n, d, cd)
        if st != ST_OK:
            return st, res, sig, touching
    return st, res, sig, touching


# -- the capture file -----------------------------------------------------------------------

# key -> (default or None when required, how many numbers (0: one), a check or None, its unit and meaning)
TARGET_KEYS = {
    "mass": (None, 0, "positive", "kg"),
    "inertia": (None, 3, "positive", "kg m^2, principal moments about its centre (x, y, z; z its axis)"),
    "radius": (None, 0, "positive", "m"),
    "length": (None, 0, "positive", "m"),
    "position": (None, 3, None, "m, its centre, inertial frame"),
    "quaternion": ([1.0, 0.0, 0.0, 0.0], 4, "unit", "w-first, target to inertial"),
    "velocity": ([0.0, 0.0, 0.0], 3, None, "m/s, its centre, inertial frame"),
    "angular_velocity": ([0.0, 0.0, 0.0], 3, None, "rad/s, target frame"),
}
CONTACT_KEYS = {
    "stiffness": (1e5, 0, "positive", "N/m^n"),
    "exponent": (1.5, 0, "positive", "n (1.5: Hertz)"),
    "damping": (0.2, 0, "nonnegative", "s/m, Hunt-Crossley's c"),
    "friction": (0.3, 0, "nonnegative", "Coulomb's mu"),
    "slip_speed": (1e-3, 0, "positive", "m/s, the friction's regularization"),
    "substeps": (10, 0, "count", "RK4 steps a control period is split into near contact"),
    "margin": (0.01, 0, "nonnegative", "m, the gap under which a step is split"),
}


PLACEMENTS = ("inertial", "clamp")


class Target(NamedTuple):
    mass: float
    inertia: np.ndarray
    radius: float
    length: float
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    placement: str = "inertial"   # "clamp": position and quaternion relative to the clamp's pose (place)

    def state(self):
        """y (13,): position, quaternion, velocity, angular velocity (Y_P, Y_Q, Y_V, Y_W)."""
        return np.concatenate([self.position, self.quaternion, self.velocity, self.angular_velocity])


class ContactLaw(NamedTuple):
    stiffness: float
    exponent: float
    damping: float
    friction: float
    slip_speed: float
    substeps: int
    margin: float


def _section(where, raw, keys, name):
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: {name}: expected a mapping, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(keys))
    if unknown:
        known = list(keys) + (["placement"] if name == "target" else [])
        raise ValueError(f"{where}: {name}.{unknown[0]}: unknown key (known: {', '.join(known)})")
    out = {}
    for key, (default, n, check, unit) in keys.items():
        label = f"{where}: {name}.{key}"
        value = raw.get(key, default)
        if value is None:
            raise ValueError(f"{label}: missing ({unit})")
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{label}: expected {'a number' if n == 0 else f'{n} numbers'} ({unit}), got {value!r}") from None
        if arr.shape != (() if n == 0 else (n,)):
            raise ValueError(f"{label}: expected {'a number' if n == 0 else f'{n} numbers'} ({unit}), got {value!r}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label}: not finite: {value!r}")
        if check == "positive" and not np.all(arr > 0):
            raise ValueError(f"{label}: must be positive ({unit}), got {value!r}")
        if check == "nonnegative" and not np.all(arr >= 0):
            raise ValueError(f"{label}: must not be negative ({unit}), got {value!r}")
        if check == "count" and not (arr == int(arr) and arr >= 1):
            raise ValueError(f"{label}: expected a whole number >= 1, got {value!r}")
        if check == "unit":
            if abs(np.linalg.norm(arr) - 1.0) > 1e-6:
                raise ValueError(f"{label}: not a unit quaternion (norm {np.linalg.norm(arr):.6g})")
            arr = arr / np.linalg.norm(arr)
        out[key] = int(arr) if check == "count" else (float(arr) if n == 0 else arr)
    return out


def load_capture(source=None):
    """(Target, ContactLaw) from a capture file (YAML, or its parsed mapping; default:
    scenarios/capture.yaml) with sections `target` and `contact`. A bad value raises a one-line
    ValueError naming its key."""
    from .cli import read_mapping
    where = "capture"
    if source is None or isinstance(source, (str, os.PathLike)):
        path = DEFAULT_CAPTURE if source is None else os.fspath(source)
        where = os.path.basename(path)
        raw = read_mapping(path, ValueError, "sections target and contact")
    else:
        raw = source
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: expected a mapping with sections target and contact")
    unknown = sorted(set(raw) - {"target", "contact"})
    if unknown:
        raise ValueError(f"{where}: {unknown[0]}: unknown section (known: target, contact)")
    if "target" not in raw:
        raise ValueError(f"{where}: target: missing section")
    tgt = dict(raw["target"]) if isinstance(raw["target"], dict) else raw["target"]
    placement = tgt.pop("placement", "inertial") if isinstance(tgt, dict) else "inertial"
    if placement not in PLACEMENTS:
        raise ValueError(f"{where}: target.placement: {placement!r} is not one of {', '.join(PLACEMENTS)}")
    target = Target(**_section(where, tgt, TARGET_KEYS, "target"), placement=placement)
    return target, ContactLaw(**_section(where, raw.get("contact"), CONTACT_KEYS, "contact"))


def contact_model(model, target, law):
    """The ContactModel of a robot model (its cylinder shapes as capsules), a Target and a ContactLaw."""
    body, a, b, r = [], [], [], []
    for i, name in enumerate(model.body_names):
        cyl = cylinder_ends(model.shapes.get(name))
        if cyl is not None:
            body.append(i)
            a.append(cyl[0])
            b.append(cyl[1])
            r.append(cyl[2])
    J = np.diag(target.inertia)
    return ContactModel(np.array(body, dtype=np.int64), np.array(a).reshape(-1, 3), np.array(b).reshape(-1, 3),
                        np.array(r, dtype=float), target.mass, J, np.linalg.inv(J), target.radius,
                        0.5 * target.length, law.stiffness, law.exponent, law.damping, law.friction, law.slip_speed,
                        int(law.substeps), float(law.margin))


# Python's entry points (plain tuples, as the plant's: plant.rk4_entry)

@njit(borrow=True)
def capture_step_entry(kdt, mt, cm, q, vI, y, inp, dt, dt_, cdt):
    return capture_step_kernel(PlantModel(KernelData(*kdt), *mt), cm, q, vI, y, PlantInputs(*inp), dt,
                               PlantData(*dt_), ContactData(*cdt))


@njit(borrow=True)
def capture_rhs_entry(kdt, mt, cm, q, vI, y, inp, dt_, cdt):
    return capture_rhs_kernel(PlantModel(KernelData(*kdt), *mt), cm, q, vI, y, PlantInputs(*inp), 2,
                              PlantData(*dt_), ContactData(*cdt))


class CaptureScene:
    """The robot (a Plant) and a free-floating target with contact between them.

    ``step(dt, u_M, bus_wrench, disturbance)`` as Plant.step (the disturbance sampled at the
    step's start, middle and end); a step that starts with a pair within the law's margin of
    touching is split into its substeps. ``y`` is the target's state
    (Y_P, Y_Q, Y_V, Y_W); ``cd`` the contact of the last evaluation (ContactData)."""

    def __init__(self, model, q, target, law, qI_dot=None, t=0.0, data=None):
        if target.placement != "inertial":
            raise ValueError(f"target: placement {target.placement}: place it first (contact.place with the clamp; "
                             "scenario_capture does)")
        self.model = model
        self.law = law
        self.target = target
        self.cm = contact_model(model, target, law)
        self.plant = Plant(model, q, qI_dot, t=t, data=data)
        self.cd = contact_data(model, self.cm)
        self._cdt = tuple(self.cd)
        self.y = target.state()
        self.n_contacts = self._evaluate()
        touching = np.flatnonzero(self.cd.depth > 0)
        if touching.size:
            j = touching[np.argmax(self.cd.depth[touching])]
            raise ValueError(f"target: overlaps {model.body_names[self.cm.body[j]]} at the start by "
                             f"{self.cd.depth[j] * 1e3:.3g} mm (move target.position)")

    @property
    def t(self):
        return self.plant.t

    def _evaluate(self):
        p = self.plant
        held, a_bus = p._bus_args(p.t)
        inp = (p.u_M, p.bus_wrench, np.zeros((3, 6)), held, np.array([a_bus] * 3))
        st, res, sig, n = capture_rhs_entry(p._kdt, p._mt, self.cm, p._q, p._qI_dot, self.y, inp, p._dt, self._cdt)
        p.check_status(st, res, sig)
        return n

    def gap(self):
        """The smallest distance between a capsule's surface and the target's at the last
        evaluation (negative: overlap), m."""
        return float(-self.cd.depth.max())

    def step(self, dt, u_M=None, bus_wrench=None, disturbance=None):
        """Plant.step's step with the target and the contact (capture_step_kernel: sub-steps near
        contact); returns the number of RK4 steps it took."""
        p = self.plant
        u, bw, dist, held, a_bus = p._step_inputs(dt, u_M, bus_wrench, disturbance)
        rows = np.zeros((3, self.model.nv))
        rows[:, :dist.shape[1]] = dist
        st, res, sig, self.n_contacts = capture_step_entry(p._kdt, p._mt, self.cm, p._q, p._qI_dot, self.y,
                                                           (u, bw, rows, held, a_bus), float(dt), p._dt, self._cdt)
        p._stepped(dt, st, res, sig)
        return int(self.cd.nsub[0])

    # -- what is conserved --------------------------------------------------------------
    def target_momentum(self):
        """(6,) the target's linear momentum and angular momentum about the inertial origin."""
        from .spatial import quat_to_rot
        R = quat_to_rot(self.y[Y_Q:Y_Q + 4])
        lin = self.cm.mass * self.y[Y_V:Y_V + 3]
        ang = R @ (self.cm.J @ self.y[Y_W:Y_W + 3]) + np.cross(self.y[Y_P:Y_P + 3], lin)
        return np.concatenate([lin, ang])

    def momentum(self):
        """(6,) robot plus target: linear momentum, angular momentum about the inertial origin."""
        from .api import system_momentum
        return system_momentum(self.model, self.plant.q, self.plant.v) + self.target_momentum()

    def energy(self):
        """Kinetic energy of robot and target plus the contact's elastic potential (J)."""
        from .api import kinetic_energy
        w, v = self.y[Y_W:Y_W + 3], self.y[Y_V:Y_V + 3]
        T_target = 0.5 * self.cm.mass * v @ v + 0.5 * w @ self.cm.J @ w
        dep = np.clip(self.cd.depth, 0.0, None)
        U = float(np.sum(self.cm.stiffness * dep ** (self.cm.exponent + 1) / (self.cm.exponent + 1)))
        return kinetic_energy(self.model, self.plant.q, self.plant.v) + T_target + U


def warm_up(model, q0, dt):
    """One step of a throwaway capture scene from q0 (the default capture file's target, moved far
    from the robot): every capture kernel compiled or loaded from numba's cache (compile_once's
    plant part)."""
    target, law = load_capture()
    far = target._replace(position=np.asarray(target.position) + np.array([0.0, 0.0, 100.0]))
    CaptureScene(model, q0, far, law).step(dt)


# -- the clamp (Fig. 6's fourth state) -------------------------------------------------------

class Clamp(NamedTuple):
    """The Bricard closed onto the target (clamp_state): the loop's passive joint's angle, the
    closed configuration there, and the target's pose in it."""
    joint: str                  # the Bricard's independent joint (the passive one: topology.passive)
    angle: float                # its angle at the clamp, rad
    q: np.ndarray               # (nq,) the closed configuration
    position: np.ndarray        # the target's centre (inertial), its axis along the port's
    axis: np.ndarray            # the net port's axis: the loop's normal, inertial (unit)
    gap: float                  # the largest fit's clearance left at the clamp (~0), m
    closing: float              # +1 or -1: the way the joint turns to close the loop


def _port(model, q, cm):
    """The net port at q: the centre and normal of the loop's inner ends (the capsules of the
    passive joint's loop: the bodies its cut joints join), and those capsules' world segments."""
    from .api import kinematics
    loop = sorted({int(b) for b in np.concatenate([model.cut_a, model.cut_b])})
    R, p, _ = kinematics(model, q)
    segs = [(p[i] + R[i] @ cm.a[j], p[i] + R[i] @ cm.b[j], cm.r[j]) for j, i in enumerate(cm.body) if i in loop]
    ends = np.array([e for a, b, _ in segs for e in (a, b)])
    centre = ends.mean(axis=0)
    _, _, vt = np.linalg.svd(ends - centre)
    normal = vt[2] if vt[2] @ (centre - p[0]) > 0 else -vt[2]     # pointing away from the bus
    return centre, normal, segs


def _fit(cm, centre, normal, segs, depth):
    """The largest clearance of the target, its axis along the normal with its lower end `depth`
    below the port's centre, over the offsets of its axis in the port's plane: (clearance, its
    centre). The clearance is the smallest distance between the target's capsule and a loop
    capsule, surfaces, maximized over the offset (Nelder-Mead)."""
    from scipy.optimize import minimize
    R = port_frame(normal)
    u, w = R[:, 0], R[:, 1]
    L = 2 * cm.half_length

    def clearance(x):
        c0 = centre + x[0] * u + x[1] * w - depth * normal
        c1 = c0 + L * normal
        gaps = []
        for a, b, r in segs:
            s, t = closest_points(a, b, c0, c1)
            gaps.append(np.linalg.norm(a + s * (b - a) - c0 - t * (c1 - c0)) - r - cm.radius)
        return min(gaps)
    res = minimize(lambda x: -clearance(x), np.zeros(2), method="Nelder-Mead",
                   options=dict(xatol=1e-7, fatol=1e-10, maxiter=400))
    x = res.x
    return clearance(x), centre + x[0] * u + x[1] * w - depth * normal + cm.half_length * normal


def clamp_state(model, q_open, cm, depth=None, tol=1e-6):
    """Fig. 6's fourth state: from the open configuration q_open (maximum extension 2), the
    Bricard's passive joint turned (by continuation, the other independent joints held) until
    the loop holds the target: the largest clearance between the target, its axis along the
    net port's normal and inserted `depth` (default: a quarter of its length) through the
    port, and the loop's links falls to zero (bisection on the angle). ValueError when the
    target does not pass through the open port, or the loop cannot close onto it."""
    from .api import move_independent
    from .topology import topology
    joint = topology(model).passive[0]
    qi = model.q_idx[model.body(joint)]
    depth = 0.5 * cm.half_length if depth is None else depth

    def fit(angle):
        q = move_independent(model, q_open, {joint: angle})
        centre, normal, segs = _port(model, q, cm)
        g, pos = _fit(cm, centre, normal, segs, depth)
        return g, q, pos, normal
    a0 = float(q_open[qi])
    g0 = fit(a0)[0]
    if g0 <= 0:
        raise ValueError(f"target: radius {cm.radius} m does not pass through the open net port "
                         f"(clearance {g0 * 1e3:.1f} mm at {joint} = {a0:.4f} rad)")
    # the way the port closes: the direction in which the clearance falls
    sign = -1.0 if fit(a0 - 0.02)[0] < fit(a0 + 0.02)[0] else 1.0
    free, step = a0, 0.05             # free: the target clear; shut: the loop through it
    while True:
        shut = free + sign * step
        if abs(shut - a0) > 1.5:
            raise ValueError(f"target: the loop does not close onto a {cm.radius} m target within 1.5 rad of {joint}")
        if fit(shut)[0] <= 0:
            break
        free = shut
    while abs(shut - free) > tol:
        mid = 0.5 * (free + shut)
        if fit(mid)[0] > 0:
            free = mid
        else:
            shut = mid
    g, q, pos, normal = fit(free)
    return Clamp(joint, free, q, pos, normal, g, sign)


def port_frame(axis):
    """The net port's frame (3, 3): its columns x, y and the port's axis z (unit), x the inertial
    y axis crossed with z (the inertial frame itself for an axis along the inertial z)."""
    z = np.asarray(axis, dtype=float)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def place(target, clamp):
    """The target in the inertial frame: as given (placement "inertial"), or (placement "clamp")
    its position an offset from the clamp's centre in the port's frame (z along the port's axis)
    and its attitude turned by the port's frame."""
    if target.placement == "inertial":
        return target
    from .spatial import quat_mul, rot_to_quat
    R = port_frame(clamp.axis)
    return target._replace(position=clamp.position + R @ target.position,
                           quaternion=quat_mul(rot_to_quat(R), target.quaternion), placement="inertial")


def scenario_capture(model, sc):
    """A scenario's capture (Scenario.capture; stage 3 without one: STAGE3_CAPTURE), or None:
    (Target in the inertial frame, ContactLaw, Clamp or None). The clamp, Fig. 6's fourth
    state, is derived from maximum extension 2 (scenario.STAGES[3]'s start) and the target's
    size once per model and file (Model.derived)."""
    if not sc.captures:
        return None
    path = sc.capture or STAGE3_CAPTURE
    target, law = load_capture(path)
    target = moved_target(target, sc)
    clamp = None
    if 3 in tuple(sc.stages) or target.placement == "clamp":
        cm = contact_model(model, target, law)
        key = ("clamp", os.path.abspath(path), os.stat(path).st_mtime_ns, sc.theta1_end, tuple(sc.attitude_end))
        clamp = model.derived(key, lambda m: clamp_state(m, _stage3_start(m, sc), cm))
    return place(target, clamp) if clamp is not None else target, law, clamp


def moved_target(target, sc):
    """The target with the scenario's spin, tumble and offset (Scenario.target_spin,
    target_tumble, target_offset): its angular velocity target_spin about the axis target_tumble
    degrees from its own axis (z) towards its x, its position moved target_offset along x of
    its placement's frame (the port's, placement clamp)."""
    if sc.target_spin is not None:
        a = np.radians(sc.target_tumble)
        target = target._replace(angular_velocity=sc.target_spin * np.array([np.sin(a), 0.0, np.cos(a)]))
    if sc.target_offset:
        target = target._replace(position=np.asarray(target.position, dtype=float) + [sc.target_offset, 0.0, 0.0])
    return target


def _stage3_start(model, sc):
    """Stage 3's desired start: maximum extension 2 (STAGES[3]'s start) with the base joint at
    theta1_end (held there after stage 1: trajectory.DesiredTrajectory) and the bus at its desired
    pose (the origin, attitude_end)."""
    from .api import move_independent, set_bus_pose, table2_state
    from .scenario import STAGES
    from .spatial import euler_zyx_to_rot, rot_to_quat
    from .topology import BUS, topology
    q = table2_state(model, STAGES[3][0])
    q = move_independent(model, q, {j: sc.theta1_end for j in topology(model).children[BUS]})
    return set_bus_pose(model, q, (0.0, 0.0, 0.0), rot_to_quat(euler_zyx_to_rot(sc.attitude_end)))


def scenario_states(model, sc):
    """The named states a scenario's desired motion goes through: the model file's, and with
    stage 3 "clamp" (STAGES[3]'s end: maximum extension 2 with the Bricard's passive joint at
    the clamp's angle, turned Scenario.clamp_squeeze further the way the loop closes: a grip
    with preload)."""
    from .scenario import STAGES
    if 3 not in tuple(sc.stages):
        return model.states
    clamp = scenario_capture(model, sc)[2]
    start, end = STAGES[3]
    return {**model.states, end: {**model.states[start], clamp.joint: clamp.angle + clamp.closing * sc.clamp_squeeze}}
