"""The paper's recursion, Eq. (25) and (28), over the five subsystems on the whole model's
kinematics (the ``*-paper`` controllers), in two passes:

- inbound, root -> end: from the parent body's measured twist V, nonlinear acceleration V_t
  (Eq. (13)) and desired linear-part acceleration V_0,d (Eq. (12) with the desired joint
  accelerations), the same for the subsystem's own bodies: the paper's "relative motion states".
- outbound, end -> root: the articulated inertia I_1 and nonlinear wrench F_TX of the subsystem's
  links (Eq. (25); the cut end bodies carry the measured C1-C3 wrench, Eq. (17)), the control torque
  of its joint from the law, and the contribution handed to the parent, r~° (Gamma_q I_1) r~°^T
  and r~° (Gamma_q F_TX + I_1 Gamma_T I_q^-1 u): the "geometry and mass parameters" and the
  "control torques".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.kinematics import crf_mul, joint_subspace
from sprbm_sim.topology import topology

from .recursion import pass_work, subsystem_inbound


@njit
def outbound_kernel(kd, bodies, X, V, V_t, f_ext, I_1, F_TX):
    """End -> root inside the subsystem, Eq. (25). On entry I_1[j], F_TX[j] hold the children's
    contributions (from other subsystems); on exit the top body's entries are complete.
    Passive joints inside (F_A = 0) are projected out with Gamma_q (Eq. (20))."""
    parent, I_body = kd.parent, kd.I_body
    for j in bodies:
        I_1[j] += I_body[j]
        F_TX[j] += crf_mul(V[j], I_body[j] @ V[j]) + I_body[j] @ V_t[j] - f_ext[j]   # X_j + I_j V_jt
    S = np.zeros((6, 6))
    for k in range(len(bodies) - 1, 0, -1):
        o = bodies[k]
        n = joint_subspace(kd, o, S)
        G = np.ascontiguousarray(S[:, :n])
        IG = I_1[o] @ G
        I_q_inv = np.linalg.inv(G.T @ IG)                           # Eq. (19)/(24)
        Gamma_q = np.eye(6) - IG @ I_q_inv @ G.T                    # Eq. (20)
        j = parent[o]
        I_1[j] += X[o].T @ (Gamma_q @ I_1[o]) @ X[o]                # Eq. (25)
        F_TX[j] += X[o].T @ (Gamma_q @ F_TX[o])                     # Eq. (25), F_A = 0 (passive)


@njit
def joint_terms(kd, j, X, I_1, F_TX, Vd0_parent):
    """At the subsystem's own (revolute) joint: I_q0 (Eq. (24)), F_Tx = Gamma_T^T F_TX (Eq. (28))
    and the desired-acceleration coupling q_d^rd = Gamma_T^T I_1 r~°^T V_0,d(parent) (Eq. (28)): the
    terms of the joint's dynamics in the recursion's form, Eq. (26)."""
    s = np.zeros(6)
    s[:3] = kd.axis[j]
    Is = I_1[j] @ s
    return s @ Is, s @ F_TX[j], Is @ (X[j] @ Vd0_parent)


@njit
def contribution_kernel(kd, j, X, I_1, F_TX, u):
    """What the subsystem hands to its parent's body (Eq. (25) with F_A = u at its joint)."""
    s = np.zeros(6)
    s[:3] = kd.axis[j]
    Is = I_1[j] @ s
    I_q = s @ Is
    Gamma_q = np.eye(6) - np.outer(Is, s) / I_q
    I_c = X[j].T @ (Gamma_q @ I_1[j]) @ X[j]
    F_c = X[j].T @ (Gamma_q @ F_TX[j] + Is * (u / I_q))
    return I_c, F_c


@dataclass
class Inbound:
    """Root -> end message: the attach body's V, V_t and V_0,d, in that body's frame."""
    V: np.ndarray
    V_t: np.ndarray
    Vd0: np.ndarray


@dataclass
class Outbound:
    """End -> root message: contribution to the parent body's I_1 and F_TX, and the torque."""
    I_1: np.ndarray
    F_TX: np.ndarray
    torque: float


class Subsystem:
    """The links of one independent joint and their terms of the recursion (nominal model)."""

    def __init__(self, model_nominal, joint, bodies=None):
        m = model_nominal
        self.model = m
        self.joint = str(joint)
        names = topology(m).bodies[self.joint] if bodies is None else tuple(bodies)
        self.body_names = names
        self.bodies = np.array([m.body(n) for n in names], dtype=np.int64)
        self.top = int(self.bodies[0])
        if m.body_names[self.top] != self.joint:
            raise ValueError(f"subsystem {joint}: its first body must be the joint's own link")
        if m.jtype[self.top] != 1:
            raise ValueError(f"subsystem {joint}: the controlled joint must be revolute")
        self.parent_body = int(m.parent[self.top])
        members = set(self.bodies.tolist())
        for b in self.bodies[1:]:
            if int(m.parent[b]) not in members:
                raise ValueError(f"subsystem {joint}: body {m.body_names[b]} is not connected inside it")
        self.cut_bodies = [b for b in self.bodies if b in set(m.cut_a.tolist()) | set(m.cut_b.tolist())]
        nb = m.nb
        self.work = pass_work(nb)               # the inbound pass's X, V, V_t, Vd0 (recursion.PassWork)
        self.X, self.V, self.V_t, self.Vd0 = self.work.X, self.work.V, self.work.V_t, self.work.Vd0
        self.I_1 = np.zeros((nb, 6, 6))
        self.F_TX = np.zeros((nb, 6))
        self.f_ext = np.zeros((nb, 6))
        self.kd = m.kd

    def inbound(self, q, v, qdd_d, msg: Inbound):
        """Root -> end pass over this subsystem's links; returns the triple of every own body."""
        self.inbound_arrays(q, v, qdd_d, msg.V, msg.V_t, msg.Vd0)

    def inbound_arrays(self, q, v, qdd_d, V_p, V_t_p, Vd0_p):
        """inbound() with the message's three 6-vectors as arguments (float64, contiguous)."""
        subsystem_inbound(self.kd, self.bodies, self.parent_body, V_p, V_t_p, Vd0_p, q, v, qdd_d, self.work)

    def message_for(self, body):
        b = int(body)
        return Inbound(self.V[b].copy(), self.V_t[b].copy(), self.Vd0[b].copy())

    def outbound(self, body_wrenches, children, law):
        """End -> root: Eq. (25) over the links, then u = law(I_q0, F_Tx, q_d^rd) at the joint.
        children: list of (attach body index, Outbound). Returns (u, Outbound for the parent)."""
        for b in self.bodies:
            self.I_1[b] = 0.0
            self.F_TX[b] = 0.0
            self.f_ext[b] = body_wrenches.get(int(b), 0.0)
        for body, msg in children:
            self.I_1[body] += msg.I_1
            self.F_TX[body] += msg.F_TX
        outbound_kernel(self.kd, self.bodies, self.X, self.V, self.V_t, self.f_ext, self.I_1, self.F_TX)
        I_q0, F_Tx, q_rd = joint_terms(self.kd, self.top, self.X, self.I_1, self.F_TX, self.Vd0[self.parent_body])
        u = float(law(I_q0, F_Tx, q_rd))
        I_c, F_c = contribution_kernel(self.kd, self.top, self.X, self.I_1, self.F_TX, u)
        return u, Outbound(I_c, F_c, u)
