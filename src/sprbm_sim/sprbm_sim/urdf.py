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
from .spatial import axis_angle, quat_to_rot, rot_to_quat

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
    (quat w-first, the model's). At b = +-90 deg a and c share one angle (c = 0 there)."""
    R = quat_to_rot(np.asarray(quat, dtype=float))
    b = np.arctan2(R[0, 2], np.hypot(R[1, 2], R[2, 2]))
    if np.hypot(R[1, 2], R[2, 2]) < 1e-12:
        return np.array([np.arctan2(R[2, 1], R[1, 1]), b, 0.0])
    return np.array([np.arctan2(-R[1, 2], R[2, 2]), b, np.arctan2(-R[0, 1], R[0, 0])])


def joint_state_names(model):
    """The URDF's moving joints in the model's order: a revolute joint's name, a spherical joint's
    three (name_x, name_y, name_z); the bus (free) has none."""
    names = []
    for i in range(model.nb):
        if model.jtype[i] == REVOLUTE:
            names.append(model.joint_names[i])
        elif model.jtype[i] == SPHERICAL:
            names += [f"{model.joint_names[i]}_{a}" for a in SPHERICAL_AXES]
    return names


def joint_state_positions(model, q):
    """The positions of joint_state_names at the configuration q."""
    out = []
    for i in range(model.nb):
        k = model.q_idx[i]
        if model.jtype[i] == REVOLUTE:
            out.append(float(q[k]))
        elif model.jtype[i] == SPHERICAL:
            out += [float(x) for x in spherical_angles(q[k:k + 4])]
    return np.array(out)


def _rx(a, k):
    return axis_angle(np.eye(3)[k], a)


def spherical_rates(angles, omega):
    """The rates of spherical_angles (a, b, c) for the joint's angular velocity omega (child frame,
    the model's v of a spherical joint): omega = Rz(c)^T Ry(b)^T (a', 0, 0) + Rz(c)^T (0, b', 0)
    + (0, 0, c'), solved in closed form. Singular at b = +-90 deg (NaN there)."""
    a, b, c = angles
    wx, wy, wz = omega
    cb = np.cos(b)
    if abs(cb) < 1e-12:
        return np.full(3, np.nan)
    ad = (wx * np.cos(c) - wy * np.sin(c)) / cb
    return np.array([ad, wx * np.sin(c) + wy * np.cos(c), wz - np.sin(b) * ad])


def joint_state_velocities(model, q, v):
    """The velocities of joint_state_names at (q, v)."""
    out = []
    for i in range(model.nb):
        k, r = model.q_idx[i], model.v_idx[i]
        if model.jtype[i] == REVOLUTE:
            out.append(float(v[r]))
        elif model.jtype[i] == SPHERICAL:
            out += [float(x) for x in spherical_rates(spherical_angles(q[k:k + 4]), v[r:r + 3])]
    return np.array(out)


def tree_transforms(model, q):
    """The URDF's moving transforms at q, as TF carries them: [(parent frame, child frame,
    translation (3,), rotation quaternion w x y z (4,))], world -> bus first (frame "world"),
    then every URDF joint's (a spherical joint's three)."""
    out = [("world", model.body_names[0], np.array(q[:3], dtype=float), np.array(q[3:7], dtype=float))]
    for i in range(1, model.nb):
        parent, child, jn, k = model.body_names[model.parent[i]], model.body_names[i], model.joint_names[i], model.q_idx[i]
        if model.jtype[i] == REVOLUTE:
            out.append((parent, child, model.p_place[i].copy(),
                        rot_to_quat(model.R_place[i] @ axis_angle(model.axis[i], q[k]))))
        elif model.jtype[i] == SPHERICAL:
            a, b, c = spherical_angles(q[k:k + 4])
            x, y = f"{child}_{jn}_x", f"{child}_{jn}_y"
            out += [(parent, x, model.p_place[i].copy(), rot_to_quat(model.R_place[i] @ _rx(a, 0))),
                    (x, y, np.zeros(3), rot_to_quat(_rx(b, 1))), (y, child, np.zeros(3), rot_to_quat(_rx(c, 2)))]
    return out


def static_transforms(model):
    """The URDF's fixed transforms (each cut's two frames), as tree_transforms gives them."""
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
