"""``rft`` and ``rpd``: the recursive controllers with the bus as the root of the recursion and
the C motors where they act (docs/control-design.md), on the subsystems' own data (docs/decentralized.md)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.subsystem import Stack, SubsystemModel, stack
from sprbm_sim.topology import BUS, topology

from ..bus_rooted import FusedWorkspace, fused_bus_rooted_kernel, fused_workspace
from ..interface import KernelController
from ..registry import register


class RecursionData(NamedTuple):
    """The bus-rooted recursion's compiled step data: the subsystems' own models stacked."""
    st: Stack
    law_pd: np.ndarray          # (nj,) Eq. (50) instead of Eq. (40)
    gains: np.ndarray           # (nj, 7) each joint's law row (distributed.gains_row)
    I_b: np.ndarray             # (6, 6) the bus's spatial inertia (the root)
    ws: FusedWorkspace          # its work.motor_w: the working C motors' wrenches per unit u_C


@njit(borrow=True, first_class=True)
def recursion_step(d, inp, out):
    """The bus-rooted recursion's control step (the fused passes): out.parts from the subsystems'
    readings, each joint's desired motion and this step's bus wrench."""
    fused_bus_rooted_kernel(d.st, d.law_pd, d.gains, inp.readings, inp.joints, inp.u_b, d.I_b, d.ws, out.parts)


class BusRootedRecursiveController(KernelController):
    """The stable recursive controllers ``rft`` and ``rpd`` (docs/control-design.md): the same
    subsystems, laws and communicated quantities as the paper's, with the bus as the root
    subsystem and the C motors where they act. Built from the subsystems' own models
    (SubsystemModel, what the joint processes hold), fed their own sensors' readings; fused: the
    subsystems stacked in one compiled call (bus_rooted.fused_bus_rooted_kernel), else the
    per-process cores of distributed.py in the graph's order. Its step writes each joint's
    torque parts (u0, u1) (the passive joint's: (u_C, 0)); the allocation combines them (u_C
    common to the working C motors)."""

    reads = frozenset({"readings", "bus_wrench"})
    allocation = "recursion"
    kernel = recursion_step
    law = "ft"

    def __init__(self, model_nominal, law=None, failed_motors=(), ft_gains=None, pd_gains=None, fused=True):
        from ..allocation import alive_cut_mask
        from ..distributed import BusRootCore, JointCore, gains_row
        super().__init__(model_nominal, failed_motors)
        m = model_nominal
        self.law = law = law or type(self).law
        self.fused = fused
        self.joints = topology(m).joints
        self.failed = alive_cut_mask(m, failed_motors)[0]
        self.subsystems = [SubsystemModel.from_model(m, j) for j in self.joints]
        gains = np.array([gains_row(law, i, ft_gains, pd_gains) for i in range(len(self.joints))])
        self.cores = {j: JointCore(sub, law, gains[i], self.failed) for i, (j, sub) in
                      enumerate(zip(self.joints, self.subsystems))}
        self.root = BusRootCore(SubsystemModel.from_model(m, BUS))
        st = stack(self.subsystems)
        # the stacked wrenches per unit u_C: each subsystem's own, one after the other
        motor_w = np.concatenate([self.cores[j].motor_w for j in self.joints])
        self.data = RecursionData(st, np.array([law == "pd"] * len(self.joints)), gains, self.root.root.I_b,
                                  fused_workspace(st, motor_w))
        self.order = [self.joints[s] for s in st.order]
        self._layout = None

    def set_failed(self, failed):
        """The working C motors (names of failed motors) of every core and of the stacked data."""
        from ..allocation import alive_cut_mask
        self.failed = alive_cut_mask(self.model, failed)[0]
        for c in self.cores.values():
            c.set_failed(self.failed)
        self.data.ws.work.motor_w[:] = np.concatenate([self.cores[j].motor_w for j in self.joints])

    def step(self, inp, out):
        if self.fused:
            super().step(inp, out)
        else:
            self._step_cores(inp, out)

    def compiled(self):
        return super().compiled() if self.fused else None

    def _step_cores(self, inp, out):
        """The graph's orchestration in one process: the cores' three passes in order."""
        if self._layout is None:
            from sprbm_sim.sensors import SensorLayout
            self._layout = SensorLayout(self.model, self.subsystems)
        lay, r = self._layout, inp.readings
        x_in = {}
        for j in self.order:                                             # pass 1, root -> end
            core, s = self.cores[j], self.joints.index(j)
            q, v, ft = lay.slice(r, s)
            core.measure(q, v, inp.joints[s])
            core.sense(ft)
            V, V_t = self.root.twist(r.bus_v) if core.parent is None else x_in[j]
            x_in.update(core.inbound(V, V_t))
        back = {}
        for j in reversed(self.order):                                   # pass 2, end -> root
            back[j] = self.cores[j].backward(back)
        roots = [j for j in self.joints if self.cores[j].parent is None]
        fwd = {j: self.root.accelerations(r.bus_v, inp.u_b, back[j]) for j in roots}
        for j in self.order:                                             # pass 3, root -> end
            msgs, part = self.cores[j].forward(*fwd[j])
            out.parts[self.joints.index(j)] = part
            fwd.update(msgs)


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
