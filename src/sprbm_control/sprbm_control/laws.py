"""The finite-time and PD laws of Sections IV-V, per independent joint (scalars or arrays).

Readings of the printed equations (docs/control-design.md):
- Eq. (32) gives the virtual control both terms, alpha_z = -K_a1 x1 - K_a2 sig(x1)^nu (RFT,
  Eq. (40): FiniteTimeGains.paper()). Eq. (47) and (49) print only the sig term, alpha_z =
  -K_alpha sig(x1)^nu (and nu_z for nu_alpha): that is K_a1 = 0, K_a2 = K_alpha
  (FiniteTimeGains.printed(), the `cft-paper` and `dft-paper` gains); the improved `cft` and
  `dft` keep the linear term, which the bounds (35)-(38) need.
- Eq. (43): near x1 = 0 the threshold f_ds replaces |x1| only inside the derivative of
  sig(x1)^nu, where |x1|^(nu-1) would be infinite; alpha_z itself keeps sig(x1)^nu.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sprbm_sim._jit import njit


@dataclass(frozen=True)
class FiniteTimeGains:
    """Section V: K_a1 = K_a2 = 15, nu = 0.8, K_z1 = diag(1.2, 1, 1, 1, 1), K_z2 = 1e-4."""
    K_a1: np.ndarray = None
    K_a2: np.ndarray = None
    nu: float = 0.8
    K_z1: np.ndarray = None
    K_z2: np.ndarray = None
    lam_sig: float = 1e-3
    delta_sig: float = 1e-3

    @staticmethod
    def paper(n=5):
        return FiniteTimeGains(K_a1=np.full(n, 15.0), K_a2=np.full(n, 15.0), nu=0.8,
                               K_z1=np.array([1.2, 1.0, 1.0, 1.0, 1.0])[:n], K_z2=np.full(n, 1e-4))

    @staticmethod
    def printed(n=5):
        """Eq. (47) and (49) as printed: alpha_z = -K_alpha sig(x1)^nu, K_alpha = 15 (no linear
        term: K_a1 = 0), alpha_z' = -nu K_alpha f_ds(x1)^(nu-1) x1', z2 = x2 + K_alpha sig(x1)^nu."""
        g = FiniteTimeGains.paper(n)
        return FiniteTimeGains(K_a1=np.zeros(n), K_a2=g.K_a2, nu=g.nu, K_z1=g.K_z1, K_z2=g.K_z2)


def finite_time_acceleration(x1, x2, qdd_d, g: FiniteTimeGains, idx=slice(None)):
    """The bracket of Eq. (40) (and of (47), (49)): the commanded joint acceleration
    q_d'' + alpha_z' - x1 - K_z1 sig(z2)^nu - K_z2 sgn(z2), with z2 = x2 - alpha_z (Eq. (31)), for
    the joints idx (an index: a scalar; a slice or nothing: an array)."""
    Ka1, Ka2, Kz1, Kz2 = (np.atleast_1d(np.asarray(a)[idx]) for a in (g.K_a1, g.K_a2, g.K_z1, g.K_z2))
    x1, x2, qdd_d = (np.broadcast_to(np.atleast_1d(np.asarray(a, dtype=float)), Ka1.shape) for a in (x1, x2, qdd_d))
    out = np.array([ft_acceleration_scalar(x1[k], x2[k], qdd_d[k], Ka1[k], Ka2[k], g.nu, Kz1[k], Kz2[k],
                                           g.lam_sig, g.delta_sig) for k in range(len(Ka1))])
    return out[0] if isinstance(idx, (int, np.integer)) else out


@njit(borrow=True)
def ft_acceleration_scalar(x1, x2, qdd_d, K_a1, K_a2, nu, K_z1, K_z2, lam_sig, delta_sig):
    """finite_time_acceleration for one joint (compiled; the fused recursion uses it)."""
    s1 = np.sign(x1) * abs(x1) ** nu                                          # sig(x1)^nu, Eq. (33)
    alpha = -K_a1 * x1 - K_a2 * s1                                            # Eq. (32)
    z2 = x2 - alpha                                                           # Eq. (31)
    fd = abs(x1) if abs(x1) >= lam_sig else abs(delta_sig)                    # Eq. (43)
    alpha_dot = -K_a1 * x2 - K_a2 * nu * fd ** (nu - 1) * x2
    return qdd_d + alpha_dot - x1 - K_z1 * np.sign(z2) * abs(z2) ** nu - K_z2 * np.sign(z2)   # Eq. (40)


def gain_table(ft_gains: FiniteTimeGains):
    """The finite-time gains as one (n, 7) array for the compiled loops, a row per joint:
    (K_a1, K_a2, nu, K_z1, K_z2, lambda_sig, Delta_sig)."""
    g = ft_gains
    n = len(g.K_a1)
    out = np.zeros((n, 7))
    for i in range(n):
        out[i] = (g.K_a1[i], g.K_a2[i], g.nu, g.K_z1[i], g.K_z2[i], g.lam_sig, g.delta_sig)
    return out


@njit(borrow=True, inner=True)
def ft_acceleration_table(x1, x2, qdd_d, gains, out):
    """The bracket of Eq. (40) for every joint, gains from gain_table (compiled loops)."""
    for i in range(out.shape[0]):
        g = gains[i]
        out[i] = ft_acceleration_scalar(x1[i], x2[i], qdd_d[i], g[0], g[1], g[2], g[3], g[4], g[5], g[6])


@dataclass(frozen=True)
class PDGains:
    """Eq. (50): K_P = [30, 10, 10, 10, 30], K_D = [20, 6, 6, 6, 15]."""
    K_P: np.ndarray = None
    K_D: np.ndarray = None

    @staticmethod
    def paper():
        return PDGains(K_P=np.array([30.0, 10, 10, 10, 30]), K_D=np.array([20.0, 6, 6, 6, 15]))
