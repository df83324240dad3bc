"""``rft-compliant``: rft with each joint yielding to the contact it feels, for the capture
(docs/control-design.md, "Compliant capture").

Each subsystem estimates the contact's generalized force on its joint from its own readings
(observer.py, (O1)-(O2)), and an admittance per joint turns it into an offset e_i of the joint's
desired motion, which rft then tracks:

    M_i e_i'' + D_i e_i' + K_i e_i = r_i                                    (A1)
    theta_d,i -> theta_d,i + e_i  (and its rate and acceleration)

with the force limiter: where |r_i| passes the joint's share of the link bearing limit,
tau_lim,i = F_lim l_i (l_i the largest distance from the joint's axis to a link surface it
carries, at the desired start), the damping falls as D_i tau_lim,i / |r_i| (A2): the joint gives
way faster the harder it is pushed. Everything a joint reads is its own (its estimate, its
admittance's state, its own limit): decentralized as rft. (A1) is integrated semi-implicitly at
the control step; the observer and the admittance advance once per control step (a repeated call
at the same step reuses them: the consistent F/T's algebraic loop then reads the first iterate's
estimate, continuous control the step's start; the torque held over the step is the last call's).
It is meant for the capture's zero-order hold with the F/T read with the held torques.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.contact import LINK_FORCE_LIMIT
from sprbm_sim.topology import topology

from ..bus_rooted import fused_inbound, fused_outbound
from ..observer import DEFAULT_GAIN, held_torques, observer_update, observer_work, subtree_momenta
from ..registry import register
from .recursive import RFT, RecursionData


@dataclass(frozen=True)
class Compliance:
    """(A1)-(A2)'s parameters, per joint (a number is every joint's), and the observer's gain."""
    M: object = 2.0             # kg m^2
    D: object = 10.0            # N m s / rad
    K: object = 10.0            # N m / rad: back to the desired motion once the contact is gone
    force_limit: float = LINK_FORCE_LIMIT   # N, the link bearing limit F_lim
    observer_gain: float = DEFAULT_GAIN     # K_O of (O2), 1/s
    deadband: float = 0.1       # N m: an estimate under it drives nothing (A3)
    feedback: float = 0.0       # kappa of (A4): the estimate's share added to a motor joint's torque
    on: bool = True             # False: the estimate only (the stiff rft's torques)

    def table(self, n, dt):
        """(n, 3) rows (M, D, K), checked, with the observer's gain against the step dt."""
        cols = []
        for k in "MDK":
            a = np.asarray(getattr(self, k), dtype=float)
            if a.ndim > 1 or (a.ndim == 1 and len(a) != n):
                raise ValueError(f"compliance: {k}: expected a number or a list of {n}, got {getattr(self, k)!r}")
            cols.append(np.broadcast_to(a, (n,)))
        rows = np.stack(cols, axis=1)
        if not np.all(np.isfinite(rows)) or np.any(rows[:, 0] <= 0) or np.any(rows[:, 1:] < 0):
            raise ValueError("compliance: M must be positive, D and K non-negative, per joint")
        if not (self.force_limit > 0 and self.observer_gain > 0):
            raise ValueError("compliance: force_limit and observer_gain must be positive")
        if self.observer_gain * dt > 1.0:                # (O2)'s pole 1 - K_O dt: past 1, it rings; past 2, unstable
            raise ValueError(f"compliance: observer_gain {self.observer_gain:g} /s times the step {dt:g} s passes 1")
        return np.ascontiguousarray(rows)


class CompliantData(NamedTuple):
    rec: RecursionData          # rft's
    ow: tuple                   # observer.ObserverWork
    gain: float                 # K_O
    dt: float                   # the control step
    adm: np.ndarray             # (nj, 3) (M, D, K) of (A1)
    limit: np.ndarray           # (nj,) tau_lim of (A2), N m
    on: bool
    deadband: float
    feedback: float
    r: np.ndarray               # (nj,) the estimate past the deadband
    e: np.ndarray               # (nj, 3) each joint's offset, its rate and acceleration
    des: np.ndarray             # (nj, 3) the desired motion rft tracks
    k_last: np.ndarray          # (1,) int: the step the observer last advanced at
    passive: int                # the passive joint's row (its part carries u_C)
    est: np.ndarray             # (n, nj) the estimate at each step (the run's record)


@njit(borrow=True)
def admittance_kernel(adm, limit, r, dt, e):
    """(A1)-(A2) over one control step, semi-implicit: each joint's offset e (nj, 3) driven by its
    estimate r."""
    for i in range(e.shape[0]):
        M, D, K = adm[i, 0], adm[i, 1], adm[i, 2]
        if abs(r[i]) > limit[i]:
            D = D * limit[i] / abs(r[i])                                 # (A2)
        e[i, 2] = (r[i] - D * e[i, 1] - K * e[i, 0]) / M                 # (A1)
        e[i, 1] += dt * e[i, 2]
        e[i, 0] += dt * e[i, 1]


@njit(borrow=True, first_class=True)
def compliant_step(d, inp, out):
    """rft's passes with the observer after pass 1 and, when on, the admittance's offsets on each
    joint's desired motion before pass 2."""
    rec = d.rec
    fused_inbound(rec.st, inp.readings, rec.ws)
    if inp.k != d.k_last[0]:                    # once per control step
        subtree_momenta(rec.st, rec.ws, inp.readings, d.ow)
        observer_update(d.ow, d.gain, d.dt)
        for i in range(d.r.shape[0]):                                   # (A3)
            x = d.ow.r[i]
            d.r[i] = x - d.deadband if x > d.deadband else (x + d.deadband if x < -d.deadband else 0.0)
        if d.on:
            admittance_kernel(d.adm, d.limit, d.r, d.dt, d.e)
        row = min(inp.k, d.est.shape[0] - 1)
        for i in range(d.ow.r.shape[0]):
            d.est[row, i] = d.ow.r[i]
        d.k_last[0] = inp.k
    for i in range(d.des.shape[0]):
        for c in range(3):
            d.des[i, c] = inp.joints[i, c] + d.e[i, c]                  # e stays 0 when off
    fused_outbound(rec.st, rec.law_pd, rec.gains, inp.readings, d.des, inp.u_b, rec.I_b, rec.ws, out.parts)
    if d.on:
        for i in range(d.r.shape[0]):                                   # (A4)
            if rec.st.active[i]:
                out.parts[i, 0] += d.feedback * d.r[i]
    held_torques(rec.st, out.parts, d.passive, d.ow)


def lever_arms(model, q, joints):
    """l_i of (A2): for each joint, the largest distance from its axis to the surface of a link it
    carries (the model file's cylinders, their radius added) at the configuration q."""
    from sprbm_sim.api import kinematics
    from sprbm_sim.kinematics import support_matrix
    from sprbm_sim.model import cylinder_ends
    R, p, _ = kinematics(model, q)
    carried = support_matrix(model)                     # (nb, nv): speed k moves body b
    out = np.zeros(len(joints))
    for s, j in enumerate(joints):
        i = model.body(j)
        o, a = p[i], R[i] @ model.axis[i]
        for b in range(model.nb):
            cyl = cylinder_ends(model.shapes.get(model.body_names[b])) if carried[b, model.v_idx[i]] else None
            if cyl is None:
                continue
            for end in cyl[:2]:
                x = p[b] + R[b] @ end - o
                out[s] = max(out[s], np.linalg.norm(x - (x @ a) * a) + cyl[2])
    return out


@register("rft-compliant")
class CompliantRFT(RFT):
    """rft with the contact observer and the admittance (A1)-(A2) on each joint (module
    docstring); Compliance(on=False): the stiff rft's torques, with the estimate recorded."""

    family, variant = None, "improved"
    offline_only = True         # the joint nodes do not run the observer yet (docs/node-graph.md)
    changes = RFT.changes + (
        ("each joint's desired motion offset by an admittance (A1) driven by its own contact estimate "
         "(the momentum observer (O1)-(O2)), its damping reduced past the bearing limit (A2)",
         "the capture's third stage, which the paper leaves to future work: compliance for the contact", "(40)"),)

    def __init__(self, model_nominal, failed_motors=(), ft_gains=None, compliance=None):
        super().__init__(model_nominal, failed_motors=failed_motors, ft_gains=ft_gains)
        self.compliance = compliance or Compliance()
        self.data_c = None

    def configure(self, trajectory):
        """The limits at the desired start and the estimate's record for the run's steps."""
        c = self.compliance
        joints = topology(self.model).joints
        adm = c.table(len(joints), float(trajectory.sc.dt))
        limit = c.force_limit * lever_arms(self.model, trajectory.q[0], joints)
        z = np.zeros
        self.data_c = CompliantData(self.data, observer_work(self.data.st), float(c.observer_gain),
                                    float(trajectory.sc.dt), adm, limit, bool(c.on), float(c.deadband),
                                    float(c.feedback), z(len(joints)), z((len(joints), 3)),
                                    z((len(joints), 3)), np.full(1, -1, dtype=np.int64),
                                    int(joints.index(topology(self.model).passive[0])),
                                    np.full((len(trajectory.q), len(joints)), np.nan))
        return self

    def compiled(self):
        if self.data_c is None:
            raise RuntimeError("rft-compliant: configure(trajectory) first (its limits and records are sized from it)")
        return compliant_step, self.data_c

    def step(self, inp, out):
        compliant_step(self.compiled()[1], inp, out)

    def records(self):
        """The run's per-step arrays beyond the loop's: each joint's contact estimate, N m."""
        return {"contact_estimate": self.data_c.est}
