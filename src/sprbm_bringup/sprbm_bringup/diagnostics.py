"""The loop-gain diagnostic (docs/control-design.md): the spectral radius of the one-step map
u_k = C(sensors(plant(x_{k-1}, u_{k-1}))) linearized in u_{k-1}, i.e. of du_k/du_{k-1}.

The F/T wrench at C1-C3 is read with the previous step's torques applied, which closes a loop
inside the sampled controller: a radius above 1 means a torque error grows from step to step
even with the state frozen. Computed by central finite differences through the real plant, the
real sensors and the real controller (no linear model involved)."""
from __future__ import annotations

import numpy as np

import sprbm_sim as ss


def jacobian_of_map(f, u0, eps=1e-6):
    """Central-difference Jacobian of f at u0."""
    u0 = np.asarray(u0, dtype=float)
    cols = []
    for j in range(len(u0)):
        d = np.zeros_like(u0)
        d[j] = eps
        cols.append((np.asarray(f(u0 + d)) - np.asarray(f(u0 - d))) / (2 * eps))
    return np.column_stack(cols)


def spectral_radius(A):
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def one_step_map(model, sc, traj, stack, q, qI_dot, k):
    """u_{k-1} (n_motors) -> u_k from the plant state x_{k-1} = (q, qI_dot) at step k-1: one
    plant step with u_{k-1} and step k-1's bus wrench held, then the closed loop's control step k
    (runner.control_step); the bus on its desired motion when sc.bus is "held"."""
    from .runner import bus_motion_of, control_step
    bus_held = sc.bus == "held"
    t = (k - 1) * sc.dt
    probe = ss.Plant(model, q, qI_dot, t=t, bus_motion=bus_motion_of(traj) if bus_held else None)
    u_b = control_step(k - 1, sc, traj, probe, stack)[2]

    def f(u_prev):
        plant = ss.Plant(model, q, qI_dot, t=t, bus_motion=bus_motion_of(traj) if bus_held else None)
        plant.step(sc.dt, u_prev, u_b, disturbance=sc.disturbance)
        return control_step(k, sc, traj, plant, stack)[0]
    return f


def loop_gain_along(model, sc, controller, reference, times, eps=1e-6):
    """Spectral radius of du_k/du_{k-1} for `controller` at the reference run's states at the
    given times (the reference run's torque as the operating point)."""
    from .runner import desired_trajectory, make_stack
    traj = desired_trajectory(model, sc)
    stack = make_stack(controller, sc, model, traj=traj)
    out = []
    for t in times:
        k = max(1, int(round(t / sc.dt)))
        if k >= len(reference.t):
            break
        q = reference.q[k - 1]
        vI = reference.v[k - 1][model.independent_v]
        f = one_step_map(model, sc, traj, stack, q, vI, k)
        A = jacobian_of_map(f, reference.u_M[k - 1], eps)
        out.append((k * sc.dt, spectral_radius(A)))
    return np.array(out)
