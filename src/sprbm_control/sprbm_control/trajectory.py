"""Desired trajectories (Section V): the 4-3-.-3-4 polynomial planner and the scenario.

A 4-3-.-3-4 trajectory has a quartic first and last segment and cubic segments between, with
position, velocity and acceleration continuous at every knot and zero velocity and acceleration at
both ends (Fig. 7). The paper does not give its via points: here the knots are equally spaced in
time and the via positions lie on the smooth step x0 + (x1 - x0) s(t/T), s = 10t^3 - 15t^4 + 6t^5,
which the planner then interpolates (documented choice; n_segments=5 by default).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sprbm_sim._jit import njit
from sprbm_sim.scenario import Scenario
from sprbm_sim.closure import (closure_bias_kernel, dependent_solve, factor_dependent, independent_map_factored,
                               newton_closure)
from sprbm_sim.data import Data
from sprbm_sim.kinematics import body_twists


class Poly434:
    """One scalar 4-3-.-3-4 trajectory from x0 at t0 to x1 at t0 + T, held outside."""

    def __init__(self, x0, x1, T, t0=0.0, n_segments=5, vias=None):
        if not T > 0:
            raise ValueError(f"duration must be positive, got {T}")
        if n_segments < 2:
            raise ValueError("a 4-3-.-3-4 trajectory needs at least 2 segments")
        self.x0, self.x1, self.T, self.t0, self.n = float(x0), float(x1), float(T), float(t0), int(n_segments)
        knots = np.linspace(0.0, T, self.n + 1)
        if vias is None:
            tau = knots / T
            s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
            pos = self.x0 + (self.x1 - self.x0) * s
        else:
            pos = np.concatenate([[x0], np.asarray(vias, dtype=float), [x1]])
            if pos.shape != (self.n + 1,):
                raise ValueError(f"expected {self.n - 1} via points")
        self.knots = knots
        self.coef = self._solve(knots, pos)

    def _degrees(self):
        return [4] + [3] * (self.n - 2) + [4]

    def _solve(self, knots, pos):
        deg = self._degrees()
        off = np.cumsum([0] + [d + 1 for d in deg])
        N = off[-1]
        A = np.zeros((N, N))
        b = np.zeros(N)
        row = 0

        def basis(d, t, der):
            out = np.zeros(d + 1)
            for k in range(der, d + 1):
                c = 1.0
                for m in range(der):
                    c *= k - m
                out[k] = c * t ** (k - der)
            return out

        for s, d in enumerate(deg):
            h = knots[s + 1] - knots[s]
            A[row, off[s]:off[s + 1]] = basis(d, 0.0, 0)      # local time from the segment start
            b[row] = pos[s]
            row += 1
            A[row, off[s]:off[s + 1]] = basis(d, h, 0)
            b[row] = pos[s + 1]
            row += 1
        for s in range(self.n - 1):
            h = knots[s + 1] - knots[s]
            for der in (1, 2):
                A[row, off[s]:off[s + 1]] = basis(deg[s], h, der)
                A[row, off[s + 1]:off[s + 2]] = -basis(deg[s + 1], 0.0, der)
                row += 1
        for der in (1, 2):
            A[row, off[0]:off[1]] = basis(deg[0], 0.0, der)
            row += 1
            h = knots[-1] - knots[-2]
            A[row, off[-2]:off[-1]] = basis(deg[-1], h, der)
            row += 1
        assert row == N
        sol = np.linalg.solve(A, b)
        return [sol[off[s]:off[s + 1]] for s in range(self.n)]

    def table(self, ts):
        """(position, velocity, acceleration) arrays at the times ts (vectorized __call__)."""
        tl = np.asarray(ts, dtype=float) - self.t0
        seg = np.clip(np.searchsorted(self.knots, tl, side="right") - 1, 0, self.n - 1)
        u = tl - self.knots[seg]
        p, v, a = np.zeros_like(u), np.zeros_like(u), np.zeros_like(u)
        for s, c in enumerate(self.coef):
            m = seg == s
            us = u[m]
            p[m] = sum(c[k] * us ** k for k in range(len(c)))
            v[m] = sum(k * c[k] * us ** (k - 1) for k in range(1, len(c)))
            a[m] = sum(k * (k - 1) * c[k] * us ** (k - 2) for k in range(2, len(c)))
        before, after = tl <= 0, tl >= self.T
        p[before], p[after] = self.x0, self.x1
        v[before | after] = 0.0
        a[before | after] = 0.0
        return p, v, a

    def __call__(self, t):
        """(position, velocity, acceleration) at time t."""
        tl = float(t) - self.t0
        if tl <= 0:
            return self.x0, 0.0, 0.0
        if tl >= self.T:
            return self.x1, 0.0, 0.0
        s = min(int(np.searchsorted(self.knots, tl, side="right")) - 1, self.n - 1)
        c = self.coef[s]
        u = tl - self.knots[s]
        p = sum(c[k] * u ** k for k in range(len(c)))
        v = sum(k * c[k] * u ** (k - 1) for k in range(1, len(c)))
        a = sum(k * (k - 1) * c[k] * u ** (k - 2) for k in range(2, len(c)))
        return p, v, a


class Chain:
    """Poly434 profiles one after the other (each holds its end outside its interval, and each
    starts where the previous ends): the sum of their deviations."""

    def __init__(self, profiles):
        self.parts = list(profiles)

    def table(self, ts):
        rows = [p.table(ts) for p in self.parts]
        pos = sum(r[0] for r in rows) - sum(p.x0 for p in self.parts[1:])
        return pos, sum(r[1] for r in rows), sum(r[2] for r in rows)

    def __call__(self, t):
        p, v, a = self.table(np.array([float(t)]))
        return float(p[0]), float(v[0]), float(a[0])


class DesiredTrajectory:
    """The desired motion of every joint and of the bus, at the control instants.

    Independent joints and the bus pitch follow Poly434 profiles; the dependent joints follow
    from the closure at each instant (Section V: "desired dependent joints from the closure"),
    with their speeds from Eq. (27) and their accelerations from J v' + J' v = 0."""

    def __init__(self, model, scenario: Scenario, table=True):
        import sprbm_sim as ss
        self.model, self.sc = model, scenario
        self.data = Data(model)
        from sprbm_sim.scenario import STAGES
        from sprbm_sim.topology import BUS, topology
        topo = topology(model)
        joints = scenario.independent_joints or topo.joints
        base = topo.children[BUS]                    # the rotational base: the subsystem on the bus
        stages = tuple(scenario.stages)
        T = scenario.t_track / len(stages)           # each stage the same planner over its share
        legs = [(STAGES[s] if len(stages) > 1 else (scenario.start_state, scenario.end_state)) for s in stages]
        from sprbm_sim.contact import scenario_states
        states = scenario_states(model, scenario)  # the model file's, and stage 3's clamp
        self.profiles = []
        for j in joints:
            parts, x = [], None
            for i, (a, b) in enumerate(legs):
                x0 = states[a][j] if x is None else x
                x = scenario.theta1_end if j in base else states[b][j]     # theta_1 held after stage 1
                parts.append(Poly434(x0, x, T, t0=i * T, n_segments=scenario.n_segments))
            self.profiles.append(parts[0] if len(parts) == 1 else Chain(parts))
        # the bus turns to its end attitude during the first stage and holds it
        self.att = [Poly434(a0, a1, T, n_segments=scenario.n_segments)
                    for a0, a1 in zip(scenario.attitude_start, scenario.attitude_end)]
        self.q0 = ss.table2_state(model, scenario.start_state, data=self.data)
        n = int(round(scenario.duration / scenario.dt)) + 1
        self.t = np.arange(n) * scenario.dt
        self.ind_q = np.array([model.q_idx[model.body(j)] for j in joints])
        self.ind_v = np.array([model.v_idx[model.body(j)] for j in joints])
        if table:
            self._build(ss)

    def independent(self, t):
        """(theta_d, theta_d', theta_d'') of the five independent joints at time t."""
        out = np.array([p(t) for p in self.profiles])
        return out[:, 0], out[:, 1], out[:, 2]

    def bus(self, t):
        """Desired bus attitude matrix A_e,d, angular velocity and acceleration (desired frame),
        position, velocity and acceleration (inertial)."""
        return tuple(x[0] for x in self._bus_rows(np.array([float(t)])))

    def bus_many(self, ts):
        """DesiredTrajectory.bus at the times ts (s), as arrays (bus_table's layout)."""
        return self._bus_rows(np.asarray(ts, dtype=float))

    def bus_table(self):
        """DesiredTrajectory.bus at every control instant, as arrays (A_ed (n, 3, 3), Omega_d,
        Omega_d', r_d, V_d, V_d' (n, 3)); built once."""
        if getattr(self, "_bus_table", None) is None:
            self._bus_table = self._bus_rows(self.t)
        return self._bus_table

    def _bus_rows(self, ts):
        from sprbm_sim.spatial import rpy_to_rot_many       # euler_zyx_to_rot's product
        e = [p.table(ts) for p in self.att]
        # only a pitch moves in the paper's scenario; general Euler rates would need the
        # kinematic map, which we apply for the single-axis case it covers exactly
        if np.any(e[0][1] != 0) or np.any(e[2][1] != 0):
            raise NotImplementedError("desired attitude: only pitch-only profiles are supported")
        n = len(ts)
        A = rpy_to_rot_many(e[0][0], e[1][0], e[2][0])
        Om, Om_dot = np.zeros((n, 3)), np.zeros((n, 3))
        Om[:, 1], Om_dot[:, 1] = e[1][1], e[1][2]
        return (np.ascontiguousarray(A), Om, Om_dot, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))

    def _build(self, ss):
        m = self.model
        n = len(self.t)
        k_end = min(int(round(self.sc.t_track / self.sc.dt)), n - 1)
        prof = np.array([p.table(self.t[:k_end + 1]) for p in self.profiles])          # (nj, 3, k_end + 1)
        self.q = np.zeros((n, m.nq))
        self.v = np.zeros((n, m.nv))
        self.a = np.zeros((n, m.nv))
        data = self.data
        st, k = desired_motion_kernel(data.pm, self.ind_q.astype(np.int64), self.q0.copy(),
                                      np.ascontiguousarray(prof.transpose(1, 2, 0)), data.ws, self.q, self.v, self.a)
        if st != 0:
            raise ss.ClosureError(self.t[k], f"the desired motion does not close at t = {self.t[k]:.3f} s "
                                  f"({'singular' if st == 2 else 'no closed configuration'})")
        self.q[k_end + 1:] = self.q[k_end]       # stable stage: hold (zero speed and acceleration)

    def sparse_at(self, k):
        """Desired (q, v, v') at step k with only what the controllers read filled: the five
        independent joints and the bus's desired q_b' (no closure solve; the node graph's path).
        From tables of the whole run, built once."""
        k = min(k, len(self.t) - 1)
        q = np.zeros(self.model.nq)
        v = np.zeros(self.model.nv)
        a = np.zeros(self.model.nv)
        tab = self.independent_at(k)
        q[self.ind_q], v[self.ind_v], a[self.ind_v] = tab[:, 0], tab[:, 1], tab[:, 2]
        a[3:6] = self.bus_table()[2][k]
        return q, v, a

    def independent_table(self):
        """(n, 5, 3): (theta_d, theta_d', theta_d'') of each independent joint at every control
        instant, rows in the order of ind_q / ind_v; built once."""
        if getattr(self, "_ind_table", None) is None:
            tab = np.array([p.table(self.t) for p in self.profiles])                  # (5, 3, n)
            self._ind_table = np.ascontiguousarray(tab.transpose(2, 0, 1))
        return self._ind_table

    def independent_at(self, k):
        """(5, 3): independent_table at step k (held after the end)."""
        return self.independent_table()[min(k, len(self.t) - 1)]

    def bus_at(self, k):
        """DesiredTrajectory.bus at step k (held after the end), from bus_table."""
        k = min(k, len(self.t) - 1)
        return tuple(x[k] for x in self.bus_table())

    def at(self, k):
        """Desired (q, v, v') at control step k (held after the end)."""
        k = min(k, len(self.t) - 1)
        return self.q[k], self.v[k], self.a[k]


def _constraint_bias(model, q, v):
    """gamma = J' v at (q, v) (the slow path of desired_motion_kernel's accelerations, for tests)."""
    from sprbm_sim.closure import closure_bias_kernel
    from sprbm_sim.kinematics import body_twists, forward_kinematics
    ws = Data(model).ws
    forward_kinematics(model.kd, q, ws.R, ws.p, ws.Rrel, ws.X)
    body_twists(model.kd, ws.X, v, ws.V, ws.V_t)
    closure_bias_kernel(model.kd, ws)
    return ws.gam.copy()


@njit
def desired_motion_kernel(pm, ind_q, q, prof, d, Q, V, A):
    """The desired motion of every joint at the instants of prof (3, n, nj: the independent
    joints' angles, rates and accelerations): the independent joints from the profiles, the
    dependent ones from the closure (Newton from the previous instant), their speeds from
    Eq. (27), v = G q_I, and their accelerations from J v' + J' v = 0. Returns (status, row): 0
    when every row closed."""
    kd, support, ind, dep = pm.kd, pm.support, pm.ind, pm.dep
    th, thd, thdd = prof[0], prof[1], prof[2]
    nI = ind.shape[0]
    vI = np.zeros(nI)
    aI = np.zeros(nI)
    for k in range(th.shape[0]):
        for i in range(ind_q.shape[0]):
            q[ind_q[i]] = th[k, i]
            vI[6 + i] = thd[k, i]
            aI[6 + i] = thdd[k, i]
        it, res = newton_closure(kd, support, dep, q, 1e-12, np.int64(50), d)
        if it < 0 or factor_dependent(d.J, dep, d.JDT, d.N, d.LN) <= 0.0:
            return 2, k
        if res > 1e-10:
            return 1, k
        independent_map_factored(d.J, ind, dep, d.JDT, d.LN, d.G, d.col, d.tmp)
        for r in range(V.shape[1]):
            acc = 0.0
            acc2 = 0.0
            for c in range(nI):
                acc += d.G[r, c] * vI[c]
                acc2 += d.G[r, c] * aI[c]
            V[k, r] = acc
            A[k, r] = acc2
        body_twists(kd, d.X, V[k], d.V, d.V_t)
        closure_bias_kernel(kd, d)
        dependent_solve(d.JDT, d.LN, d.gam, d.col, d.tmp)
        for r in range(dep.shape[0]):
            A[k, dep[r]] += d.col[r]
        Q[k] = q
    return 0, th.shape[0] - 1
