"""Export the model as URDF (docs/model.md, "URDF export"): the spanning tree of the model file,
for ROS 2's tools (robot_state_publisher, RViz's RobotModel and TF displays, Foxglove's 3D panel).

URDF describes a tree of links joined by one-axis or fixed joints, so:
- the bus is the root link: its pose in the world is not a URDF joint (robot_state_publisher
  skips floating joints); the simulator publishes world -> bus on /tf itself;
- a revolute joint is a `continuous` joint (ours have no limits) with its axis in the child's
  frame;
- a spherical joint S is three `continuous` joints about x, y and z of its placement, through two
  massless links `<child>_<S>_x`, `<child>_<S>_y`: the child's rotation is Rx(a) Ry(b) Rz(c), the angles
  of spherical_angles (the JointState names `S_x`, `S_y`, `S_z`);
- the cut joints C1-C3 (the loops' closures) cannot be URDF joints (a link has one parent): each
  is an `<sprbm:cut_joint>` element (name, the two links, the axis in side a's cut frame; URDF
  parsers ignore it), and a fixed frame `<C>_a`, `<C>_b` on each side, so that TF shows both sides
  of each cut (they coincide up to the rotation about the axis when the loop is closed).
Inertias are about each body's centre of mass in its frame; gravity is not part of URDF.
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from .model import REVOLUTE, SPHERICAL, cylinder_ends
from .spatial import quat_mul_many, rot_to_quat

CUT_NAMESPACE = "urn:sprbm:cut-joints"
SPHERICAL_AXES = "xyz"


def _f(v):
    return " ".join(f"{float(x) + 0.0:.17g}" for x in np.ravel(v))      # + 0.0: no "-0"


def rot_to_rpy(R):
    """URDF roll-pitch-yaw of R = Rz(yaw) Ry(pitch) Rx(roll) (spatial.rpy_to_rot's inverse)."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:          # pitch +-90 deg: roll and yaw share one angle
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def spherical_angles(quat):
    """(a, b, c) with quat_to_rot(quat) = Rx(a) Ry(b) Rz(c): a spherical joint's three URDF joints
    (quat w-first, the model's; (n, 4) gives (n, 3)). At b = +-90 deg a and c share one angle
    (c = 0 there)."""
    w, x, y, z = np.moveaxis(np.asarray(quat, dtype=float), -1, 0)
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)   # fastmath.quat_rot_into's
    r11, r12 = 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)                              # (the 7 entries needed;
    r21, r22 = 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)                              # a whole R costs 30 % more)
    cb = np.hypot(r12, r22)
    gimbal = cb < 1e-12
    a = np.where(gimbal, np.arctan2(r21, r11), np.arctan2(-r12, r22))
    return np.stack([a, np.arctan2(r02, cb), np.where(gimbal, 0.0, np.arctan2(-r01, r00))], axis=-1)


def spherical_rates(angles, omega):
    """The rates of spherical_angles (a, b, c) for the joint's angular velocity omega (child frame,
    the model's v of a spherical joint; (n, 3) each for n joints): omega = Rz(c)^T Ry(b)^T (a', 0, 0)
    + Rz(c)^T (0, b', 0) + (0, 0, c'), solved in closed form. Singular at b = +-90 deg (NaN there)."""
    a, b, c = np.moveaxis(np.asarray(angles, dtype=float), -1, 0)
    wx, wy, wz = np.moveaxis(np.asarray(omega, dtype=float), -1, 0)
    cb = np.cos(b)
    singular = np.abs(cb) < 1e-12
    ad = (wx * np.cos(c) - wy * np.sin(c)) / np.where(singular, 1.0, cb)
    rates = np.stack([ad, wx * np.sin(c) + wy * np.cos(c), wz - np.sin(b) * ad], axis=-1)
    return np.where(singular[..., None], np.nan, rates)


class TreeState:
    """The URDF's joint states and moving transforms of a model, made once by the caller (the
    simulator, a test) and evaluated at each (q, v) in a few array passes.

    names: the URDF's moving joints in the model's order (a revolute joint's name, a spherical
    joint's three, name_x, name_y, name_z; the bus, free, has none). frames: the moving transforms
    as TF carries them, (parent frame, child frame): world -> bus first (frame "world"), then one
    per name, in the same order: each of them rotates about one axis (the revolute joint's, or x,
    y, z of a spherical joint's chain) by that name's position, after a fixed placement."""

    def __init__(self, model):
        self.names, self.frames = [], [("world", model.body_names[0])]
        rev_slot, rev_q, rev_v, sph_slot, sph_q, sph_v = [], [], [], [], [], []
        place_q, place_t, axes = [], [], []
        eye = np.eye(3)
        for i in range(1, model.nb):
            parent, child, jn = model.body_names[model.parent[i]], model.body_names[i], model.joint_names[i]
            slot = len(self.names)
            if model.jtype[i] == REVOLUTE:
                self.names.append(jn)
                self.frames.append((parent, child))
                rev_slot.append(slot), rev_q.append(model.q_idx[i]), rev_v.append(model.v_idx[i])
                place_q.append(rot_to_quat(model.R_place[i])), place_t.append(model.p_place[i]), axes.append(model.axis[i])
            elif model.jtype[i] == SPHERICAL:
                chain = [parent] + [f"{child}_{jn}_{a}" for a in SPHERICAL_AXES[:2]] + [child]
                self.names += [f"{jn}_{a}" for a in SPHERICAL_AXES]
                self.frames += list(zip(chain[:-1], chain[1:]))
                sph_slot.append(slot), sph_q.append(model.q_idx[i]), sph_v.append(model.v_idx[i])
                place_q += [rot_to_quat(model.R_place[i]), np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0])]
                place_t += [model.p_place[i], np.zeros(3), np.zeros(3)]
                axes += list(eye)
        self.rev_slot, self.rev_q, self.rev_v = (np.array(a, dtype=np.int64) for a in (rev_slot, rev_q, rev_v))
        r3, r4 = np.arange(3), np.arange(4)
        self.sph_slot = np.array(sph_slot, dtype=np.int64).reshape(-1, 1) + r3
        self.sph_q = np.array(sph_q, dtype=np.int64).reshape(-1, 1) + r4
        self.sph_v = np.array(sph_v, dtype=np.int64).reshape(-1, 1) + r3
        self.place_q = np.array(place_q).reshape(-1, 4)
        self.place_t = np.array(place_t, dtype=float).reshape(-1, 3)
        self.axes = np.array(axes, dtype=float).reshape(-1, 3)

    def positions(self, q):
        """The positions of `names` at the configuration q."""
        out = np.empty(len(self.names))
        out[self.rev_slot] = q[self.rev_q]
        out[self.sph_slot] = spherical_angles(q[self.sph_q])
        return out

    def velocities(self, q, v, positions=None):
        """The velocities of `names` at (q, v) (positions: self.positions(q), if at hand)."""
        out = np.empty(len(self.names))
        out[self.rev_slot] = v[self.rev_v]
        pos = self.positions(q) if positions is None else positions
        out[self.sph_slot] = spherical_rates(pos[self.sph_slot], v[self.sph_v])
        return out

    def transforms(self, q, positions=None):
        """The translations (n, 3) and rotations (n, 4, w x y z) of `frames` at q."""
        pos = self.positions(q) if positions is None else positions
        half = 0.5 * pos
        about_axis = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * self.axes], axis=1)
        t = np.concatenate([np.asarray(q[:3], dtype=float)[None], self.place_t])
        quat = np.concatenate([np.asarray(q[3:7], dtype=float)[None], quat_mul_many(self.place_q, about_axis)])
        return t, quat


def static_transforms(model):
    """The URDF's fixed transforms (each cut's two frames): [(parent frame, child frame,
    translation (3,), rotation quaternion w x y z (4,))]."""
    out = []
    for c in range(model.nc):
        cn = model.cut_names[c]
        out += [(model.body_names[model.cut_a[c]], f"{cn}_a", model.cut_p_a[c].copy(), rot_to_quat(model.cut_R_a[c])),
                (model.body_names[model.cut_b[c]], f"{cn}_b", model.cut_p_b[c].copy(), rot_to_quat(model.cut_R_b[c]))]
    return out


def _origin(p, R):
    return f'<origin xyz="{_f(p)}" rpy="{_f(rot_to_rpy(R))}"/>'


def _shape_visuals(shape):
    """<visual> elements of a model-file shape (a box about the frame's origin; a cylinder from a
    point along an axis)."""
    out = []
    if "box" in shape:
        out.append(f'<visual><geometry><box size="{_f(shape["box"])}"/></geometry></visual>')
    cyl = cylinder_ends(shape)
    if cyl is not None:
        a, b, radius = cyl
        length = float(np.linalg.norm(b - a))
        ax = (b - a) / length
        z = np.array([0.0, 0.0, 1.0])
        v, c = np.cross(z, ax), float(z @ ax)
        if np.linalg.norm(v) < 1e-12:                 # along z already (or against it)
            R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        else:                                         # Rodrigues: z onto the axis
            K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
            R = np.eye(3) + K + K @ K / (1 + c)
        out.append(f'<visual>{_origin((a + b) / 2, R)}<geometry><cylinder radius="{radius:.17g}" '
                   f'length="{length:.17g}"/></geometry></visual>')
    return out


def to_urdf(model):
    """The URDF text of the model's spanning tree (module docstring)."""
    name = model.raw.get("name", "sprbm")
    lines = ['<?xml version="1.0"?>',
             f'<robot name={quoteattr(name)} xmlns:sprbm="{CUT_NAMESPACE}">']

    def link(n, i=None):
        if i is None:                                 # a massless link (between a spherical joint's axes, a cut frame)
            lines.append(f"  <link name={quoteattr(n)}/>")
            return
        J = model.J_C[i]
        lines.append(f"  <link name={quoteattr(n)}>")
        lines.append(f'    <inertial><origin xyz="{_f(model.com[i])}" rpy="0 0 0"/><mass value="{model.mass[i]:.17g}"/>'
                     f'<inertia ixx="{J[0, 0]:.17g}" ixy="{J[0, 1]:.17g}" ixz="{J[0, 2]:.17g}" iyy="{J[1, 1]:.17g}" '
                     f'iyz="{J[1, 2]:.17g}" izz="{J[2, 2]:.17g}"/></inertial>')
        for v in _shape_visuals(model.shapes.get(n) or {}):
            lines.append("    " + v)
        lines.append("  </link>")

    def joint(n, kind, parent, child, origin, axis=None):
        lines.append(f"  <joint name={quoteattr(n)} type=\"{kind}\"><parent link={quoteattr(parent)}/>"
                     f"<child link={quoteattr(child)}/>{origin}"
                     + (f'<axis xyz="{_f(axis)}"/>' if axis is not None else "") + "</joint>")

    for i in range(model.nb):
        link(model.body_names[i], i)
    eye = np.eye(3)
    for i in range(1, model.nb):
        parent, child, jn = model.body_names[model.parent[i]], model.body_names[i], model.joint_names[i]
        origin = _origin(model.p_place[i], model.R_place[i])
        if model.jtype[i] == REVOLUTE:
            joint(jn, "continuous", parent, child, origin, model.axis[i])
        elif model.jtype[i] == SPHERICAL:
            chain = [parent] + [f"{child}_{jn}_{a}" for a in SPHERICAL_AXES[:2]] + [child]
            for k, a in enumerate(SPHERICAL_AXES):
                if k < 2:
                    link(chain[k + 1])
                joint(f"{jn}_{a}", "continuous", chain[k], chain[k + 1], origin if k == 0 else _origin(np.zeros(3), eye),
                      eye[k])
        else:
            raise ValueError(f"URDF export: body {child!r} has a joint type URDF cannot express below the root")
    for c in range(model.nc):
        cn = model.cut_names[c]
        a, b = model.body_names[model.cut_a[c]], model.body_names[model.cut_b[c]]
        for side, body, p, R in zip("ab", (a, b), (model.cut_p_a[c], model.cut_p_b[c]), (model.cut_R_a[c], model.cut_R_b[c])):
            link(f"{cn}_{side}")
            joint(f"{cn}_{side}_frame", "fixed", body, f"{cn}_{side}", _origin(p, R))
        lines.append(f"  <sprbm:cut_joint name={quoteattr(cn)} type=\"revolute\" link_a={quoteattr(a)} "
                     f"link_b={quoteattr(b)} frame_a={quoteattr(cn + '_a')} frame_b={quoteattr(cn + '_b')} "
                     f'axis="{_f(model.cut_axis[c])}"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
