"""Configuration vectors q (29): the neutral one, and setting a joint or the bus pose in one
(the coordinates: docs/model.md, "Coordinates")."""
from __future__ import annotations

import numpy as np

from .kinematics import FREE, REVOLUTE, SPHERICAL


def neutral_configuration(model):
    """Bus at the origin with identity attitude, every angle 0, every quaternion identity."""
    q = np.zeros(model.nq)
    for i in range(model.nb):
        qi = model.q_idx[i]
        if model.jtype[i] == FREE:
            q[qi + 3] = 1.0
        elif model.jtype[i] == SPHERICAL:
            q[qi] = 1.0
    return q


def set_joint(model, q, name, value):
    i = model.body(name)
    qi, t = model.q_idx[i], model.jtype[i]
    if t == REVOLUTE:
        q[qi] = float(value)
    elif t == SPHERICAL:
        Q = np.asarray(value, dtype=float)
        q[qi:qi + 4] = Q / np.linalg.norm(Q)
    else:
        raise ValueError("set the bus pose with set_bus_pose")
    return q


def set_bus_pose(model, q, position, quaternion):
    qi = model.q_idx[0]
    q[qi:qi + 3] = position
    Q = np.asarray(quaternion, dtype=float)
    q[qi + 3:qi + 7] = Q / np.linalg.norm(Q)
    return q
