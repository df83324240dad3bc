"""``cft``: the centralized finite-time controller, Eqs. (46)-(47)."""
from __future__ import annotations

import numpy as np

from sprbm_sim._jit import njit

from ..interface import Controller, Desired, Measurement, independent_errors
from ..laws import FiniteTimeGains, finite_time_acceleration
from ..reduced import ReducedModel
from ..registry import register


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


@register("cft")
class CentralizedController(Controller):
    """CFT, Eqs. (46)-(47): u = M_theta10 (commanded acceleration) + F_t,theta1; the bus is taken
    to follow its desired acceleration (its deviation is part of d_theta1)."""

    compiled_kind = "centralized"

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None):
        super().__init__(model_nominal, failed_motors)
        self.red = ReducedModel(model_nominal)
        self.g = ft_gains or FiniteTimeGains.paper()

    def update(self, meas: Measurement, des: Desired, u_b=None):
        x1, x2, qdd_d = independent_errors(self.model, meas, des)
        Mr, F, _ = self.red.terms(meas.q, meas.v)
        a_cmd = finite_time_acceleration(x1, x2, qdd_d, self.g)
        u = np.zeros(5)
        cft_kernel(Mr, F, a_cmd, np.ascontiguousarray(des.a[:6]), u)
        return u
