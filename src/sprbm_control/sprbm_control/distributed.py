"""The bus-rooted recursive controller split into what each process of the node graph runs.

ROS-free. A JointCore is one independent joint's controller, built from its own subsystem's
parameters only (a sprbm_sim.subsystem.SubsystemModel, as announced on SubsystemParameters) and
fed its own sensors' readings (sprbm_sim.sensors) and its neighbours' pass messages; a
BusRootCore is the bus node's share of the recursion (the bus's inertia only);
combine_torques is the allocator's last step. The offline controller
(controllers.BusRootedRecursiveController) runs the same subsystems' data, stacked, in one
compiled call; the nodes run the cores across processes, turning each call's inputs and outputs
into messages. One control step k:

  pass 1, root -> end (twists):   bus navigation -> #1 -> #11, #21, #31;  #11 -> #12B
  pass 2, end -> root (Eq. (25)):   #12B -> #11;  #11, #21, #31 -> #1;  #1 -> bus
  pass 3, root -> end (accels):   bus -> #1 -> #11, #21, #31;  #11 -> #12B
  torques:                        #1, #11, #21, #31: (u0, u1); #12B: u_C  -> allocator -> u_M
"""
from __future__ import annotations

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.closure import cut_angles_kernel
from sprbm_sim.data import Data
from sprbm_sim.kinematics import forward_kinematics
from sprbm_sim.model import KernelData
from sprbm_sim.subsystem import SubsystemModel
from sprbm_sim.topology import BUS, topology

from .laws import FiniteTimeGains, PDGains, gain_table
from .bus_rooted import (BusRoot, ChildPasses, HybridOutbound, JointLaw, hybrid_forward_kernel,
                         subsystem_backward_with_children)
from .recursion import FT_ROWS, PassWork, ft_body_wrenches_kernel, pass_work, subsystem_inbound


def gains_row(law, index, ft_gains=None, pd_gains=None):
    """The law's gains as the compiled pass reads them (7): Eq. (40)'s K_a1, K_a2, nu, K_z1,
    K_z2, lambda_sig, Delta_sig, or Eq. (50)'s K_P, K_D (then zeros). index: the joint's row."""
    if law == "pd":
        g = pd_gains or PDGains.paper()
        row = np.zeros(7)
        row[:2] = g.K_P[index], g.K_D[index]
        return row
    return gain_table(ft_gains or FiniteTimeGains.paper())[index].copy()


class JointCore:
    """One independent joint's controller: its subsystem's own model, its law, its share of the
    passes. Everything it reads is its own sensors' readings and its neighbours' messages."""

    def __init__(self, sub: SubsystemModel, law="ft", gains=None, failed_motors=()):
        if not isinstance(sub, SubsystemModel):
            raise TypeError("JointCore takes its subsystem's SubsystemModel (SubsystemModel.from_model or "
                            "the SubsystemParameters it announces)")
        if law not in ("ft", "pd"):
            raise ValueError(f"unknown law {law!r}: 'ft' (RFT, Eq. (40)) or 'pd' (RPD, Eq. (50))")
        if gains is None or np.shape(gains) != (7,):
            raise ValueError("gains: the law's row of 7 numbers (distributed.gains_row)")
        self.sub, self.joint, self.law = sub, sub.joint, law
        self.kd = sub.kernel_data()
        self._kdt = tuple(self.kd)              # what the entry points below take (a plain tuple)
        self.parent = sub.parent_joint or None
        self.children = list(sub.children)
        self.active = bool(sub.actuated)
        self.gains_row = np.ascontiguousarray(gains, dtype=np.float64)
        self.bodies = np.arange(1, sub.n + 1, dtype=np.int64)
        self.attach = {c: int(b) for c, b in zip(sub.children, sub.child_attach)}
        self.work = pass_work(sub.n + 1)        # f_ext: its own F/T readings' wrenches; motor_w: its C motors'
        self._wt = tuple(self.work)
        self._s3 = np.empty((FT_ROWS, 3))
        self._no_qdd = np.zeros(sub.nv)
        self._all = np.ones(len(sub.cuts), dtype=np.bool_)
        self._enc = sub.encoders
        n = len(self.children)
        self._children = ChildPasses(np.array([self.attach[c] for c in self.children], dtype=np.int64).reshape(n),
                                     np.zeros((n, 6, 6)), np.zeros((n, 6)), np.zeros((n, 6)))
        self.q = self.v = None
        self.qdd_cmd = 0.0
        self.set_failed(failed_motors)

    @classmethod
    def from_model(cls, model_nominal, joint, law="ft", failed_motors=(), ft_gains=None, pd_gains=None):
        """The core of `joint` from a whole (nominal) model: its slice, then the core."""
        sub = SubsystemModel.from_model(model_nominal, joint)
        return cls(sub, law, gains_row(law, topology(model_nominal).index(joint), ft_gains, pd_gains), failed_motors)

    def set_failed(self, failed):
        """The working C motors of its own cuts (names of failed motors; others are ignored)."""
        self.work.motor_w[:] = self.sub.motor_wrenches(failed)

    @property
    def motor_w(self):
        return self.work.motor_w

    # pass 1 ---------------------------------------------------------------------------------
    def measure(self, q, v, desired):
        """q, v: its own sensors' readings (the subsystem's reading layout: joint angles, its cuts'
        encoder angles, quaternions; the rates likewise); desired = (theta_d, theta_d', theta_d'')
        of its joint."""
        self.q = np.ascontiguousarray(q, dtype=np.float64)
        self.v = np.ascontiguousarray(v, dtype=np.float64)
        th_d, thd_d, thdd_d = desired
        self.x1 = self.q[0] - th_d          # its own joint is its first link's (revolute, first)
        self.x2 = self.v[0] - thd_d
        self.qdd_d = thdd_d

    def sense(self, ft):
        """ft (m, 6): the F/T readings of its own cuts (order of sub.cuts), taken at the encoder
        angles of this step's readings (measure). Pass 2 needs them, pass 1 does not."""
        if not len(self.sub.cuts):
            return
        ft_own_wrenches(self._kdt, np.ascontiguousarray(ft, dtype=np.float64), self.q[self._enc], self._all,
                        self.work.f_ext, self._s3)

    @property
    def wrenches(self):
        return self.work.f_ext

    def inbound(self, V_parent, V_t_parent):
        """Pass 1 at this joint; returns {child joint: (V, V_t)} of each child's attach link."""
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        inbound_entry(self._kdt, self.bodies, f(V_parent), f(V_t_parent), self.q, self.v, self._no_qdd, self._wt)
        V, V_t = self.work.V, self.work.V_t
        return {c: (V[b].copy(), V_t[b].copy()) for c, b in self.attach.items()}

    # pass 2 ---------------------------------------------------------------------------------
    def backward(self, child_msgs):
        """Pass 2: child_msgs {child joint: HybridOutbound}; returns this joint's HybridOutbound
        (new arrays: a message may keep them)."""
        missing = [c for c in self.children if c not in child_msgs]
        if missing:
            raise ValueError(f"subsystem {self.joint}: no pass-2 message from {', '.join(missing)}")
        ch = self._children
        for k, c in enumerate(self.children):
            m = child_msgs[c]
            ch.I_1[k], ch.F0[k], ch.F1[k] = m.I_1, m.F0, m.F1
        out = HybridOutbound(np.zeros((6, 6)), np.zeros(6), np.zeros(6))
        law = JointLaw(self.law == "pd", self.gains_row, float(self.x1), float(self.x2), float(self.qdd_d))
        self.qdd_cmd = backward_entry(self._kdt, self.bodies, self._wt, ch, law, self.active, out)
        return out

    # pass 3 ---------------------------------------------------------------------------------
    def forward(self, a0_parent, a1_parent):
        """Pass 3: returns ({child joint: (a0, a1)}, torque part) where the torque part is
        (u0, u1) (u = u0 + u_C u1) for a motor joint, or (u_C, 0) for the passive #12B."""
        a0, a1 = self.work.a0, self.work.a1
        a0[0], a1[0] = a0_parent, a1_parent
        r0, r1 = forward_entry(self._kdt, self.bodies, self._wt, self.qdd_cmd, self.active)
        out = {c: (a0[b].copy(), a1[b].copy()) for c, b in self.attach.items()}
        if not self.active:
            return out, ((self.qdd_cmd - r0) / r1, 0.0)
        return out, (r0, r1)


_ZERO6 = np.zeros(6)


# A joint process's entry points into the passes' kernels. numba unboxes a NamedTuple argument (a
# subsystem's KernelData, its PassWork) about twice as slowly as a plain tuple of the same arrays,
# and a joint process makes four of these calls a step: they take plain tuples and rebuild the
# named ones.

@njit(borrow=True)
def ft_own_wrenches(kdt, ft, angles, mask, out, s3):
    """out (n + 1, 6): the wrenches of a subsystem's own cut F/T readings on its own links (the
    constraint part, docs/control-design.md), at the C-motor encoder angles."""
    out[:, :] = 0.0
    ft_body_wrenches_kernel(KernelData(*kdt), ft, angles, mask, out, s3, bool(False))


@njit(borrow=True)
def inbound_entry(kdt, bodies, V_p, V_t_p, q, v, qdd_d, wt):
    subsystem_inbound(KernelData(*kdt), bodies, 0, V_p, V_t_p, _ZERO6, q, v, qdd_d, PassWork(*wt))


@njit(borrow=True)
def backward_entry(kdt, bodies, wt, ch, law, active, out):
    return subsystem_backward_with_children(KernelData(*kdt), bodies, PassWork(*wt), ch, law, active, out)


@njit(borrow=True)
def forward_entry(kdt, bodies, wt, qdd_cmd, active):
    return hybrid_forward_kernel(KernelData(*kdt), bodies, PassWork(*wt), qdd_cmd, active)


def cut_angles_of(model, q, data=None):
    """The cut joints' angles from the joint states by one kinematics pass (data: the model's
    Data, a new one when None)."""
    ws = (Data(model) if data is None else data).ws
    out = np.zeros(model.nc)
    cut_angles_from_q(model.kd, np.ascontiguousarray(q, dtype=np.float64), ws, out)
    return out


@njit(borrow=True)
def cut_angles_from_q(kd, q, ws, out):
    forward_kinematics(kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    cut_angles_kernel(kd, ws.R, out, ws.s3)


class BusRootCore:
    """The bus node's share: the bus twist for pass 1, the root of pass 2, the start of pass 3.
    It holds the bus's own parameters only (SubsystemModel of the bus)."""

    def __init__(self, bus: SubsystemModel):
        if not isinstance(bus, SubsystemModel) or bus.joint != BUS:
            raise TypeError("BusRootCore takes the bus's SubsystemModel (SubsystemModel.from_model(model, 'bus'))")
        self.bus = bus
        self.root = BusRoot(bus.kernel_data().I_body[1])

    @staticmethod
    def twist(bus_v):
        """The bus's measured twist [omega; v] (bus frame) from its navigation state
        [v_b; omega_b], and its V_t (zero at the root)."""
        return np.concatenate([bus_v[3:6], bus_v[0:3]]), np.zeros(6)

    def accelerations(self, bus_v, u_b, msg_from_1: HybridOutbound):
        return self.root.accelerations(self.twist(bus_v)[0], np.asarray(u_b, dtype=float), [msg_from_1])


def warm_up_core(core):
    """Run a joint core's kernels once on made-up readings (JIT compile or cache load), so that
    its node does not declare itself ready and then stall the first control step."""
    sub = core.sub
    q = np.zeros(sub.nq)
    for k in range(len(sub.spherical)):
        q[len(sub.revolute) + len(sub.cuts) + 4 * k] = 1.0           # identity quaternions
    core.measure(q, np.zeros(sub.nv), (0.0, 0.0, 0.0))
    core.sense(np.zeros((len(sub.cuts), 6)))
    core.inbound(np.zeros(6), np.zeros(6))
    eye = np.eye(6)
    core.backward({c: HybridOutbound(eye.copy(), np.zeros(6), np.zeros(6)) for c in core.children})
    core.forward(np.zeros(6), np.zeros(6))
