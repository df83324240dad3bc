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
from sprbm_sim.plant import reduced_terms_kernel

from ..allocation import allocate_from_table, allocation_table
from ..interface import Controller, JointPart, independent_errors
from ..laws import FiniteTimeGains, finite_time_acceleration, ft_acceleration_scalar, gain_table
from ..reduced import ReducedModel
from ..registry import register


class DFTSchedule(NamedTuple):
    """What each DFT joint knows before the run, per control step k."""
    M_ii: np.ndarray            # (n, 5) M_theta10,ii at q_d(k)
    c: np.ndarray               # (n, 5) F*_i per unit squared rate of joint i at q_d(k)


@njit
def dft_schedule_kernel(kd, support, ind, dep, Q, d, M_ii, c):
    """M_ii and c of DFTSchedule at the closed configurations Q (n, nq). Returns (status, row)."""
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
    from sprbm_sim.kinematics import support_matrix
    from sprbm_sim.plant import make_data
    m = model_nominal
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    n, nj = Q.shape[0], len(m.independent_v) - 6
    M_ii, c = np.zeros((n, nj)), np.zeros((n, nj))
    st, k = dft_schedule_kernel(m.kd, support_matrix(m), m.independent_v, m.dependent_v, Q, make_data(m), M_ii, c)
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


@register("dft")
class DecentralizedController(Controller):
    """``dft``: Eq. (49) per joint from its own encoder and the schedule, Eq. (32)'s alpha_z
    (module docstring);
    u_M by the tabulated Eq. (5). configure(trajectory) tabulates both before the run."""

    graph = "distributed"
    returns_motor_torques = True
    compiled_kind = "decentralized"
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
        from sprbm_sim.sensors import SensorLayout
        super().__init__(model_nominal, failed_motors)
        self.g = ft_gains or FiniteTimeGains.paper()
        self.gains = gain_table(self.g)
        self.layout = SensorLayout(model_nominal)
        failed = {str(f).lstrip("#") for f in failed_motors}
        self.alive = np.array([mo not in failed for mo in model_nominal.motors])
        self.schedule = self.allocation = None
        self._key = None

    def configure(self, trajectory):
        """Tabulate the schedule and the allocation along the trajectory's desired
        configurations (cached per trajectory)."""
        key = id(trajectory)
        if self._key != key:
            self.schedule = dft_schedule(self.model, trajectory.q)
            self.allocation = allocation_table(self.model, trajectory.q, self.alive)
            self._key = key
        return self

    @staticmethod
    def joint_part(model_nominal, joint, trajectory, ft_gains=None):
        """The part of `joint`'s process: its columns of the schedule (computed before the run)."""
        from sprbm_sim.topology import topology
        return DFTJoint(dft_schedule(model_nominal, trajectory.q), topology(model_nominal).index(joint), ft_gains)

    def update(self, meas, des, u_b=None):
        if self.schedule is None:
            raise RuntimeError("dft: configure(trajectory) first (the schedule is tabulated before the run)")
        s, lay, r = self.schedule, self.layout, meas.readings
        theta, rate = r.q[lay.joint_q], r.v[lay.joint_v]          # each joint's own encoder
        x1, x2, qdd_d = theta - des.joints[:, 0], rate - des.joints[:, 1], des.joints[:, 2]
        u = np.zeros(len(theta))
        dft_law_kernel(meas.k, s.M_ii, s.c, self.gains, x1, x2, qdd_d, rate, u)
        self.motor_torques = np.zeros(len(self.model.motors))
        allocate_from_table(self.allocation.P, meas.k, u, self.motor_torques)
        return u


@njit
def dft_coupled_kernel(kd, support, ind, dep, q, v, d, a_cmd, whole, out):
    """``dft-paper``: u_i = M_theta10,ii (commanded acceleration)_i + F*_t,theta1,i at the
    measured state, F*_i being F_t,theta1's i-th entry at the speeds of joint i alone
    (v = G e_i q_i); ``whole``: F*_i = F_t,theta1,i (``dft-paper-whole``). Returns a status."""
    st = reduced_terms_kernel(kd, support, ind, dep, q, v, d)
    if st != 0:
        return st
    n = out.shape[0]
    M_ii = np.empty(n)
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


@register("dft-paper")
class PaperDFT(Controller):
    """``dft-paper``: Eq. (49) as printed, M_ii and F*_i of the reduced model at the measured
    state of the whole robot (module docstring); u_I, allocated by Eq. (5). It needs the whole
    state: in the graph it runs in the centralized node."""

    compiled_kind = "decentralized_coupled"
    whole = False
    family, variant = "DFT", "printed"
    reading = ("M_theta10,ii: the diagonal of Eq. (47)'s M_theta10 at the measured state; F*_i (the star: "
               "the decentralized model's term) the part of F_t,theta1,i due to joint i's own speed; "
               "alpha* = -K_alpha sig(x1)^nu as printed")

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None):
        super().__init__(model_nominal, failed_motors)
        self.red = ReducedModel(model_nominal)
        self.g = ft_gains or self.default_gains()

    @staticmethod
    def default_gains():
        return FiniteTimeGains.printed()

    def update(self, meas, des, u_b=None):
        m, red = self.model, self.red
        x1, x2, qdd_d = independent_errors(m, meas, des)
        a_cmd = finite_time_acceleration(x1, x2, qdd_d, self.g)
        u = np.zeros(len(x1))
        st = dft_coupled_kernel(m.kd, red.support, m.independent_v, m.dependent_v,
                                np.ascontiguousarray(meas.q, dtype=float), np.ascontiguousarray(meas.v, dtype=float),
                                red.data, a_cmd, self.whole, u)
        if st != 0:
            raise ValueError(f"the nominal model's reduced dynamics failed at this state (status {st})")
        return u


@register("dft-paper-whole")
class PaperDFTWhole(PaperDFT):
    """``dft-paper-whole``: Eq. (49) with F*_i = F_t,theta1,i, the whole i-th entry at the
    measured state (the alternative reading of the star)."""

    whole = True
    variant = "alternative"
    reading = "F*_i read as F_t,theta1,i, the whole i-th entry at the measured state (every speed)"


def rate_stability(model_true, model_nominal, Q, ft_gains=None, every=50):
    """Why Eq. (49) needs a fast control rate on this robot (docs/decentralized.md). Each joint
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
