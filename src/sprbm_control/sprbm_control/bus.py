"""Finite-time position and attitude control of the bus, Eqs. (44)-(45).

Frames: v_b, omega_b in the bus frame (Eq. 1); A_e,b the bus attitude (bus -> inertial);
A_e,d the desired attitude; Omega_d, Omega_d' the desired angular velocity and acceleration in
the desired frame. The paper writes omega_e = omega_b - A_b,e Omega_d, but its F_tb carries
J_b0 A_d,b^T omega_d', i.e. Omega_d in the desired frame; we map it with A_d,b^T = A_b,d (the two
readings coincide for the paper's pitch-only manoeuvre, whose axis both frames share).
m_b0, J_b0 are the nominal mass and inertia of the bus itself (Table I times the mass ratio);
the arm's reaction is part of the disturbance d_b.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sprbm_sim._jit import njit

from .laws import f_ds, sig


@njit(inline="always")
def _mv(A, x):
    """A x for a small matrix, without the BLAS call numba makes of every @."""
    out = np.empty(A.shape[0])
    for i in range(A.shape[0]):
        acc = 0.0
        for k in range(A.shape[1]):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


@njit(inline="always")
def _mtm(A, B):
    """A^T B for 3x3 matrices, without a BLAS call."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]
    return out


@njit
def vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


@njit
def attitude_error(A_ed, A_eb):
    """Psi_e of Eq. (44) and T_Psi (Psi_e' = T_Psi omega_e), with A_d,b = A_e,d^T A_e,b."""
    A_db = _mtm(A_ed, A_eb)
    tr = A_db[0, 0] + A_db[1, 1] + A_db[2, 2]
    if tr <= -1.0 + 1e-9:
        raise ValueError("attitude error of 180 deg: Psi_e is undefined there")
    k = 1.0 / (2.0 * np.sqrt(1.0 + tr))
    Psi = k * vee(A_db - A_db.T)
    T_Psi = k * (tr * np.eye(3) - A_db.T + 2.0 * np.outer(Psi, Psi))
    return Psi, T_Psi, A_db


@njit
def bus_law(m_b0, J_b0, M_b, K_b1, K_b2, beta_b, gamma_b, lam_sig, delta_sig,
            r_b, A_eb, v_b, w_b, A_ed, Om_d, Om_d_dot, r_d, V_d, V_d_dot):
    """u_b of Eq. (45) with the error model of Eq. (44)."""
    Psi, T_Psi, A_db = attitude_error(A_ed, A_eb)
    A_be = A_eb.T
    x1 = np.concatenate((r_b - r_d, Psi))                               # Eq. (44)
    w_d_b = _mv(A_db.T, Om_d)                                           # Omega_d in the bus frame
    x2 = np.concatenate((v_b - _mv(A_be, V_d), w_b - w_d_b))
    w_e = x2[3:]
    F_tb = np.concatenate((
        -m_b0 * (_mv(A_be, V_d_dot) + np.cross(w_b, v_b) - np.cross(w_b, _mv(A_be, V_d))),
        -np.cross(w_b, _mv(J_b0, w_b)) - _mv(J_b0, np.cross(w_b, w_e)) - _mv(J_b0, _mv(A_db.T, Om_d_dot))))
    x1_dot = np.concatenate((_mv(A_eb, x2[:3]), _mv(T_Psi, x2[3:])))    # T_b x2
    s = x2 + beta_b * sig(x1, gamma_b)                                  # Eq. (45)
    return (-F_tb - K_b1 * np.sign(s) - K_b2 * s
            - gamma_b * _mv(M_b, beta_b * f_ds(x1, lam_sig, delta_sig) ** (gamma_b - 1) * x1_dot))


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
        self.J_b0 = np.asarray(J_b0, dtype=float)
        self.g = gains or BusGains()
        self.M_b = np.zeros((6, 6))
        self.M_b[:3, :3] = self.m_b0 * np.eye(3)
        self.M_b[3:, 3:] = self.J_b0

    @classmethod
    def from_model(cls, model_nominal, gains: BusGains | None = None):
        return cls(model_nominal.mass[0], model_nominal.J_C[0], gains)

    def update(self, r_b, A_eb, v_b, w_b, desired):
        """desired = (A_ed, Omega_d, Omega_d', r_d, V_d, V_d') (DesiredTrajectory.bus)."""
        A_ed, Om_d, Om_d_dot, r_d, V_d, V_d_dot = (np.ascontiguousarray(x, dtype=np.float64) for x in desired)
        g = self.g
        f = lambda x: np.ascontiguousarray(x, dtype=np.float64)
        return bus_law(self.m_b0, self.J_b0, self.M_b, f(g.K_b1), f(g.K_b2), f(g.beta_b), float(g.gamma_b),
                       float(g.lam_sig), float(g.delta_sig), f(r_b), f(A_eb), f(v_b), f(w_b),
                       A_ed, Om_d, Om_d_dot, r_d, V_d, V_d_dot)
