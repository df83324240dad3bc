"""The offline closed loop of runner.run as one compiled function (docs/performance.md).

The same step as runner.control_step and the node graph, and the same kernels: sensors
(plant.sensor_wrenches_kernel, closure.cut_angles_kernel, then sensors.gather_readings_kernel:
each subsystem's own readings and the bus's navigation state, what the simulator publishes), the
bus law (bus.bus_law_into, Eqs. 44-45), the joint controller (bus_rooted.fused_bus_rooted_kernel
for rft/rpd on the subsystems' stacked own data, and the kernels of controllers/dft.py and
controllers/cft.py), the allocation (distributed.combine_torques_kernel,
allocation.allocate_from_table, allocation.allocate_kernel, Eq. 5) and the
plant's RK4 step (plant.rk4_kernel). What it removes is Python between them: about 0.3 ms per
step. runner.run uses it for every controller it knows; the Python loop stays the reference
(tests/test_closed_loop.py checks the two agree) and serves custom controller objects and the
bus-held diagnostic plant.

Timing inside the loop: the controller's share of each step (joint controller + allocation, as
runner.control_step measures it) is read from the CPU's time-stamp counter and converted to seconds
with the run's own wall clock.
"""
from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from sprbm_control.allocation import G_IM_kernel, allocate_from_table, allocate_kernel
from sprbm_control.bus import BUS_SCRATCH_SHAPE, bus_law_into
from sprbm_control.controllers.cft import SCRATCH_SHAPE as CFT_SCRATCH, cft_kernel
from sprbm_control.controllers.dft import dft_coupled_kernel, dft_law_kernel
from sprbm_control.distributed import combine_torques_kernel
from sprbm_control.laws import ft_acceleration_table
from sprbm_control.bus_rooted import fused_bus_rooted_kernel
from sprbm_sim._jit import cycle_counter, njit
from sprbm_sim.closure import cut_angles_kernel
from sprbm_sim.fastmath import quat_rot_into
from sprbm_sim.plant import generalized_force, reduced_terms_kernel, rk4_kernel, sensor_wrenches_kernel
from sprbm_sim.sensors import add_noise_kernel, gather_readings_kernel, layout_of

RECURSIVE, CENTRALIZED, DECENTRALIZED, DECENTRALIZED_COUPLED = 0, 1, 2, 3
# the branch of each built-in controller (its class's compiled_kind); any other runs the Python loop
BRANCHES = {"recursive": RECURSIVE, "centralized": CENTRALIZED, "decentralized": DECENTRALIZED,
            "decentralized_coupled": DECENTRALIZED_COUPLED}
# end codes: 0 ran to the end; 1 divergence bound; 2 the plant stopped (sim status); 3 allocation
END_OK, END_DIVERGED, END_PLANT, END_ALLOCATION = 0, 1, 2, 3


class RecursiveArgs(NamedTuple):
    """The bus-rooted controller's data (controllers.BusRootedRecursiveController)."""
    st: tuple                   # the subsystems' Stack
    law_pd: np.ndarray
    gains: np.ndarray           # (5, 7) each joint's law row; the finite-time rows for CFT/DFT
    motor_w: np.ndarray
    I_b: np.ndarray
    ws: tuple                   # FusedWorkspace
    parts: np.ndarray
    motor_part: np.ndarray
    motor_cut: np.ndarray
    alive_cuts: np.ndarray


class ScheduleArgs(NamedTuple):
    """The DFT's schedule (controllers.dft: M_ii, c) and its allocation table's pseudoinverse P."""
    M_ii: np.ndarray
    c: np.ndarray
    P: np.ndarray


class LoopSpec(NamedTuple):
    kind: int                   # RECURSIVE, CENTRALIZED, DECENTRALIZED or DECENTRALIZED_COUPLED
    n: int                      # steps 0..n
    dt: float
    iq: np.ndarray              # the independent joints' coordinates, for the records
    iv: np.ndarray
    max_angle: float            # the divergence bounds (runner.DIVERGED_ANGLE, DIVERGED_TORQUE)
    max_torque: float


class PlantArgs(NamedTuple):
    """The plant (true model): its kernel data, closure tables, motor map, state and PlantData."""
    kd: tuple
    support: np.ndarray
    ind: np.ndarray
    dep: np.ndarray
    motor_v: np.ndarray
    motor_c: np.ndarray
    q: np.ndarray
    vI: np.ndarray
    d: tuple


class DesiredArgs(NamedTuple):
    """The desired motion at every step, and the disturbance at k, k + dt/2, k + dt."""
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    A_ed: np.ndarray            # the bus's desired attitude, angular velocity and acceleration,
    Om_d: np.ndarray            # position, velocity and acceleration (DesiredTrajectory.bus_table)
    Om_dd: np.ndarray
    r_d: np.ndarray
    V_d: np.ndarray
    V_dd: np.ndarray
    dist: np.ndarray
    joints: np.ndarray          # (n + 1, 5, 3) each joint's (theta, theta', theta'')


class BusLawArgs(NamedTuple):
    """Eqs. (44)-(45) with the nominal bus (bus.BusController)."""
    m_b0: float
    J_b0: np.ndarray
    M_b: np.ndarray
    K_b1: np.ndarray
    K_b2: np.ndarray
    beta_b: np.ndarray
    gamma_b: float
    lam_sig: float
    delta_sig: float


class ControllerArgs(NamedTuple):
    """The joint controller on the nominal model: the recursive branch's data, the DFT's
    schedule, the reduced model of CFT and the coupled DFT, the working motors."""
    kd: tuple
    rec: tuple
    sch: tuple
    support: np.ndarray
    d: tuple
    alive_motors: np.ndarray
    cft_bus: int                # CFT: how the bus enters (controllers.cft: BUS_IGNORED, BUS_FREE, BUS_WRENCH)
    dft_whole: bool             # dft-paper-whole: F*_i the whole i-th entry of F_t (controllers.dft)


class Records(NamedTuple):
    """The runner's arrays, filled step by step."""
    x1: np.ndarray
    x2: np.ndarray
    u_I: np.ndarray
    u_M: np.ndarray
    u_b: np.ndarray
    bus_err: np.ndarray
    q: np.ndarray
    v: np.ndarray
    cycles: np.ndarray


@njit
def closed_loop_kernel(spec, plant, des, bus, lay, rd, noise, ctrl, out):
    """Runs steps 0..n; returns (end code, last step, plant status, residual, sigma_min). lay, rd:
    where each subsystem's reading comes from, and the readings' buffers; noise: the sensors'
    SensorNoise (sprbm_sim.sensors), also on the whole state that a centralized controller reads."""
    kind, n, dt, iq, iv, max_angle, max_torque = spec
    kd, support, ind, dep, motor_v, motor_c, q, vI, d = plant
    des_q, des_v, des_a, A_ed, Om_d, Om_dd, r_d, V_d, V_dd, dist, des_j = des
    m_b0, J_b0, M_b, K_b1, K_b2, beta_b, gamma_b, lam_sig, delta_sig = bus
    kdn, rec, sch, supn, dn, alive_motors, cft_bus, dft_whole = ctrl
    x1_rec, x2_rec, uI_rec, uM_rec, ub_rec, bus_err, q_rec, v_rec, ctrl_cycles = out
    nc = kd.cut_a.shape[0]
    nm = motor_v.shape[0]
    nj = iq.shape[0]
    ft = np.zeros((nc, 6))
    angles = np.zeros(nc)
    u_M = np.zeros(nm)
    u_I = np.zeros(nj)
    tau = np.zeros(d.v.shape[0])
    zero6 = np.zeros(6)
    x1 = np.zeros(nj)
    x2 = np.zeros(nj)
    ex1, ex2, eqd, rate = np.zeros(nj), np.zeros(nj), np.zeros(nj), np.zeros(nj)
    qdd = np.zeros(nj)
    a_cmd = np.zeros(nj)
    A = np.zeros((nj, nm))
    A_eb = np.zeros((3, 3))
    u_b = np.zeros(6)
    cft_s = np.zeros(CFT_SCRATCH)
    qm, vm = q.copy(), d.v.copy()           # the measured whole state (with the encoders' noise)
    wb = np.zeros(BUS_SCRATCH_SHAPE)        # bus_law_into's scratch; its row 0 is x1 = [r_e; Psi_e]
    for k in range(n + 1):
        v = d.v
        # sensors: F/T at C1-C3 with the inputs held over the last step, the C-motor encoders,
        # then each subsystem's own readings and the bus's navigation state
        sensor_wrenches_kernel(kd, dep, motor_c, u_M, d, ft)
        cut_angles_kernel(kd, d.R, angles, d.s3)
        gather_readings_kernel(lay, q, v, angles, d.J_axis, ft, rd)
        add_noise_kernel(lay, noise, k, rd)
        quat_rot_into(rd.bus_q[3:7], A_eb)
        if not bus_law_into(m_b0, J_b0, M_b, K_b1, K_b2, beta_b, gamma_b, lam_sig, delta_sig, rd.bus_q[:3], A_eb,
                            rd.bus_v[:3], rd.bus_v[3:6], A_ed[k], Om_d[k], Om_dd[k], r_d[k], V_d[k], V_dd[k], u_b, wb):
            raise ValueError("attitude error of 180 deg: Psi_e is undefined there")
        c0 = cycle_counter()
        for i in range(nj):
            x1[i] = q[iq[i]] - des_q[k, iq[i]]
            x2[i] = v[iv[i]] - des_v[k, iv[i]]
            qdd[i] = des_a[k, iv[i]]
        if kind == RECURSIVE:
            fused_bus_rooted_kernel(rec.st, rec.law_pd, rec.gains, rd, des_j[k], rec.motor_w, u_b, rec.I_b, rec.ws,
                                    rec.parts)
            combine_torques_kernel(rec.parts, rec.motor_part, rec.motor_cut, rec.alive_cuts, u_M)
            generalized_force(d.J_axis, motor_v, motor_c, u_M, zero6, zero6, tau)   # u_I = G_IM u_M
            for i in range(nj):
                acc = 0.0
                for r in range(tau.shape[0]):
                    acc += d.GT[6 + i, r] * tau[r]           # G^T by rows (dynamics_terms)
                u_I[i] = acc
        elif kind == DECENTRALIZED:
            for i in range(nj):                  # each joint's own encoder
                th_r = rd.q[rec.st.joint_q[i]]
                rate[i] = rd.v[rec.st.joint_v[i]]
                ex1[i] = th_r - des_j[k, i, 0]
                ex2[i] = rate[i] - des_j[k, i, 1]
                eqd[i] = des_j[k, i, 2]
            dft_law_kernel(k, sch.M_ii, sch.c, rec.gains, ex1, ex2, eqd, rate, u_I)
            allocate_from_table(sch.P, k, u_I, u_M)
        else:
            for r in range(q.shape[0]):
                qm[r] = q[r] + (noise.q[k, r] if noise.on else 0.0)
            for r in range(v.shape[0]):
                vm[r] = v[r] + (noise.v[k, r] if noise.on else 0.0)
            for i in range(nj):
                ex1[i] = qm[iq[i]] - des_q[k, iq[i]]
                ex2[i] = vm[iv[i]] - des_v[k, iv[i]]
            ft_acceleration_table(ex1, ex2, qdd, rec.gains, a_cmd)
            if kind == CENTRALIZED:
                reduced_terms_kernel(kdn, supn, ind, dep, qm, vm, dn)
                cft_kernel(dn.Mr, dn.F, a_cmd, u_b, cft_bus, u_I, cft_s)
            else:
                dft_coupled_kernel(kdn, supn, ind, dep, qm, vm, dn, a_cmd, dft_whole, u_I)
            G_IM_kernel(d.G, d.J_axis, motor_v, motor_c, A)
            if not allocate_kernel(A, alive_motors, u_I, u_M):
                return END_ALLOCATION, k, 0, 0.0, 0.0
        ctrl_cycles[k] = cycle_counter() - c0
        # records
        for i in range(nj):
            x1_rec[k, i] = x1[i]
            x2_rec[k, i] = x2[i]
            uI_rec[k, i] = u_I[i]
        uM_rec[k] = u_M
        ub_rec[k] = u_b
        q_rec[k] = q
        v_rec[k] = v
        for i in range(6):
            bus_err[k, i] = wb[0, i]             # Eq. (44)'s x1 of this step
        bad = False
        for i in range(nm):
            if not np.isfinite(u_M[i]) or abs(u_M[i]) > max_torque:
                bad = True
        for i in range(nj):
            if abs(x1[i]) > max_angle:
                bad = True
        if bad:
            return END_DIVERGED, k, 0, 0.0, 0.0
        if k == n:
            break
        st, res, sig = rk4_kernel(kd, support, ind, dep, motor_v, motor_c, q, vI, u_M, u_b,
                                  dist[k, 0], dist[k, 1], dist[k, 2], dt, False, zero6, zero6, zero6, d)
        if st != 0:
            return END_PLANT, k, st, res, sig
    return END_OK, n, 0, 0.0, 0.0


def run_compiled(ctrl, kind, sc, traj, plant, bus, alloc, iq, iv, rec, limits):
    """Fill rec (the runner's arrays) by closed_loop_kernel; returns (end code, last step, plant
    status, residual, sigma_min, controller seconds per step (array), wall seconds)."""
    from sprbm_control.distributed import motor_sources
    m, nominal = plant.model, ctrl.model
    n = len(rec["t"]) - 1
    qd, vd, ad = traj.q[:n + 1], traj.v[:n + 1], traj.a[:n + 1].copy()
    A_ed, Om, Om_dot, r_d, V_d, V_dd = (x[:n + 1] for x in traj.bus_table())
    ad[:, 3:6] = Om_dot            # the bus's desired q_b' (pitch-only: the same in both frames)
    des_j = traj.independent_table()[:n + 1]
    ts = np.arange(n + 1) * sc.dt
    dist = np.stack([np.asarray(sc.disturbance(ts + c * sc.dt)).T for c in (0.0, 0.5, 1.0)], axis=1)
    g = bus.g
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
    motor_part, motor_cut = motor_sources(m)
    # the recursive branch's data; for the other controllers a stand-in of the same types
    rc = ctrl if kind == RECURSIVE else _stand_in(nominal)
    gains = rc.gains if kind == RECURSIVE else _ft_gains(ctrl)
    recursive = RecursiveArgs(rc.stack, rc.law_pd, gains, rc.motor_w, rc.root.root.I_b, rc.workspace, rc.parts,
                              motor_part, motor_cut, ctrl.alive_cuts if kind == RECURSIVE else np.ones(m.nc, dtype=np.bool_))
    if kind == DECENTRALIZED:
        schedule = ScheduleArgs(ctrl.schedule.M_ii, ctrl.schedule.c, ctrl.allocation.P)
    else:
        schedule = ScheduleArgs(np.zeros((1, 5)), np.zeros((1, 5)), np.zeros((1, len(m.motors), 5)))
    red = getattr(ctrl, "red", None)
    lay = layout_of(m)
    c_start = _cycles_now()
    w0 = time.perf_counter()
    end, last, st, res, sig = closed_loop_kernel(
        LoopSpec(kind, n, float(sc.dt), np.array(iq, dtype=np.int64), np.array(iv, dtype=np.int64), *limits),
        PlantArgs(m.kd, plant.support, plant.ind, plant.dep, plant.motor_v, plant.motor_c, plant.q, plant.qI_dot,
                  plant.data),
        DesiredArgs(f(qd), f(vd), f(ad), A_ed, Om, Om_dot, r_d, V_d, V_dd, f(dist), des_j),
        BusLawArgs(bus.m_b0, bus.J_b0, bus.M_b, f(g.K_b1), f(g.K_b2), f(g.beta_b), float(g.gamma_b),
                   float(g.lam_sig), float(g.delta_sig)),
        lay.arrays, lay.empty(), sc.sensor_noise(m, n),
        ControllerArgs(nominal.kd, recursive, schedule, red.support if red is not None else plant.support,
                       red.data if red is not None else plant.data, np.array(alloc.alive, dtype=np.bool_),
                       int(getattr(ctrl, "bus_mode", 0)), bool(getattr(ctrl, "whole", False))),
        Records(rec["x1"], rec["x2"], rec["u_I"], rec["u_M"], rec["u_b"], rec["bus_err"], rec["q"], rec["v"],
                rec["cycles"]))
    wall = time.perf_counter() - w0
    cycles = _cycles_now() - c_start
    per_cycle = wall / cycles if cycles > 0 else np.nan
    return end, last, st, res, sig, rec["cycles"] * per_cycle, wall


_STAND_INS = {}


def _stand_in(nominal):
    """A bus-rooted controller on the nominal model, whose data fill the recursive branch's
    arguments when another branch runs (numba types every argument)."""
    from sprbm_control.controllers.recursive import RFT
    hit = _STAND_INS.get(id(nominal))
    if hit is None or hit[0] is not nominal:
        hit = _STAND_INS[id(nominal)] = (nominal, RFT(nominal))
    return hit[1]


def _ft_gains(ctrl):
    from sprbm_control.laws import gain_table
    return gain_table(ctrl.g)


@njit
def _cycles():
    return cycle_counter()


def _cycles_now():
    return int(_cycles())
