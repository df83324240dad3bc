"""The centralized finite-time controller (CFT), Eqs. (46)-(47): as printed and the fair one.

Eq. (47): u = M_theta10 (q_d'' + alpha_z' - x1 - K_z1 sig(z2)^nu - K_z2 sgn(z2)) + F_t,theta1,
with alpha_z = -K_alpha sig(x1)^nu. M_theta10, F_t,theta1: the nominal model reduced to the
independent coordinates (reduced.py), Mr [q_b''; q_I''] + F = [u_b; u_I] (the bus's six
coordinates first). Three readings of how the bus enters, one kernel (cft_kernel's bus_mode):

- ``cft-paper`` (BUS_IGNORED, Eq. (47) as printed): M_theta10 is the joints' block Mr_II and
  F_t,theta1 the joints' rows F_I; the bus's acceleration is part of the disturbance d_theta1.
- ``cft-paper-free`` (BUS_FREE, the alternative reading of M_theta10): the joints' inertia of
  the free-floating robot with the bus unforced, Mr_II - Mr_Ib Mr_bb^-1 Mr_bI (and F reduced
  the same way), as if the bus were not controlled.
- ``cft`` (BUS_WRENCH, the fair one): the full free-floating reduced model with this step's bus
  wrench u_b, the information the bus-rooted ``rft`` has: the bus's recoil
  q_b'' = Mr_bb^-1 (u_b - F_b - Mr_bI a) is predicted and u = Mr_II a + Mr_Ib q_b'' + F_I, so the
  joints get their commanded acceleration a exactly on the nominal model. It also keeps Eq. (32)'s
  linear term in alpha_z (FiniteTimeGains.paper(), as RFT's Eq. (40) has it).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import cholesky_into, cholesky_solve_into
from sprbm_sim.data import Data, PlantData, PlantModel
from sprbm_sim.plant import reduced_terms_kernel

from ..interface import KernelController
from ..laws import FiniteTimeGains, ft_acceleration_table, gain_table
from ..registry import register

BUS_IGNORED, BUS_FREE, BUS_WRENCH = 0, 1, 2


class CFTScratch(NamedTuple):
    """cft_kernel's arrays (it allocates nothing)."""
    rhs: np.ndarray             # (6,) Mr_bb q_b'' = rhs
    qdd_b: np.ndarray           # (6,) the bus's predicted acceleration
    L: np.ndarray               # (6, 6) Mr_bb's Cholesky factor


def cft_scratch():
    return CFTScratch(np.zeros(6), np.zeros(6), np.zeros((6, 6)))


@njit(borrow=True, inner=True)
def cft_kernel(Mr, F, a_cmd, u_b, bus_mode, out, S):
    """Eq. (47): out = the independent-joint torques that give the joints the commanded
    accelerations a_cmd on the reduced model (Mr, F), the bus entering by bus_mode (module
    docstring). S: a CFTScratch."""
    n = out.shape[0]
    rhs, qdd_b, L = S.rhs, S.qdd_b, S.L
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


class JointErrors(NamedTuple):
    """The independent joints' errors of a step from the whole state (Section III-C), and the
    commanded accelerations of the finite-time bracket: the centralized laws' scratch."""
    iq: np.ndarray              # (nj,) the independent joints' coordinates
    iv: np.ndarray              # (nj,) ... and speeds
    x1: np.ndarray              # (nj,) theta_I - theta_d,I
    x2: np.ndarray              # (nj,) q_I - q_d,I
    qdd_d: np.ndarray           # (nj,) q_d,I''
    a_cmd: np.ndarray           # (nj,) the bracket of Eq. (40) / (47)


def joint_errors(model):
    from sprbm_sim.topology import topology
    joints = topology(model).joints
    n = len(joints)
    i = lambda a: np.array(a, dtype=np.int64)
    return JointErrors(i([model.q_idx[model.body(j)] for j in joints]), i([model.v_idx[model.body(j)] for j in joints]),
                       np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))


@njit(borrow=True, inner=True)
def finite_time_command(e, gains, inp):
    """e.x1, e.x2, e.qdd_d of the step from the whole state inp.q, inp.v and the desired
    motion, and the commanded accelerations e.a_cmd of the finite-time bracket (gains: one row a
    joint, laws.gain_table)."""
    for i in range(e.iq.shape[0]):
        e.x1[i] = inp.q[e.iq[i]] - inp.des_q[e.iq[i]]
        e.x2[i] = inp.v[e.iv[i]] - inp.des_v[e.iv[i]]
        e.qdd_d[i] = inp.des_a[e.iv[i]]
    ft_acceleration_table(e.x1, e.x2, e.qdd_d, gains, e.a_cmd)


class CFTData(NamedTuple):
    pm: PlantModel              # the nominal model (its reduced dynamics, Eq. (46))
    ws: PlantData               # its workspace
    e: JointErrors
    gains: np.ndarray           # (nj, 7) laws.gain_table
    bus_mode: int               # BUS_IGNORED, BUS_FREE or BUS_WRENCH
    S: CFTScratch


@njit(borrow=True, first_class=True)
def cft_step(d, inp, out):
    """Eq. (47) at the measured whole state: out.u_I (NaN where the nominal model's reduced
    dynamics fail, which the loop stops on)."""
    finite_time_command(d.e, d.gains, inp)
    pm = d.pm
    if reduced_terms_kernel(pm.kd, pm.support, pm.ind, pm.dep, inp.q, inp.v, d.ws) != 0:
        out.u_I[:] = np.nan
        return
    cft_kernel(d.ws.Mr, d.ws.F, d.e.a_cmd, inp.u_b, d.bus_mode, out.u_I, d.S)


class CentralizedController(KernelController):
    """CFT (module docstring): the whole state and the nominal model in one place."""

    reads = frozenset({"state", "bus_wrench"})
    allocation = "measured"
    kernel = cft_step
    bus_mode = BUS_WRENCH

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None):
        super().__init__(model_nominal, failed_motors)
        self.g = ft_gains or self.default_gains()
        data = Data(model_nominal)
        self.data = CFTData(data.pm, data.ws, joint_errors(model_nominal), gain_table(self.g), int(self.bus_mode),
                            cft_scratch())

    @staticmethod
    def default_gains():
        return FiniteTimeGains.paper()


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
    reads = frozenset({"state"})
    bus_mode = BUS_IGNORED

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
