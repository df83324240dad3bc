"""One run of a study: a pure function of (spec, run key) that returns its row (docs/studies.md,
"The dataset"). What the workers import; it needs the spec's normal form only (a worker on
another machine has no spec file)."""
from __future__ import annotations

import os
import socket
import time

import numpy as np

from .spec import FAILED, FLAGS, PARAMS, WORDS, load_spec

_SPECS = {}          # per worker process: the spec, its model and its desired motions, by digest


def _spec_and_model(doc):
    """(spec, model, {planner fields: DesiredTrajectory}) of the spec doc, built once per worker:
    the runs of a point share the model and the desired motion (which the mass ratio, the draws
    and the noise leave alone)."""
    import json
    import sprbm_sim as ss
    key = json.dumps(doc, sort_keys=True)
    hit = _SPECS.get(key)
    if hit is None:
        spec = load_spec(doc)
        hit = _SPECS[key] = (spec, ss.load_model(spec.config), {})
    return hit


PLANNER = ("start_state", "end_state", "theta1_end", "attitude_start", "attitude_end", "t_track", "duration", "dt",
           "n_segments", "stages", "independent_joints", "capture", "clamp_squeeze")


def _trajectory(model, sc, trajectories):
    """The scenario's desired motion (runner.desired_trajectory), once per planner setting."""
    from ..runner import desired_trajectory
    key = tuple(getattr(sc, f) for f in PLANNER)
    if key not in trajectories:
        trajectories[key] = desired_trajectory(model, sc)
    return trajectories[key]


def _worker():
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


RESULTS = ("tracking_angle_err", "tracking_rate_err", "stable_angle_err", "stable_rate_err", "peak_motor_torque")
# a capture's (report.capture_metrics; NaN, or False, without a target)
CAPTURE = ("peak_contact_force_N", "touching_at_end", "spin_reduction", "detumble_s")


def scenario_of(spec, params, draws):
    """The run's Scenario (sprbm_sim.scenario) from its parameters and draws."""
    from sprbm_sim.scenario import HYPOTHESES, Scenario
    base = Scenario()
    return Scenario.of_stages(spec.stages, dt=params["dt"], duration=params["duration"], t_track=params["t_track"],
                              target_spin=params["target_spin"], target_tumble=params["target_tumble"],
                              target_offset=params["target_offset"], clamp_squeeze=params["clamp_squeeze"],
                              mass_ratio=params["mass_ratio"], body_scale=draws["body_scale"],
                              com_offset=draws["com_offset"], initial_offset=draws["initial_offset"],
                              ft_noise=params["ft_noise"], encoder_noise=params["encoder_noise"],
                              noise_seed=draws["noise_seed"],
                              disturbance_force=base.disturbance_force * params["disturbance"],
                              disturbance_torque=base.disturbance_torque * params["disturbance"],
                              **{h: params[h] for h in HYPOTHESES})


def key_str(key):
    """A run key (controller, point, draw) as the dataset's `key` column: "controller/point/draw"."""
    return f"{key[0]}/{key[1]}/{key[2]}"


def row_of(spec, key, params, draws, **outcome):
    """A dataset row: the run's key, parameters (the duration resolved as Scenario.of_stages
    resolves it) and draws, then `outcome` (the results, or a failure's fields)."""
    from sprbm_sim.scenario import Scenario
    controller, point, draw = key
    params = dict(params)
    if params["duration"] is None or params["t_track"] is None:
        sc = Scenario.of_stages(spec.stages, t_track=params["t_track"])
        params["duration"] = sc.duration if params["duration"] is None else params["duration"]
        params["t_track"] = sc.t_track
    return dict(key=key_str(key), controller=controller, point=int(point), draw=int(draw), **params,
                body_scales=draws["body_scale"], initial_offsets=draws["initial_offset"],
                com_offsets=None if draws["com_offset"] is None else np.asarray(draws["com_offset"]).ravel().tolist(),
                noise_seed=int(draws["noise_seed"]), **outcome)


def failed_outcome(failure):
    """The outcome fields of a run that could not be made: no results, its failure."""
    return dict({k: np.nan for k in RESULTS + CAPTURE}, captured=False, diverged=True, diverged_at=0.0,
                failure=failure, steps=0, controller_step_us=np.nan)


def run_one(doc, key, keep_series=False):
    """The row of run `key` = (controller, point, draw) of the spec `doc` (its normal form). A run
    that diverges or raises is a row with its failure, never an exception."""
    from sprbm_sim import SimulationError
    from ..report import metrics
    from ..runner import run
    spec, model, trajectories = _spec_and_model(doc)
    params, draws = spec.parameters(key)
    t0 = time.perf_counter()
    series = None
    try:
        sc = scenario_of(spec, params, draws)
        gains = dict(spec.gains, **{k: params[k] for k in spec.param_names() if k not in PARAMS and k != FAILED})
        failed = tuple(x for x in params[FAILED].split(",") if x)
        if params["schedule"] == "free":        # the free-running graph's model, its message delays
            from sprbm_control.gains import controller_kwargs
            from sprbm_control.registry import controller_class
            from ..delayed import delays_of, run_delayed
            kw = controller_kwargs(controller_class(key[0]), gains, key[0]) if gains else None
            res = run_delayed(key[0], sc, delays_of(params, draws["noise_seed"]), model, kw, failed)
        else:
            res = run(key[0], sc, model, failed_motors=failed, gains=gains or None,
                      trajectory=_trajectory(model, sc, trajectories))
        m = metrics(res)
        cap = m["capture"] or {}
        outcome = dict({k: float(m[k]) for k in RESULTS},
                       **{k: np.nan if cap.get(k) is None else float(cap[k]) for k in CAPTURE},
                       captured=bool(cap.get("captured", False)), diverged=res.diverged_at is not None,
                       diverged_at=np.nan if res.diverged_at is None else float(res.diverged_at),
                       failure=res.failure or "", steps=int(len(res.t)), controller_step_us=float(m["controller_step_us"]))
        series = res.arrays() if keep_series else None
    except (SimulationError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        outcome = failed_outcome(f"{type(exc).__name__}: {exc}")
    row = row_of(spec, key, params, draws, **outcome, wall_time_s=time.perf_counter() - t0, worker=_worker(),
                 finished_unix=time.time())
    if keep_series:
        row["_series"] = series
    return row


def schema(spec):
    """The dataset's Arrow schema (every part the same, so the parts read as one table)."""
    import pyarrow as pa
    f64, lst = pa.float64(), pa.list_(pa.float64())
    fields = [("key", pa.string()), ("controller", pa.string()), ("point", pa.int64()), ("draw", pa.int64())]
    fields += [(p, pa.string() if p == FAILED or p in WORDS else pa.bool_() if p in FLAGS else f64)
               for p in spec.param_names()]
    fields += [(k, f64) for k in RESULTS + CAPTURE] + [("captured", pa.bool_())]
    fields += [("diverged", pa.bool_()), ("diverged_at", f64), ("failure", pa.string()), ("steps", pa.int64()),
               ("controller_step_us", f64), ("body_scales", lst), ("com_offsets", lst), ("initial_offsets", lst),
               ("noise_seed", pa.int64()), ("wall_time_s", f64), ("worker", pa.string()), ("finished_unix", f64)]
    return pa.schema(fields)
