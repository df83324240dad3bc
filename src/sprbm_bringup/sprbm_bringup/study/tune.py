"""sprbm-experiment tune: Optuna over a controller's gains, each trial a small Monte Carlo batch
on the Dask cluster (docs/studies.md, "Gain tuning").

Objective (minimised): the 90th percentile over the batch of the tracking stage's max |angle
error| (rad), for a trial whose runs all end with every motor torque within --torque-limit; a
trial with a diverged run scores 10 + the fraction diverged, one past the torque limit 1 + the
excess in N m, so any feasible trial beats every infeasible one. Every trial meets the same
draws of the mass ratio (common random numbers); the first trial is the controller's own gains
(Section V's). The best gains are then compared with the controller's own on a held-out batch
(other draws), and written as a gains file that sprbm-experiment --gains and the graph accept.
"""
from __future__ import annotations

import os
import time

import numpy as np

# the search space: absolute gains for the scalars, a factor on the controller's own vector for
# the per-joint ones (1.0 is Section V's)
FT_SPACE = dict(K_a1=("log", 1.0, 100.0), K_a2=("log", 1.0, 100.0), nu=("lin", 0.55, 0.95), K_z1_scale=("log", 0.1, 10.0))
PD_SPACE = dict(K_P_scale=("log", 0.1, 10.0), K_D_scale=("log", 0.1, 10.0))
INFEASIBLE_DIVERGED = 10.0
INFEASIBLE_TORQUE = 1.0


def space_of(cls):
    from sprbm_control.gains import FT_KEYS, PD_KEYS, gain_names
    names = gain_names(cls)
    return FT_SPACE if names == FT_KEYS else PD_SPACE if names == PD_KEYS else None


def gains_of(params, own):
    """Trial parameters -> {gain: value} (own: the controller's gains, sprbm_control.gains.effective)."""
    g = {}
    for k, v in params.items():
        if k.endswith("_scale"):
            g[k[:-6]] = (np.asarray(own[k[:-6]], dtype=float) * v).tolist()
        else:
            g[k] = float(v)
    return g


def own_params(space, own):
    """The trial parameters that give the controller's own gains."""
    return {k: (1.0 if k.endswith("_scale") else float(np.mean(own[k]))) for k in space}


def objective_of(rows, torque_limit):
    """(objective, p90 tracking error, peak torque, diverged runs) of a batch's rows."""
    div = sum(bool(r["diverged"]) for r in rows)
    errs = np.array([r["tracking_angle_err"] for r in rows if not r["diverged"]], dtype=float)
    peak = float(np.nanmax([r["peak_motor_torque"] for r in rows] + [0.0]))
    p90 = float(np.percentile(errs, 90)) if len(errs) else float("nan")
    if div:
        return INFEASIBLE_DIVERGED + div / len(rows), p90, peak, div
    if peak > torque_limit:
        return INFEASIBLE_TORQUE + (peak - torque_limit), p90, peak, div
    return p90, p90, peak, div


def batch_doc(args, gains, seed, runs):
    doc = dict(name="tune-batch", controllers=[args.controller], seed=int(seed), runs=int(runs),
               scenario=dict(stages=[1], dt=args.dt, **({"duration": args.duration} if args.duration else {})),
               axes=dict(mass_ratio=f"uniform({args.low!r}, {args.high!r})"))
    if gains:
        doc["gains"] = gains
    return doc


def cmd_tune(args):
    import optuna
    from sprbm_control.gains import dump_gains, effective
    from sprbm_control.registry import controller_class, names
    from ..usage import UsageError, out_dir
    from .engine import Engine
    from .spec import load_spec
    from .sweep import read_rows, run_sweep
    if args.controller not in names():
        raise UsageError(f"--controller: unknown controller {args.controller!r}; choose from {', '.join(names())}")
    cls = controller_class(args.controller)
    space = space_of(cls)
    if space is None:
        raise UsageError(f"--controller: {args.controller!r} takes no gains to tune")
    for k, lo in (("trials", 1), ("batch", 1), ("validate", 1)):
        if getattr(args, k) < lo:
            raise UsageError(f"--{k} must be at least {lo}, got {getattr(args, k)}")
    if not (0 < args.low < args.high and np.isfinite(args.high)):
        raise UsageError(f"need 0 < --low < --high, finite, got {args.low}, {args.high}")
    if not (args.torque_limit > 0 and np.isfinite(args.torque_limit)):
        raise UsageError(f"--torque-limit must be a positive number, got {args.torque_limit}")
    if not (args.dt > 0 and np.isfinite(args.dt)) or (args.duration is not None and not args.duration > 0):
        raise UsageError("--dt and --duration must be positive numbers")
    load_spec(batch_doc(args, None, args.seed, args.batch))          # the batch checks as a spec
    out = out_dir(args.out)
    db = os.path.join(out, "optuna.db")
    if os.path.exists(db) and not args.resume:
        raise UsageError(f"{out} has a tuning study already (optuna.db): --resume continues it, or use another --out")
    own = effective(cls, {})
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=args.seed),
                                storage=f"sqlite:///{db}", study_name="tune", load_if_exists=True)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not study.trials:
        study.enqueue_trial(own_params(space, own))                  # trial 0: the controller's own gains
    quiet = lambda *_: None
    t0 = time.perf_counter()
    with Engine(args.engine, args.scheduler, args.workers) as eng:
        def objective(trial):
            params = {}
            for k, (kind, lo, hi) in space.items():
                params[k] = trial.suggest_float(k, lo, hi, log=kind == "log")
            gains = gains_of(params, own)
            folder = os.path.join(out, "trials", f"trial-{trial.number:04d}")
            spec = load_spec(batch_doc(args, gains, args.seed, args.batch))
            run_sweep(spec, folder, client_engine=eng, resume=True, log=quiet, label=f"trial {trial.number}")
            value, p90, peak, div = objective_of(read_rows(folder), args.torque_limit)
            trial.set_user_attr("p90_tracking_angle_err", p90)
            trial.set_user_attr("peak_motor_torque", peak)
            trial.set_user_attr("diverged", div)
            best = min([value] + [t.value for t in study.trials if t.value is not None])
            print(f"tune: trial {trial.number + 1}/{args.trials}: " + ", ".join(f"{k} {v:.3g}" for k, v in params.items())
                  + f" -> p90 {p90:.3e} rad, peak {peak:.3f} N m, {div} diverged: objective {value:.4g} "
                  f"(best {best:.4g}), {time.perf_counter() - t0:.0f} s", flush=True)
            return value
        left = args.trials - len(done)
        if left > 0:
            print(f"tune: {args.controller}, {left} trial(s) of {args.batch} runs each on {eng.n_workers()} worker(s)"
                  + (f", {len(done)} done already" if done else ""), flush=True)
            study.optimize(objective, n_trials=left, catch=())
        best = study.best_trial
        best_gains = gains_of(best.params, own)
        # the held-out batch: other draws (seed + 1), the best gains against the controller's own
        val = {}
        for tag, gains in (("own", None), ("best", best_gains)):
            folder = os.path.join(out, f"validate-{tag}")
            spec = load_spec(batch_doc(args, gains, args.seed + 1, args.validate))
            run_sweep(spec, folder, client_engine=eng, resume=True, log=quiet, label=f"validate {tag}")
            val[tag] = objective_of(read_rows(folder), args.torque_limit)
    path = os.path.join(out, "best_gains.yaml")
    dump_gains(best_gains, path, controller=args.controller, comments=[
        f"sprbm-experiment tune --controller {args.controller}: trial {best.number} of {len(study.trials)}, "
        f"objective {best.value:.4g} on {args.batch} runs (seed {args.seed}),",
        f"held-out {args.validate} runs (seed {args.seed + 1}): p90 tracking {val['best'][1]:.3e} rad against "
        f"{val['own'][1]:.3e} with the controller's own gains"])
    _tune_report(study, args, own, best_gains, val, out)
    print(f"tune: best gains in {path} (sprbm-experiment paper --gains, start_graph.sh --gains); report "
          f"{os.path.join(out, 'report.md')}")
    return 0


def _tune_report(study, args, own, best_gains, val, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    trials = [t for t in study.trials if t.value is not None]
    v = np.array([t.value for t in trials])
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.semilogy([t.number for t in trials], v, "o", ms=4, label="trial")
    ax.semilogy([t.number for t in trials], np.minimum.accumulate(v), "-", label="best so far")
    ax.set(xlabel="trial", ylabel="objective (p90 tracking error, rad; >= 1: infeasible)",
           title=f"tuning {args.controller}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "trials.png"), dpi=90)
    plt.close(fig)
    def fmt(x):            # one number for a gain that is every joint's alike
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or np.all(x == x.flat[0]):
            return f"{x.flat[0]:.4g}"
        return "[" + ", ".join(f"{y:.3g}" for y in x) + "]"
    lines = [f"# Gain tuning: {args.controller}", "",
             f"{len(study.trials)} Optuna trials (TPE, seed {args.seed}), each {args.batch} runs of the scenario "
             f"({args.duration or 20:g} s at dt = {args.dt:g} s) with the mass ratio drawn U({args.low:g}, {args.high:g}), "
             "the same draws in every trial. Objective: the 90th percentile of the tracking stage's max |angle error|, "
             f"every run ending with |u_M| <= {args.torque_limit:g} N m (else infeasible). Trial 0 is the "
             "controller's own gains (Section V's).", "",
             "| gain | Section V | best |", "|---|---|---|"]
    for k in best_gains:
        lines.append(f"| {k} | {fmt(own[k])} | {fmt(best_gains[k])} |")
    lines += ["", f"Held-out batch ({args.validate} runs, seed {args.seed + 1}):", "",
              "| gains | p90 tracking angle (rad) | peak torque (N m) | diverged |", "|---|---|---|---|"]
    for tag, name in (("own", "Section V"), ("best", "tuned")):
        _, p90, peak, div = val[tag]
        lines.append(f"| {name} | {p90:.3e} | {peak:.3f} | {div} |")
    lines += ["", "Files: `best_gains.yaml` (a gains file), `trials.png`, `optuna.db` (the Optuna study, "
              "`--resume` continues it), `trials/trial-NNNN/` (each trial's runs as a dataset)."]
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
