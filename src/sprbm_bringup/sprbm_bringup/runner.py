"""The offline closed loop of Section V: plant + bus law + joint controller + allocation.

One control step (the same data flow as the node graph, docs/decentralized.md, "What crosses each process boundary"):
plant state -> sensors (joint states, F/T at C1-C3, bus state) -> bus law (44)-(45) and joint
controller -> u_I -> allocation (5) -> u_M -> plant, held for one step (zero-order hold).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

import sprbm_sim as ss
from sprbm_control.allocation import Allocator
from sprbm_control.bus import BusController
from sprbm_control.interface import Desired, Measurement
from sprbm_control.registry import make_controller
from sprbm_control.trajectory import DesiredTrajectory
from sprbm_sim.scenario import Scenario
from sprbm_sim.sensors import layout_of
from sprbm_sim.topology import topology

DIVERGED_ANGLE = 1.0      # rad: an independent-joint error past this is a divergence
DIVERGED_TORQUE = 1e3     # N m


@dataclass
class RunResult:
    controller: str
    scenario: Scenario
    t: np.ndarray
    x1: np.ndarray            # (N, 5) angle errors theta_I - theta_d,I
    x2: np.ndarray            # (N, 5) rate errors
    u_I: np.ndarray           # (N, 5) independent-joint torques
    u_M: np.ndarray           # (N, 7) motor torques after allocation
    u_b: np.ndarray           # (N, 6) bus wrench
    bus_err: np.ndarray       # (N, 6) bus position error (m) and attitude error Psi_e
    ctrl_time: np.ndarray     # (N,) joint controller + allocation compute time per step, s
    q: np.ndarray = None      # (N, 29) plant configuration at each control instant
    v: np.ndarray = None      # (N, 25)
    wall_time: float = 0.0
    diverged_at: float | None = None
    failure: str = ""
    extra: dict = field(default_factory=dict)

    def arrays(self):
        return dict(t=self.t, x1=self.x1, x2=self.x2, u_I=self.u_I, u_M=self.u_M, u_b=self.u_b,
                    bus_err=self.bus_err, ctrl_time=self.ctrl_time)


_TRAJ_CACHE = {}


def desired_trajectory(model, scenario):
    key = (id(model), scenario.start_state, scenario.end_state, scenario.theta1_end, scenario.t_track,
           scenario.duration, scenario.dt, scenario.n_segments, tuple(scenario.stages))
    if key not in _TRAJ_CACHE:
        _TRAJ_CACHE[key] = DesiredTrajectory(model, scenario)
    return _TRAJ_CACHE[key]


def bus_motion_of(traj):
    """The desired bus acceleration q_b' = [v_b'; omega_b'] (bus frame) for the bus-held plant."""
    def f(t):
        _, _, Om_dot, _, _, V_d_dot = traj.bus(t)
        return np.concatenate([V_d_dot, Om_dot])
    return f


def make_stack(controller, sc, model, failed_motors=(), controller_obj=None, traj=None, gains=None):
    """The controllers' side of the loop: (nominal model, joint controller, bus law, allocator).
    A controller with a configure(trajectory) step (the DFT's schedule) is configured here,
    before the run. gains: {key: value} overrides of the controller's gains (sprbm_control.gains)."""
    nominal = ss.load_model(model.path, scale=sc.mass_ratio, body_scale=sc.body_scale, com_offset=sc.com_offset)
    ctrl = controller_obj or make_controller(controller, nominal, failed_motors, gains)
    if traj is not None and hasattr(ctrl, "configure"):
        ctrl.configure(traj)
    return nominal, ctrl, BusController.from_model(nominal), Allocator(nominal, failed_motors)


def control_step(k, sc, traj, plant, ctrl, bus, alloc, noise=None):
    """One control step's computation from the plant's sensors: (u_M, u_I, u_b, compute time,
    desired). The same data flow as the node graph: the subsystems' own readings
    (sprbm_sim.sensors, what the simulator publishes) for the decentralized controllers, the whole
    state for a centralized one, the bus's navigation state for the bus law. noise: the sensors'
    SensorNoise (Scenario.sensor_noise), on the readings and on the whole state."""
    from sprbm_sim.sensors import add_noise_kernel
    from sprbm_sim.spatial import quat_to_rot
    t = k * sc.dt
    q, v = plant.q, plant.v
    lay = layout_of(plant.model)
    ft, angles = plant.cut_wrenches(), plant.cut_angles()
    readings = lay.read(plant, cut_angles=angles, cut_wrenches=ft)
    q_m, v_m = q.copy(), v
    if noise is not None and noise.on:
        add_noise_kernel(lay.arrays, noise, k, readings)
        q_m, v_m = q + noise.q[k], v + noise.v[k]
        ft, angles = ft + noise.ft[k], angles + noise.cut[k, :, 0]
    meas = Measurement(k, t, q_m, v_m, ft, angles, plant.independent_forces, readings)
    qd, vd, ad = traj.at(k)
    bus_des = traj.bus_at(k)
    ad = ad.copy()
    ad[3:6] = bus_des[2]       # the bus's desired q_b' (pitch-only: the same in both frames)
    des = Desired(qd, vd, ad, traj.independent_at(k))
    bq, bv = readings.bus_q, readings.bus_v
    u_b = bus.update(bq[:3], quat_to_rot(bq[3:7]), bv[:3], bv[3:6], bus_des)
    t0 = time.perf_counter()
    u_I = ctrl.update(meas, des, u_b)
    u_M = ctrl.motor_torques if getattr(ctrl, "returns_motor_torques", False) else alloc.allocate(q, u_I)
    return u_M, u_I, u_b, time.perf_counter() - t0, des, bus_des


def _compiled_kind(ctrl, bus_held, compiled):
    """Which branch of closed_loop_kernel runs this controller (its class's compiled_kind), or
    None for the Python loop (any other controller, or the bus-held diagnostic plant)."""
    from .closed_loop import BRANCHES
    kind = getattr(type(ctrl), "compiled_kind", None)
    if not compiled or bus_held or kind is None or not getattr(ctrl, "fused", True):
        return None
    return BRANCHES[kind]


def run(controller="rft", scenario: Scenario | None = None, model=None, failed_motors=(), progress=None,
        controller_obj=None, bus_held=False, compiled=True, gains=None):
    """Run the scenario with one controller; returns a RunResult (a divergence ends the run early
    and is recorded, not raised). bus_held: the diagnostic plant whose bus follows its desired
    motion exactly. compiled: the whole loop in one compiled call (closed_loop.py) for rft, rpd,
    cft and dft; False, or any other controller, runs the Python loop (the reference). gains:
    {key: value} overrides of the controller's gains (sprbm_control.gains, e.g. a --gains file)."""
    sc = scenario or Scenario()
    if not (sc.dt > 0):
        raise ValueError(f"dt must be positive, got {sc.dt}")
    if not (sc.duration > 0):
        raise ValueError(f"duration must be positive, got {sc.duration}")
    model = model or ss.load_model()
    traj = desired_trajectory(model, sc)
    nominal, ctrl, bus, alloc = make_stack(controller, sc, model, failed_motors, controller_obj, traj, gains)
    from sprbm_sim.spatial import euler_zyx_to_rot, rot_to_quat
    q0 = ss.set_bus_pose(model, traj.q0.copy(), (0, 0, 0), rot_to_quat(euler_zyx_to_rot(sc.attitude_start)))
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    if sc.initial_offset is not None:       # off the desired start; the plant closes the loops again
        q0[iq] += np.asarray(sc.initial_offset, dtype=float)
    plant = ss.Plant(model, q0, bus_motion=bus_motion_of(traj) if bus_held else None)
    n = int(round(sc.duration / sc.dt))
    rec = {k: np.full((n + 1, d), np.nan) for k, d in
           (("x1", 5), ("x2", 5), ("u_I", 5), ("u_M", 7), ("u_b", 6), ("bus_err", 6), ("q", model.nq), ("v", model.nv))}
    ctrl_time = np.zeros(n + 1)
    t_arr = np.arange(n + 1) * sc.dt
    diverged, failure = None, ""
    wall0 = time.perf_counter()
    from sprbm_control.bus import attitude_error
    from sprbm_sim.spatial import quat_to_rot
    last = n
    kind = _compiled_kind(ctrl, bus_held, compiled)
    if kind is not None:
        from .closed_loop import END_ALLOCATION, END_DIVERGED, END_PLANT, run_compiled
        rec["t"] = t_arr
        rec["cycles"] = np.zeros(n + 1, dtype=np.int64)
        end, last, st, res, sig, ctrl_time, wall = run_compiled(ctrl, kind, sc, traj, plant, bus, alloc, iq, iv, rec,
                                                                (DIVERGED_ANGLE, DIVERGED_TORQUE))
        if end == END_DIVERGED:
            diverged, failure = last * sc.dt, "error or torque past the divergence bound"
        elif end == END_PLANT:
            try:
                plant.check_status(st, res, sig)          # the same error text as the Python loop's
            except ss.SimulationError as e:
                diverged, failure = last * sc.dt, e.reason
        elif end == END_ALLOCATION:
            diverged, failure = last * sc.dt, "allocation: the working motors no longer span the joints"
        if progress is not None:
            progress(last, n)
        sl = slice(0, last + 1)
        return RunResult(controller, sc, t_arr[sl], rec["x1"][sl], rec["x2"][sl], rec["u_I"][sl], rec["u_M"][sl],
                         rec["u_b"][sl], rec["bus_err"][sl], ctrl_time[sl], rec["q"][sl], rec["v"][sl], wall,
                         diverged, failure)
    noise = sc.sensor_noise(model, n)
    for k in range(n + 1):
        q, v = plant.q, plant.v
        u_M, u_I, u_b, ctrl_time[k], des, bus_des = control_step(k, sc, traj, plant, ctrl, bus, alloc, noise)
        rec["x1"][k] = q[iq] - des.q[iq]
        rec["x2"][k] = v[iv] - des.v[iv]
        rec["u_I"][k], rec["u_M"][k], rec["u_b"][k] = u_I, u_M, u_b
        rec["q"][k], rec["v"][k] = q, v
        rec["bus_err"][k, :3] = q[:3] - bus_des[3]
        rec["bus_err"][k, 3:] = attitude_error(bus_des[0], quat_to_rot(q[3:7]))[0]
        bad = (not np.all(np.isfinite(u_M))) or np.abs(rec["x1"][k]).max() > DIVERGED_ANGLE \
            or np.abs(u_M).max() > DIVERGED_TORQUE
        if bad:
            diverged, failure, last = k * sc.dt, "error or torque past the divergence bound", k
            break
        if progress is not None:
            progress(k, n)
        if k == n:
            break
        try:
            plant.step(sc.dt, u_M, u_b, disturbance=sc.disturbance)
        except ss.SimulationError as exc:
            diverged, failure, last = exc.t, exc.reason, k
            break
    wall = time.perf_counter() - wall0
    sl = slice(0, last + 1)
    return RunResult(controller, sc, t_arr[sl], rec["x1"][sl], rec["x2"][sl], rec["u_I"][sl], rec["u_M"][sl],
                     rec["u_b"][sl], rec["bus_err"][sl], ctrl_time[sl], rec["q"][sl], rec["v"][sl], wall,
                     diverged, failure)
