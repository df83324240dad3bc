"""The bus-rooted recursive controller split into what each process of the node graph runs.

ROS-free: a JointCore is one independent joint's controller, a BusRootCore the bus node's share
of the recursion, combine_torques the allocator's last step. The offline controller
(controllers.BusRootedRecursiveController) runs these same objects in sequence; the nodes run them
across processes, turning each call's inputs and outputs into messages. One control step k:

  pass 1, root -> end (twists):   bus state -> #1 -> #11, #21, #31;  #11 -> #12B
  pass 2, end -> root (Eq. 25):   #12B -> #11;  #11, #21, #31 -> #1;  #1 -> bus
  pass 3, root -> end (accels):   bus -> #1 -> #11, #21, #31;  #11 -> #12B
  torques:                        #1, #11, #21, #31: (u0, u1); #12B: u_C  -> allocator -> u_M
"""
from __future__ import annotations

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.closure import cut_angles_kernel
from sprbm_sim.kinematics import forward_kinematics

from .laws import FiniteTimeGains, PDGains
from .recursion import (DEFAULT_SPLIT, BusRoot, HybridBackward, HybridOutbound, Subsystem, ft_body_wrenches_kernel,
                        hybrid_forward, motor_body_wrenches)

JOINTS = ("1", "11", "21", "31", "12B")
PASSIVE = "12B"          # its torque is delivered by the C motors (u_C), not by a motor at #12B


def topology(model, split=None):
    """(parent joint or None for the bus, children joints) of every subsystem."""
    split = split or DEFAULT_SPLIT
    owner = {}
    for j, bodies in split.items():
        for b in bodies:
            owner[model.body(b)] = j
    parent = {j: owner.get(int(model.parent[model.body(j)])) for j in JOINTS}
    children = {j: [c for c in JOINTS if parent[c] == j] for j in JOINTS}
    return parent, children


def alive_cut_mask(model, failed):
    failed = tuple(str(f).lstrip("#") for f in (failed or ()))
    unknown = [f for f in failed if f not in model.motors]
    if unknown:
        raise ValueError(f"unknown motor(s) {', '.join(unknown)}; motors are {', '.join(model.motors)}")
    alive = np.array([c not in failed for c in model.cut_names])
    if not alive.any():
        raise ValueError("all three C motors failed: theta_12B is unactuated")
    if any(j in failed for j in JOINTS[:4]):
        raise ValueError("a failed motor at #1, #11, #21 or #31 leaves its joint unactuated")
    return failed, alive


class JointCore:
    """One independent joint's controller: its subsystem, its law, its share of the passes."""

    def __init__(self, model_nominal, joint, law="ft", failed_motors=(), ft_gains=None, pd_gains=None):
        m = model_nominal
        if joint not in JOINTS:
            raise ValueError(f"unknown joint {joint!r}; choose one of {', '.join(JOINTS)}")
        if law not in ("ft", "pd"):
            raise ValueError(f"unknown law {law!r}: 'ft' (RFT, Eq. 40) or 'pd' (RPD, Eq. 50)")
        self.model, self.joint, self.law = m, joint, law
        self.index = JOINTS.index(joint)
        self.sub = Subsystem(m, joint)
        self.parent, children = topology(m)
        self.parent, self.children = self.parent[joint], children[joint]
        self.ftg = ft_gains or FiniteTimeGains.paper()
        self.pdg = pd_gains or PDGains.paper()
        self.qi = m.q_idx[m.body(joint)]
        self.vi = m.v_idx[m.body(joint)]
        my_bodies = set(self.sub.bodies.tolist())
        self.cuts = [c for c in range(m.nc) if m.cut_a[c] in my_bodies or m.cut_b[c] in my_bodies]
        self.cut_mask = np.array([c in self.cuts for c in range(m.nc)], dtype=np.bool_)
        self.attach = {c: self.child_attach_body(c) for c in self.children}
        self._backward = HybridBackward(self.sub, [self.attach[c] for c in self.children])
        g, i = self.ftg, self.index
        # the law's gains as the compiled pass reads them: Eq. (40)'s seven, or Eq. (50)'s K_P, K_D
        self.gains_row = np.zeros(7)
        if law == "pd":
            self.gains_row[:2] = self.pdg.K_P[i], self.pdg.K_D[i]
        else:
            self.gains_row[:] = g.K_a1[i], g.K_a2[i], g.nu, g.K_z1[i], g.K_z2[i], g.lam_sig, g.delta_sig
        # the per-step arrays, allocated once (this runs at 1 kHz in each joint process)
        self._all_w = np.zeros((m.nb, 6))
        self.wrenches = np.zeros((m.nb, 6))
        self._s3 = np.empty((10, 3))
        self._no_qdd = np.zeros(m.nv)
        self._angles = np.zeros(m.nc)
        self._kin = (np.zeros((m.nb, 3, 3)), np.zeros((m.nb, 3)), np.zeros((m.nb, 3, 3)), np.zeros((m.nb, 6, 6)))  # R, p, Rrel, X
        self.set_failed(failed_motors)

    def set_failed(self, failed):
        _, alive = alive_cut_mask(self.model, failed)
        self.motor_w = np.zeros((self.model.nb, 6))
        for b, w in motor_body_wrenches(self.model, alive).items():
            self.motor_w[b] = w

    def child_attach_body(self, child_core_or_joint):
        j = child_core_or_joint if isinstance(child_core_or_joint, str) else child_core_or_joint.joint
        return int(self.model.parent[self.model.body(j)])

    # pass 1 ---------------------------------------------------------------------------------
    def measure(self, q, v, desired):
        """q (29), v (25): joint states; desired = (theta_d, theta_d', theta_d'') of this joint."""
        self.q, self.v = q, v
        th_d, thd_d, thdd_d = desired
        self.x1 = q[self.qi] - th_d
        self.x2 = v[self.vi] - thd_d
        self.qdd_d = thdd_d

    def sense(self, ft, cut_angles=None):
        """ft (nc, 6): the F/T readings (only this subsystem's cut joints are read); cut_angles:
        the C1-C3 encoder angles (from the measured q by kinematics when not given). Pass 2 needs
        them, pass 1 does not; a subsystem without a cut joint has no F/T wrench."""
        if not self.cuts:
            return
        measured = cut_angles is not None
        if measured:
            self._angles[:] = cut_angles
        subsystem_ft_wrenches(self.model.kd, np.ascontiguousarray(self.q, dtype=np.float64), *self._kin, measured,
                              self._angles, np.ascontiguousarray(ft, dtype=np.float64), self.cut_mask, self.sub.bodies,
                              self._all_w, self.wrenches, self._s3)

    def inbound(self, V_parent, V_t_parent):
        """Pass 1 at this joint; returns {child joint: (V, V_t)} of each child's attach body."""
        self.sub.inbound_arrays(self.q, self.v, self._no_qdd, V_parent, V_t_parent, self._no_qdd[:6])
        return {c: (self.sub.V[b].copy(), self.sub.V_t[b].copy()) for c, b in self.attach.items()}

    # pass 2 ---------------------------------------------------------------------------------
    def backward(self, child_msgs):
        """Pass 2: child_msgs {child joint: HybridOutbound}; returns this joint's HybridOutbound."""
        return self._backward(self.wrenches, self.motor_w, [child_msgs[c] for c in self.children], self.law == "pd",
                              self.gains_row, self.x1, self.x2, self.qdd_d, active=(self.joint != PASSIVE))

    # pass 3 ---------------------------------------------------------------------------------
    def forward(self, a0_parent, a1_parent):
        """Pass 3: returns ({child joint: (a0, a1)}, torque part) where the torque part is
        (u0, u1) (u = u0 + u_C u1) for a motor joint, or (u_C, 0) for #12B."""
        r0, r1 = hybrid_forward(self.sub, (a0_parent, a1_parent))
        out = {c: (self.sub.a0[b].copy(), self.sub.a1[b].copy()) for c, b in self.attach.items()}
        if self.joint == PASSIVE:
            self.beta = r1
            return out, ((self.sub.qdd_cmd - r0) / r1, 0.0)
        return out, (r0, r1)


def cut_angles_of(model, q):
    """The C1-C3 angles from the joint states by one kinematics pass."""
    from sprbm_sim.api import _Scratch
    ws, _ = _Scratch.get(model)
    out = np.zeros(model.nc)
    cut_angles_from_q(model.kd, np.ascontiguousarray(q, dtype=np.float64), ws["R"], ws["p"], ws["Rrel"], ws["X"], out,
                      ws["s3"])
    return out


@njit(borrow=True)
def cut_angles_from_q(kd, q, R, p, Rrel, X, out, s3):
    forward_kinematics(kd, q, R, p, Rrel, X)
    cut_angles_kernel(kd, R, out, s3)


@njit(borrow=True)
def subsystem_ft_wrenches(kd, q, R, p, Rrel, X, angles_given, angles, ft, cut_mask, bodies, all_w, out, s3):
    """out[b] for the subsystem's bodies b: the wrenches of its cut joints' F/T readings (the
    constraint part, control-notes 2), at the C1-C3 angles (from q by kinematics unless given)."""
    if not angles_given:
        cut_angles_from_q(kd, q, R, p, Rrel, X, angles, s3)
    all_w[:, :] = 0.0
    ft_body_wrenches_kernel(kd, ft, angles, cut_mask, all_w, s3)
    for b in bodies:                    # only this subsystem's links; the cut's other side is not ours
        for r in range(6):
            out[b, r] = all_w[b, r]


class BusRootCore:
    """The bus node's share: the bus twist for pass 1, the root of pass 2, the start of pass 3."""

    def __init__(self, model_nominal):
        self.root = BusRoot(model_nominal)

    @staticmethod
    def twist(v):
        """The bus's measured twist [omega; v] (bus frame) and its V_t (zero at the root)."""
        return np.concatenate([v[3:6], v[0:3]]), np.zeros(6)

    def accelerations(self, v, u_b, msg_from_1: HybridOutbound):
        return self.root.accelerations(self.twist(v)[0], np.asarray(u_b, dtype=float), [msg_from_1])


def motor_sources(model):
    """For each motor of u_M: the index of its joint in JOINTS (-1 for a C motor), and its cut
    index (-1 for a tree motor); the tables of combine_torques_kernel."""
    part = np.array([JOINTS.index(n) if n in JOINTS else -1 for n in model.motors], dtype=np.int64)
    cut = np.array([model.cut_names.index(n) if n in model.cut_names else -1 for n in model.motors], dtype=np.int64)
    return part, cut


@njit(borrow=True)
def combine_torques_kernel(parts, motor_part, motor_cut, alive_cuts, u_M):
    """u_M from the joints' torque parts (rows in the order of JOINTS; the passive #12B's row
    is (u_C, 0)): a tree motor gives u0 + u_C u1, a working C motor u_C, a failed one 0."""
    u_C = parts[parts.shape[0] - 1, 0]
    for k in range(u_M.shape[0]):
        if motor_part[k] >= 0:
            u_M[k] = parts[motor_part[k], 0] + u_C * parts[motor_part[k], 1]
        elif alive_cuts[motor_cut[k]]:
            u_M[k] = u_C
        else:
            u_M[k] = 0.0


def combine_torques(model, parts, failed_motors=()):
    """The allocator's step for the bus-rooted controller: u_M from the joints' torque parts.
    parts: {joint: (u0, u1)} for #1, #11, #21, #31 and {"12B": (u_C, 0)}."""
    _, alive = alive_cut_mask(model, failed_motors)
    table = np.array([parts[j] for j in JOINTS], dtype=float)
    u_M = np.zeros(len(model.motors))
    combine_torques_kernel(table, *motor_sources(model), alive, u_M)
    return u_M


def warm_up(model_nominal, law="ft"):
    """Run every kernel a controller node uses once (JIT compile or cache load), so that no node
    declares itself ready and then stalls the first control step."""
    import sprbm_sim as ss
    from .bus import BusController
    from .controllers import BusRootedRecursiveController, Desired, Measurement
    q = ss.table2_state(model_nominal, "flexion")
    v = np.zeros(model_nominal.nv)
    from .controllers import ReducedModel
    ReducedModel(model_nominal).terms(q, v)                     # dft, cft
    ctrl = BusRootedRecursiveController(model_nominal, law, fused=False)   # the nodes' per-core path
    des = Desired(q, v, np.zeros(model_nominal.nv))
    eye = np.eye(3)
    z = np.zeros(3)
    u_b = BusController.from_model(model_nominal).update(z, eye, z, z, (eye, z, z, z, z, z))
    ctrl.update(Measurement(0, 0.0, q, v, np.zeros((model_nominal.nc, 6))), des, u_b)
