"""The joint-space controllers of Sections IV-V on the five independent joints
(theta_1, theta_11, theta_21, theta_31, theta_12B):

- ``rft``: recursive decentralized finite-time control, Eqs. (31)-(43), law (40);
- ``rpd``: recursive decentralized PD, Eq. (50);
- ``cft``: centralized finite-time, Eqs. (46)-(47);
- ``dft``: decentralized finite-time, Eqs. (48)-(49).

Each takes a Measurement (the measured joint states, the F/T readings at C1-C3, the bus state)
and the desired motion, and returns u_I (5). The recursive ones are five Subsystem objects run
in the order of the paper's two passes, exactly as the node graph runs them across processes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.plant import reduced_terms_kernel

from .laws import FiniteTimeGains, PDGains, finite_time_acceleration
from .recursion import SCRATCH_SHAPE, Inbound, Subsystem, ft_body_wrenches_kernel

JOINTS = ("1", "11", "21", "31", "12B")


@dataclass
class Measurement:
    """What the controllers get at a control step (Section II-B): joint states (measured at the
    driven joints, the others computed from them by kinematics), the six-axis F/T readings at
    C1-C3 ([moment; force], side a's cut frame), and the bus state."""
    k: int
    t: float
    q: np.ndarray          # (29,)
    v: np.ndarray          # (25,)
    ft: np.ndarray         # (3, 6)
    cut_angles: np.ndarray = None   # (3,) C1-C3 encoder angles (from q by kinematics when None)
    independent_forces: object = None  # u_M -> u_I (Eq. 5) at this state, for reporting u_I


@dataclass
class Desired:
    q: np.ndarray          # (29,) desired configuration (closed)
    v: np.ndarray          # (25,)
    a: np.ndarray          # (25,) desired accelerations; bus entries: the bus's desired q_b'


def independent_errors(model, meas, des):
    """x1 = theta_I - theta_d,I, x2 = q_I - q_d,I (Section III-C), order of JOINTS."""
    iq = [model.q_idx[model.body(j)] for j in JOINTS]
    iv = [model.v_idx[model.body(j)] for j in JOINTS]
    return meas.q[iq] - des.q[iq], meas.v[iv] - des.v[iv], des.a[iv]


class RecursiveController:
    """RFT (law "ft", Eq. 40) or RPD (law "pd", Eq. 50) over the five subsystems."""

    def __init__(self, model_nominal, law="ft", ft_gains=None, pd_gains=None):
        self.model = model_nominal
        self.law = law
        self.ftg = ft_gains or FiniteTimeGains.paper()
        self.pdg = pd_gains or PDGains.paper()
        self.subs = {j: Subsystem(model_nominal, j) for j in JOINTS}
        owner = {}
        for j, s in self.subs.items():
            for b in s.bodies:
                owner[int(b)] = j
        self.owner = owner
        self.parent_sub = {j: owner.get(s.parent_body) for j, s in self.subs.items()}   # None: the bus
        self.children = {j: [c for c in JOINTS if self.parent_sub[c] == j] for j in JOINTS}
        self.inbound_order = [j for j in JOINTS]          # #1 first, #12B after #11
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
            i = JOINTS.index(j)
            children = [(self.subs[c].parent_body, out[c]) for c in self.children[j]]
            u[j], out[j] = s.outbound(wrenches, children, self.joint_law(i, x1[i], x2[i], qdd_d[i]))
        self.root_message = out["1"]
        return np.array([u[j] for j in JOINTS])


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


@njit
def dft_kernel(kd, support, ind, dep, q, v, d, a_cmd, out):
    """Eq. (49): u_i = M_theta10,ii (commanded acceleration)_i + F*_t,theta1,i, where F*_i is
    F_t,theta1's i-th entry at the speeds of joint i alone (v = G e_i q_i). Returns a status."""
    st = reduced_terms_kernel(kd, support, ind, dep, q, v, d)
    if st != 0:
        return st
    n = out.shape[0]
    M_ii = np.empty(n)
    for i in range(n):
        M_ii[i] = d.Mr[6 + i, 6 + i]
    G = d.G.copy()
    v_i = np.empty(v.shape[0])
    for i in range(n):
        qi = v[ind[6 + i]]
        for r in range(v.shape[0]):
            v_i[r] = G[r, 6 + i] * qi
        st = reduced_terms_kernel(kd, support, ind, dep, q, v_i, d)
        if st != 0:
            return st
        out[i] = M_ii[i] * a_cmd[i] + d.F[6 + i]
    return 0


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


class DecentralizedController:
    """DFT, Eqs. (48)-(49): each joint with its own diagonal inertia M_theta10,ii and its own
    nonlinear term F*_t,theta1,i (the part of F_t,theta1 due to its own speed alone); every
    coupling between joints is left to the disturbance d*."""

    def __init__(self, model_nominal, ft_gains=None):
        self.model = model_nominal
        self.red = ReducedModel(model_nominal)
        self.g = ft_gains or FiniteTimeGains.paper()

    def update(self, meas: Measurement, des: Desired, u_b=None):
        m, red = self.model, self.red
        x1, x2, qdd_d = independent_errors(m, meas, des)
        a_cmd = finite_time_acceleration(x1, x2, qdd_d, self.g)
        u = np.zeros(5)
        st = dft_kernel(m.kd, red.support, m.independent_v, m.dependent_v, np.ascontiguousarray(meas.q, dtype=float),
                        np.ascontiguousarray(meas.v, dtype=float), red.data, a_cmd, u)
        if st != 0:
            raise ValueError(f"the nominal model's reduced dynamics failed at this state (status {st})")
        return u


def fused_workspace(model, n_joints=len(JOINTS)):
    """fused_bus_rooted_kernel's workspace: the per-body arrays X, V, V_t, I_1, F0, F1, a0, a1,
    f_ext, then its scratch (the passes' S, two 6x6 and four 6-vector blocks of the bus root, the
    joints' x1, x2, q_d'', commanded q'', zero joint accelerations, 3-vectors) and the mask of
    every cut (each F/T sensor is read, whichever motors work)."""
    nb = model.nb
    arrays = tuple(np.zeros(s) for s in ((nb, 6, 6), (nb, 6), (nb, 6), (nb, 6, 6), (nb, 6), (nb, 6), (nb, 6), (nb, 6),
                                         (nb, 6), SCRATCH_SHAPE, (2, 6, 6), (4, 6), (4, n_joints), model.nv, (10, 3)))
    return arrays + (np.ones(model.nc, dtype=np.bool_),)


class BusRootedRecursiveController:
    """The stable recursive controllers ``rft`` and ``rpd`` (README, "Stable recursive
    controllers"): the same subsystems, laws and communicated quantities as the paper's, with the
    bus as the root subsystem and the C motors where they act. It runs the per-process cores of
    distributed.py in the graph's order. Returns u_I (the equivalent independent-joint torques,
    G_IM u_M) and sets ``motor_torques`` (u_M): u_C is common to the working C motors."""

    returns_motor_torques = True

    def __init__(self, model_nominal, law="ft", failed_motors=(), ft_gains=None, pd_gains=None, fused=True):
        from .distributed import BusRootCore, JointCore
        self.model = model_nominal
        self.law = law
        self.fused = fused
        self.cores = {j: JointCore(model_nominal, j, law, failed_motors, ft_gains, pd_gains) for j in JOINTS}
        self.root = BusRootCore(model_nominal)
        self.set_failed(failed_motors)
        order = []
        frontier = [j for j in JOINTS if self.cores[j].parent is None]
        while frontier:
            order += frontier
            frontier = [c for j in frontier for c in self.cores[j].children]
        self.inbound_order, self.outbound_order = order, list(reversed(order))
        self._fused_tables()

    def _fused_tables(self):
        """The subsystem layout as arrays for fused_bus_rooted_kernel (same cores, same order)."""
        m = self.model
        n = len(JOINTS)
        L = max(len(self.cores[j].sub.bodies) for j in JOINTS)
        self.f_bodies = np.zeros((n, L), dtype=np.int64)
        self.f_len = np.zeros(n, dtype=np.int64)
        for i, j in enumerate(JOINTS):
            b = self.cores[j].sub.bodies
            self.f_bodies[i, :len(b)] = b
            self.f_len[i] = len(b)
        self.f_order = np.array([JOINTS.index(j) for j in self.inbound_order], dtype=np.int64)
        self.f_parent = np.array([self.cores[j].sub.parent_body for j in JOINTS], dtype=np.int64)
        self.f_qi = np.array([self.cores[j].qi for j in JOINTS], dtype=np.int64)
        self.f_vi = np.array([self.cores[j].vi for j in JOINTS], dtype=np.int64)
        self.f_active = np.array([j != "12B" for j in JOINTS])
        self.f_pd = np.array([self.law == "pd"] * n)
        g, pdg = self.cores["1"].ftg, self.cores["1"].pdg
        self.f_gains = np.zeros((n, 7))
        for i in range(n):
            if self.law == "pd":
                self.f_gains[i, :2] = pdg.K_P[i], pdg.K_D[i]
            else:
                self.f_gains[i] = (g.K_a1[i], g.K_a2[i], g.nu, g.K_z1[i], g.K_z2[i], g.lam_sig, g.delta_sig)
        self.f_ws = fused_workspace(m)
        self.f_parts = np.zeros((n, 2))

    def set_failed(self, failed):
        from .distributed import alive_cut_mask
        self.failed, self.alive_cuts = alive_cut_mask(self.model, failed)
        for c in self.cores.values():
            c.set_failed(self.failed)

    def update(self, meas: Measurement, des: Desired, u_b=None):
        from .allocation import G_IM
        from .distributed import combine_torques
        m = self.model
        if u_b is None:
            raise ValueError("the bus-rooted recursion needs the bus wrench u_b of this step")
        if self.fused:
            parts = self._update_fused(meas, des, u_b)
        else:
            parts = self._update_cores(meas, des, u_b)
        self.motor_torques = combine_torques(m, parts, self.failed)
        if meas.independent_forces is not None:        # the runner's cheap G_IM (plant workspace)
            return meas.independent_forces(self.motor_torques)
        return G_IM(m, meas.q) @ self.motor_torques

    def _update_fused(self, meas, des, u_b):
        from .distributed import cut_angles_of
        from .recursion import fused_bus_rooted_kernel
        m = self.model
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        angles = cut_angles_of(m, meas.q) if meas.cut_angles is None else meas.cut_angles
        fused_bus_rooted_kernel(m.kd, self.f_bodies, self.f_len, self.f_order, self.f_parent, self.f_active,
                                self.f_qi, self.f_vi, self.f_pd, self.f_gains, f(meas.q), f(meas.v), f(meas.ft),
                                f(angles), f(des.q), f(des.v), f(des.a), self.cores["1"].motor_w, f(u_b),
                                m.I_body[0], *self.f_ws, self.f_parts)
        p = self.f_parts
        return {"1": (p[0, 0], p[0, 1]), "11": (p[1, 0], p[1, 1]), "21": (p[2, 0], p[2, 1]),
                "31": (p[3, 0], p[3, 1]), "12B": (p[4, 0], p[4, 1])}

    def _update_cores(self, meas, des, u_b):
        m = self.model
        x_in = {}
        for j in self.inbound_order:                                     # pass 1, root -> end
            core = self.cores[j]
            core.measure(meas.q, meas.v, (des.q[core.qi], des.v[core.vi], des.a[core.vi]))
            core.sense(meas.ft, meas.cut_angles)
            V, V_t = self.root.twist(meas.v) if core.parent is None else x_in[j]
            x_in.update(core.inbound(V, V_t))
        back = {}
        for j in self.outbound_order:                                    # pass 2, end -> root
            back[j] = self.cores[j].backward(back)
        root = next(j for j in JOINTS if self.cores[j].parent is None)
        fwd = {root: self.root.accelerations(meas.v, u_b, back[root])}
        parts = {}
        for j in self.inbound_order:                                     # pass 3, root -> end
            msgs, parts[j] = self.cores[j].forward(*fwd[j])
            fwd.update(msgs)
        self.beta = self.cores["12B"].beta
        return parts


CONTROLLERS = ("cft", "dft", "rpd", "rft", "rpd-paper", "rft-paper")


def make_controller(name, model_nominal, failed_motors=()):
    name = str(name).lower()
    if name == "rft":
        return BusRootedRecursiveController(model_nominal, "ft", failed_motors)
    if name == "rpd":
        return BusRootedRecursiveController(model_nominal, "pd", failed_motors)
    if name == "rft-paper":
        return RecursiveController(model_nominal, "ft")
    if name == "rpd-paper":
        return RecursiveController(model_nominal, "pd")
    if name == "cft":
        return CentralizedController(model_nominal)
    if name == "dft":
        return DecentralizedController(model_nominal)
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
