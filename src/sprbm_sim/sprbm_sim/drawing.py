"""What the pictures draw, as geometry (ROS-free, no plotting here): link cylinders, the bus box,
joint points and both halves of each cut joint, all in the inertial frame. The pictures
(``render.py``), the animations and the ROS markers all draw from these functions."""
from __future__ import annotations

import numpy as np

from . import api
from .model import cylinder_ends


def joint_points(model, q):
    """{joint name: inertial position} of every tree joint (#1, #11, ..., S1-S3, #12B, ...)."""
    R, p, _ = api.kinematics(model, q)
    return {model.joint_names[i]: p[i].copy() for i in range(1, model.nb)}


def cut_points(model, q):
    """{cut name: (point on side a, point on side b)}; they coincide on a closed configuration."""
    R, p, _ = api.kinematics(model, q)
    out = {}
    for c in range(model.nc):
        a, b = model.cut_a[c], model.cut_b[c]
        out[model.cut_names[c]] = (p[a] + R[a] @ model.cut_p_a[c], p[b] + R[b] @ model.cut_p_b[c])
    return out


def link_cylinders(model, q):
    """[(body name, start, end, radius)] for every body drawn as a cylinder (model file shapes)."""
    R, p, _ = api.kinematics(model, q)
    out = []
    for i, name in enumerate(model.body_names):
        cyl = cylinder_ends(model.shapes.get(name))
        if cyl is None:
            continue
        start, end, radius = cyl
        out.append((name, p[i] + R[i] @ start, p[i] + R[i] @ end, radius))
    return out


def bus_box(model, q):
    """(8 corners (8, 3), 12 edges as index pairs) of the bus box."""
    R, p, _ = api.kinematics(model, q)
    size = np.asarray((model.shapes.get(model.body_names[0]) or {}).get("box", [0.3, 0.3, 0.5]), dtype=float)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = p[0] + (signs * size / 2) @ R[0].T
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(signs[i] != signs[j]) == 1]
    return corners, edges


def target_axis(y, half_length):
    """(start, end) of a capture target's axis, inertial, from its state y (contact.Y_P, Y_Q:
    position, quaternion w-first; its axis the target frame's z)."""
    from .spatial import quat_to_rot
    c, z = np.asarray(y[0:3], dtype=float), quat_to_rot(np.asarray(y[3:7], dtype=float))[:, 2]
    return c - half_length * z, c + half_length * z
