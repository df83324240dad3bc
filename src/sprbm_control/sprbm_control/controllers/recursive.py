"""``rft`` and ``rpd``: the recursive controllers with the bus as the root of the recursion and
the C motors where they act (docs/control-design.md), on the subsystems' own data (docs/decentralized.md)."""
from __future__ import annotations

import numpy as np

from sprbm_sim.subsystem import SubsystemModel, stack
from sprbm_sim.topology import topology

from ..interface import Controller, Desired, Measurement
from ..bus_rooted import fused_bus_rooted_kernel, fused_workspace
from ..registry import register


class BusRootedRecursiveController(Controller):
    """The stable recursive controllers ``rft`` and ``rpd`` (docs/control-design.md): the same
    subsystems, laws and communicated quantities as the paper's, with the bus as the root
    subsystem and the C motors where they act. Built from the five subsystems' own models
    (SubsystemModel, what the joint processes hold), fed their own sensors' readings; fused: the
    five stacked in one compiled call (bus_rooted.fused_bus_rooted_kernel), else the per-process
    cores of distributed.py in the graph's order. Returns u_I (the equivalent independent-joint
    torques, G_IM u_M) and sets ``motor_torques`` (u_M): u_C is common to the working C motors."""

    graph = "recursive"
    returns_motor_torques = True
    compiled_kind = "recursive"

    law = "ft"

    def __init__(self, model_nominal, law=None, failed_motors=(), ft_gains=None, pd_gains=None, fused=True):
        from ..distributed import BusRootCore, JointCore, gains_row
        super().__init__(model_nominal, failed_motors)
        m = model_nominal
        self.law = law = law or type(self).law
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
        from ..distributed import alive_cut_mask
        self.failed, self.alive_cuts = alive_cut_mask(self.model, failed)
        for c in self.cores.values():
            c.set_failed(self.failed)
        # the stacked wrenches per unit u_C: each subsystem's own, one after the other
        self.motor_w = np.ascontiguousarray(np.concatenate([self.cores[j].motor_w for j in self.joints]))

    def update(self, meas: Measurement, des: Desired, u_b=None):
        from ..allocation import G_IM
        from ..distributed import combine_torques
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


_BUS_ROOTED = (
    ("the bus is the root subsystem: each joint held to its commanded acceleration in the end->root pass "
     "(hybrid dynamics), the bus's I_1b V_b' = u_b - F_TXb with this step's u_b, a third root->end pass "
     "with the predicted accelerations, which replace the desired ones in q_d''^rd",
     "the printed scheme assumes the bus follows its desired motion; on the free bus the sampled loop "
     "through the F/T readings has gain above 1 and rft-paper diverges (docs/control-design.md)",
     "(21), (25), (28)"),
    ("#12B passive, the C motors' torque pairs on the cut bodies (u_C common to the working C motors)",
     "where the motors act in the hardware; the F/T readings then no longer feed the controller's own "
     "output back", "(5), (17)"),
)


@register("rft")
class RFT(BusRootedRecursiveController):
    """The bus-rooted recursion with the finite-time law, Eq. (40)."""

    law = "ft"
    family, variant = "RFT", "improved"
    changes = _BUS_ROOTED


@register("rpd")
class RPD(BusRootedRecursiveController):
    """The bus-rooted recursion with the PD law, Eq. (50)."""

    law = "pd"
    family, variant = "RPD", "improved"
    changes = _BUS_ROOTED + (
        ("u = F_Tx + q_d''^rd + I_q0 q_d'' - K_P x1 - K_D x2: both of Eq. (50)'s readings' terms",
         "the coupling term of the model (28) that the law must cancel, and the feed-forward the units call for",
         "(50)"),)
