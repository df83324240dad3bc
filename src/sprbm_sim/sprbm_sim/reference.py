"""The assembled reference configuration, derived from the model file's own geometry
(docs/model.md, "Geometry"): the threefold-symmetric "crown" of the Bricard loop at one state's
independent joints. Every other state is reached from it by continuation in the independent
joints (api.table2_state), which keeps the assembly branch of Table II.

The model file asks for it with `reference_state: {crown: <state>}`. The derivation is for the
SPRBM's family: three legs (#i1, #i2 revolute, S_i spherical) carrying a line-symmetric Bricard
loop whose links alternate the twists +alpha (links iB) and -alpha (links iA), all of length a,
its S centres at the #iB joints. Everything is read from the model: a and alpha from the cut
frames, the legs' radius, height and lengths from the joint placements.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .configuration import neutral_configuration, set_joint
from .kinematics import REVOLUTE, SPHERICAL, forward_kinematics
from .model import ModelError
from .spatial import rot_to_quat


class Leg(NamedTuple):
    """One leg of the SPRBM's family, by body name, read off the tree: the actuated joint on the
    rotational base (#i1), the one after it (#i2), the spherical joint (S_i, link iA) and the
    Bricard joint at its centre (#iB)."""
    top: str
    middle: str
    spherical: str
    bricard: str


def base_body(model):
    """The rotational base: the link of the subsystem that hangs from the bus."""
    from .topology import BUS, topology
    topo = topology(model)
    on_bus = topo.children[BUS]
    if len(on_bus) != 1:
        raise ModelError(f"{model.path}: reference_state: crown needs one subsystem on the bus, found {len(on_bus)}")
    return topo.bodies[on_bus[0]][0]


def legs(model):
    """The legs (Leg) in body order: each actuated joint on the base, then the unique chain
    revolute -> spherical -> revolute below it."""
    children = {i: [j for j in range(model.nb) if model.parent[j] == i] for i in range(model.nb)}
    base = model.body(base_body(model))
    out = []
    for t in children[base]:
        chain, b = [t], t
        for want in (REVOLUTE, SPHERICAL, REVOLUTE):
            nxt = [c for c in children[b] if model.jtype[c] == want]
            if len(nxt) != 1:
                raise ModelError(f"{model.path}: reference_state: crown needs the SPRBM's legs (below "
                                 f"{model.body_names[t]}: revolute, spherical, revolute)")
            b = nxt[0]
            chain.append(b)
        out.append(Leg(*(model.body_names[i] for i in chain)))
    if len(out) != 3:
        raise ModelError(f"{model.path}: reference_state: crown needs three legs on the base, found {len(out)}")
    return out


def _Rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _Rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _H(R=np.eye(3), p=(0.0, 0.0, 0.0)):
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = p
    return M


def bricard_geometry(model):
    """(a, alpha): the Bricard links' length and twist, from the first cut joint's frames (side a
    on a link iB: Tx(a) Rx(+alpha); side b on a link iA: Tx(-a) Rx(-alpha) Rz(pi))."""
    if model.nc == 0:
        raise ModelError(f"{model.path}: reference_state: crown needs the Bricard's cut joints")
    a = float(np.linalg.norm(model.cut_p_a[0]))
    R = model.cut_R_a[0]
    alpha = float(np.arctan2(R[2, 1], R[1, 1]))
    return a, alpha


def crown(model, state):
    """The closed configuration (29) of the crown at `state`'s independent joints, bus at the
    origin (the closure residual is at round-off; api.reference_configuration polishes it)."""
    if state not in model.states:
        raise ModelError(f"{model.path}: reference_state.crown: unknown state {state!r}")
    st = model.states[state]
    a, alpha = bricard_geometry(model)
    base, leg = base_body(model), legs(model)
    p11, p12, pS = (model.p_place[model.body(b)] for b in leg[0][:3])
    r1, h1 = float(np.hypot(p11[0], p11[1])), float(p11[2])        # #i1 on the base: radius, height
    l1, l2 = float(np.linalg.norm(p12)), float(np.linalg.norm(pS))  # links i1, i2
    # the crown: theta_A = theta_C, cos theta = cos alpha / (1 + cos alpha) (DH angle)
    th_dh = np.arccos(np.cos(alpha) / (1.0 + np.cos(alpha)))
    theta_12B = np.pi - th_dh
    twists = [alpha, -alpha] * 3
    F = [np.eye(4)]
    for k in range(6):
        F.append(F[-1] @ _H(_Rz(th_dh)) @ _H(p=(a, 0.0, 0.0)) @ _H(_Rx(twists[k])))
    if np.abs(F[6] - np.eye(4)).max() > 1e-9:
        raise ModelError(f"{model.path}: reference_state: the Bricard's DH loop (a = {a:g}, alpha = {alpha:g}) "
                         "does not close as a crown")
    S = np.array([F[0][:3, 3], F[2][:3, 3], F[4][:3, 3]])
    c = S.mean(0)
    n = np.cross(S[1] - S[0], S[2] - S[0])
    n /= np.linalg.norm(n)
    x = S[0] - c
    rho = np.linalg.norm(x)
    x /= rho
    RB = np.array([x, np.cross(n, x), n])                  # Bricard coordinates -> base coordinates
    theta_i1 = float(st[leg[0].top])
    E = np.array([r1 + l1 * np.cos(theta_i1), h1 + l1 * np.sin(theta_i1)])
    if l2 < abs(rho - E[0]):
        raise ModelError(f"{model.path}: reference_state: the legs (links {l1:g}, {l2:g} m) cannot reach the "
                         f"Bricard's S centres (radius {rho:g} m) at {state}")
    zS = E[1] + np.sqrt(l2 ** 2 - (rho - E[0]) ** 2)
    theta_i2 = np.mod(np.arctan2(zS - E[1], rho - E[0]) - theta_i1 - np.pi, 2 * np.pi)
    q = neutral_configuration(model)
    set_joint(model, q, base, st.get(base, 0.0))
    for lg in leg:
        set_joint(model, q, lg.top, theta_i1)
        set_joint(model, q, lg.middle, theta_i2)
        set_joint(model, q, lg.bricard, theta_12B)
    nb = model.nb
    R, p, Rrel, X = np.zeros((nb, 3, 3)), np.zeros((nb, 3)), np.zeros((nb, 3, 3)), np.zeros((nb, 6, 6))
    forward_kinematics(model.kd, q, R, p, Rrel, X)
    base_R = R[model.body(base)]
    for lg, k in zip(leg, (0, 2, 4)):
        R_i2 = R[model.body(lg.middle)]
        set_joint(model, q, lg.spherical, rot_to_quat(R_i2.T @ base_R @ RB @ F[k][:3, :3]))
    return q
