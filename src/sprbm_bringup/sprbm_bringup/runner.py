"""The offline closed loop of Section V: plant + bus law + joint controller + allocation.

One control step (the same data flow as the node graph, README "One control step"):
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
from sprbm_control.controllers import Desired, Measurement, make_controller
from sprbm_control.trajectory import DesiredTrajectory, Scenario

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
           scenario.duration, scenario.dt, scenario.n_segments)
    if key not in _TRAJ_CACHE:
        _TRAJ_CACHE[key] = DesiredTrajectory(model, scenario)
    return _TRAJ_CACHE[key]


def run(controller="rft", scenario: Scenario | None = None, model=None, failed_motors=(), progress=None,
        controller_obj=None):
    """Run the scenario with one controller; returns a RunResult (a divergence ends the run early
    and is recorded, not raised)."""
    sc = scenario or Scenario()
    if not (sc.dt > 0):
        raise ValueError(f"dt must be positive, got {sc.dt}")
    if not (sc.duration > 0):
        raise ValueError(f"duration must be positive, got {sc.duration}")
    model = model or ss.load_model()
    nominal = ss.load_model(model.path, scale=sc.mass_ratio)
    traj = desired_trajectory(model, sc)
    ctrl = controller_obj or make_controller(controller, nominal)
    bus = BusController.from_model(nominal)
    alloc = Allocator(nominal, failed_motors)
    from sprbm_sim.spatial import euler_zyx_to_rot, rot_to_quat
    q0 = ss.set_bus_pose(model, traj.q0.copy(), (0, 0, 0), rot_to_quat(euler_zyx_to_rot(sc.attitude_start)))
    plant = ss.Plant(model, q0)
    n = int(round(sc.duration / sc.dt))
    rec = {k: np.full((n + 1, d), np.nan) for k, d in
           (("x1", 5), ("x2", 5), ("u_I", 5), ("u_M", 7), ("u_b", 6), ("bus_err", 6))}
    ctrl_time = np.zeros(n + 1)
    t_arr = np.arange(n + 1) * sc.dt
    diverged, failure = None, ""
    wall0 = time.perf_counter()
    from sprbm_control.bus import attitude_error
    from sprbm_sim.spatial import quat_to_rot
    last = n
    for k in range(n + 1):
        t = k * sc.dt
        q, v = plant.q, plant.v
        meas = Measurement(k, t, q.copy(), v, plant.cut_wrenches())
        qd, vd, ad = traj.at(k)
        A_ed, Om, Om_dot, r_d, V_d, V_d_dot = bus_des = traj.bus(t)
        ad = ad.copy()
        ad[3:6] = Om_dot           # the bus's desired q_b' (pitch-only: the same in both frames)
        des = Desired(qd, vd, ad)
        A_eb = quat_to_rot(q[3:7])
        u_b = bus.update(q[:3], A_eb, v[:3], v[3:6], bus_des)
        t0 = time.perf_counter()
        u_I = ctrl.update(meas, des)
        u_M = alloc.allocate(q, u_I)
        ctrl_time[k] = time.perf_counter() - t0
        iq = [model.q_idx[model.body(j)] for j in ("1", "11", "21", "31", "12B")]
        iv = [model.v_idx[model.body(j)] for j in ("1", "11", "21", "31", "12B")]
        rec["x1"][k] = q[iq] - qd[iq]
        rec["x2"][k] = v[iv] - vd[iv]
        rec["u_I"][k], rec["u_M"][k], rec["u_b"][k] = u_I, u_M, u_b
        rec["bus_err"][k, :3] = q[:3] - r_d
        rec["bus_err"][k, 3:] = attitude_error(A_ed, A_eb)[0]
        bad = (not np.all(np.isfinite(u_M))) or np.abs(rec["x1"][k]).max() > DIVERGED_ANGLE \
            or np.abs(u_M).max() > DIVERGED_TORQUE
        if bad:
            diverged, failure, last = t, "error or torque past the divergence bound", k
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
                     rec["u_b"][sl], rec["bus_err"][sl], ctrl_time[sl], wall, diverged, failure)
