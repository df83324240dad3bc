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
(CaptureScene.step): a contact lasts tens of milliseconds at these stiffnesses, a few 1 ms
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


# what the contact kernels write (contact_data): per capsule the overlap, the contact point and
# the force on the target; the robot's generalized contact force, the target's wrench, RK4's
# target stages
CONTACT_FIELDS = ("depth", "point", "force", "tau_c", "wrench", "dist3", "y0", "ys", "ky", "Rt", "w3")
ContactData = namedtuple("ContactData", CONTACT_FIELDS)


def contact_data(model, cm):
    nk = cm.body.shape[0]
    shapes = dict(depth=nk, point=(nk, 3), force=(nk, 3), tau_c=model.nv, wrench=6, dist3=(3, model.nv), y0=NY,
                  ys=NY, ky=(4, NY), Rt=(3, 3), w3=(6, 3))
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


@njit(borrow=True)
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
                vr[0] -= (d.L[k, 0] + d.W[k, 1] * P[2] - d.W[k, 2] * P[1]) * vk
                vr[1] -= (d.L[k, 1] + d.W[k, 2] * P[0] - d.W[k, 0] * P[2]) * vk
                vr[2] -= (d.L[k, 2] + d.W[k, 0] * P[1] - d.W[k, 1] * P[0]) * vk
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
                cd.tau_c[k] -= ((d.L[k, 0] + d.W[k, 1] * P[2] - d.W[k, 2] * P[1]) * F[0]
                                + (d.L[k, 1] + d.W[k, 2] * P[0] - d.W[k, 0] * P[2]) * F[1]
                                + (d.L[k, 2] + d.W[k, 0] * P[1] - d.W[k, 1] * P[0]) * F[2])
    return n_touch


@njit(borrow=True)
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


@njit(borrow=True)
def _with_contact(dist, tau_c, out):
    """out = the disturbance row dist (a bus wrench, or a generalized force on the first
    coordinates: plant.generalized_force) plus the generalized contact force."""
    for k in range(out.shape[0]):
        out[k] = tau_c[k]
    for k in range(dist.shape[0]):
        out[k] += dist[k]


@njit(borrow=True)
def capture_rhs_kernel(pm, cm, q, vI, y, inp, row, d, cd):
    """One evaluation of robot and target with contact at (q, vI, y), q closed in place, with
    inp's row `row` of the disturbance and bus-held rows (plant.rhs_kernel with the contact's
    generalized force beside the disturbance). Leaves the robot's rates in d, the contact in cd
    and the target's rate in cd.ky[0]; returns (status, residual, sigma_min, pairs in contact)."""
    st, res, sig = dynamics_terms(pm.kd, pm.support, pm.ind, pm.dep, q, vI, True, d)
    if st != ST_OK:
        return st, res, sig, 0
    n = contact_kernel(cm, pm.support, d, y, cd)
    _with_contact(inp.dist[row], cd.tau_c, cd.dist3[row])
    st = accelerations(pm, inp.u_M, inp.bus_wrench, cd.dist3[row], inp.bus_held, inp.a_bus[row], d)
    target_rate(cm, y, cd.wrench, cd.Rt, cd.ky[0])
    return st, res, sig, n


@njit(borrow=True)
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


class Target(NamedTuple):
    mass: float
    inertia: np.ndarray
    radius: float
    length: float
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray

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
        raise ValueError(f"{where}: {name}.{unknown[0]}: unknown key (known: {', '.join(keys)})")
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
    import yaml
    where = "capture"
    if source is None or isinstance(source, (str, os.PathLike)):
        path = DEFAULT_CAPTURE if source is None else os.fspath(source)
        where = os.path.basename(path)
        with open(path) as fh:
            raw = yaml.safe_load(fh)
    else:
        raw = source
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: expected a mapping with sections target and contact")
    unknown = sorted(set(raw) - {"target", "contact"})
    if unknown:
        raise ValueError(f"{where}: {unknown[0]}: unknown section (known: target, contact)")
    if "target" not in raw:
        raise ValueError(f"{where}: target: missing section")
    target = Target(**_section(where, raw["target"], TARGET_KEYS, "target"))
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
                        0.5 * target.length, law.stiffness, law.exponent, law.damping, law.friction, law.slip_speed)


# Python's entry points (plain tuples, as the plant's: plant.rk4_entry)

@njit(borrow=True)
def capture_rk4_entry(kdt, mt, cm, q, vI, y, inp, dt, dt_, cdt):
    return capture_rk4_kernel(PlantModel(KernelData(*kdt), *mt), cm, q, vI, y, PlantInputs(*inp), dt,
                              PlantData(*dt_), ContactData(*cdt))


@njit(borrow=True)
def capture_rhs_entry(kdt, mt, cm, q, vI, y, inp, dt_, cdt):
    return capture_rhs_kernel(PlantModel(KernelData(*kdt), *mt), cm, q, vI, y, PlantInputs(*inp), 2,
                              PlantData(*dt_), ContactData(*cdt))


class CaptureScene:
    """The robot (a Plant) and a free-floating target with contact between them.

    ``step(dt, u_M, bus_wrench, disturbance)`` as Plant.step; a step that starts with a pair
    within the law's margin of touching is split into its substeps. ``y`` is the target's state
    (Y_P, Y_Q, Y_V, Y_W); ``cd`` the contact of the last evaluation (ContactData)."""

    def __init__(self, model, q, target, law, qI_dot=None, t=0.0, data=None):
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
        p = self.plant
        n = self.law.substeps if self.gap() < self.law.margin else 1
        h = dt / n
        for _ in range(n):
            u, bw, dist, held, a_bus = p._step_inputs(h, u_M, bus_wrench, disturbance)
            st, res, sig, self.n_contacts = capture_rk4_entry(p._kdt, p._mt, self.cm, p._q, p._qI_dot, self.y,
                                                              (u, bw, dist, held, a_bus), float(h), p._dt, self._cdt)
            p.check_status(st, res, sig)
            p.t += h
            p.residual, p.sigma_min = res, sig
        return n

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
