"""The immutable SPRBM model (Pinocchio's Model): topology, joints, placements, inertias.

Read from a YAML file (default: ``models/sprbm.yaml``) and validated; every error names the
file and the key. Algorithms never change a Model; they take it and a Data (sprbm_sim.Data(model),
sprbm_sim/data.py) that the caller makes and keeps.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
import yaml

from . import spatial

DEFAULT_MODEL = os.path.join(os.path.dirname(__file__), "models", "sprbm.yaml")

FREE, REVOLUTE, SPHERICAL = 0, 1, 2
_JOINT_TYPES = {"free": FREE, "revolute": REVOLUTE, "spherical": SPHERICAL}
_NQ = {FREE: 7, REVOLUTE: 1, SPHERICAL: 4}
_NV = {FREE: 6, REVOLUTE: 1, SPHERICAL: 3}


class KernelData(NamedTuple):
    """The arrays the kinematics and recursion kernels read (Model.kd: the whole model's; a
    subsystem's own: sprbm_sim.subsystem), by name: kd.parent, kd.axis, ..."""
    parent: np.ndarray          # (nb,) parent body, -1 for body 0
    jtype: np.ndarray           # (nb,)
    q_idx: np.ndarray           # (nb,) first coordinate of the body's joint in the readings' q
    v_idx: np.ndarray           # (nb,) first speed in the readings' v
    R_place: np.ndarray         # (nb, 3, 3)
    p_place: np.ndarray         # (nb, 3)
    axis: np.ndarray            # (nb, 3)
    I_body: np.ndarray          # (nb, 6, 6) Eq. (56), about the body origin
    cut_a: np.ndarray           # (ne,) body on side a of each cut entry, -1 when not one of ours
    cut_b: np.ndarray           # (ne,) likewise side b
    cut_R_a: np.ndarray         # (ne, 3, 3) the cut frame on side a (identity when not ours)
    cut_p_a: np.ndarray         # (ne, 3)
    cut_R_b: np.ndarray         # (ne, 3, 3)
    cut_p_b: np.ndarray         # (ne, 3)
    cut_axis: np.ndarray        # (ne, 3) the joint axis in the cut frames
    cut_t: np.ndarray           # (ne, 2, 3) two directions perpendicular to it


class ModelError(ValueError):
    """A model file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Model:
    """Topology and parameters, as plain arrays (numba kernels read ``kd``)."""

    path: str
    scale: float
    body_names: tuple
    joint_names: tuple          # name of each body's inboard joint ("#1", "S1", ...)
    parent: np.ndarray          # (nb,) parent body index, -1 for the root
    jtype: np.ndarray           # (nb,) FREE / REVOLUTE / SPHERICAL
    q_idx: np.ndarray           # (nb,) first configuration coordinate of the inboard joint
    v_idx: np.ndarray           # (nb,) first velocity coordinate (order of Eqs. (1)-(2))
    R_place: np.ndarray         # (nb, 3, 3) joint frame in the parent frame (rotation)
    p_place: np.ndarray         # (nb, 3)    joint frame origin in the parent frame
    axis: np.ndarray            # (nb, 3)    revolute axis in the joint frame (unit)
    mass: np.ndarray            # (nb,)
    com: np.ndarray             # (nb, 3) centre of mass in the body frame
    J_C: np.ndarray             # (nb, 3, 3) inertia about the centre of mass, body frame
    I_body: np.ndarray          # (nb, 6, 6) I_j of Eq. (56), about the body origin
    cut_names: tuple
    cut_a: np.ndarray           # (nc,) body on side a of each cut joint
    cut_b: np.ndarray           # (nc,)
    cut_R_a: np.ndarray         # (nc, 3, 3) cut frame on body a
    cut_p_a: np.ndarray         # (nc, 3)
    cut_R_b: np.ndarray         # (nc, 3, 3) cut frame on body b
    cut_p_b: np.ndarray         # (nc, 3)
    cut_axis: np.ndarray        # (nc, 3) joint axis in the cut frames
    cut_t: np.ndarray           # (nc, 2, 3) the two directions perpendicular to the axis
    motors: tuple               # names of the driven joints, in the order of u_M (Eq. (5))
    ft_sensors: tuple           # cut joints carrying six-axis F/T sensors
    independent: tuple          # bodies whose inboard joint coordinates are independent (Eq. (3))
    states: dict                # named states: {name: {joint: value}} (Table II)
    paper_dependent: dict       # Table II's dependent values, for reports
    reference: dict             # one assembled configuration: {crown: state} (derived) or {joint: value}
    shapes: dict                # body name -> its shape: drawings, exports, and the contact's capsules (contact.py)
    raw: dict = field(repr=False, default_factory=dict)

    # -- sizes -------------------------------------------------------------------------
    @property
    def nb(self):
        return len(self.body_names)

    @cached_property
    def nq(self):
        return int(sum(_NQ[int(t)] for t in self.jtype))

    @cached_property
    def nv(self):
        return int(sum(_NV[int(t)] for t in self.jtype))

    @property
    def nc(self):
        return len(self.cut_names)

    def body(self, name):
        try:
            return self.body_names.index(str(name))
        except ValueError:
            raise KeyError(f"unknown body {name!r}; bodies: {', '.join(self.body_names)}") from None

    def nv_of(self, i):
        return _NV[int(self.jtype[i])]

    def nq_of(self, i):
        return _NQ[int(self.jtype[i])]

    @cached_property
    def independent_v(self):
        """Velocity indices of the independent speeds q_I of Eq. (3) (11 for the SPRBM)."""
        idx = []
        for name in self.independent:
            i = self.body(name)
            idx.extend(range(self.v_idx[i], self.v_idx[i] + self.nv_of(i)))
        return np.array(idx, dtype=np.int64)

    @cached_property
    def dependent_v(self):
        """Velocity indices of the dependent speeds q_D of Eq. (4) (14 for the SPRBM)."""
        ind = set(self.independent_v.tolist())
        return np.array([k for k in range(self.nv) if k not in ind], dtype=np.int64)

    @cached_property
    def dependent_q(self):
        """Configuration indices of the dependent joints (re-solved by the closure)."""
        ind = set(self.independent)
        idx = []
        for i, name in enumerate(self.body_names):
            if name not in ind:
                idx.extend(range(self.q_idx[i], self.q_idx[i] + self.nq_of(i)))
        return np.array(idx, dtype=np.int64)

    @cached_property
    def depth_first(self):
        """Body indices in depth-first order (the order Pinocchio's CRBA and MuJoCo's qvel use)."""
        children = {i: [j for j in range(self.nb) if self.parent[j] == i] for i in range(self.nb)}
        order, stack = [], [0]
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(children[i]))
        return tuple(order)

    @cached_property
    def kd(self):
        """The arrays the numba kernels take, by name (KernelData), built once per model and
        held by it (they die with it)."""
        i = lambda a: np.ascontiguousarray(a, dtype=np.int64)
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        return KernelData(i(self.parent), i(self.jtype), i(self.q_idx), i(self.v_idx), f(self.R_place),
                          f(self.p_place), f(self.axis), f(self.I_body), i(self.cut_a), i(self.cut_b),
                          f(self.cut_R_a), f(self.cut_p_a), f(self.cut_R_b), f(self.cut_p_b), f(self.cut_axis),
                          f(self.cut_t))

    def derived(self, name, build):
        """What build(model) derives from this model (e.g. topology.topology's subsystems), built
        on first use and held by the model: it dies with it (no module-level cache)."""
        memo = self.__dict__.setdefault("_derived", {})
        if name not in memo:
            memo[name] = build(self)
        return memo[name]


# -- loading and validation ---------------------------------------------------------------

def _err(path, key, msg):
    return ModelError(f"{path}: {key}: {msg}")


# the key the loader read last, for a value of the wrong kind that a check did not foresee (a
# list where a name belongs): load_model names it in its one-line error
_last_key = [""]


def _vec(path, key, value, n):
    _last_key[0] = key
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _err(path, key, f"expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise _err(path, key, f"expected {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _err(path, key, f"non-finite number in {value!r}")
    return arr


def _num(path, key, value):
    _last_key[0] = key
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(path, key, f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise _err(path, key, f"non-finite number {value!r}")
    return float(value)


def _need(path, d, key, where):
    _last_key[0] = f"{where}.{key}" if where else key
    if not isinstance(d, dict) or key not in d:
        raise _err(path, f"{where}.{key}" if where else key, "missing key")
    return d[key]


def _origin(path, key, d):
    _last_key[0] = key
    if d is None:
        return np.eye(3), np.zeros(3)
    if not isinstance(d, dict):
        raise _err(path, key, f"expected a mapping with xyz and rpy, got {d!r}")
    unknown = set(d) - {"xyz", "rpy"}
    if unknown:
        raise _err(path, key, f"unknown key(s) {sorted(unknown)}; expected xyz, rpy")
    xyz = _vec(path, f"{key}.xyz", d.get("xyz", [0, 0, 0]), 3)
    rpy = _vec(path, f"{key}.rpy", d.get("rpy", [0, 0, 0]), 3)
    return spatial.rpy_to_rot(rpy), xyz


def _inertia(path, key, value):
    _last_key[0] = key
    arr = np.asarray(value, dtype=float) if value is not None else None
    if arr is None or arr.shape not in ((3,), (3, 3)):
        raise _err(path, key, f"expected 3 principal moments or a 3x3 matrix, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise _err(path, key, "non-finite number")
    J = np.diag(arr) if arr.shape == (3,) else arr
    if not np.allclose(J, J.T, atol=1e-12):
        raise _err(path, key, "inertia matrix is not symmetric")
    ev = np.linalg.eigvalsh(J)
    if ev.min() <= 0:
        raise _err(path, key, f"inertia is not positive definite (eigenvalues {ev.round(6).tolist()})")
    # triangle inequality of a rigid body's principal moments
    if ev[0] + ev[1] < ev[2] * (1 - 1e-9):
        raise _err(path, key, f"principal moments {ev.round(6).tolist()} violate the triangle inequality")
    return J


_PARSED = {}


def _parsed(path):
    """The file's YAML, parsed once per (path, size, mtime): a Monte Carlo sweep loads the
    nominal model once per run, and parsing is most of a load. A deep copy, so that _build can
    never change the cached tree."""
    import copy
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if key not in _PARSED:
        with open(path) as fh:       # libyaml's loader where PyYAML has it: ten times as fast
            _PARSED[key] = yaml.load(fh, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    return copy.deepcopy(_PARSED[key])


def cylinder_ends(shape):
    """(start, end, radius) in the body's frame of a model-file shape's cylinder (from a point,
    along an axis, a length), or None when the shape has none."""
    cyl = (shape or {}).get("cylinder")
    if not cyl:
        return None
    start = np.asarray(cyl.get("from", [0, 0, 0]), dtype=float)
    axis = np.asarray(cyl.get("axis", [0, 0, 1]), dtype=float)
    return start, start + float(cyl["length"]) * axis / np.linalg.norm(axis), float(cyl["radius"])


def load_model(path=None, scale=1.0, body_scale=None, com_offset=None):
    """Load and validate a model file. ``scale`` multiplies every mass and inertia
    (the controllers' nominal model is ``scale=5/6``, Section V); ``body_scale`` (nb,) multiplies
    each body's mass and inertia by a factor of its own on top, and ``com_offset`` (nb, 3), in m,
    moves each body's centre of mass in its frame (the Monte Carlo's model errors)."""
    path = os.fspath(path) if path is not None else DEFAULT_MODEL
    try:
        raw = _parsed(path)
    except FileNotFoundError:
        raise ModelError(f"{path}: file not found") from None
    except OSError as exc:
        raise ModelError(f"{path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ModelError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ModelError(f"{path}: expected a mapping at the top level")
    scale = _num(path, "scale", scale)
    if scale <= 0:
        raise ModelError(f"{path}: scale: must be positive, got {scale}")
    _last_key[0] = "bodies"
    try:
        return _build(path, raw, scale, body_scale, com_offset)
    except ModelError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, IndexError, np.linalg.LinAlgError) as exc:
        what = " ".join(str(exc).split()) or type(exc).__name__
        raise ModelError(f"{path}: {_last_key[0]}: a value of the wrong kind ({what})") from None


def _perturbation(path, name, value, shape, n):
    """A per-body perturbation array (n, *shape) or None, checked."""
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    if a.shape != (n, *shape) or not np.all(np.isfinite(a)):
        raise ModelError(f"{path}: {name}: expected {(n, *shape)} finite numbers, got shape {a.shape}")
    return a


def _build(path, raw, scale, body_scale=None, com_offset=None):
    bodies = _need(path, raw, "bodies", "")
    if not isinstance(bodies, list) or not bodies:
        raise _err(path, "bodies", "expected a non-empty list")
    body_scale = _perturbation(path, "body_scale", body_scale, (), len(bodies))
    com_offset = _perturbation(path, "com_offset", com_offset, (3,), len(bodies))
    if body_scale is not None and np.any(body_scale <= 0):
        raise ModelError(f"{path}: body_scale: every factor must be positive")
    names, jnames = [], []
    parent, jtype, q_idx, v_idx = [], [], [], []
    R_place, p_place, axis, mass, com, J_C, I_body = [], [], [], [], [], [], []
    shapes = {}
    nq = nv = 0
    for k, b in enumerate(bodies):
        where = f"bodies[{k}]"
        name = str(_need(path, b, "name", where))
        where = f"bodies[{name}]"
        if name in names:
            raise _err(path, f"{where}.name", "duplicate body name")
        par = b.get("parent")
        joint = _need(path, b, "joint", where)
        jt = _need(path, joint, "type", f"{where}.joint")
        if jt not in _JOINT_TYPES:
            raise _err(path, f"{where}.joint.type", f"unknown joint type {jt!r}; expected one of {sorted(_JOINT_TYPES)}")
        jt = _JOINT_TYPES[jt]
        if par is None:
            if k != 0:
                raise _err(path, f"{where}.parent", "only the first body may be the root (parent: null)")
            if jt != FREE:
                raise _err(path, f"{where}.joint.type", "the root body must have a free joint (free-floating bus)")
            pidx = -1
        else:
            par = str(par)
            if par not in names:
                if any(str(bb.get("name")) == par for bb in bodies if isinstance(bb, dict)):
                    raise _err(path, f"{where}.parent", f"parent {par!r} is listed after its child "
                               "(bodies must be in tree order; a cycle also ends here)")
                raise _err(path, f"{where}.parent", f"unknown parent body {par!r}")
            if par == name:
                raise _err(path, f"{where}.parent", "a body cannot be its own parent (cycle)")
            if jt == FREE:
                raise _err(path, f"{where}.joint.type", "only the root may have a free joint")
            pidx = names.index(par)
        Rp, pp = _origin(path, f"{where}.joint.origin", joint.get("origin"))
        ax = np.zeros(3)
        if jt == REVOLUTE:
            ax = _vec(path, f"{where}.joint.axis", _need(path, joint, "axis", f"{where}.joint"), 3)
            if np.linalg.norm(ax) < 1e-9:
                raise _err(path, f"{where}.joint.axis", "zero axis")
            ax = ax / np.linalg.norm(ax)
        m = _num(path, f"{where}.mass", _need(path, b, "mass", where))
        if m <= 0:
            raise _err(path, f"{where}.mass", f"must be positive, got {m}")
        c = _vec(path, f"{where}.com", _need(path, b, "com", where), 3)
        J = _inertia(path, f"{where}.inertia", _need(path, b, "inertia", where))
        m, J = m * scale, J * scale
        if body_scale is not None:
            m, J = m * body_scale[k], J * body_scale[k]
        if com_offset is not None:
            c = c + com_offset[k]
        names.append(name)
        jnames.append(str(joint.get("name", name)))
        parent.append(pidx)
        jtype.append(jt)
        q_idx.append(nq)
        v_idx.append(nv)
        nq += _NQ[jt]
        nv += _NV[jt]
        R_place.append(Rp)
        p_place.append(pp)
        axis.append(ax)
        mass.append(m)
        com.append(c)
        J_C.append(J)
        I_body.append(spatial.inertia_at_origin(m, c, J))
        shapes[name] = b.get("shape", {})

    cuts = raw.get("cut_joints", []) or []
    if not isinstance(cuts, list):
        raise _err(path, "cut_joints", "expected a list")
    cut_names, ca, cb, cRa, cpa, cRb, cpb, cax, ct = [], [], [], [], [], [], [], [], []
    for k, c in enumerate(cuts):
        where = f"cut_joints[{k}]"
        cname = str(_need(path, c, "name", where))
        where = f"cut_joints[{cname}]"
        if _need(path, c, "type", where) != "revolute":
            raise _err(path, f"{where}.type", "only revolute cut joints are supported")
        for side, store_b, store_R, store_p in zip("ab", (ca, cb), (cRa, cRb), (cpa, cpb)):
            bname = str(_need(path, c, f"body_{side}", where))
            if bname not in names:
                raise _err(path, f"{where}.body_{side}", f"unknown body {bname!r}")
            store_b.append(names.index(bname))
            R, p = _origin(path, f"{where}.origin_{side}", c.get(f"origin_{side}"))
            store_R.append(R)
            store_p.append(p)
        if ca[-1] == cb[-1]:
            raise _err(path, where, "body_a and body_b are the same body")
        ax = _vec(path, f"{where}.axis", _need(path, c, "axis", where), 3)
        if np.linalg.norm(ax) < 1e-9:
            raise _err(path, f"{where}.axis", "zero axis")
        ax = ax / np.linalg.norm(ax)
        t1, t2 = spatial.perpendicular_basis(ax)
        cut_names.append(cname)
        cax.append(ax)
        ct.append(np.array([t1, t2]))

    joint_set = set(names) | set(cut_names)

    def _names_list(key, allowed, what):
        val = raw.get(key, [])
        if not isinstance(val, list):
            raise _err(path, key, "expected a list")
        out = []
        for v in val:
            if str(v) not in allowed:
                raise _err(path, key, f"unknown {what} {v!r}")
            out.append(str(v))
        return tuple(out)

    motors = _names_list("motors", joint_set, "joint")
    ft = _names_list("ft_sensors", set(cut_names), "cut joint")
    independent = _names_list("independent", set(names), "body")
    states = raw.get("states", {}) or {}
    for sname, st in states.items():
        if not isinstance(st, dict):
            raise _err(path, f"states.{sname}", "expected a mapping joint -> angle")
        for j, val in st.items():
            if str(j) not in names:
                raise _err(path, f"states.{sname}.{j}", "unknown joint")
            _num(path, f"states.{sname}.{j}", val)
    reference = raw.get("reference_state", {}) or {}
    if not isinstance(reference, dict):
        raise _err(path, "reference_state", "expected a mapping: {crown: STATE} or joint -> value")
    if "crown" in reference:                # derived from the geometry (sprbm_sim/reference.py)
        if len(reference) != 1 or str(reference["crown"]) not in states:
            raise _err(path, "reference_state.crown", f"expected one of the states {sorted(states)}, alone")
        reference = {"crown": str(reference["crown"])}
    for j, val in reference.items():
        if j == "crown":
            continue
        if str(j) not in names:
            raise _err(path, f"reference_state.{j}", "unknown joint")
        i = names.index(str(j))
        n = _NQ[jtype[i]]
        if n == 1:
            _num(path, f"reference_state.{j}", val)
        else:
            _vec(path, f"reference_state.{j}", val, n)

    as_arr = lambda x, shape: np.array(x, dtype=float).reshape(shape)
    nc = len(cut_names)
    return Model(
        path=path, scale=scale, body_names=tuple(names), joint_names=tuple(jnames),
        parent=np.array(parent, dtype=np.int64), jtype=np.array(jtype, dtype=np.int64),
        q_idx=np.array(q_idx, dtype=np.int64), v_idx=np.array(v_idx, dtype=np.int64),
        R_place=np.array(R_place), p_place=np.array(p_place), axis=np.array(axis),
        mass=np.array(mass), com=np.array(com), J_C=np.array(J_C), I_body=np.array(I_body),
        cut_names=tuple(cut_names), cut_a=np.array(ca, dtype=np.int64), cut_b=np.array(cb, dtype=np.int64),
        cut_R_a=as_arr(cRa, (nc, 3, 3)), cut_p_a=as_arr(cpa, (nc, 3)),
        cut_R_b=as_arr(cRb, (nc, 3, 3)), cut_p_b=as_arr(cpb, (nc, 3)),
        cut_axis=as_arr(cax, (nc, 3)), cut_t=as_arr(ct, (nc, 2, 3)),
        motors=motors, ft_sensors=ft, independent=independent,
        states={str(k): {str(j): float(v) for j, v in st.items()} for k, st in states.items()},
        paper_dependent=raw.get("paper_dependent", {}) or {},
        reference={str(k): v for k, v in reference.items()}, shapes=shapes, raw=raw)
