"""One subsystem's own model: what a joint controller holds, announces and builds its core from.

A SubsystemModel carries the parameters of a subsystem's links only (masses, inertias, joint
placements and axes, its cut-joint frames, where its children attach), nothing of the rest of
the robot. `from_model` slices it out of a whole Model; a joint process then keeps only the
slice (and announces it on /subsystem_parameters, whose message holds exactly these
fields). `kernel_data` turns it into the arrays the recursion kernels take, in the layout of
Model.kd with local indices:
  body 0 = the body the subsystem hangs from (its parent's link, or the bus): only its twist and
           acceleration are ever used, and they arrive in the parent's messages;
  body k = bodies[k - 1].
The subsystem's sensor readings (sprbm_sim.sensors) are indexed the same way: q holds the
revolute angles of its links (in body order), then the C-motor encoder angles of its cuts, then
the quaternions of its spherical joints; v the revolute rates, the cut-angle rates, then the
spherical joints' angular velocities. (That is the order of its SubsystemSensors message:
joints.position, then orientation; joints.velocity, then angular_velocity.)

`stack` concatenates several subsystems' kernel data into one array set with body offsets (each
keeps its own body 0): the offline controller runs the five subsystems in one compiled call on
the same local data the five joint processes hold (bus_rooted.fused_bus_rooted_kernel).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import spatial
from .model import FREE, REVOLUTE, SPHERICAL, KernelData
from .topology import BUS, topology

_NQ = {FREE: 7, REVOLUTE: 1, SPHERICAL: 4}
_NV = {FREE: 6, REVOLUTE: 1, SPHERICAL: 3}


class SubsystemError(ValueError):
    """Subsystem parameters that cannot be used (a malformed announcement, a bad slice)."""


@dataclass(frozen=True)
class SubsystemModel:
    joint: str                  # the independent joint at its top ("11"), or "bus" for the root
    actuated: bool              # a motor sits on that joint
    parent_joint: str           # the subsystem it hangs from ("" for the bus itself)
    parent_body: str            # the parent's link it hangs from ("" for the bus)
    bodies: tuple               # its links, parents before children
    joint_names: tuple          # each link's inboard joint ("#11", "#12", "S1")
    joint_type: np.ndarray      # (n,) REVOLUTE, SPHERICAL (FREE for the bus)
    parent: np.ndarray          # (n,) each link's parent: 0 = parent_body, k = bodies[k - 1]
    axis: np.ndarray            # (n, 3) revolute axis in its joint frame (0 otherwise)
    R_place: np.ndarray         # (n, 3, 3) joint frame in the parent link's frame
    p_place: np.ndarray         # (n, 3)
    mass: np.ndarray            # (n,) kg
    com: np.ndarray             # (n, 3) centre of mass, link frame
    J_C: np.ndarray             # (n, 3, 3) inertia about the centre of mass, link frame
    children: tuple             # the subsystems hanging from its links
    child_attach: np.ndarray    # (nch,) 1-based index into bodies of the link each hangs from
    cuts: tuple                 # the cut joints at its links ("C1")
    cut_side_a: np.ndarray      # (m,) its link is side a of the cut (the F/T sensor's frame)
    cut_body: np.ndarray        # (m,) 1-based index into bodies
    cut_R: np.ndarray           # (m, 3, 3) the cut frame on its link
    cut_p: np.ndarray           # (m, 3)
    cut_axis: np.ndarray        # (m, 3) joint axis in the cut frame
    cut_motor: np.ndarray       # (m,) a C motor drives the cut joint

    def __post_init__(self):
        self.validate()

    # -- sizes and reading layout -------------------------------------------------------
    @property
    def n(self):
        return len(self.bodies)

    @property
    def revolute(self):
        """Indices (into bodies) of the revolute links, in body order."""
        return tuple(k for k in range(self.n) if self.joint_type[k] == REVOLUTE)

    @property
    def spherical(self):
        return tuple(k for k in range(self.n) if self.joint_type[k] == SPHERICAL)

    @property
    def nq(self):
        return int(sum(_NQ[int(t)] for t in self.joint_type)) + len(self.cuts)

    @property
    def nv(self):
        return int(sum(_NV[int(t)] for t in self.joint_type)) + len(self.cuts)

    @property
    def encoders(self):
        """Where its cuts' encoder angles (and rates) sit in its readings' q (and v)."""
        return len(self.revolute) + np.arange(len(self.cuts), dtype=np.int64)

    def reading_index(self):
        """(q_idx, v_idx) of each link (n,) in the readings: revolute ones first, in body order,
        then (after the encoders) the spherical ones (module docstring)."""
        q_idx = np.zeros(self.n, dtype=np.int64)
        v_idx = np.zeros(self.n, dtype=np.int64)
        qo = vo = 0
        free = tuple(k for k in range(self.n) if self.joint_type[k] == FREE)
        for g, group in enumerate((self.revolute, self.spherical, free)):
            if g == 1:                          # the encoders come between
                qo += len(self.cuts)
                vo += len(self.cuts)
            for k in group:
                t = int(self.joint_type[k])
                q_idx[k], v_idx[k] = qo, vo
                qo += _NQ[t]
                vo += _NV[t]
        return q_idx, v_idx

    # -- checks -------------------------------------------------------------------------
    def validate(self):
        n, m = self.n, len(self.cuts)
        where = f"subsystem {self.joint!r}"

        def shape(name, want):
            a = np.asarray(getattr(self, name))
            if a.shape != want:
                raise SubsystemError(f"{where}: {name}: expected shape {want}, got {a.shape}")
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise SubsystemError(f"{where}: {name}: non-finite number")
        if n == 0:
            raise SubsystemError(f"{where}: no links")
        if len(self.joint_names) != n:
            raise SubsystemError(f"{where}: {len(self.joint_names)} joint names for {n} links")
        for name, want in (("joint_type", (n,)), ("parent", (n,)), ("axis", (n, 3)), ("R_place", (n, 3, 3)),
                           ("p_place", (n, 3)), ("mass", (n,)), ("com", (n, 3)), ("J_C", (n, 3, 3)),
                           ("child_attach", (len(self.children),)), ("cut_side_a", (m,)), ("cut_body", (m,)),
                           ("cut_R", (m, 3, 3)), ("cut_p", (m, 3)), ("cut_axis", (m, 3)), ("cut_motor", (m,))):
            shape(name, want)
        for k in range(n):
            if int(self.joint_type[k]) not in (FREE, REVOLUTE, SPHERICAL):
                raise SubsystemError(f"{where}: link {self.bodies[k]}: unknown joint type {self.joint_type[k]}")
            if not 0 <= int(self.parent[k]) <= k:
                raise SubsystemError(f"{where}: link {self.bodies[k]}: parent {self.parent[k]} is not 0 or an "
                                     "earlier link")
            if self.mass[k] <= 0 or np.linalg.eigvalsh(0.5 * (self.J_C[k] + self.J_C[k].T)).min() <= 0:
                raise SubsystemError(f"{where}: link {self.bodies[k]}: mass and inertia must be positive")
            if int(self.joint_type[k]) == REVOLUTE and abs(np.linalg.norm(self.axis[k]) - 1.0) > 1e-9:
                raise SubsystemError(f"{where}: link {self.bodies[k]}: the joint axis is not a unit vector")
        if self.joint != BUS and (int(self.joint_type[0]) != REVOLUTE or int(self.parent[0]) != 0):
            raise SubsystemError(f"{where}: its first link must hang from the parent body on a revolute joint")
        for name, idx in (("child_attach", self.child_attach), ("cut_body", self.cut_body)):
            if np.any((np.asarray(idx) < 1) | (np.asarray(idx) > n)):
                raise SubsystemError(f"{where}: {name}: every entry must be a link, 1..{n}")
        if len(set(self.children)) != len(self.children) or len(set(self.cuts)) != len(self.cuts):
            raise SubsystemError(f"{where}: a child or a cut is listed twice")

    # -- the kernels' arrays ------------------------------------------------------------
    def kernel_data(self) -> KernelData:
        """The local Model.kd of the module docstring (body 0 = the parent body)."""
        n, m = self.n, len(self.cuts)
        q_idx, v_idx = self.reading_index()
        I_body = np.zeros((n + 1, 6, 6))
        for k in range(n):
            I_body[k + 1] = spatial.inertia_at_origin(self.mass[k], self.com[k], self.J_C[k])
        eye = np.tile(np.eye(3), (m, 1, 1))
        side_a = np.asarray(self.cut_side_a, dtype=bool)
        cut_t = np.zeros((m, 2, 3))
        for c in range(m):
            cut_t[c] = spatial.perpendicular_basis(self.cut_axis[c])
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        i = lambda a: np.ascontiguousarray(a, dtype=np.int64)
        return KernelData(
            parent=i(np.concatenate([[-1], self.parent])), jtype=i(np.concatenate([[FREE], self.joint_type])),
            q_idx=i(np.concatenate([[0], q_idx])), v_idx=i(np.concatenate([[0], v_idx])),
            R_place=f(np.concatenate([np.eye(3)[None], self.R_place])),
            p_place=f(np.concatenate([np.zeros((1, 3)), self.p_place])),
            axis=f(np.concatenate([np.zeros((1, 3)), self.axis])), I_body=f(I_body),
            cut_a=i(np.where(side_a, self.cut_body, -1)), cut_b=i(np.where(side_a, -1, self.cut_body)),
            cut_R_a=f(np.where(side_a[:, None, None], self.cut_R, eye)),
            cut_p_a=f(np.where(side_a[:, None], self.cut_p, 0.0)),
            cut_R_b=f(np.where(side_a[:, None, None], eye, self.cut_R)),
            cut_p_b=f(np.where(side_a[:, None], 0.0, self.cut_p)),
            cut_axis=f(self.cut_axis), cut_t=f(cut_t))

    def motor_wrenches(self, failed=()):
        """(n + 1, 6): the wrench on each link per unit common C-motor torque u_C, from the
        working C motors of its cuts (+axis on side b, -axis on side a; link frame at its
        origin). `failed`: names of failed motors (others' names are ignored here)."""
        out = np.zeros((self.n + 1, 6))
        failed = {str(f).lstrip("#") for f in failed}
        for c, name in enumerate(self.cuts):
            if not self.cut_motor[c] or name in failed:
                continue
            sign = -1.0 if self.cut_side_a[c] else 1.0
            out[int(self.cut_body[c]), :3] += sign * (self.cut_R[c] @ self.cut_axis[c])
        return out

    # -- from a whole model ---------------------------------------------------------------
    @classmethod
    def from_model(cls, model, joint):
        """The slice of `model` that subsystem `joint` holds ("bus" for the root)."""
        topo = topology(model)
        joint = str(joint)
        if joint == BUS:
            names, parent_joint, parent_body = (model.body_names[0],), "", ""
        elif joint in topo.joints:
            names, parent_joint, parent_body = topo.bodies[joint], topo.parent[joint], topo.parent_body[joint]
            parent_joint = "" if parent_joint == BUS else parent_joint
        else:
            raise SubsystemError(f"unknown subsystem {joint!r}; subsystems: {', '.join((BUS,) + topo.joints)}")
        idx = [model.body(b) for b in names]
        local = {b: k + 1 for k, b in enumerate(names)}
        parent = [local.get(model.body_names[int(model.parent[i])], 0) for i in idx]
        children = topo.children[joint]
        attach = [local[topo.parent_body[c]] for c in children]
        cuts = () if joint == BUS else topo.cuts[joint]
        side_a = [model.body_names[int(model.cut_a[c])] in local for c in cuts]
        cut_body = [local[model.body_names[int(model.cut_a[c] if a else model.cut_b[c])]] for c, a in zip(cuts, side_a)]
        cut_R = [model.cut_R_a[c] if a else model.cut_R_b[c] for c, a in zip(cuts, side_a)]
        cut_p = [model.cut_p_a[c] if a else model.cut_p_b[c] for c, a in zip(cuts, side_a)]
        return cls(
            joint=joint, actuated=(joint != BUS and topo.actuated[joint]), parent_joint=parent_joint,
            parent_body=parent_body, bodies=tuple(names), joint_names=tuple(model.joint_names[i] for i in idx),
            joint_type=model.jtype[idx].astype(np.int64), parent=np.array(parent, dtype=np.int64),
            axis=model.axis[idx].copy(), R_place=model.R_place[idx].copy(), p_place=model.p_place[idx].copy(),
            mass=model.mass[idx].copy(), com=model.com[idx].copy(), J_C=model.J_C[idx].copy(),
            children=tuple(children), child_attach=np.array(attach, dtype=np.int64),
            cuts=tuple(model.cut_names[c] for c in cuts), cut_side_a=np.array(side_a, dtype=bool),
            cut_body=np.array(cut_body, dtype=np.int64), cut_R=np.array(cut_R).reshape(len(cuts), 3, 3),
            cut_p=np.array(cut_p).reshape(len(cuts), 3), cut_axis=model.cut_axis[list(cuts)].reshape(len(cuts), 3),
            cut_motor=np.array([model.cut_names[c] in model.motors for c in cuts], dtype=bool))


class Stack(NamedTuple):
    """Several subsystems' kernel data in one array set (stack()); s indexes the subsystems in
    the order given, and every body index is a row of the stacked arrays."""
    kd: KernelData
    bodies: np.ndarray          # (ns, L) each subsystem's own links (stacked rows), padded
    n_bodies: np.ndarray        # (ns,)
    order: np.ndarray           # (ns,) root -> end
    ghost: np.ndarray           # (ns,) the row of each subsystem's body 0
    attach: np.ndarray          # (ns,) the parent's row it hangs from, -1 for a subsystem on the bus
    active: np.ndarray          # (ns,) actuated
    joint_q: np.ndarray         # (ns,) its own joint's angle in the stacked readings' q
    joint_v: np.ndarray         # (ns,)
    cut_q: np.ndarray           # (ne,) each cut entry's encoder angle in the stacked readings' q
    q_off: np.ndarray           # (ns + 1,) each subsystem's slice of the stacked readings
    v_off: np.ndarray
    e_off: np.ndarray           # cut entries


def stack(subsystems):
    """One Stack of SubsystemModels (each with its own parent body; the order given is kept)."""
    subs = list(subsystems)
    kds = [s.kernel_data() for s in subs]
    nb = [len(k.parent) for k in kds]
    b_off = np.concatenate([[0], np.cumsum(nb)]).astype(np.int64)
    q_off = np.concatenate([[0], np.cumsum([s.nq for s in subs])]).astype(np.int64)
    v_off = np.concatenate([[0], np.cumsum([s.nv for s in subs])]).astype(np.int64)
    e_off = np.concatenate([[0], np.cumsum([len(s.cuts) for s in subs])]).astype(np.int64)
    shift = lambda a, o: np.where(a >= 0, a + o, -1)
    fields = {}
    for name in KernelData._fields:
        parts = []
        for s, k in enumerate(kds):
            a = getattr(k, name)
            if name in ("parent", "cut_a", "cut_b"):
                a = shift(a, b_off[s])
            elif name == "q_idx":
                a = a + q_off[s]
            elif name == "v_idx":
                a = a + v_off[s]
            parts.append(a)
        fields[name] = np.ascontiguousarray(np.concatenate(parts))
    names = [s.joint for s in subs]
    L = max(s.n for s in subs)
    bodies = np.zeros((len(subs), L), dtype=np.int64)
    for s, sub in enumerate(subs):
        bodies[s, :sub.n] = b_off[s] + 1 + np.arange(sub.n)
    attach = np.full(len(subs), -1, dtype=np.int64)
    for s, sub in enumerate(subs):
        if sub.parent_joint:
            if sub.parent_joint not in names:
                raise SubsystemError(f"subsystem {sub.joint}: its parent {sub.parent_joint} is not in the stack")
            p = names.index(sub.parent_joint)
            parent = subs[p]
            k = parent.children.index(sub.joint) if sub.joint in parent.children else -1
            if k < 0:
                raise SubsystemError(f"subsystem {sub.joint}: not among the children of {sub.parent_joint}")
            attach[s] = b_off[p] + int(parent.child_attach[k])
    depth = []
    for sub in subs:
        d, j = 0, sub
        while j.parent_joint:
            j = subs[names.index(j.parent_joint)]
            d += 1
        depth.append(d)
    order = np.array(sorted(range(len(subs)), key=lambda s: (depth[s], s)), dtype=np.int64)
    q_first = [kds[s].q_idx[1] + q_off[s] for s in range(len(subs))]
    v_first = [kds[s].v_idx[1] + v_off[s] for s in range(len(subs))]
    cut_q = np.concatenate([q_off[s] + sub.encoders for s, sub in enumerate(subs)]).astype(np.int64)
    return Stack(KernelData(**fields), bodies, np.array([s.n for s in subs], dtype=np.int64), order,
                 b_off[:-1].copy(), attach, np.array([s.actuated for s in subs]),
                 np.array(q_first, dtype=np.int64), np.array(v_first, dtype=np.int64), cut_q, q_off, v_off, e_off)
