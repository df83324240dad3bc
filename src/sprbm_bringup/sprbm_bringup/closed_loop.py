"""The closed loop of Section V, one control step after another (docs/performance.md):

  plant state -> sensors (each subsystem's own readings, the bus's navigation state, the F/T
  readings with the inputs held over the last step, sensor noise) -> bus law (44)-(45) -> the
  controller's step (interface.StepInput -> StepOutput) -> allocation (5), by the controller's
  declaration (allocation.allocate_into) -> the plant's RK4 step with u_M and u_b held.

It is one function, closed_loop(step, cdata, lp, cap), written once: numba compiles it for a
controller with a compiled step (step(cdata, inp, out) passed as a first-class function of the
one signature interface.step_signature, so the loop names no controller and reads none of its
internals; one compiled loop per type of controller data, cached on disk), and Python runs the
same function for a controller written in Python (step = the controller's own step method), the
reference the tests hold the compiled loop to. Every piece of work in it is a kernel the node
graph calls too: the simulator's sensors and RK4, the bus node's law, the controllers' steps,
the allocator's allocate_into. runner.run builds the loop's data (Loop; a capture's CaptureLoop,
which closed_loop takes split: its Loop, and cap its target's and contact's data) and calls it
in chunks, reporting progress between them.

Timing inside the loop: the controller's share of each step (its step and the allocation) is
read from the CPU's time-stamp counter and converted to seconds with the run's own wall clock.
"""
from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from numba import types as nb_types
from numba.core.extending import intrinsic, lower_builtin, type_callable

from sprbm_control.allocation import MEASURED, RECURSION, G_IM_kernel, allocate_into
from sprbm_control.bus import BusDesired, BusLawState, bus_law_into, bus_scratch
from sprbm_control.interface import StepInput, StepOutput, step_signature
from sprbm_sim._jit import cycle_counter, njit
from sprbm_sim.closure import cut_angles_kernel
from sprbm_sim.contact import capture_step_kernel
from sprbm_sim.fastmath import lu_solve_into, quat_rot_into
from sprbm_sim.plant import (RK4_SAMPLE, PlantInputs, accelerations, generalized_force, rk4_begin, rk4_end,
                             rk4_kernel, rk4_slope, rk4_stage, sensor_wrenches_kernel)
from sprbm_sim.sensors import add_noise_kernel, gather_readings_kernel

# end codes: 0 ran to the end; 1 divergence bound; 2 the plant stopped (sim status); 3 allocation
END_OK, END_DIVERGED, END_PLANT, END_ALLOCATION = 0, 1, 2, 3


class LoopSpec(NamedTuple):
    k0: int                     # this call's first step
    k1: int                     # ... and its last (a run goes in chunks: progress between them)
    n: int                      # the run's last step (no RK4 step after it)
    dt: float
    iq: np.ndarray              # the independent joints' coordinates, for the records
    iv: np.ndarray
    max_angle: float            # the divergence bounds (runner.DIVERGED_ANGLE, DIVERGED_TORQUE)
    max_torque: float
    bus_held: bool              # the diagnostic plant whose bus follows its desired motion
    continuous: bool            # the controller at every RK4 stage (Scenario.timing "continuous")
    consistent: bool            # the F/T read with this step's torque (Scenario.ft_reading "consistent")
    sub: int                    # rows of the desired tables per step: 1, or 2 (continuous: the half steps too)
    alg_tol: float              # the algebraic loop's tolerance on the torques (consistent), N m
    alg_iters: int              # ... and its Newton iterations at most
    alg_fresh: bool             # ... its Jacobian by differences at every step (else when the last one falls short)


class PlantArgs(NamedTuple):
    """The true plant: its model's side (PlantModel), its workspace and its state (in place)."""
    pm: tuple
    d: tuple
    q: np.ndarray
    vI: np.ndarray


class DesiredArgs(NamedTuple):
    """The desired motion at every control instant (every step, and every half step when the
    control is continuous: LoopSpec.sub rows a step), the disturbance and the bus-held plant's bus
    accelerations at each step's start, middle and end."""
    q: np.ndarray               # (sub n + 1, nq)
    v: np.ndarray               # (sub n + 1, nv)
    a: np.ndarray               # (sub n + 1, nv) (bus entries: its desired q_b')
    joints: np.ndarray          # (sub n + 1, nj, 3) each joint's (theta, theta', theta'')
    bus: tuple                  # (A_ed, Omega_d, Omega_d', r_d, V_d, V_d') (DesiredTrajectory.bus_table)
    dist: np.ndarray            # (n + 1, 3, nv) the generalized disturbance (plant.generalized_force)
    a_bus: np.ndarray           # (n + 1, 3, 6)


class SensorArgs(NamedTuple):
    lay: tuple                  # sensors.ReadingLayout
    rd: tuple                   # sensors.SensorReadings, filled every step
    noise: tuple                # sensors.SensorNoise


class Work(NamedTuple):
    """The loop's per-step arrays."""
    ft: np.ndarray              # (nc, 6) the F/T readings (true)
    angles: np.ndarray          # (nc,) the cut angles (true)
    q_m: np.ndarray             # the whole state, F/T readings and cut angles as measured (noise)
    v_m: np.ndarray
    ft_m: np.ndarray
    angles_m: np.ndarray
    u_b: np.ndarray             # (6,) this step's bus wrench
    A_eb: np.ndarray            # (3, 3) the measured bus attitude
    wb: tuple                   # bus.BusScratch: the bus law's scratch (its x1 is Eq. 44's error)
    out: tuple                  # interface.StepOutput
    u_M: np.ndarray             # (n_motors,) this step's motor torques (the last step's until allocated)
    A: np.ndarray               # (nj, n_motors) G_IM at the state (allocation "measured")
    tau: np.ndarray             # (nv,) the motors' generalized force (u_I of "recursion")
    zero6: np.ndarray           # (6,) zeros (no bus wrench in tau)
    status: np.ndarray          # (3,) int: end code, last step, plant status
    fstatus: np.ndarray         # (2,) the plant's closure residual and sigma_min at a stop
    alg: tuple                  # AlgebraicWork: the consistent F/T's Newton solve


class AlgebraicWork(NamedTuple):
    """The algebraic loop u = G(u) of the consistent F/T reading: G maps the motor torques that the
    F/T sensors read to the controller's allocated output (affine for a controller linear in the
    readings); Newton with its Jacobian by differences."""
    u: np.ndarray               # (nm,) the iterate
    g: np.ndarray               # (nm,) G(u)
    J: np.ndarray               # (nm, nm) dG/du
    M: np.ndarray               # (nm, nm) I - J, factored in place
    r: np.ndarray               # (nm,) the right-hand side, then the Newton step
    piv: np.ndarray             # (nm,) int: the factor's pivots
    state: np.ndarray           # (4,) int: phase, difference column, iterations, have a Jacobian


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
    alg_iters: np.ndarray       # (n + 1,) the consistent F/T's Newton iterations (0 when held)
    alg_residual: np.ndarray    # (n + 1,) max |G(u) - u| at its end, N m
    alg_J: np.ndarray           # (n + 1 or 1, nm, nm) its Jacobian at each step (kept when consistent)
    ft: np.ndarray              # (n + 1, nc, 6) the F/T readings the controller read (before noise)


class Loop(NamedTuple):
    spec: LoopSpec
    plant: PlantArgs
    des: DesiredArgs
    bus: tuple                  # bus.BusLaw: Eqs. (44)-(45) with the nominal bus
    sens: SensorArgs
    alloc: tuple                # allocation.AllocationData
    work: Work
    rec: Records


class CaptureArgs(NamedTuple):
    """A capture run's target and contact (sprbm_sim.contact), and their records."""
    cm: tuple                   # contact.ContactModel
    cd: tuple                   # contact.ContactData: the last evaluation's contact
    y: np.ndarray               # (13,) the target's state, in place
    y_rec: np.ndarray           # (n + 1, 13) the target's state at each step
    force: np.ndarray           # (n + 1, nk, 3) each capsule's contact force on the target (ground truth)
    tau_c: np.ndarray           # (n + 1, nv) the robot's generalized contact force, J^T f_c (ground truth)


# Loop's fields and the capture's: the loop with capture_plant for its plant part
CaptureLoop = NamedTuple("CaptureLoop", [*Loop.__annotations__.items(), ("capture", CaptureArgs)])


@njit
def _cycles():
    return cycle_counter()


@njit(borrow=True, inner=True)
def sense_step(k, q, pl, sn, w):
    """The sensors at the plant's current evaluation (configuration q: the step's, or an RK4
    stage's; the F/T readings with the torques w.u_M that its accelerations hold): the F/T
    readings, the cut angles, every subsystem's readings and the bus's, the noise of step k on
    the readings and on the measured whole state."""
    pm, d = pl.pm, pl.d
    sensor_wrenches_kernel(pm.kd, pm.dep, pm.motor_c, w.u_M, d, w.ft)
    cut_angles_kernel(pm.kd, d.R, w.angles, d.s3)
    gather_readings_kernel(sn.lay, q, d.v, w.angles, d.J_axis, w.ft, sn.rd)
    add_noise_kernel(sn.lay, sn.noise, k, sn.rd)
    nz = sn.noise
    for r in range(q.shape[0]):
        w.q_m[r] = q[r] + (nz.q[k, r] if nz.on else 0.0)
    for r in range(d.v.shape[0]):
        w.v_m[r] = d.v[r] + (nz.v[k, r] if nz.on else 0.0)
    for c in range(w.ft.shape[0]):
        w.angles_m[c] = w.angles[c] + (nz.cut[k, c, 0] if nz.on else 0.0)
        for i in range(6):
            w.ft_m[c, i] = w.ft[c, i] + (nz.ft[k, c, i] if nz.on else 0.0)


@njit(borrow=True, inner=True)
def bus_step(row, bus, rd, bus_des, w):
    """u_b of Eq. (45) from the bus's navigation state, the desired bus of table row `row` (False
    at a 180 degree attitude error)."""
    quat_rot_into(rd.bus_q[3:7], w.A_eb)
    A_ed, Om_d, Om_dd, r_d, V_d, V_dd = bus_des
    st = BusLawState(rd.bus_q[:3], w.A_eb, rd.bus_v[:3], rd.bus_v[3:6])
    return bus_law_into(bus, st, BusDesired(A_ed[row], Om_d[row], Om_dd[row], r_d[row], V_d[row], V_dd[row]), w.u_b, w.wb)


@njit(inner=True)
def allocate_step(k, pl, al, w):
    """u_M by the controller's allocation (allocate_into, as the graph's allocator); for
    "recursion" also u_I = G_IM u_M at the state, for the records. False: the working motors no
    longer span the joints."""
    pm, d = pl.pm, pl.d
    if al.mode == MEASURED:             # G_IM at the (true) state
        G_IM_kernel(d.G, d.J_axis, pm.motor_v, pm.motor_c, w.A)
    if not allocate_into(al, w.A, k, w.out.u_I, w.out.parts, w.u_M):
        return False
    if al.mode == RECURSION:            # u_I = G_IM u_M (G^T by rows)
        generalized_force(d.J_axis, pm.motor_v, pm.motor_c, w.u_M, w.zero6, w.zero6, w.tau)
        for i in range(w.out.u_I.shape[0]):
            acc = 0.0
            for r in range(w.tau.shape[0]):
                acc += d.GT[6 + i, r] * w.tau[r]
            w.out.u_I[i] = acc
    return True


@njit(borrow=True, inner=True)
def record_step(k, sp, pl, des, w, rec):
    """Step k's records; True when it is past the divergence bounds."""
    d = pl.d
    row = sp.sub * k
    bad = False
    for i in range(sp.iq.shape[0]):
        rec.x1[k, i] = pl.q[sp.iq[i]] - des.q[row, sp.iq[i]]
        rec.x2[k, i] = d.v[sp.iv[i]] - des.v[row, sp.iv[i]]
        rec.u_I[k, i] = w.out.u_I[i]
        if abs(rec.x1[k, i]) > sp.max_angle:
            bad = True
    for m in range(w.u_M.shape[0]):
        rec.u_M[k, m] = w.u_M[m]
        if not np.isfinite(w.u_M[m]) or abs(w.u_M[m]) > sp.max_torque:
            bad = True
    for i in range(6):
        rec.u_b[k, i] = w.u_b[i]
        rec.bus_err[k, i] = w.wb.x1[i]           # Eq. (44)'s x1 of this step
    for r in range(pl.q.shape[0]):
        rec.q[k, r] = pl.q[r]
    for r in range(d.v.shape[0]):
        rec.v[k, r] = d.v[r]
    for c in range(w.ft.shape[0]):
        for j in range(6):
            rec.ft[k, c, j] = w.ft[c, j]
    return bad


END_ATTITUDE = 4            # observe's: the bus law is undefined (an attitude error of 180 deg)


@njit(borrow=True, first_class=True)
def observe(k, s, lp):
    """Step k's sensors (sense_step) and bus law (bus_step) at the plant's current evaluation:
    the step's state (s = 0) or RK4 stage s's (continuous control); END_OK, or END_ATTITUDE."""
    sp, pl = lp.spec, lp.plant
    sense_step(k, pl.q if s == 0 else pl.d.qs, pl, lp.sens, lp.work)
    row = sp.sub * k + (RK4_SAMPLE[s] if sp.sub == 2 else 0)
    if not bus_step(row, lp.bus, lp.sens.rd, lp.des.bus, lp.work):
        return END_ATTITUDE
    return END_OK


@njit(first_class=True)
def allocate(k, lp):
    """allocate_step: END_OK, or END_ALLOCATION."""
    return END_OK if allocate_step(k, lp.plant, lp.alloc, lp.work) else END_ALLOCATION


@njit(borrow=True, first_class=True)
def record(k, lp):
    """record_step: END_OK, or END_DIVERGED."""
    return END_DIVERGED if record_step(k, lp.spec, lp.plant, lp.des, lp.work, lp.rec) else END_OK


# plant(k, s, op, lp, cap)'s operations
STAGE, SLOPE, FINISH, APPLY = 0, 1, 2, 3


@njit(borrow=True, first_class=True)
def plant(k, s, op, lp, cap):
    """The plant's share of step k at RK4 stage s. STAGE (continuous control, s >= 1): stage s's
    state and terms, and its accelerations with the last torques (what its sensors read). SLOPE
    (continuous): stage s's slope with this stage's torques. FINISH: the step's end from the four
    slopes (continuous), or the whole RK4 step with u_M and u_b held. APPLY: the accelerations at
    the current evaluation with the torques w.u_M (what the F/T sensors then read). Returns END_OK
    or END_PLANT (its status in lp.work). cap: capture_plant's (NO_CAPTURE here, unread)."""
    sp, pl, des, w = lp.spec, lp.plant, lp.des, lp.work
    inp = PlantInputs(w.u_M, w.u_b, des.dist[k], sp.bus_held, des.a_bus[k])
    st, res, sig = 0, 0.0, 0.0
    if op == FINISH:
        if sp.continuous:
            st, res, sig = rk4_end(pl.pm, pl.q, pl.vI, inp, sp.dt, pl.d)
        else:
            st, res, sig = rk4_kernel(pl.pm, pl.q, pl.vI, inp, sp.dt, pl.d)
    elif op == SLOPE:
        if sp.continuous:
            if s == 0:
                st, res, sig = rk4_begin(pl.pm, pl.q, pl.vI, pl.d)
            if st == 0:
                st = rk4_slope(pl.pm, s, inp, pl.d)
    else:
        if op == STAGE:
            st, res, sig = rk4_stage(pl.pm, s, sp.dt, pl.d)
        if st == 0:
            st = _accelerations(k, s, lp)
    return _plant_end(w, st, res, sig)


@njit(borrow=True, inner=True)
def _accelerations(k, s, lp):
    """The accelerations at the plant's current evaluation (step k, RK4 stage s) with the torques
    w.u_M, which the F/T sensors then read (plant's APPLY, and algebra's trial torques); the
    plant's status. A function of its own so that algebra need not call plant with a constant
    operation, which numba would compile as a version of plant of its own."""
    pl, des, w = lp.plant, lp.des, lp.work
    return accelerations(pl.pm, w.u_M, w.u_b, des.dist[k, RK4_SAMPLE[s]], lp.spec.bus_held,
                         des.a_bus[k, RK4_SAMPLE[s]], pl.d)


@njit(borrow=True, inner=True)
def _plant_end(w, st, res, sig):
    """A plant part's end code: END_OK, or END_PLANT with the plant's status, closure residual and
    sigma_min kept in w."""
    if st != 0:
        w.status[0], w.status[2] = END_PLANT, st
        w.fstatus[0], w.fstatus[1] = res, sig
        return END_PLANT
    return END_OK


ST_UNSUPPORTED = 9              # capture_plant's status for an operation it does not have


@njit(borrow=True, first_class=True)
def capture_plant(k, s, op, lp, cap):
    """plant() with the target and the contact (cap: a CaptureLoop's CaptureArgs; the control
    once a step, the F/T read with the torques held, as Scenario.check requires): FINISH, the
    step of robot and target (contact.capture_step_kernel: sub-steps near contact) with u_M and
    u_b held, and the records of the target's state and the contact forces at its end. Returns
    END_OK or END_PLANT."""
    sp, pl, des, w, cp = lp.spec, lp.plant, lp.des, lp.work, cap
    st, res, sig = 0, 0.0, 0.0
    if op == FINISH:
        inp = PlantInputs(w.u_M, w.u_b, des.dist[k], sp.bus_held, des.a_bus[k])
        st, res, sig, _ = capture_step_kernel(pl.pm, cp.cm, pl.q, pl.vI, cp.y, inp, sp.dt, pl.d, cp.cd)
        if st == 0:
            for r in range(cp.y.shape[0]):
                cp.y_rec[k + 1, r] = cp.y[r]
            for j in range(cp.force.shape[1]):
                for r in range(3):
                    cp.force[k + 1, j, r] = cp.cd.force[j, r]
            for r in range(cp.tau_c.shape[1]):
                cp.tau_c[k + 1, r] = cp.cd.tau_c[r]
    else:                        # the other operations are continuous control's and the consistent F/T's
        st = ST_UNSUPPORTED
    return _plant_end(w, st, res, sig)


AGAIN, END_SINGULAR = 5, 6      # algebra's: run the control again; I - dG/du singular
_PHASE, _COL, _ITERS, _HAVE_J = 0, 1, 2, 3      # AlgebraicWork.state
_FIRST, _EVAL, _COLUMN = 0, 1, 2                # its phases


@njit(borrow=True, inner=True)
def _try(alg, w, j):
    """Set the torques the F/T sensors read: the iterate, plus a difference on motor j (j >= 0)."""
    for i in range(alg.u.shape[0]):
        w.u_M[i] = alg.u[i]
    if j >= 0:
        w.u_M[j] += 1e-4 * max(1.0, abs(alg.u[j]))


@njit(borrow=True, inner=True)
def _newton(alg, w):
    """The Newton step: solve (I - J) r = g - u in place (LU with partial pivoting), u += r, and
    the iterate's torques to read next; False when I - J is singular."""
    n = alg.u.shape[0]
    for i in range(n):
        for j in range(n):
            alg.M[i, j] = (1.0 if i == j else 0.0) - alg.J[i, j]
        alg.r[i] = alg.g[i] - alg.u[i]
    if not lu_solve_into(alg.M, alg.r, alg.piv):
        return False
    for i in range(n):
        alg.u[i] += alg.r[i]
    alg.state[_ITERS] += 1
    _try(alg, w, -1)
    return True


@njit(borrow=True, first_class=True)
def algebra(k, s, lp):
    """After each control evaluation (observe, step, allocate): the consistent F/T reading's
    algebraic loop u = G(u) (G: the torques the F/T readings of the motor torques u lead to).
    Newton with dG/du by differences, computed when there is none yet, when the last one did not
    close the loop in one step, or at every step (LoopSpec.alg_fresh); G is affine for a
    controller linear in the readings, so one Newton step closes it. Returns END_OK (the
    torques settled; at once with a held reading), AGAIN (the torques to read are applied: run
    the control again), END_PLANT or END_SINGULAR."""
    sp, w, rec = lp.spec, lp.work, lp.rec
    if not sp.consistent:
        return END_OK
    alg = w.alg
    st, nm = alg.state, alg.u.shape[0]
    if st[_PHASE] == _FIRST:                # G at the held torques: the first iterate
        for i in range(nm):
            alg.u[i] = w.u_M[i]
        st[_PHASE], st[_ITERS] = _EVAL, 1
    elif st[_PHASE] == _EVAL:               # G(u): settled, or a Newton step
        res = 0.0
        for i in range(nm):
            alg.g[i] = w.u_M[i]
            res = max(res, abs(alg.g[i] - alg.u[i]))
        rec.alg_residual[k] = res
        if res <= sp.alg_tol or st[_ITERS] > sp.alg_iters:
            if s == 0:
                rec.alg_iters[k] = st[_ITERS]
            st[_PHASE] = _FIRST
            return END_OK
        if st[_HAVE_J] == 0 or sp.alg_fresh or st[_ITERS] > 1:
            st[_PHASE], st[_COL] = _COLUMN, 0
            _try(alg, w, 0)
        elif not _newton(alg, w):
            return END_SINGULAR
    else:                                   # dG/du_j by a difference
        j = st[_COL]
        h = 1e-4 * max(1.0, abs(alg.u[j]))
        for i in range(nm):
            alg.J[i, j] = (w.u_M[i] - alg.g[i]) / h
        if j + 1 < nm:
            st[_COL] = j + 1
            _try(alg, w, j + 1)
        else:
            st[_HAVE_J], st[_PHASE] = 1, _EVAL
            if s == 0 and rec.alg_J.shape[0] > 1:
                for a in range(nm):
                    for b in range(nm):
                        rec.alg_J[k, a, b] = alg.J[a, b]
            if not _newton(alg, w):
                return END_SINGULAR
    return AGAIN if _plant_end(w, _accelerations(k, s, lp), 0.0, 0.0) == END_OK else END_PLANT


def closed_loop(step, cdata, lp, cap, observe, allocate, record, plant, algebra):
    """Steps lp.spec.k0..k1 of the closed loop (module docstring) with the controller's step
    step(cdata, inp, out) and the loop's kernels (PARTS); returns the end code (also in
    lp.work.status with the last step and the plant's status). Compiled, lp and cap are the
    addresses stash wrote them to (_Loop).

    Each step: the control at the step's state (observe, step, allocate; again until the
    algebraic loop of a consistent F/T reading settles), the records, then the plant: the RK4
    step with the torques held, or, with continuous control, the control again at each RK4
    stage and each stage's slope with its own torques."""
    lp, cap = _loop_of(observe, lp), _capture_of(plant, cap)     # compiled: read at their addresses
    sp, sn, des, w, rec = lp.spec, lp.sens, lp.des, lp.work, lp.rec
    for k in range(sp.k0, sp.k1 + 1):
        w.status[1] = k
        for s in range(4 if sp.continuous else 1):
            if s > 0 and plant(k, s, STAGE, lp, cap) != END_OK:
                return END_PLANT
            row = sp.sub * k + (RK4_SAMPLE[s] if sp.sub == 2 else 0)
            first = s == 0
            end = AGAIN
            while end == AGAIN:
                end = observe(k, s, lp)
                if end != END_OK:
                    break
                c0 = _cycles()
                step(cdata, StepInput(k, sn.rd, w.q_m, w.v_m, w.ft_m, w.angles_m, des.q[row], des.v[row], des.a[row],
                                      des.joints[row], w.u_b), w.out)
                end = allocate(k, lp)
                if first:
                    rec.cycles[k] = _cycles() - c0
                    first = False
                if end == END_OK:
                    end = algebra(k, s, lp)
            if end == END_OK and s == 0:
                end = record(k, lp)
                if end == END_OK and k == sp.n:
                    break
            if end == END_OK and sp.continuous:
                end = plant(k, s, SLOPE, lp, cap)
            if end != END_OK:
                w.status[0] = end
                return end
        if k == sp.n:
            break
        if plant(k, 0, FINISH, lp, cap) != END_OK:
            return END_PLANT
    w.status[0] = END_OK
    return END_OK


PARTS = (observe, allocate, record, plant, algebra)
CAPTURE_PARTS = (observe, allocate, record, capture_plant, algebra)


# -- the compiled loop's entry: the loop's data by address -------------------------------------
# numba builds, for every compiled version of a function called from Python, a wrapper that
# unboxes each argument at each call; for the Loop (nested tuples of ~100 arrays) it was 9 s of
# each closed loop's 15 s of compilation, once per type of controller data. The compiled loop
# takes the Loop and the capture's data instead as the addresses of two byte buffers that stash
# wrote them to (stash: compiled once per type of Loop, whatever the controller), and its first
# line reads them back (_loop_of, _capture_of: in Python the values themselves; compiled, a load
# of the type the parts' signatures name). The buffers hold the arrays' addresses, not the
# arrays: the Loop must outlive the call (_Loop.__call__ holds it), and a buffer is read as the
# type it was written as (_Loop checks the types before each call: another type compiles
# another version).

@intrinsic
def _store(typingctx, value, addr):
    def codegen(context, builder, sig, args):
        builder.store(args[0], builder.inttoptr(args[1], context.get_value_type(sig.args[0]).as_pointer()))
        return context.get_dummy_value()
    return nb_types.void(value, addr), codegen


@njit(borrow=True)
def stash(value, addr):
    """Write value, as compiled code holds it, to the buffer at addr (value_size(its type) bytes)."""
    _store(value, addr)


def value_size(t):
    """The bytes compiled code holds a value of numba type t in (stash's buffer)."""
    from numba.core.registry import cpu_target
    ctx = cpu_target.target_context
    return ctx.get_abi_sizeof(ctx.get_value_type(t))


def _loop_of(observe, lp):
    """The Loop lp is: lp itself, or (in the compiled loop's entry) the Loop at the address lp,
    of the type of observe's third argument."""
    return lp


def _capture_of(plant, cap):
    """The capture's data cap is: cap itself, or (compiled, cap an address) the data at cap, of
    the type of plant's fifth argument."""
    return cap


def _typed_at(position):
    """numba's typing of _loop_of or _capture_of: with an address, the type of the part's argument
    at `position` (their own compiled code: a load, _load_at, no function of its own)."""
    def typing(context):
        def typer(part, addr):
            if isinstance(part, nb_types.FunctionType) and isinstance(addr, nb_types.Integer):
                return part.signature.args[position]
            return None
        return typer
    return typing


def _load_at(context, builder, sig, args):
    return builder.load(builder.inttoptr(args[1], context.get_value_type(sig.return_type).as_pointer()))


type_callable(_loop_of)(_typed_at(2))
type_callable(_capture_of)(_typed_at(4))
lower_builtin(_loop_of, nb_types.FunctionType, nb_types.Integer)(_load_at)
lower_builtin(_capture_of, nb_types.FunctionType, nb_types.Integer)(_load_at)


NO_CAPTURE = np.int64(0)      # a plain loop's capture argument (plant does not read it)


def split(lp):
    """(the Loop, the capture's data) of lp, as closed_loop takes them: a CaptureLoop's Loop
    fields are a Loop like any other, so a capture's loop runs the plain loop's compiled parts
    (observe, allocate, record, algebra) and only its plant part (capture_plant) is its own."""
    if isinstance(lp, CaptureLoop):
        return Loop(*lp[:len(Loop._fields)]), lp.capture
    return lp, NO_CAPTURE


def parts_of(lp):
    """The loop's parts for lp: a CaptureLoop's plant is capture_plant."""
    return CAPTURE_PARTS if isinstance(lp, CaptureLoop) else PARTS


_COMPILED = {}          # per controller kernel: its compiled loops (one per type of data and loop)


def compiled_loop(kernel, cdata, lp, model):
    """The compiled closed_loop for the controller step `kernel` of data `cdata`: numba compiles
    (or loads from its cache) the loop once per type of controller data and its parts (PARTS)
    once, each behind a function pointer, so that a new controller compiles only the loop's own
    few lines. Returns a function of (kernel, cdata, lp)."""
    loops = _COMPILED.setdefault(kernel, [])
    for fn in loops:
        if fn.matches(cdata, lp):
            return fn
    fn = _Loop(kernel, cdata, lp, model)
    loops.append(fn)
    return fn


def _part_signatures(lp):
    """The numba signatures of PARTS for the types of lp (split: the Loop's, the plant's with the
    capture's data too)."""
    from numba import typeof, types
    core, cap = split(lp)
    i64, loop_t, cap_t = types.int64, typeof(core), typeof(cap)
    return (i64(i64, i64, loop_t), i64(i64, loop_t), i64(i64, loop_t), i64(i64, i64, i64, loop_t, cap_t),
            i64(i64, i64, loop_t))


def compile_loop(cdata, lp, model):
    """The compiled closed loop (closed_loop, its Loop and capture by address) for a controller
    step of data `cdata` and the Loop lp, and stash for lp's types (numba compiles them or loads
    them from its cache). It needs the types only: neither the step nor the loop's parts (PARTS)
    is compiled here (_Loop compiles them before its first call), so compile_once compiles every
    controller's loop in one process, the steps in another."""
    from numba import njit as nb_njit, typeof, types
    sig = step_signature(cdata, model)
    for value in split(lp):
        stash.compile((typeof(value), types.intp))
    return nb_njit(types.int64(types.FunctionType(sig), sig.args[0], types.intp, types.intp,
                               *(types.FunctionType(ps) for ps in _part_signatures(lp))),
                   cache=True, _nrt=False, no_cfunc_wrapper=True)(closed_loop)


class _Loop:
    """The compiled loops of one controller kernel for one pair of Python classes of its data and
    of the Loop: numba checks the controller data's exact type at each call (in C, no typeof per
    run), this the Loop's and the capture's (the loop reads them by address), and a call
    whose types differ (an array of another layout) compiles a variant of its own."""

    def __init__(self, kernel, cdata, lp, model):
        self.kernel, self.model = kernel, model
        self.cdata_cls, self.loop_cls = type(cdata), type(lp)
        self.parts = parts_of(lp)
        self.variants = []            # (the Loop's and the capture's numba types, their sizes, the loop)
        self._compile(cdata, lp)

    def matches(self, cdata, lp):
        return type(cdata) is self.cdata_cls and type(lp) is self.loop_cls

    def _compile(self, cdata, lp):
        from numba import typeof
        from numba._dispatcher import compute_fingerprint
        part_sigs = _part_signatures(lp)
        for f, ps in zip(self.parts, part_sigs):
            f.compile(ps.args)
        if getattr(self.kernel, "targetoptions", {}).get("no_cfunc_wrapper"):
            raise ValueError(f"{self.kernel.py_func.__qualname__}: a controller's step is passed to the closed loop as a "
                             "function pointer: compile it with sprbm_sim._jit.njit(first_class=True) or numba's njit")
        self.kernel.compile(step_signature(cdata, self.model).args)
        values = split(lp)
        self.variants.append((tuple(compute_fingerprint(v) for v in values),
                              tuple(value_size(typeof(v)) for v in values), compile_loop(cdata, lp, self.model)))

    def __call__(self, kernel, cdata, lp):
        from numba._dispatcher import compute_fingerprint
        values = split(lp)                           # held until the loop returns (the buffers point into them)
        kinds = tuple(compute_fingerprint(v) for v in values)    # numba's type key, in C: ~30 us, typeof 2.6 ms
        for _ in range(2):
            for vkinds, sizes, disp in self.variants:
                if vkinds != kinds:
                    continue
                bufs = [np.empty(n, np.uint8) for n in sizes]
                for v, b in zip(values, bufs):
                    stash(v, b.ctypes.data)
                try:
                    return disp(kernel, cdata, bufs[0].ctypes.data, bufs[1].ctypes.data, *self.parts)
                except TypeError as exc:
                    if "No matching definition" not in str(exc):
                        raise
            self._compile(cdata, lp)
        raise TypeError(f"{self.kernel.py_func.__qualname__}: no compiled loop for these types")


_RAISED = {END_ATTITUDE: "attitude error of 180 deg: Psi_e is undefined there",
           END_SINGULAR: "consistent F/T: I - dG/du is singular, the algebraic loop has no solution"}


def python_step(ctrl, inp, out):
    """A controller's own step (the Python reference, and any controller without a compiled form)."""
    ctrl.step(inp, out)


def run_loop(lp, model, ctrl, compiled=True, chunk=1000, progress=None):
    """Run lp's steps in chunks (progress(k, n) between them): compiled when the controller has a
    compiled step and `compiled`, else in Python. Returns (end code, last step, controller seconds
    per step (array), wall seconds)."""
    form = ctrl.compiled() if compiled else None
    if form is not None:
        kernel, cdata = form
        fn = compiled_loop(kernel, cdata, lp, model)
        call = lambda loop: fn(kernel, cdata, loop)
    else:
        call = lambda loop: closed_loop(python_step, ctrl, *split(loop), *parts_of(loop))
    sp = lp.spec
    c_start = int(_cycles())
    w0 = time.perf_counter()
    end, k = END_OK, sp.k0
    while k <= sp.k1:
        k1 = min(sp.k1, k + chunk - 1)
        end = call(lp._replace(spec=sp._replace(k0=k, k1=k1)))
        if progress is not None:
            progress(int(lp.work.status[1]), sp.n)
        if end != END_OK:
            break
        k = k1 + 1
    if end in _RAISED:
        raise ValueError(_RAISED[end])
    wall = time.perf_counter() - w0
    cycles = int(_cycles()) - c_start
    per_cycle = wall / cycles if cycles > 0 else np.nan
    return end, int(lp.work.status[1]), lp.rec.cycles * per_cycle, wall


def build_loop(sc, traj, plant, nominal, bus, alloc, n, k0=0, bus_held=False, limits=(1.0, 1e3), half=None,
               alg_tol=1e-10, alg_iters=5, alg_fresh=False, capture=None):
    """The Loop of a run: steps k0..n of the scenario sc with the desired motion traj, on the
    plant (its state is updated in place), the nominal model's bus law `bus` (bus.BusController)
    and allocation data `alloc` (allocation.allocation_data). With continuous control
    (sc.timing) `half` is the desired motion at half steps (dt / 2), whose rows the stages read.
    capture: a contact.CaptureScene whose plant is `plant` (a CaptureLoop: target and contact)."""
    from sprbm_sim.topology import topology
    m = plant.model
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
    joints = topology(m).joints
    iq = np.array([m.q_idx[m.body(j)] for j in joints], dtype=np.int64)
    iv = np.array([m.v_idx[m.body(j)] for j in joints], dtype=np.int64)
    continuous = sc.timing == "continuous"
    if capture is not None:
        sc.check()                      # a capture's timing and F/T reading (Scenario.check)
    if continuous and half is None:
        raise ValueError("continuous control: build_loop needs the desired motion at half steps (half=)")
    table, sub = (half, 2) if continuous else (traj, 1)
    rows = sub * n + 1
    qd, vd, ad = table.q[:rows], table.v[:rows], table.a[:rows].copy()
    bus_tab = tuple(f(x[:rows]) for x in table.bus_table())
    ad[:, 3:6] = bus_tab[2]         # the bus's desired q_b' (pitch-only: the same in both frames)
    ts = np.arange(n + 1) * sc.dt
    stages = [ts + c * sc.dt for c in (0.0, 0.5, 1.0)]
    dist = np.zeros((n + 1, 3, m.nv))  # the generalized disturbance: on the bus, or on the joints
    for c, t in enumerate(stages):
        dist[:, c, :6] = np.asarray(sc.disturbance(t)).T
        dist[:, c, iv] = sc.joint_disturbance(t, len(joints))
    a_bus = np.zeros((n + 1, 3, 6))
    if bus_held:                    # the bus's desired q_b' = [V_d'; Omega_d'] at the stage times
        for c, t in enumerate(stages):
            b = traj.bus_many(t)
            a_bus[:, c, :3], a_bus[:, c, 3:] = b[5], b[2]
    lay = plant.data.layout
    nm, nj, nc = len(m.motors), len(joints), m.nc
    z = np.zeros
    alg = AlgebraicWork(z(nm), z(nm), z((nm, nm)), z((nm, nm)), z(nm), np.zeros(nm, dtype=np.int64),
                        np.zeros(4, dtype=np.int64))
    work = Work(z((nc, 6)), z(nc), z(m.nq), z(m.nv), z((nc, 6)), z(nc), z(6), z((3, 3)), bus_scratch(),
                StepOutput(z(nj), z((nj, 2))), f(plant.u_M).copy(), z((nj, nm)), z(m.nv), z(6),
                np.zeros(3, dtype=np.int64), z(2), alg)
    consistent = sc.ft_reading == "consistent"
    rec = Records(*(np.full((n + 1, d), np.nan) for d in (nj, nj, nj, nm, 6, 6, m.nq, m.nv)),
                  np.zeros(n + 1, dtype=np.int64), np.zeros(n + 1, dtype=np.int64), z(n + 1),
                  z((n + 1 if consistent else 1, nm, nm)), z((n + 1, nc, 6)))
    parts = (LoopSpec(int(k0), int(n), int(n), float(sc.dt), iq, iv, float(limits[0]), float(limits[1]),
                      bool(bus_held), continuous, consistent, sub, float(alg_tol), int(alg_iters), bool(alg_fresh)),
             PlantArgs(plant.pm, plant.ws, plant.q, plant.qI_dot),
             DesiredArgs(f(qd), f(vd), f(ad), f(table.independent_table()[:rows]), bus_tab, f(dist), f(a_bus)),
             bus.law, SensorArgs(lay.arrays, lay.empty(), sc.sensor_noise(m, n)), alloc, work, rec)
    if capture is None:
        return Loop(*parts)
    if capture.plant is not plant:
        raise ValueError("build_loop: capture must be the scene of this plant")
    y_rec = np.full((n + 1, capture.y.shape[0]), np.nan)
    y_rec[k0] = capture.y
    force = np.zeros((n + 1, capture.cd.force.shape[0], 3))
    force[k0] = capture.cd.force
    tau_c = np.zeros((n + 1, m.nv))
    tau_c[k0] = capture.cd.tau_c
    return CaptureLoop(*parts, CaptureArgs(capture.cm, capture.cd, capture.y, y_rec, force, tau_c))
