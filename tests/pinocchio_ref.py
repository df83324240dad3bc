"""The same open tree built in Pinocchio, an independent reference for M and F_t.

Coordinate mapping: Pinocchio's free-flyer q is [xyz, quaternion x y z w] and its velocity is
[v; omega] in the body frame, as our q_b of Eq. (1); its spherical joints use x y z w
quaternions and child-frame angular velocity, as ours; joints are added in our body order, so
Pinocchio's CRBA needs depth-first joint order (each subtree's speeds contiguous), and Eq. (2)
is not depth-first, so the Pinocchio tree is built depth-first and the coordinates permuted;
quaternions are also reordered (w first here, x y z w there).
"""
import numpy as np
import pinocchio as pin

from sprbm_sim.kinematics import FREE, REVOLUTE, SPHERICAL


class PinTree:
    """Pinocchio model of our open tree, with the coordinate maps."""

    def __init__(self, model):
        self.model = model
        self.order = list(model.depth_first)
        self.pm = build(model, self.order)
        self.vperm = np.concatenate([np.arange(model.v_idx[i], model.v_idx[i] + model.nv_of(i)) for i in self.order])
        self.qperm = np.concatenate([np.arange(model.q_idx[i], model.q_idx[i] + model.nq_of(i)) for i in self.order])

    def q(self, q):
        return to_pin_q(self.model, q)[self.qperm]

    def v(self, v):
        return np.asarray(v)[self.vperm]

    def v_back(self, vp):
        out = np.empty_like(vp)
        out[self.vperm] = vp
        return out

    def mass_matrix(self, q):
        Mp = pin.crba(self.pm, self.pm.createData(), self.q(q))
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        M = np.empty_like(Mp)
        M[np.ix_(self.vperm, self.vperm)] = Mp
        return M

    def bias(self, q, v):
        return self.v_back(pin.nonLinearEffects(self.pm, self.pm.createData(), self.q(q), self.v(v)))

    def aba(self, q, v, tau):
        return self.v_back(pin.aba(self.pm, self.pm.createData(), self.q(q), self.v(v), self.v(tau)))


def build(model, order):
    pm = pin.Model()
    pm.gravity = pin.Motion.Zero()
    ids = {}
    for i in order:
        t = model.jtype[i]
        if t == FREE:
            jm = pin.JointModelFreeFlyer()
        elif t == REVOLUTE:
            jm = pin.JointModelRevoluteUnaligned(model.axis[i])
        else:
            jm = pin.JointModelSpherical()
        parent_id = 0 if model.parent[i] < 0 else ids[int(model.parent[i])]
        placement = pin.SE3(model.R_place[i], model.p_place[i])
        jid = pm.addJoint(parent_id, jm, placement, f"j_{model.body_names[i]}")
        pm.appendBodyToJoint(jid, pin.Inertia(model.mass[i], model.com[i], model.J_C[i]), pin.SE3.Identity())
        ids[i] = jid
    return pm


def to_pin_q(model, q):
    out = q.copy()
    for i in range(model.nb):
        qi = model.q_idx[i]
        if model.jtype[i] == FREE:
            w, x, y, z = q[qi + 3:qi + 7]
            out[qi + 3:qi + 7] = [x, y, z, w]
        elif model.jtype[i] == SPHERICAL:
            w, x, y, z = q[qi:qi + 4]
            out[qi:qi + 4] = [x, y, z, w]
    return out
