"""The external generalized force on each joint from the subsystems' own readings: a
generalized-momentum observer per subsystem (De Luca and Mattone, 2003), on the quantities the
bus-rooted recursion passes anyway (docs/control-design.md, "Contact estimation").

Subsystem i carries the links of its joint and, through its children, every link outboard of it
(its subtree). The subtree's spatial momentum in the frame of the joint's first link (body 1),

    H_i = sum_k X_k^T I_k V_k                       (each link's I V carried in by Eq. (8)'s X^T)

obeys, in that moving frame, H_i' + V_1 x* H_i = (the wrenches from outside the subtree)
(Featherstone's f = I a + v x* I v summed over the links). From outside come: the joint's wrench,
whose moment about the axis S is the joint's motor torque tau_i (0 at the passive #12B); the
cut joints whose other side is outside the subtree, measured whole by their F/T sensors (a cut
inside the subtree is read by both its sides' subsystems with opposite signs and cancels); and
the contact. Projected on S (constant in body 1's frame), p_i = S^T H_i:

    p_i' = tau_i + beta_i + tau_c,i,       beta_i = S^T B_i - S^T (V_1 x* H_i)          (O1)

B_i the F/T wrenches carried in like H_i, tau_c,i = S^T (the contact wrenches on the subtree),
the joint's entry of the open tree's generalized contact force J^T f_c. The observer's residual

    r_i = K_O (p_i(t) - p_i(0) - int_0^t (tau_i + beta_i + r_i) ds)                  (O2)

has r_i' = K_O (tau_c,i - r_i): the contact's generalized force through a first-order lag of
time constant 1 / K_O, from velocities only (no accelerations). What a subsystem reads: its links'
twists (pass 1), its own F/T sensors and inertias, its joint's torque over the last step, and
from each child the child's H and B carried to the link it hangs from (two wrenches, like pass
2's messages). Discrete at the control step k: over the step that ends at k, tau is the torque
held over it (the loop's zero-order hold), and beta's integral the trapezoid of its readings at
the step's two ends. (The start's readings hold the torques of the step before, the end's those
of the step: the F/T sensors respond at once to a change of torque. Measured on the scripted
impact of docs/control-design.md, the trapezoid's error is two thirds of the end's alone.)
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.fastmath import crf_add, mv6, x_tf_into

from .allocation import combined_torque
from .recursion import ft_body_wrenches_kernel

DEFAULT_GAIN = 500.0            # K_O, 1/s: a 2 ms lag


class ObserverWork(NamedTuple):
    """The observer's state and scratch over a Stack's rows (observer_work)."""
    h: np.ndarray               # (nb, 6) each row's subtree momentum, its frame
    b: np.ndarray               # (nb, 6) ... and its F/T readings (whole) as wrenches, carried in likewise
    t6: np.ndarray              # (6,) a carried wrench
    p: np.ndarray               # (ns,) p_i of (O1), this step
    beta: np.ndarray            # (ns,) beta_i of (O1), this step
    beta_last: np.ndarray       # (ns,) ... the last step's
    p0: np.ndarray              # (ns,) p_i at the first step
    integral: np.ndarray        # (ns,) the integral of (O2)
    r: np.ndarray               # (ns,) the estimate of tau_c,i
    tau: np.ndarray             # (ns,) each joint's motor torque held over the step that follows
    started: np.ndarray         # (1,) int: 0 before the first step


def observer_work(st):
    """An ObserverWork for the Stack st (sprbm_sim.subsystem.stack)."""
    nb, ns = st.kd.parent.shape[0], st.n_bodies.shape[0]
    z = np.zeros
    return ObserverWork(z((nb, 6)), z((nb, 6)), z(6), z(ns), z(ns), z(ns), z(ns), z(ns), z(ns), z(ns),
                        np.zeros(1, dtype=np.int64))


@njit(borrow=True)
def subtree_momenta(st, fw, r, ow):
    """p_i and beta_i of (O1) for every subsystem of the Stack st at the readings r, fw being the
    FusedWorkspace after pass 1 (its rows' X and V, the cut entries' encoder angles:
    bus_rooted.fused_inbound). End -> root: each subsystem carries its links' rows into body 1,
    then hands body 1's row, carried to the link it hangs from, to its parent (the message)."""
    kd, w = st.kd, fw.work
    h, b, t6 = ow.h, ow.b, ow.t6
    ns = st.n_bodies.shape[0]
    for s in range(ns):
        g = st.ghost[s]
        for a in range(6):
            h[g, a] = 0.0
            b[g, a] = 0.0
        for i in range(st.n_bodies[s]):
            j = st.bodies[s, i]
            mv6(kd.I_body[j], w.V[j], h[j])                            # I_k V_k
            for a in range(6):
                b[j, a] = 0.0
    ft_body_wrenches_kernel(kd, r.ft, fw.angles, fw.all_cuts, b, fw.s3, bool(True))
    for kk in range(ns - 1, -1, -1):
        s = st.order[kk]
        for i in range(st.n_bodies[s] - 1, -1, -1):
            j = st.bodies[s, i]
            lam = kd.parent[j]
            x_tf_into(w.X[j], kd.p_place[j], h[j], t6)                  # X_j^T: into the parent's frame
            for a in range(6):
                h[lam, a] += t6[a]
            x_tf_into(w.X[j], kd.p_place[j], b[j], t6)
            for a in range(6):
                b[lam, a] += t6[a]
        j1 = st.bodies[s, 0]
        S, H = kd.axis[j1], h[j1]
        for a in range(6):
            t6[a] = 0.0
        crf_add(w.V[j1], H, t6)                                         # V_1 x* H_i
        ow.p[s] = S[0] * H[0] + S[1] * H[1] + S[2] * H[2]
        ow.beta[s] = S[0] * (b[j1, 0] - t6[0]) + S[1] * (b[j1, 1] - t6[1]) + S[2] * (b[j1, 2] - t6[2])
        pa, g = st.attach[s], st.ghost[s]
        if pa >= 0:                                                     # the message to the parent
            for a in range(6):
                h[pa, a] += h[g, a]
                b[pa, a] += b[g, a]


@njit(borrow=True, inner=True)
def observer_update(ow, gain, dt):
    """(O2) at this step from p and beta (subtree_momenta) and the torques held over the step
    that ends here (ow.tau): ow.r, the estimate of each joint's tau_c. The first step starts it
    (r = 0)."""
    ns = ow.p.shape[0]
    if ow.started[0] == 0:
        for s in range(ns):
            ow.p0[s] = ow.p[s]
            ow.integral[s] = 0.0
            ow.r[s] = 0.0
        ow.started[0] = 1
    else:
        for s in range(ns):
            ow.integral[s] += dt * (ow.tau[s] + 0.5 * (ow.beta_last[s] + ow.beta[s]) + ow.r[s])
            ow.r[s] = gain * (ow.p[s] - ow.p0[s] - ow.integral[s])
    for s in range(ns):
        ow.beta_last[s] = ow.beta[s]


@njit(borrow=True, inner=True)
def held_torques(st, parts, passive, ow):
    """Each joint's motor torque from this step's torque parts, held over the next step: the
    allocation's u0 + u_C u1 at a motor joint (allocation.combined_torque), 0 at the passive one
    (its C motors act through the cuts, which the F/T sensors read whole)."""
    for s in range(st.n_bodies.shape[0]):
        ow.tau[s] = combined_torque(parts, passive, s) if st.active[s] else 0.0
