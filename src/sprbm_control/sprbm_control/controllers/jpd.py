"""``jpd``: a joint-space PD with model feed-forward, the worked example of docs/controllers.md
(a controller added in this one file: the registry finds it, the runner, sprbm-experiment and
the node graph run it).

u_I = M_theta10 (q_d'' - K_P x1 - K_D x2) + M_theta10,Ib q_b,d'' + F_t,theta1: the error dynamics
of Eq. (46) made linear and decoupled, x1'' = -K_P x1 - K_D x2, by the nominal reduced model at
the measured state; in orbit there is no gravity term to feed forward. Centralized: it needs the
whole state (it reads "state": in the graph one node, the centralized one, reads the ground truth).
"""
from __future__ import annotations

import numpy as np

from ..interface import Controller, independent_errors
from ..reduced import ReducedModel
from ..registry import register


@register("jpd")
class JointPD(Controller):
    reads = frozenset({"state"})        # the whole state: it runs in the graph's centralized node
    allocation = "measured"             # Eq. (5) at the measured state

    def __init__(self, model_nominal, failed_motors=(), K_P=100.0, K_D=20.0):
        super().__init__(model_nominal, failed_motors)
        n = len(model_nominal.independent_v) - 6
        self.K_P = np.broadcast_to(np.asarray(K_P, dtype=float), (n,)).copy()      # 1/s^2
        self.K_D = np.broadcast_to(np.asarray(K_D, dtype=float), (n,)).copy()      # 1/s
        self.red = ReducedModel(model_nominal)

    def step(self, inp, out):
        x1, x2, qdd_d = independent_errors(self.model, inp)
        Mr, F, _ = self.red.terms(inp.q, inp.v)
        a = qdd_d - self.K_P * x1 - self.K_D * x2
        out.u_I[:] = Mr[6:, 6:] @ a + Mr[6:, :6] @ inp.des_a[:6] + F[6:]
