"""The decentralized finite-time controller (DFT) of Eqs. (48)-(49): as printed and improved.

Eq. (49): u*_i = M_theta10,ii (q_d,i'' + alpha*_z,i' - x_1,i - K_z1,i sig(z*_2,i)^nu - K_z2,i
sgn(z*_2,i)) + F*_t,theta1i, alpha*_z,i = -K_alpha,i sig(x_1,i)^nu. "The DFT did not consider
the disturbance caused by other joints". Eq. (49) does not say at which state M_theta10,ii and
F* are taken, nor what F* is beyond its star (docs/control-design.md):

- ``dft-paper`` (as printed): M_theta10,ii, the diagonal of Eq. (47)'s M_theta10, at the
  measured state, F*_i the part of F_t,theta1,i due to joint i's own speed (the star: the
  decentralized model's term), alpha* without a linear term (FiniteTimeGains.printed()). It
  needs the whole state every step (six reduced-model evaluations): offline, or the graph's
  centralized node.
- ``dft-paper-whole`` (the alternative reading of F*): F*_i = F_t,theta1,i, the whole i-th
  entry at the measured state (every joint's and the bus's speeds).
- ``dft`` (improved, decentralized): both from a schedule tabulated before the run from the
  nominal model along the desired trajectory q_d(t) (DFTSchedule): M_ii(k) = M_theta10,ii(q_d),
  and F*_i = c_i(k) theta_i'^2 with c_i the i-th entry of F_t,theta1 at q_d for a unit speed of
  joint i alone (F_t is quadratic in the speeds, so this is exact in the joint's own measured
  rate); Eq. (32)'s alpha_z with its linear term. A joint process then needs its own encoder
  and the table, no message from other joints. The allocation of Eq. (5) is decentralized in
  the same way (allocation.allocation_table).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.data import Data, PlantData, PlantModel
from sprbm_sim.plant import reduced_terms_kernel

from ..interface import DistributedController, JointPart, KernelController
from ..laws import FiniteTimeGains, ft_acceleration_scalar, gain_table
from ..reduced import ReducedModel
from ..registry import register
from .cft import JointErrors, finite_time_command, joint_errors


class DFTSchedule(NamedTuple):
    """What each DFT joint knows before the run, per control step k."""
    M_ii: np.ndarray            # (n, nj) M_theta10,ii at q_d(k)
    c: np.ndarray               # (n, nj) F*_i per unit squared rate of joint i at q_d(k)


@njit
def dft_schedule_kernel(pm, Q, d, M_ii, c):
    """M_ii and c of DFTSchedule at the closed configurations Q (n, nq). Returns (status, row)."""
    kd, support, ind, dep = pm.kd, pm.support, pm.ind, pm.dep
    n, nj = M_ii.shape
    v = np.zeros(d.v.shape[0])
    for k in range(n):
        v[:] = 0.0
        st = reduced_terms_kernel(kd, support, ind, dep, Q[k], v, d)
        if st != 0:
            return st, k
        for i in range(nj):
            M_ii[k, i] = d.Mr[6 + i, 6 + i]
        for i in range(nj):
            v[:] = 0.0
            v[ind[6 + i]] = 1.0
            st = reduced_terms_kernel(kd, support, ind, dep, Q[k], v, d)
            if st != 0:
                return st, k
            c[k, i] = d.F[6 + i]
    return 0, n - 1


def dft_schedule(model_nominal, Q):
    """The DFTSchedule along the desired configurations Q (n, nq) of the nominal model, computed
    once before a run."""
    m = model_nominal
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    n, nj = Q.shape[0], len(m.independent_v) - 6
    M_ii, c = np.zeros((n, nj)), np.zeros((n, nj))
    data = Data(m)
    st, k = dft_schedule_kernel(data.pm, Q, data.ws, M_ii, c)
    if st != 0:
        raise ValueError(f"DFT schedule: the nominal model's reduced dynamics failed at the desired state of step {k}")
    return DFTSchedule(M_ii, c)


@njit(borrow=True)
def dft_law_kernel(k, M_ii, c, gains, x1, x2, qdd_d, rate, out):
    """Eq. (49) with the schedule's row k for each joint i: u_i = M_ii (the finite-time
    acceleration of its own errors) + c_i rate_i^2."""
    kk = min(k, M_ii.shape[0] - 1)
    for i in range(out.shape[0]):
        g = gains[i]
        a = ft_acceleration_scalar(x1[i], x2[i], qdd_d[i], g[0], g[1], g[2], g[3], g[4], g[5], g[6])
        out[i] = M_ii[kk, i] * a + c[kk, i] * rate[i] * rate[i]


class DFTJoint(JointPart):
    """One joint's Eq. (49) in its own process: its own encoder and its columns of the schedule."""

    def __init__(self, schedule, index, ft_gains=None):
        self.M_ii = np.ascontiguousarray(schedule.M_ii[:, index:index + 1])
        self.c = np.ascontiguousarray(schedule.c[:, index:index + 1])
        self.gains = np.ascontiguousarray(gain_table(ft_gains or FiniteTimeGains.paper())[index:index + 1])
        self._u = np.zeros(1)
        self.update(0, np.zeros(1), np.zeros(1), None, np.zeros(3))          # JIT warm-up

    def update(self, k, q, v, ft, desired):
        dft_law_kernel(k, self.M_ii, self.c, self.gains, np.array([q[0] - desired[0]]),
                       np.array([v[0] - desired[1]]), np.array([desired[2]]), v[0:1], self._u)
        return float(self._u[0])


class DFTData(NamedTuple):
    """The whole robot's DFT joints in one compiled step: each joint's own encoder in the stacked
    readings and its columns of the schedule."""
    M_ii: np.ndarray            # DFTSchedule's
    c: np.ndarray
    gains: np.ndarray           # (nj, 7) laws.gain_table
    joint_q: np.ndarray         # (nj,) each joint's own angle in the stacked readings
    joint_v: np.ndarray
    x1: np.ndarray              # (nj,) scratch: the errors, the desired accelerations, the rates
    x2: np.ndarray
    qdd_d: np.ndarray
    rate: np.ndarray


@njit(borrow=True, first_class=True)
def dft_step(d, inp, out):
    """Eq. (49) for every joint from its own encoder (what each DFTJoint computes in its process)."""
    r = inp.readings
    for i in range(d.joint_q.shape[0]):
        d.rate[i] = r.v[d.joint_v[i]]
        d.x1[i] = r.q[d.joint_q[i]] - inp.joints[i, 0]
        d.x2[i] = d.rate[i] - inp.joints[i, 1]
        d.qdd_d[i] = inp.joints[i, 2]
    dft_law_kernel(inp.k, d.M_ii, d.c, d.gains, d.x1, d.x2, d.qdd_d, d.rate, out.u_I)


@register("dft")
class DecentralizedController(DistributedController):
    """``dft``: Eq. (49) per joint from its own encoder and the schedule, Eq. (32)'s alpha_z
    (module docstring); Eq. (5) along the desired motion. configure(trajectory) tabulates the
    schedule before the run; the offline step runs its joints' parts, or all of them in one
    compiled call (dft_step, the same law kernel)."""

    family, variant = "DFT", "improved"
    changes = (
        ("alpha_z = -K_a1 x1 - K_a2 sig(x1)^nu (Eq. 32's linear term kept)",
         "the virtual control of Eq. (32), as in RFT's Eq. (40)", "(49)"),
        ("M_ii and F*_i = c_i theta_i'^2 tabulated before the run along the desired motion q_d(t); "
         "Eq. (5)'s allocation tabulated the same way",
         "decentralized information: a joint process has its own encoder, not the whole state that "
         "M_theta10(q) needs", "(48)-(49), (5)"),
    )

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None):
        super().__init__(model_nominal, failed_motors)
        self.g = ft_gains or FiniteTimeGains.paper()
        self.data = None

    def part_gains(self):
        return {"ft_gains": self.g}

    @staticmethod
    def joint_part(model_nominal, joint, trajectory, ft_gains=None):
        """The part of `joint`'s process: its columns of the schedule (computed before the run)."""
        from sprbm_sim.topology import topology
        return DFTJoint(dft_schedule(model_nominal, trajectory.q), topology(model_nominal).index(joint), ft_gains)

    def configure(self, trajectory):
        """The schedule along the trajectory's desired configurations, once, and every joint's part
        and the compiled step's data from it."""
        sch = dft_schedule(self.model, trajectory.q)
        self.parts = [DFTJoint(sch, i, self.g) for i in range(sch.M_ii.shape[1])]
        self.layout = Data(self.model).layout
        lay, n = self.layout, sch.M_ii.shape[1]
        z = np.zeros
        self.data = DFTData(sch.M_ii, sch.c, gain_table(self.g), np.ascontiguousarray(lay.joint_q),
                            np.ascontiguousarray(lay.joint_v), z(n), z(n), z(n), z(n))
        return self

    def compiled(self):
        if self.data is None:
            raise RuntimeError("dft: configure(trajectory) first (the schedule is tabulated before the run)")
        return dft_step, self.data


# the printed DFT's readings of M_theta10,ii (Scenario.dft_inertia)
INERTIA = {"reduced": 0, "tree": 1, "free": 2, "flexion": 3}


@njit(inner=True)
def dft_coupled_kernel(kd, support, ind, dep, q, v, d, a_cmd, whole, inertia, M_const, out):
    """``dft-paper``: u_i = M_theta10,ii (commanded acceleration)_i + F*_t,theta1,i at the
    measured state, F*_i being F_t,theta1's i-th entry at the speeds of joint i alone
    (v = G e_i q_i); ``whole``: F*_i = F_t,theta1,i (``dft-paper-whole``). M_theta10,ii by the
    reading `inertia` (INERTIA): the diagonal of Eq. (47)'s reduced model at the state, the open
    tree's mass matrix's diagonal at the state, the free-floating robot's joint inertia
    Mr_II - Mr_Ib Mr_bb^-1 Mr_bI's diagonal, or M_const (taken at flexion). Returns a status."""
    st = reduced_terms_kernel(kd, support, ind, dep, q, v, d)
    if st != 0:
        return st
    n = out.shape[0]
    M_ii = np.empty(n)
    if inertia == 1:
        for i in range(n):
            M_ii[i] = d.M[ind[6 + i], ind[6 + i]]
    elif inertia == 2:
        Mbb = d.Mr[:6, :6].copy()
        for i in range(n):
            x = np.linalg.solve(Mbb, d.Mr[:6, 6 + i].copy())
            acc = d.Mr[6 + i, 6 + i]
            for r in range(6):
                acc -= d.Mr[6 + i, r] * x[r]
            M_ii[i] = acc
    elif inertia == 3:
        for i in range(n):
            M_ii[i] = M_const[i]
    else:
        for i in range(n):
            M_ii[i] = d.Mr[6 + i, 6 + i]
    if whole:
        for i in range(n):
            out[i] = M_ii[i] * a_cmd[i] + d.F[6 + i]
        return 0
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


class DFTPaperData(NamedTuple):
    pm: PlantModel              # the nominal model
    ws: PlantData
    e: JointErrors
    gains: np.ndarray           # (nj, 7) laws.gain_table
    whole: bool                 # F*_i the whole i-th entry of F_t (dft-paper-whole)
    inertia: int                # the reading of M_theta10,ii (INERTIA)
    M_const: np.ndarray         # (nj,) M_theta10,ii at flexion (inertia "flexion")


@njit(first_class=True)
def dft_paper_step(d, inp, out):
    """Eq. (49) as printed at the measured whole state (NaN where the nominal model's reduced
    dynamics fail, which the loop stops on)."""
    finite_time_command(d.e, d.gains, inp)
    pm = d.pm
    if dft_coupled_kernel(pm.kd, pm.support, pm.ind, pm.dep, inp.q, inp.v, d.ws, d.e.a_cmd, d.whole, d.inertia,
                          d.M_const, out.u_I) != 0:
        out.u_I[:] = np.nan


@register("dft-paper")
class PaperDFT(KernelController):
    """``dft-paper``: Eq. (49) as printed, M_ii and F*_i of the reduced model at the measured
    state of the whole robot (module docstring); u_I, allocated by Eq. (5). It needs the whole
    state: in the graph it runs in the centralized node."""

    reads = frozenset({"state"})
    allocation = "measured"
    kernel = dft_paper_step
    whole = False
    family, variant = "DFT", "printed"
    reading = ("M_theta10,ii: the diagonal of Eq. (47)'s M_theta10 at the measured state; F*_i (the star: "
               "the decentralized model's term) the part of F_t,theta1,i due to joint i's own speed; "
               "alpha* = -K_alpha sig(x1)^nu as printed")

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None):
        super().__init__(model_nominal, failed_motors)
        self.g = ft_gains or self.default_gains()
        data = Data(model_nominal)
        nj = len(data.layout.joint_q)
        self.data = DFTPaperData(data.pm, data.ws, joint_errors(model_nominal), gain_table(self.g), bool(self.whole),
                                 INERTIA["reduced"], np.zeros(nj))

    def configure(self, trajectory):
        """The scenario's reading of M_theta10,ii (Scenario.dft_inertia; "flexion": the reduced
        model's diagonal at the desired start, the flexion state, taken once)."""
        reading = getattr(trajectory.sc, "dft_inertia", "reduced")
        M_const = self.data.M_const
        if reading == "flexion":
            Mr = ReducedModel(self.model).terms(trajectory.q[0], np.zeros(self.model.nv))[0]
            M_const = np.ascontiguousarray(np.diag(Mr)[6:])
        self.data = self.data._replace(inertia=INERTIA[reading], M_const=M_const)
        return self

    @staticmethod
    def default_gains():
        return FiniteTimeGains.printed()


@register("dft-paper-whole")
class PaperDFTWhole(PaperDFT):
    """``dft-paper-whole``: Eq. (49) with F*_i = F_t,theta1,i, the whole i-th entry at the
    measured state (the alternative reading of the star)."""

    whole = True
    variant = "alternative"
    reading = "F*_i read as F_t,theta1,i, the whole i-th entry at the measured state (every speed)"


def rate_stability(model_true, model_nominal, Q, ft_gains=None, every=50):
    """Why Eq. (49) needs a fast control rate on this robot (docs/decentralized.md), from the
    decentralized model of Eq. (48), x2' = M_theta10,ii^-1 (u* + d* - F*) - q_d''. Each joint
    scales its rate feedback by its model inertia M_ii; the robot presents the joints' torques
    with the coupled inverse inertia (Mr^-1)_II of the true model (bus recoil included), so the
    rate errors obey x2' = -g A x2 with A = (Mr^-1)_II diag(M_ii) and g = K_a1 + K_a2 nu
    Delta^(nu - 1), the rate gain of the finite-time bracket at small errors. Held over a control
    period dt (zero-order hold) that is stable for g lambda_max(A) dt < 2. At the desired
    configurations Q[::every] returns (rows, lambda_max (n,), dt_max (n,) = 2 / (g lambda_max))."""
    g = ft_gains or FiniteTimeGains.paper()
    rate_gain = float(np.max(g.K_a1 + g.K_a2 * g.nu * abs(g.delta_sig) ** (g.nu - 1.0)))
    true, nom = ReducedModel(model_true), ReducedModel(model_nominal)
    rows = np.arange(0, len(Q), every)
    lam = np.zeros(len(rows))
    zero = np.zeros(model_true.nv)
    for r, k in enumerate(rows):
        Mt = true.terms(Q[k], zero)[0]
        Mn = nom.terms(Q[k], zero)[0]
        A = np.linalg.inv(Mt)[6:, 6:] @ np.diag(np.diag(Mn)[6:])
        lam[r] = np.max(np.real(np.linalg.eigvals(A)))
    return rows, lam, 2.0 / (rate_gain * lam)
