"""The joint-space controllers of Sections IV-V on the five independent joints
(theta_1, theta_11, theta_21, theta_31, theta_12B):

- ``rft``: recursive decentralized finite-time control, Eqs. (31)-(43), law (40);
- ``rpd``: recursive decentralized PD, Eq. (50);
- ``cft``: centralized finite-time, Eqs. (46)-(47);
- ``dft``, ``dft-coupled``: decentralized finite-time, Eqs. (48)-(49) (dft.py).

Each takes a Measurement and the desired motion, and returns u_I (5). The decentralized ones
read only the subsystems' own sensors (Measurement.readings); the centralized CFT reads the
whole state. The recursive ones run the five subsystems' own data in the order of the passes,
exactly as the node graph runs them across processes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.plant import reduced_terms_kernel
from sprbm_sim.sensors import SensorReadings
from sprbm_sim.subsystem import SubsystemModel, stack
from sprbm_sim.topology import topology

from .laws import FiniteTimeGains, PDGains, finite_time_acceleration
from .recursion import Inbound, Subsystem, ft_body_wrenches_kernel, fused_bus_rooted_kernel, fused_workspace


@dataclass
class Measurement:
    """What the controllers get at a control step (Section II-B). `readings`: every subsystem's
    own sensors and the bus's navigation state (sprbm_sim.sensors), what the decentralized
    controllers read. q, v, ft, cut_angles: the whole state and the F/T readings at C1-C3
    ([moment; force], side a's cut frame), what a centralized controller (and the paper's
    recursion, which runs the whole model's kinematics) reads."""
    k: int
    t: float
    q: np.ndarray          # (29,)
    v: np.ndarray          # (25,)
    ft: np.ndarray         # (3, 6)
    cut_angles: np.ndarray = None   # (3,) C1-C3 encoder angles (from q by kinematics when None)
    independent_forces: object = None  # u_M -> u_I (Eq. 5) at this state, for reporting u_I
    readings: SensorReadings = None


@dataclass
class Desired:
    q: np.ndarray          # (29,) desired configuration (closed)
    v: np.ndarray          # (25,)
    a: np.ndarray          # (25,) desired accelerations; bus entries: the bus's desired q_b'
    joints: np.ndarray = None   # (5, 3) each independent joint's (theta_d, theta_d', theta_d'')


def independent_errors(model, meas, des):
    """x1 = theta_I - theta_d,I, x2 = q_I - q_d,I (Section III-C), in the subsystems' order."""
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    return meas.q[iq] - des.q[iq], meas.v[iv] - des.v[iv], des.a[iv]


class RecursiveController:
    """RFT (law "ft", Eq. 40) or RPD (law "pd", Eq. 50) over the five subsystems."""

    def __init__(self, model_nominal, law="ft", ft_gains=None, pd_gains=None):
        self.model = model_nominal
        self.law = law
        self.ftg = ft_gains or FiniteTimeGains.paper()
        self.pdg = pd_gains or PDGains.paper()
        self.joints = joints = topology(model_nominal).joints
        self.subs = {j: Subsystem(model_nominal, j) for j in joints}
        owner = {}
        for j, s in self.subs.items():
            for b in s.bodies:
                owner[int(b)] = j
        self.owner = owner
        self.parent_sub = {j: owner.get(s.parent_body) for j, s in self.subs.items()}   # None: the bus
        self.children = {j: [c for c in joints if self.parent_sub[c] == j] for j in joints}
        self.inbound_order = list(joints)                 # #1 first, #12B after #11
        self.inbound_order.sort(key=lambda j: self._depth(j))
        self.outbound_order = list(reversed(self.inbound_order))

    def _depth(self, j):
        d = 0
        while self.parent_sub[j] is not None:
            j = self.parent_sub[j]
            d += 1
        return d

    def joint_law(self, idx, x1, x2, qdd_d):
        g = self.ftg
        if self.law == "ft":
            a_cmd = finite_time_acceleration(x1, x2, qdd_d, g, idx)
            return lambda I_q0, F_Tx, q_rd: I_q0 * a_cmd + F_Tx + q_rd               # Eq. (40)
        KP, KD = self.pdg.K_P[idx], self.pdg.K_D[idx]
        # Eq. (50), "+ q_d" read as the feedforward acceleration scaled by the nominal inertia
        return lambda I_q0, F_Tx, q_rd: F_Tx + q_rd + I_q0 * qdd_d - KP * x1 - KD * x2

    def update(self, meas: Measurement, des: Desired, u_b=None):
        m = self.model
        x1, x2, qdd_d = independent_errors(m, meas, des)
        # the bus (root): measured twist, V_t = 0, desired acceleration from the bus trajectory
        Vb = np.concatenate([meas.v[3:6], meas.v[0:3]])
        Vd0b = np.concatenate([des.a[3:6], des.a[0:3]])
        msgs = {None: Inbound(Vb, np.zeros(6), Vd0b)}
        for j in self.inbound_order:                                     # root -> end
            s, ps = self.subs[j], self.parent_sub[j]
            msg = msgs[None] if ps is None else self.subs[ps].message_for(s.parent_body)
            s.inbound(meas.q, meas.v, des.a, msg)
        from .distributed import cut_angles_of
        cut_angles = cut_angles_of(m, meas.q) if meas.cut_angles is None else meas.cut_angles
        W = np.zeros((m.nb, 6))
        ft_body_wrenches_kernel(m.kd, np.ascontiguousarray(meas.ft, dtype=np.float64),
                                np.ascontiguousarray(cut_angles, dtype=np.float64), np.ones(m.nc, dtype=np.bool_), W,
                                np.empty((10, 3)))
        wrenches = {int(b): W[b] for b in set(m.cut_a.tolist()) | set(m.cut_b.tolist())}
        out, u = {}, {}
        for j in self.outbound_order:                                    # end -> root
            s = self.subs[j]
            i = self.joints.index(j)
            children = [(self.subs[c].parent_body, out[c]) for c in self.children[j]]
            u[j], out[j] = s.outbound(wrenches, children, self.joint_law(i, x1[i], x2[i], qdd_d[i]))
        return np.array([u[j] for j in self.joints])


class ReducedModel:
    """M_theta10 and F_t,theta1 of Eq. (46): the closed-loop system's dynamics in the independent
    coordinates, from the nominal model: G^T M G, G^T (F_t + M c) (one compiled call)."""

    def __init__(self, model_nominal):
        from sprbm_sim.kinematics import support_matrix
        from sprbm_sim.plant import make_data
        self.model = model_nominal
        self.data = make_data(model_nominal)
        self.support = support_matrix(model_nominal)

    def terms(self, q, v):
        from sprbm_sim.plant import ST_OK
        m, d = self.model, self.data
        st = reduced_terms_kernel(m.kd, self.support, m.independent_v, m.dependent_v,
                                  np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64), d)
        if st != ST_OK:
            raise ValueError(f"the nominal model's reduced dynamics failed at this state (status {st})")
        return d.Mr.copy(), d.F.copy(), d.G.copy()


@njit(borrow=True)
def cft_kernel(Mr, F, a_cmd, qdd_b, out):
    """Eq. (47): u = M_theta10 (commanded acceleration) + the bus's coupling + F_t,theta1."""
    n = out.shape[0]
    for i in range(n):
        acc = F[6 + i]
        for k in range(n):
            acc += Mr[6 + i, 6 + k] * a_cmd[k]
        for k in range(6):
            acc += Mr[6 + i, k] * qdd_b[k]
        out[i] = acc


class CentralizedController:
    """CFT, Eqs. (46)-(47): u = M_theta10 (commanded acceleration) + F_t,theta1; the bus is taken
    to follow its desired acceleration (its deviation is part of d_theta1)."""

    def __init__(self, model_nominal, ft_gains=None):
        self.model = model_nominal
        self.red = ReducedModel(model_nominal)
        self.g = ft_gains or FiniteTimeGains.paper()

    def update(self, meas: Measurement, des: Desired, u_b=None):
        x1, x2, qdd_d = independent_errors(self.model, meas, des)
        Mr, F, _ = self.red.terms(meas.q, meas.v)
        a_cmd = finite_time_acceleration(x1, x2, qdd_d, self.g)
        u = np.zeros(5)
        cft_kernel(Mr, F, a_cmd, np.ascontiguousarray(des.a[:6]), u)
        return u


class BusRootedRecursiveController:
    """The stable recursive controllers ``rft`` and ``rpd`` (docs/control-design.md): the same
    subsystems, laws and communicated quantities as the paper's, with the bus as the root
    subsystem and the C motors where they act. Built from the five subsystems' own models
    (SubsystemModel, what the joint processes hold), fed their own sensors' readings; fused: the
    five stacked in one compiled call (recursion.fused_bus_rooted_kernel), else the per-process
    cores of distributed.py in the graph's order. Returns u_I (the equivalent independent-joint
    torques, G_IM u_M) and sets ``motor_torques`` (u_M): u_C is common to the working C motors."""

    returns_motor_torques = True

    def __init__(self, model_nominal, law="ft", failed_motors=(), ft_gains=None, pd_gains=None, fused=True):
        from .distributed import BusRootCore, JointCore, gains_row
        m = self.model = model_nominal
        self.law = law
        self.fused = fused
        self.joints = topology(m).joints
        self.subsystems = [SubsystemModel.from_model(m, j) for j in self.joints]
        self.gains = np.array([gains_row(law, i, ft_gains, pd_gains) for i in range(len(self.joints))])
        self.cores = {j: JointCore(sub, law, self.gains[i], failed_motors) for i, (j, sub) in
                      enumerate(zip(self.joints, self.subsystems))}
        self.root = BusRootCore(SubsystemModel.from_model(m, "bus"))
        self.stack = stack(self.subsystems)
        self.law_pd = np.array([law == "pd"] * len(self.joints))
        self.workspace = fused_workspace(self.stack)
        self.parts = np.zeros((len(self.joints), 2))
        self.order = [self.joints[s] for s in self.stack.order]
        self.set_failed(failed_motors)

    def set_failed(self, failed):
        from .distributed import alive_cut_mask
        self.failed, self.alive_cuts = alive_cut_mask(self.model, failed)
        for c in self.cores.values():
            c.set_failed(self.failed)
        # the stacked wrenches per unit u_C: each subsystem's own, one after the other
        self.motor_w = np.ascontiguousarray(np.concatenate([self.cores[j].motor_w for j in self.joints]))

    def update(self, meas: Measurement, des: Desired, u_b=None):
        from .allocation import G_IM
        from .distributed import combine_torques
        m = self.model
        if u_b is None:
            raise ValueError("the bus-rooted recursion needs the bus wrench u_b of this step")
        if meas.readings is None or des.joints is None:
            raise ValueError("the bus-rooted recursion reads the subsystems' sensors (Measurement.readings) "
                             "and each joint's desired motion (Desired.joints)")
        parts = self._update_fused(meas, des, u_b) if self.fused else self._update_cores(meas, des, u_b)
        self.motor_torques = combine_torques(m, parts, self.failed)
        if meas.independent_forces is not None:        # the runner's cheap G_IM (plant workspace)
            return meas.independent_forces(self.motor_torques)
        return G_IM(m, meas.q) @ self.motor_torques

    def _update_fused(self, meas, des, u_b):
        fused_bus_rooted_kernel(self.stack, self.law_pd, self.gains, meas.readings,
                                np.ascontiguousarray(des.joints, dtype=np.float64), self.motor_w,
                                np.ascontiguousarray(u_b, dtype=np.float64), self.root.root.I_b, self.workspace,
                                self.parts)
        return {j: (self.parts[i, 0], self.parts[i, 1]) for i, j in enumerate(self.joints)}

    def _update_cores(self, meas, des, u_b):
        from sprbm_sim.sensors import SensorLayout
        lay = getattr(self, "_layout", None) or SensorLayout(self.model, self.subsystems)
        self._layout = lay
        r = meas.readings
        x_in = {}
        for j in self.order:                                             # pass 1, root -> end
            core, s = self.cores[j], self.joints.index(j)
            q, v, ft = lay.slice(r, s)
            core.measure(q, v, des.joints[s])
            core.sense(ft)
            V, V_t = self.root.twist(r.bus_v) if core.parent is None else x_in[j]
            x_in.update(core.inbound(V, V_t))
        back = {}
        for j in reversed(self.order):                                   # pass 2, end -> root
            back[j] = self.cores[j].backward(back)
        roots = [j for j in self.joints if self.cores[j].parent is None]
        fwd = {j: self.root.accelerations(r.bus_v, u_b, back[j]) for j in roots}
        parts = {}
        for j in self.order:                                             # pass 3, root -> end
            msgs, parts[j] = self.cores[j].forward(*fwd[j])
            fwd.update(msgs)
        return parts
