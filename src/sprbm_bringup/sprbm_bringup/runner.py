"""The offline closed loop of Section V: plant + bus law + joint controller + allocation.

One control step (the same data flow as the node graph, docs/decentralized.md, "What crosses each
process boundary"): plant state -> sensors (joint states, F/T at the cuts, bus state) -> bus law
(44)-(45) and the controller's step -> allocation (5) by the controller's declaration -> u_M ->
plant, held for one step (zero-order hold). run() builds the run's data and hands it to the one
closed loop of closed_loop.py (compiled, or the same function in Python).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

import sprbm_sim as ss
from sprbm_control.allocation import allocation_data
from sprbm_control.bus import BusController
from sprbm_control.registry import make_controller
from sprbm_control.trajectory import DesiredTrajectory
from sprbm_sim.contact import CaptureScene, scenario_capture
from sprbm_sim.scenario import Scenario
from sprbm_sim.topology import topology

DIVERGED_ANGLE = 1.0      # rad: an independent-joint error past this is a divergence
DIVERGED_TORQUE = 1e3     # N m


@dataclass
class RunResult:
    controller: str
    scenario: Scenario
    t: np.ndarray
    x1: np.ndarray            # (N, nj) angle errors theta_I - theta_d,I
    x2: np.ndarray            # (N, nj) rate errors
    u_I: np.ndarray           # (N, nj) independent-joint torques
    u_M: np.ndarray           # (N, n_motors) motor torques after allocation
    u_b: np.ndarray           # (N, 6) bus wrench
    bus_err: np.ndarray       # (N, 6) bus position error (m) and attitude error Psi_e
    ctrl_time: np.ndarray     # (N,) joint controller + allocation compute time per step, s
    q: np.ndarray = None      # (N, nq) plant configuration at each control instant
    v: np.ndarray = None      # (N, nv)
    wall_time: float = 0.0
    diverged_at: float | None = None
    failure: str = ""
    extra: dict = field(default_factory=dict)

    def arrays(self):
        out = dict(t=self.t, x1=self.x1, x2=self.x2, u_I=self.u_I, u_M=self.u_M, u_b=self.u_b,
                   bus_err=self.bus_err, ctrl_time=self.ctrl_time)
        for key in ("target", "contact_force", "contact_tau", "contact_estimate"):   # a capture's, an observer's
            if key in self.extra:
                out[key] = self.extra[key]
        return out


def desired_trajectory(model, scenario):
    """The scenario's desired motion on `model` (DesiredTrajectory, the closure solved at every
    step). A caller that runs one scenario many times (a study's worker) builds it once and
    hands it to run(trajectory=)."""
    return DesiredTrajectory(model, scenario)


def bus_motion_of(traj):
    """The desired bus acceleration q_b' = [v_b'; omega_b'] (bus frame) for the bus-held plant."""
    def f(t):
        _, _, Om_dot, _, _, V_d_dot = traj.bus(t)
        return np.concatenate([V_d_dot, Om_dot])
    return f


def nominal_model(model, sc):
    """The controllers' nominal model of the scenario: the mass ratio, per-body scatter and
    centre-of-mass offsets on the plant's model file, on the bodies sc.model_error says (all; the
    links only, the bus exact; none)."""
    if sc.model_error == "none":
        return ss.load_model(model.path)
    if sc.model_error == "links":               # the bus exact: its own factor undoes the ratio and scatter
        scale = np.ones(model.nb) if sc.body_scale is None else np.array(sc.body_scale, dtype=float)
        scale[0] = 1.0 / sc.mass_ratio
        com = None if sc.com_offset is None else np.array(sc.com_offset, dtype=float)
        if com is not None:
            com[0] = 0.0
        return ss.load_model(model.path, scale=sc.mass_ratio, body_scale=scale, com_offset=com)
    return ss.load_model(model.path, scale=sc.mass_ratio, body_scale=sc.body_scale, com_offset=sc.com_offset)


def make_stack(controller, sc, model, failed_motors=(), controller_obj=None, traj=None, gains=None):
    """The controllers' side of the loop: (nominal model, joint controller, bus law, allocation
    data). The controller is configured with the trajectory (its tables before the run); its
    torques are allocated by its declaration (allocation.allocation_data). gains: {key: value}
    overrides of the controller's gains (sprbm_control.gains)."""
    from dataclasses import replace
    from sprbm_control.bus import BusGains
    nominal = nominal_model(model, sc)
    ctrl = controller_obj or make_controller(controller, nominal, failed_motors, gains)
    if traj is not None:
        ctrl.configure(traj)
    alloc = allocation_data(ctrl.allocation, nominal, failed_motors, None if traj is None else traj.q)
    g = BusGains()
    bus_gains = replace(g, K_b1=g.K_b1 * sc.bus_gain, K_b2=g.K_b2 * sc.bus_gain) if sc.bus_gain != 1.0 else g
    return nominal, ctrl, BusController.from_model(nominal, bus_gains), alloc


def initial_state(model, sc, traj):
    """The plant's initial configuration: the desired start, the bus turned to its start attitude,
    the scenario's initial offset on the independent joints (the plant closes the loops again)."""
    from sprbm_sim.spatial import euler_zyx_to_rot, rot_to_quat
    q0 = ss.set_bus_pose(model, traj.q0.copy(), (0, 0, 0), rot_to_quat(euler_zyx_to_rot(sc.attitude_start)))
    if sc.initial_offset is not None:
        joints = topology(model).joints
        q0[[model.q_idx[model.body(j)] for j in joints]] += np.asarray(sc.initial_offset, dtype=float)
    return q0


@dataclass
class PreparedRun:
    """A run's data before its first step (prepare): the checked scenario, its model, the
    controller, the plant, the capture's scene (or None) and the closed loop's data."""
    controller: str
    scenario: Scenario
    model: object
    ctrl: object
    plant: object
    scene: object
    n: int
    lp: tuple


def prepare(controller="rft", scenario: Scenario | None = None, model=None, failed_motors=(),
            controller_obj=None, gains=None, trajectory=None, loop_options=None):
    """run()'s data, built and checked, without a step run (run's arguments; compile_once
    compiles a controller's loop from it)."""
    from .closed_loop import build_loop
    from dataclasses import replace
    sc = (scenario or Scenario()).check()
    if not (sc.dt > 0):
        raise ValueError(f"dt must be positive, got {sc.dt}")
    if not (sc.duration > 0):
        raise ValueError(f"duration must be positive, got {sc.duration}")
    model = model or ss.load_model()
    traj = trajectory or desired_trajectory(model, sc)
    half = desired_trajectory(model, replace(sc, dt=sc.dt / 2)) if sc.timing == "continuous" else None
    nominal, ctrl, bus, alloc = make_stack(controller, sc, model, failed_motors, controller_obj, traj, gains)
    capture = scenario_capture(model, sc)        # a target and contact (Fig. 6's stage 3), or None
    scene = None
    if capture is None:
        plant = ss.Plant(model, initial_state(model, sc, traj))
    else:
        scene = CaptureScene(model, initial_state(model, sc, traj), capture[0], capture[1])
        plant = scene.plant
    n = int(round(sc.duration / sc.dt))
    lp = build_loop(sc, traj, plant, nominal, bus, alloc, n, bus_held=sc.bus == "held",
                    limits=(DIVERGED_ANGLE, DIVERGED_TORQUE), half=half, capture=scene, **(loop_options or {}))
    return PreparedRun(controller, sc, model, ctrl, plant, scene, n, lp)


def run(controller="rft", scenario: Scenario | None = None, model=None, failed_motors=(), progress=None,
        controller_obj=None, compiled=True, gains=None, trajectory=None, loop_options=None):
    """Run the scenario with one controller; returns a RunResult (a divergence ends the run early
    and is recorded, not raised); the scenario's hypotheses (sc.bus "held": the plant whose bus
    follows its desired motion exactly, ...) shape the simulation. compiled: the closed loop
    compiled when the controller has a compiled step (closed_loop.py); False runs the same loop
    in Python (the reference). gains: {key: value}
    overrides of the controller's gains (sprbm_control.gains, e.g. a --gains file). trajectory:
    the scenario's desired motion on `model`, when the caller has it (desired_trajectory).
    loop_options: closed_loop.build_loop's settings of the algebraic loop (alg_tol, ...)."""
    from .closed_loop import END_ALLOCATION, END_DIVERGED, END_PLANT, run_loop
    pr = prepare(controller, scenario, model, failed_motors, controller_obj, gains, trajectory, loop_options)
    sc, model, ctrl, plant, scene, n, lp = pr.scenario, pr.model, pr.ctrl, pr.plant, pr.scene, pr.n, pr.lp
    end, last, ctrl_time, wall = run_loop(lp, model, ctrl, compiled, progress=progress)
    diverged, failure = None, ""
    if end == END_DIVERGED:
        diverged, failure = last * sc.dt, "error or torque past the divergence bound"
    elif end == END_PLANT:
        plant.t = last * sc.dt
        try:
            plant.check_status(int(lp.work.status[2]), *lp.work.fstatus)       # the plant's own error text
        except ss.SimulationError as e:
            diverged, failure = last * sc.dt, e.reason
    elif end == END_ALLOCATION:
        diverged, failure = last * sc.dt, "allocation: the working motors no longer span the joints"
    rec = lp.rec
    sl = slice(0, last + 1)
    t_arr = np.arange(n + 1) * sc.dt
    extra = dict(ft=rec.ft[sl])                  # the F/T readings the controller read
    if scene is not None:                        # the target's state, the contact forces on it (truth)
        extra.update(target=lp.capture.y_rec[sl], contact_force=lp.capture.force[sl], contact_tau=lp.capture.tau_c[sl])
    extra.update({key: a[sl] for key, a in ctrl.records().items()})   # the controller's own (Controller.records)
    if sc.ft_reading == "consistent":           # the algebraic loop: how it converged, its Jacobian
        extra.update(alg_iters=rec.alg_iters[sl], alg_residual=rec.alg_residual[sl], alg_J=rec.alg_J[sl])
    return RunResult(controller, sc, t_arr[sl], rec.x1[sl], rec.x2[sl], rec.u_I[sl], rec.u_M[sl], rec.u_b[sl],
                     rec.bus_err[sl], ctrl_time[sl], rec.q[sl], rec.v[sl], wall, diverged, failure, extra)


def control_step(k, sc, traj, plant, stack, compiled=False):
    """One control step of the closed loop at step k from the plant's current state (its held
    u_M is what the F/T sensors read): (u_M, u_I, u_b), copies. stack: make_stack's (nominal,
    controller, bus law, allocation data)."""
    from .closed_loop import END_ALLOCATION, build_loop, run_loop
    nominal, ctrl, bus, alloc = stack
    lp = build_loop(sc, traj, plant, nominal, bus, alloc, k, k0=k, limits=(DIVERGED_ANGLE, DIVERGED_TORQUE))
    end = run_loop(lp, plant.model, ctrl, compiled)[0]
    if end == END_ALLOCATION:
        raise ValueError(f"step {k}: allocation: the working motors no longer span the joints")
    w = lp.work
    return w.u_M.copy(), w.out.u_I.copy(), w.u_b.copy()
