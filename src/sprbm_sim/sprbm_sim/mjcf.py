"""Export the model as MuJoCo MJCF: a free joint for the bus, hinge and ball joints, inertias at
the body frames' centres of mass, the three cut revolute joints as equality constraints (two
site-based `connect`s along each C axis, 0.05 m apart), zero gravity.

The equality constraints are stiff by default (docs/model.md, "MJCF export"): MuJoCo's default
soft constraints (solref 0.02) let a torque-free run drift 5e-6 rad from the rigid loop in 1 s;
with solref's time constant at its floor of two timesteps and solimp 0.9999 the drift is below
1e-10 rad at the 1 ms step (tests/test_visual.py).

Coordinate mapping (docs/model.md, "MJCF export"): MuJoCo orders qpos/qvel depth-first through the body
tree (ours: Eq. (2) order, see Model.depth_first); its free joint's linear velocity is in the world frame
(ours: bus frame), its angular velocity in the body frame (ours too); quaternions are w-first in
both. Hinge angles and ball quaternions are the same numbers as ours.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .model import cylinder_ends
from .spatial import rot_to_quat

CONNECT_SPACING = 0.05
# solimp: impedance 0.9999 at zero violation and beyond; solref's time constant is set to 2 x the
# timestep, the smallest MuJoCo accepts without disabling its refsafe check
STIFF_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def _f(v):
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


class CaptureExport(NamedTuple):
    """What to_mjcf adds for a capture scene (sprbm_sim.contact): the target as a free body and
    a contact pair between it and each link's capsule. MuJoCo's contact is a soft constraint
    with a linear spring: solref's direct form (-stiffness, -damping) sets the reference
    acceleration -b r' - k r of the pair, so its force is m_eff d (k delta + b delta'), m_eff
    the pair's effective mass along the normal and d solimp's impedance (fixed here)."""
    cm: object                   # contact.ContactModel
    y: np.ndarray                # the target's state (contact.Y_P, Y_Q, Y_V, Y_W)
    stiffness: float             # solref's k, 1/s^2
    damping: float = 0.0         # solref's b, 1/s
    impedance: float = 0.9999    # solimp's d at every depth
    condim: int = 1              # 1: frictionless; 3: with friction (cm.friction)


def to_mjcf(model, timestep=1e-3, stiff=True, capture=None):
    """The MJCF text. stiff=False keeps MuJoCo's default soft equality constraints; capture (a
    CaptureExport) adds a target and its contact pairs."""
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep must be a positive number, got {timestep}")
    children = {i: [j for j in range(model.nb) if model.parent[j] == i] for i in range(model.nb)}
    sites = {i: [] for i in range(model.nb)}
    eqs = []
    for c in range(model.nc):
        name = model.cut_names[c]
        for side, body, R, p in zip("ab", (model.cut_a[c], model.cut_b[c]), (model.cut_R_a[c], model.cut_R_b[c]),
                                    (model.cut_p_a[c], model.cut_p_b[c])):
            n = R @ model.cut_axis[c]
            for k in (0, 1):
                sites[int(body)].append((f"{name}_{side}{k}", p + k * CONNECT_SPACING * n))
        for k in (0, 1):
            eqs.append(f'    <connect name="{name}_{k}" site1="{name}_a{k}" site2="{name}_b{k}"/>')
    lines = [f'<mujoco model="{model.raw.get("name", "sprbm")}">',
             '  <compiler angle="radian" inertiafromgeom="false"/>',
             f'  <option gravity="0 0 0" timestep="{timestep:g}" integrator="RK4"/>',
             '  <default>',
             '    <geom contype="0" conaffinity="0"/>']
    if stiff:
        lines.append(f'    <equality solref="{2 * timestep:.17g} 1" solimp="{_f(STIFF_SOLIMP)}"/>')
    lines += ['  </default>',
             "  <worldbody>"]

    def body(i, depth):
        ind = "  " * depth
        name = model.body_names[i]
        if model.parent[i] < 0:
            lines.append(f'{ind}<body name="{name}" pos="0 0 0">')
            lines.append(f'{ind}  <freejoint name="{model.joint_names[i]}"/>')
        else:
            q = rot_to_quat(model.R_place[i])
            lines.append(f'{ind}<body name="{name}" pos="{_f(model.p_place[i])}" quat="{_f(q)}">')
            jn = model.joint_names[i]
            if model.jtype[i] == 1:
                lines.append(f'{ind}  <joint name="{jn}" type="hinge" axis="{_f(model.axis[i])}"/>')
            else:
                lines.append(f'{ind}  <joint name="{jn}" type="ball"/>')
        J = model.J_C[i]
        lines.append(f'{ind}  <inertial pos="{_f(model.com[i])}" mass="{model.mass[i]:.17g}" '
                     f'fullinertia="{_f([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])}"/>')
        shape = model.shapes.get(name) or {}
        if "box" in shape:
            lines.append(f'{ind}  <geom type="box" size="{_f(np.asarray(shape["box"]) / 2)}"/>')
        cyl = cylinder_ends(shape)
        if cyl is not None:
            a, b, radius = cyl
            lines.append(f'{ind}  <geom type="cylinder" size="{radius!r}" fromto="{_f(a)} {_f(b)}"/>')
        if capture is not None and i in capture.cm.body:
            j = list(capture.cm.body).index(i)
            lines.append(f'{ind}  <geom name="contact_{name}" type="capsule" size="{_f(capture.cm.r[j])}" '
                         f'fromto="{_f(capture.cm.a[j])} {_f(capture.cm.b[j])}"/>')
        for sname, sp in sites[i]:
            lines.append(f'{ind}  <site name="{sname}" pos="{_f(sp)}" size="0.01"/>')
        for j in children[i]:
            body(j, depth + 1)
        lines.append(f"{ind}</body>")

    body(0, 2)
    if capture is not None:
        lines += _target_lines(capture)
    lines += ["  </worldbody>", "  <equality>"] + eqs + ["  </equality>"]
    if capture is not None:
        lines.append("  <contact>")
        imp = _f([capture.impedance, capture.impedance, 0.001, 0.5, 2.0])
        mu = capture.cm.friction
        for i in capture.cm.body:
            lines.append(f'    <pair geom1="target" geom2="contact_{model.body_names[i]}" condim="{capture.condim}" '
                         f'friction="{_f([mu, mu, 0.005, 0.0001, 0.0001])}" '
                         f'solref="{_f([-capture.stiffness, -capture.damping])}" solimp="{imp}"/>')
        lines.append("  </contact>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def _target_lines(capture):
    from .contact import Y_P, Y_Q
    cm, y = capture.cm, capture.y
    J = np.diag(cm.J)
    return [f'    <body name="target" pos="{_f(y[Y_P:Y_P + 3])}" quat="{_f(y[Y_Q:Y_Q + 4])}">',
            '      <freejoint name="target"/>',
            f'      <inertial pos="0 0 0" mass="{_f(cm.mass)}" diaginertia="{_f(J)}"/>',
            f'      <geom name="target" type="capsule" size="{_f(cm.radius)}" '
            f'fromto="{_f([0, 0, -cm.half_length, 0, 0, cm.half_length])}"/>',
            '    </body>']


def velocity_map(model, q):
    """T with qvel_mujoco = T v (ours), and the permutation of configuration coordinates."""
    from .spatial import quat_to_rot
    order = model.depth_first
    vperm = np.concatenate([np.arange(model.v_idx[i], model.v_idx[i] + model.nv_of(i)) for i in order])
    qperm = np.concatenate([np.arange(model.q_idx[i], model.q_idx[i] + model.nq_of(i)) for i in order])
    T = np.zeros((model.nv, model.nv))
    for r, c in enumerate(vperm):
        T[r, c] = 1.0
    R = quat_to_rot(q[3:7])
    T[:3, :3] = R                       # free joint: world-frame linear velocity
    return T, qperm



def input_table(model, mj_model, q, u_M, bus_wrench):
    """Our inputs as MuJoCo's applied forces, step by step, from a recorded run (q (N, nq), u_M
    (N, 7), bus_wrench (N, 6)): (qfrc_applied (N, nv), xfrc_applied (N, nbody, 6)) to copy into
    MjData before each mj_step. The tree motors of u_M go on their joint's dof; each cut motor is
    the torque pair about its C axis on the two halves (Eq. (14)'s J_axis^T u; held in the world
    frame over the step); the bus wrench [force; torque] (bus frame) is the free joint's
    generalized force (MuJoCo: world-frame force, body-frame torque). Frames from our kinematics."""
    from .api import kinematics
    n = len(q)
    qfrc = np.zeros((n, mj_model.nv))
    xfrc = np.zeros((n, mj_model.nbody, 6))
    bus_dof = int(mj_model.joint(model.joint_names[0]).dofadr[0])
    motors = []
    for name in model.motors:
        if name in model.cut_names:
            c = model.cut_names.index(name)
            motors.append((None, c, mj_model.body(model.body_names[model.cut_a[c]]).id,
                           mj_model.body(model.body_names[model.cut_b[c]]).id))
        else:
            motors.append((int(mj_model.joint(model.joint_names[model.body(name)]).dofadr[0]), None, 0, 0))
    for k in range(n):
        R = kinematics(model, q[k])[0]
        for j, (dof, c, a, b) in enumerate(motors):
            if dof is not None:
                qfrc[k, dof] += u_M[k, j]
            else:
                axis = R[model.cut_a[c]] @ (model.cut_R_a[c] @ model.cut_axis[c])
                xfrc[k, b, 3:] += u_M[k, j] * axis
                xfrc[k, a, 3:] -= u_M[k, j] * axis
        qfrc[k, bus_dof:bus_dof + 3] += R[0] @ bus_wrench[k, :3]
        qfrc[k, bus_dof + 3:bus_dof + 6] += bus_wrench[k, 3:6]
    return qfrc, xfrc
