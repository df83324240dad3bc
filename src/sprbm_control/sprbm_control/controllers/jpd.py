"""``jpd``: a joint-space PD with model feed-forward, the worked example of docs/controllers.md
(a controller added in this one file: the registry finds it, the runner, sprbm-experiment and
the node graph run it).

u_I = M_theta10 (q_d'' - K_P x1 - K_D x2) + M_theta10,Ib q_b,d'' + F_t,theta1: the error dynamics
of Eq. (46) made linear and decoupled, x1'' = -K_P x1 - K_D x2, by the nominal reduced model at
the measured state; in orbit there is no gravity term to feed forward. Centralized: it needs the
whole state (graph "centralized": one node reads the ground truth).
"""
from __future__ import annotations

import numpy as np

from ..interface import Controller, independent_errors
from ..reduced import ReducedModel
from ..registry import register


@register("jpd")
class JointPD(Controller):
    graph = "centralized"

    def __init__(self, model_nominal, failed_motors=(), K_P=100.0, K_D=20.0):
        super().__init__(model_nominal, failed_motors)
        n = len(model_nominal.independent_v) - 6
        self.K_P = np.broadcast_to(np.asarray(K_P, dtype=float), (n,)).copy()      # 1/s^2
        self.K_D = np.broadcast_to(np.asarray(K_D, dtype=float), (n,)).copy()      # 1/s
        self.red = ReducedModel(model_nominal)

    def update(self, meas, des, u_b=None):
        x1, x2, qdd_d = independent_errors(self.model, meas, des)
        Mr, F, _ = self.red.terms(meas.q, meas.v)
        a = qdd_d - self.K_P * x1 - self.K_D * x2
        return Mr[6:, 6:] @ a + Mr[6:, :6] @ des.a[:6] + F[6:]
