"""Finite-time position and attitude control of the bus, Eqs. (44)-(45).

Frames: v_b, omega_b in the bus frame (Eq. (1)); A_e,b the bus attitude (bus -> inertial);
A_e,d the desired attitude; Omega_d, Omega_d' the desired angular velocity and acceleration in
the desired frame. The paper writes omega_e = omega_b - A_b,e Omega_d, but its F_tb carries
J_b0 A_d,b^T omega_d', i.e. Omega_d in the desired frame; we map it with A_d,b^T = A_b,d (the two
readings coincide for the paper's pitch-only manoeuvre, whose axis both frames share).
m_b0, J_b0 are the nominal mass and inertia of the bus itself (Table I times the mass ratio);
the arm's reaction is part of the disturbance d_b.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import mtv3, mv3


@njit(inline="always")
def _attitude_error_into(A_ed, A_eb, A_db, Psi, T_Psi):
    """Psi_e of Eq. (44) and T_Psi (Psi_e' = T_Psi omega_e), with A_d,b = A_e,d^T A_e,b, into the
    given arrays. Returns False at an attitude error of 180 deg, where Psi_e is undefined."""
    for i in range(3):
        for j in range(3):
            A_db[i, j] = A_ed[0, i] * A_eb[0, j] + A_ed[1, i] * A_eb[1, j] + A_ed[2, i] * A_eb[2, j]
    tr = A_db[0, 0] + A_db[1, 1] + A_db[2, 2]
    if tr <= -1.0 + 1e-9:
        return False
    k = 1.0 / (2.0 * np.sqrt(1.0 + tr))
    Psi[0] = k * (A_db[2, 1] - A_db[1, 2])
    Psi[1] = k * (A_db[0, 2] - A_db[2, 0])
    Psi[2] = k * (A_db[1, 0] - A_db[0, 1])
    for i in range(3):
        for j in range(3):
            T_Psi[i, j] = k * ((tr if i == j else 0.0) - A_db[j, i] + 2.0 * Psi[i] * Psi[j])
    return True


@njit
def attitude_error(A_ed, A_eb):
    """Psi_e of Eq. (44) and T_Psi (Psi_e' = T_Psi omega_e), with A_d,b = A_e,d^T A_e,b."""
    A_db, Psi, T_Psi = np.empty((3, 3)), np.empty(3), np.empty((3, 3))
    if not _attitude_error_into(A_ed, A_eb, A_db, Psi, T_Psi):
        raise ValueError("attitude error of 180 deg: Psi_e is undefined there")
    return Psi, T_Psi, A_db


class BusLaw(NamedTuple):
    """Eqs. (44)-(45)'s parameters: the nominal bus and the gains (BusGains)."""
    m_b0: float
    J_b0: np.ndarray            # (3, 3)
    M_b: np.ndarray             # (6, 6) diag(m_b0 I3, J_b0)
    K_b1: np.ndarray            # (6,)
    K_b2: np.ndarray            # (6,)
    beta_b: np.ndarray          # (6,)
    gamma_b: float
    lam_sig: float
    delta_sig: float


class BusLawState(NamedTuple):
    """The bus's measured state (navigation sensors)."""
    r_b: np.ndarray             # (3,) position, inertial
    A_eb: np.ndarray            # (3, 3) attitude, bus -> inertial
    v_b: np.ndarray             # (3,) velocity, bus frame
    w_b: np.ndarray             # (3,) angular velocity, bus frame


class BusDesired(NamedTuple):
    """The bus's desired motion at a step (DesiredTrajectory.bus)."""
    A_ed: np.ndarray            # (3, 3) attitude
    Om_d: np.ndarray            # (3,) angular velocity and acceleration, desired frame
    Om_d_dot: np.ndarray
    r_d: np.ndarray             # (3,) position, velocity, acceleration, inertial
    V_d: np.ndarray
    V_d_dot: np.ndarray


class BusScratch(NamedTuple):
    """bus_law_into's arrays (it allocates nothing); x1 is Eq. (44)'s error [r_e; Psi_e]."""
    x1: np.ndarray              # (6,)
    x2: np.ndarray              # (6,) [v_e; omega_e]
    F_tb: np.ndarray            # (6,) Eq. (45)'s F_tb
    x1_dot: np.ndarray          # (6,)
    y: np.ndarray               # (6,)
    A_db: np.ndarray            # (3, 3) A_d,b = A_e,d^T A_e,b
    T_Psi: np.ndarray           # (3, 3) Psi_e' = T_Psi omega_e
    t0: np.ndarray              # (3,) work vectors
    t1: np.ndarray
    t2: np.ndarray
    t3: np.ndarray


def bus_scratch():
    z = np.zeros
    return BusScratch(z(6), z(6), z(6), z(6), z(6), z((3, 3)), z((3, 3)), z(3), z(3), z(3), z(3))


@njit(inline="always")
def _cross_sub(a, b, out):
    """out -= a x b."""
    out[0] -= a[1] * b[2] - a[2] * b[1]
    out[1] -= a[2] * b[0] - a[0] * b[2]
    out[2] -= a[0] * b[1] - a[1] * b[0]


@njit(borrow=True)
def bus_law_into(law, st, des, out, w):
    """u_b of Eq. (45) with the error model of Eq. (44) into out (6), without allocating: law a
    BusLaw, st the measured BusLawState, des the BusDesired (or a tuple of its six arrays), w a
    BusScratch. Returns False at an attitude error of 180 deg, where Psi_e is undefined."""
    A_ed, Om_d, Om_d_dot, r_d, V_d, V_d_dot = des
    r_b, A_eb, v_b, w_b = st.r_b, st.A_eb, st.v_b, st.w_b
    m_b0, J_b0, M_b, K_b1, K_b2, beta_b, gamma_b, lam_sig = (law.m_b0, law.J_b0, law.M_b, law.K_b1, law.K_b2,
                                                             law.beta_b, law.gamma_b, law.lam_sig)
    x1, x2, F_tb, x1_dot, y, A_db, T_Psi = w.x1, w.x2, w.F_tb, w.x1_dot, w.y, w.A_db, w.T_Psi
    t0, t1, t2, t3 = w.t0, w.t1, w.t2, w.t3
    if not _attitude_error_into(A_ed, A_eb, A_db, x1[3:], T_Psi):      # x1 = [r_e; Psi_e], Eq. (44)
        return False
    for i in range(3):
        x1[i] = r_b[i] - r_d[i]
    mtv3(A_eb, V_d, t0)                                                # A_b,e V_d
    mtv3(A_db, Om_d, t1)                                               # Omega_d in the bus frame
    for i in range(3):
        x2[i] = v_b[i] - t0[i]
        x2[3 + i] = w_b[i] - t1[i]
    w_e = x2[3:]
    mtv3(A_eb, V_d_dot, t2)                                            # F_tb, force part
    for i in range(3):
        t2[i] += w_b[(i + 1) % 3] * v_b[(i + 2) % 3] - w_b[(i + 2) % 3] * v_b[(i + 1) % 3]
    _cross_sub(w_b, t0, t2)
    for i in range(3):
        F_tb[i] = -m_b0 * t2[i]
    mv3(J_b0, w_b, t0)                                                 # torque part
    mtv3(A_db, Om_d_dot, t3)
    for i in range(3):
        t1[i] = (w_b[(i + 1) % 3] * w_e[(i + 2) % 3] - w_b[(i + 2) % 3] * w_e[(i + 1) % 3]) + t3[i]
    mv3(J_b0, t1, t2)
    for i in range(3):
        F_tb[3 + i] = -t2[i]
    _cross_sub(w_b, t0, F_tb[3:])
    mv3(A_eb, x2[:3], x1_dot[:3])                                      # T_b x2
    mv3(T_Psi, x2[3:], x1_dot[3:])
    for i in range(6):
        a = abs(x1[i])
        s = x2[i] + beta_b[i] * np.sign(x1[i]) * a ** gamma_b            # Eq. (45)
        fd = a if a >= lam_sig else abs(law.delta_sig)                  # Eq. (43)
        y[i] = beta_b[i] * fd ** (gamma_b - 1) * x1_dot[i]
        out[i] = -F_tb[i] - K_b1[i] * np.sign(s) - K_b2[i] * s
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += M_b[i, j] * y[j]
        out[i] -= gamma_b * acc
    return True


def bus_law(law, st, des):
    """u_b of Eq. (45) as a new array (bus_law_into)."""
    out = np.zeros(6)
    if not bus_law_into(law, st, des, out, bus_scratch()):
        raise ValueError("attitude error of 180 deg: Psi_e is undefined there")
    return out


@dataclass(frozen=True)
class BusGains:
    """Section V: K_b1 = 1e-4 I6, K_b2 = diag(20,20,20,30,30,30), beta_b = 10 I6, gamma_b = 0.8,
    Delta_sig = lambda_sig = 0.001."""
    K_b1: np.ndarray = field(default_factory=lambda: np.full(6, 1e-4))
    K_b2: np.ndarray = field(default_factory=lambda: np.array([20.0, 20, 20, 30, 30, 30]))
    beta_b: np.ndarray = field(default_factory=lambda: np.full(6, 10.0))
    gamma_b: float = 0.8
    lam_sig: float = 1e-3
    delta_sig: float = 1e-3


class BusController:
    """u_b of Eq. (45), [force; torque] in the bus frame."""

    def __init__(self, m_b0, J_b0, gains: BusGains | None = None):
        self.m_b0 = float(m_b0)
        self.J_b0 = np.ascontiguousarray(J_b0, dtype=np.float64)
        self.g = g = gains or BusGains()
        self.M_b = np.zeros((6, 6))
        self.M_b[:3, :3] = self.m_b0 * np.eye(3)
        self.M_b[3:, 3:] = self.J_b0
        f = lambda x: np.ascontiguousarray(x, dtype=np.float64)
        self.law = BusLaw(self.m_b0, self.J_b0, self.M_b, f(g.K_b1), f(g.K_b2), f(g.beta_b), float(g.gamma_b),
                          float(g.lam_sig), float(g.delta_sig))

    @classmethod
    def from_model(cls, model_nominal, gains: BusGains | None = None):
        return cls(model_nominal.mass[0], model_nominal.J_C[0], gains)

    def update(self, r_b, A_eb, v_b, w_b, desired):
        """desired = (A_ed, Omega_d, Omega_d', r_d, V_d, V_d') (DesiredTrajectory.bus)."""
        f = lambda x: np.ascontiguousarray(x, dtype=np.float64)
        return bus_law(self.law, BusLawState(f(r_b), f(A_eb), f(v_b), f(w_b)), BusDesired(*(f(x) for x in desired)))
