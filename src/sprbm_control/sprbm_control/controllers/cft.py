"""The centralized finite-time controller (CFT), Eqs. (46)-(47): as printed and the fair one.

Eq. (47): u = M_theta10 (q_d'' + alpha_z' - x1 - K_z1 sig(z2)^nu - K_z2 sgn(z2)) + F_t,theta1,
with alpha_z = -K_alpha sig(x1)^nu. M_theta10, F_t,theta1: the nominal model reduced to the
independent coordinates (reduced.py), Mr [q_b''; q_I''] + F = [u_b; u_I] (the bus's six
coordinates first). Three readings of how the bus enters, one kernel (cft_kernel's bus_mode):

- ``cft-paper`` (BUS_IGNORED, Eq. 47 as printed): M_theta10 is the joints' block Mr_II and
  F_t,theta1 the joints' rows F_I; the bus's acceleration is part of the disturbance d_theta1.
- ``cft-paper-free`` (BUS_FREE, the alternative reading of M_theta10): the joints' inertia of
  the free-floating robot with the bus unforced, Mr_II - Mr_Ib Mr_bb^-1 Mr_bI (and F reduced
  the same way), as if the bus were not controlled.
- ``cft`` (BUS_WRENCH, the fair one): the full free-floating reduced model with this step's bus
  wrench u_b, the information the bus-rooted ``rft`` has: the bus's recoil
  q_b'' = Mr_bb^-1 (u_b - F_b - Mr_bI a) is predicted and u = Mr_II a + Mr_Ib q_b'' + F_I, so the
  joints get their commanded acceleration a exactly on the nominal model. It also keeps Eq. (32)'s
  linear term in alpha_z (FiniteTimeGains.paper(), as RFT's Eq. 40 has it).
"""
from __future__ import annotations

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import cholesky_into, cholesky_solve_into

from ..interface import Controller, Desired, Measurement, independent_errors
from ..laws import FiniteTimeGains, finite_time_acceleration
from ..reduced import ReducedModel
from ..registry import register

BUS_IGNORED, BUS_FREE, BUS_WRENCH = 0, 1, 2
SCRATCH_SHAPE = (8, 6)          # cft_kernel's: the right-hand side, q_b'', Mr_bb's Cholesky factor


@njit(borrow=True)
def cft_kernel(Mr, F, a_cmd, u_b, bus_mode, out, S):
    """Eq. (47): out = the independent-joint torques that give the joints the commanded
    accelerations a_cmd on the reduced model (Mr, F), the bus entering by bus_mode (module
    docstring). S: scratch of SCRATCH_SHAPE."""
    n = out.shape[0]
    rhs, qdd_b, L = S[0], S[1], S[2:8]
    qdd_b[:] = 0.0
    if bus_mode != BUS_IGNORED:
        for r in range(6):          # Mr_bb q_b'' = u_b - F_b - Mr_bI a (u_b = 0: the bus unforced)
            acc = (u_b[r] if bus_mode == BUS_WRENCH else 0.0) - F[r]
            for k in range(n):
                acc -= Mr[r, 6 + k] * a_cmd[k]
            rhs[r] = acc
        cholesky_into(Mr[:6, :6], L)
        cholesky_solve_into(L, rhs, qdd_b)
    for i in range(n):
        acc = F[6 + i]
        for k in range(n):
            acc += Mr[6 + i, 6 + k] * a_cmd[k]
        for k in range(6):
            acc += Mr[6 + i, k] * qdd_b[k]
        out[i] = acc


class CentralizedController(Controller):
    """CFT (module docstring): the whole state and the nominal model in one place."""

    compiled_kind = "centralized"
    bus_mode = BUS_WRENCH
    needs_bus_wrench = True         # the graph's centralized node waits for this step's u_b

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None):
        super().__init__(model_nominal, failed_motors)
        self.red = ReducedModel(model_nominal)
        self.g = ft_gains or self.default_gains()
        self._S = np.zeros(SCRATCH_SHAPE)

    @staticmethod
    def default_gains():
        return FiniteTimeGains.paper()

    def update(self, meas: Measurement, des: Desired, u_b=None):
        if self.bus_mode == BUS_WRENCH and u_b is None:
            raise ValueError(f"{self.name}: needs this step's bus wrench u_b")
        x1, x2, qdd_d = independent_errors(self.model, meas, des)
        Mr, F, _ = self.red.terms(meas.q, meas.v)
        a_cmd = finite_time_acceleration(x1, x2, qdd_d, self.g)
        u = np.zeros(5)
        ub = np.zeros(6) if u_b is None else np.ascontiguousarray(u_b, dtype=np.float64)
        cft_kernel(Mr, F, a_cmd, ub, self.bus_mode, u, self._S)
        return u


@register("cft")
class FairCFT(CentralizedController):
    """``cft``: Eq. (47) on the full free-floating reduced model with this step's u_b, Eq. (32)'s
    alpha_z (the same information and virtual control as ``rft``)."""

    family, variant = "CFT", "improved"
    changes = (
        ("alpha_z = -K_a1 x1 - K_a2 sig(x1)^nu (Eq. 32's linear term kept, K_a1 = K_a2 = 15)",
         "the virtual control of Eq. (32), which the bounds (35)-(38) and RFT's Eq. (40) use", "(47)"),
        ("the bus enters through the full free-floating reduced model and this step's bus wrench u_b: "
         "u = Mr_II a + Mr_Ib q_b'' + F_I, q_b'' = Mr_bb^-1 (u_b - F_b - Mr_bI a)",
         "equal information: the decentralized rft knows u_b and the bus recoil; Eq. (47) leaves the bus "
         "acceleration in d_theta1", "(46)-(47)"),
    )


@register("cft-paper")
class PaperCFT(CentralizedController):
    """``cft-paper``: Eq. (47) as printed (M_theta10 = Mr_II, alpha_z = -K_alpha sig(x1)^nu)."""

    family, variant = "CFT", "printed"
    reading = ("nu_z in z2 read as nu_alpha (the only exponent defined); M_theta10, F_t,theta1: the joints' "
               "block and rows of the nominal reduced model at the measured state (the bus acceleration "
               "is part of d_theta1)")
    bus_mode = BUS_IGNORED
    needs_bus_wrench = False

    @staticmethod
    def default_gains():
        return FiniteTimeGains.printed()


@register("cft-paper-free")
class PaperCFTFree(PaperCFT):
    """``cft-paper-free``: Eq. (47) with the alternative reading of M_theta10 (the free-floating
    robot's joint inertia with the bus unforced)."""

    variant = "alternative"
    reading = ("M_theta10 read as the free-floating robot's joint inertia with the bus unforced, "
               "Mr_II - Mr_Ib Mr_bb^-1 Mr_bI (F_t,theta1 reduced the same way)")
    bus_mode = BUS_FREE
