"""``rft-paper``, ``rpd-paper`` and ``rpd-paper-rd``: the paper's recursive controllers as
printed, Eq. (25), (28), (31)-(43) (law 40) and (50), on the whole model's kinematics
(docs/control-design.md: they diverge on the free-floating bus).

Eq. (40): u = I_q0 (q_d'' + alpha_z' - x1 - K_z1 sig(z2)^nu - K_z2 sgn(z2)) + F_Tx + q_d''^rd.
Eq. (50): u = F_Tx - K_P x1 - K_D x2 + q_d''. Its last term is an acceleration added to a torque;
two readings of it, both run:
- ``rpd-paper``: the units force a factor, the nominal inertia: + I_q0 q_d'' (the feed-forward
  of the desired acceleration);
- ``rpd-paper-rd``: the superscript rd was lost: + q_d''^rd, Eq. (28)'s coupling term, as in
  Eq. (40).
"""
from __future__ import annotations

import numpy as np

from sprbm_sim.topology import topology

from ..interface import Controller, independent_errors
from ..laws import FiniteTimeGains, PDGains, finite_time_acceleration
from ..paper_recursion import Inbound, Subsystem
from ..recursion import FT_ROWS, ft_body_wrenches_kernel
from ..registry import register


class RecursiveController(Controller):
    """RFT (law "ft", Eq. (40)) or RPD (law "pd" or "pd-rd", Eq. (50)) over the five subsystems, on the whole
    model's kinematics and the F/T readings: offline only (the graph's centralized node reads the
    ground truth, which has no F/T reading)."""

    reads = frozenset({"state", "ft"})       # the whole model's kinematics and every cut's F/T reading: offline
    allocation = "measured"
    law = "ft"

    def __init__(self, model_nominal, law=None, ft_gains=None, pd_gains=None, failed_motors=()):
        super().__init__(model_nominal, failed_motors)
        law = law or type(self).law
        if law not in ("ft", "pd", "pd-rd"):
            raise ValueError(f"law {law!r}: one of ft (Eq. (40)), pd, pd-rd (Eq. 50's two readings)")
        self.law = law
        self.terms = {}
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
        """The law of joint idx as a function of the recursion's (I_q0, F_Tx, q_rd); each call
        is kept in self.terms[idx] = (I_q0, F_Tx, q_rd, u) for inspection."""
        if self.law == "ft":
            a_cmd = finite_time_acceleration(x1, x2, qdd_d, self.ftg, idx)
            law = lambda I_q0, F_Tx, q_rd: I_q0 * a_cmd + F_Tx + q_rd                # Eq. (40)
        else:
            KP, KD = self.pdg.K_P[idx], self.pdg.K_D[idx]
            if self.law == "pd":        # Eq. (50), + I_q0 q_d'' (the units' reading)
                law = lambda I_q0, F_Tx, q_rd: F_Tx - KP * x1 - KD * x2 + I_q0 * qdd_d
            else:                       # Eq. (50), + q_d''^rd (the lost superscript's reading)
                law = lambda I_q0, F_Tx, q_rd: F_Tx - KP * x1 - KD * x2 + q_rd

        def keep(I_q0, F_Tx, q_rd):
            u = law(I_q0, F_Tx, q_rd)
            self.terms[idx] = (I_q0, F_Tx, q_rd, u)
            return u
        return keep

    def step(self, inp, out):
        m = self.model
        x1, x2, qdd_d = independent_errors(m, inp)
        # the bus (root): measured twist, V_t = 0, desired acceleration from the bus trajectory
        Vb = np.concatenate([inp.v[3:6], inp.v[0:3]])
        Vd0b = np.concatenate([inp.des_a[3:6], inp.des_a[0:3]])
        msgs = {None: Inbound(Vb, np.zeros(6), Vd0b)}
        for j in self.inbound_order:                                     # root -> end
            s, ps = self.subs[j], self.parent_sub[j]
            msg = msgs[None] if ps is None else self.subs[ps].message_for(s.parent_body)
            s.inbound(inp.q, inp.v, inp.des_a, msg)
        W = np.zeros((m.nb, 6))
        ft_body_wrenches_kernel(m.kd, np.ascontiguousarray(inp.ft, dtype=np.float64),
                                np.ascontiguousarray(inp.cut_angles, dtype=np.float64), np.ones(m.nc, dtype=np.bool_), W,
                                np.empty((FT_ROWS, 3)), False)
        wrenches = {int(b): W[b] for b in set(m.cut_a.tolist()) | set(m.cut_b.tolist())}
        back, u = {}, {}
        for j in self.outbound_order:                                    # end -> root
            s = self.subs[j]
            i = self.joints.index(j)
            children = [(self.subs[c].parent_body, back[c]) for c in self.children[j]]
            u[j], back[j] = s.outbound(wrenches, children, self.joint_law(i, x1[i], x2[i], qdd_d[i]))
        out.u_I[:] = [u[j] for j in self.joints]


@register("rft-paper")
class PaperRFT(RecursiveController):
    family, variant = "RFT", "printed"
    reading = ("Eq. (25): the child's term is its articulated inertia I_1 (printed I_o), projected from the "
               "left (Gamma_q I_1); Eq. (43)'s f_ds replaces |x1| inside the derivative of sig(x1)^nu only; "
               "the bus (the root) follows its desired acceleration, the F/T readings' constraint part on "
               "the cut bodies (Eq. (17)); u_12B at #12B, allocated by Eq. (5)")
    law = "ft"


@register("rpd-paper")
class PaperRPD(RecursiveController):
    family, variant = "RPD", "printed"
    reading = ("Eq. (50)'s + q_d'' (an acceleration in a torque) times the nominal inertia I_q0, which the "
               "units force; the recursion as rft-paper's")
    law = "pd"


@register("rpd-paper-rd")
class PaperRPDrd(RecursiveController):
    family, variant = "RPD", "alternative"
    reading = "Eq. (50)'s + q_d'' read as q_d''^rd (the superscript lost), Eq. (28)'s coupling term as in Eq. (40)"
    law = "pd-rd"
