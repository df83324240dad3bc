"""sprbm-experiment: the paper's experiment (Section V) and its Monte Carlo, offline.

  sprbm-experiment paper --out DIR [--controller NAME ...] [--dt S] [--duration S]
                         [--failed-motors C2[,C3]] [--mass-ratio R] [--no-figures]
  sprbm-experiment montecarlo --out DIR [--runs 300] [--seed S] [--workers N] [--resume]
                         [--low 0.5] [--high 1.5] [--controller rft] [--duration S]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
import warnings

import numpy as np

warnings.filterwarnings("ignore", module="numba")

# `paper` runs every registered controller (sprbm_control.registry), the paper's four first
PAPER_ORDER = ("cft", "dft", "rpd-paper", "rft-paper", "rpd", "rft")


def paper_set():
    from sprbm_control.registry import names
    return tuple(n for n in PAPER_ORDER if n in names()) + tuple(n for n in names() if n not in PAPER_ORDER)


class UsageError(ValueError):
    pass


def _fail(msg):
    print(f"sprbm-experiment: error: {msg}", file=sys.stderr)
    return 2


def _out_dir(path):
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create output folder {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise UsageError(f"output folder {path} is not writable")
    return path


def _scenario(args, mass_ratio=None):
    from sprbm_sim.scenario import Scenario
    if not (args.dt > 0 and np.isfinite(args.dt)):
        raise UsageError(f"--dt must be a positive number of seconds, got {args.dt}")
    if not (args.duration > 0 and np.isfinite(args.duration)):
        raise UsageError(f"--duration must be positive, got {args.duration}")
    r = args.mass_ratio if mass_ratio is None else mass_ratio
    if not (r > 0):
        raise UsageError(f"--mass-ratio must be positive, got {r}")
    return Scenario(dt=args.dt, duration=args.duration, mass_ratio=r)


def _failed(text, model):
    if not text:
        return ()
    names = tuple(s.strip().lstrip("#") for s in text.split(",") if s.strip())
    bad = [n for n in names if n not in model.motors]
    if bad:
        raise UsageError(f"--failed-motors: unknown motor {bad[0]!r}; motors are {', '.join(model.motors)}")
    return names


class _Progress:
    def __init__(self, label, total):
        try:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=label, unit="step", mininterval=1.0, file=sys.stderr,
                            disable=not sys.stderr.isatty() and os.environ.get("SPRBM_PROGRESS") != "1")
        except ImportError:  # pragma: no cover
            self.bar = None
        self.last = 0

    def __call__(self, k, n):
        if self.bar is not None and k - self.last >= 500:
            self.bar.update(k - self.last)
            self.last = k

    def close(self):
        if self.bar is not None:
            self.bar.close()


def cmd_paper(args):
    import sprbm_sim as ss
    from sprbm_control.registry import CONTROLLERS
    from . import report
    from .runner import desired_trajectory, run
    model = ss.load_model(args.config)
    names = args.controller or list(paper_set())
    for n in names:
        if n not in CONTROLLERS:
            raise UsageError(f"unknown controller {n!r}; choose from {', '.join(CONTROLLERS)}")
    failed = _failed(args.failed_motors, model)
    sc = _scenario(args)
    out = _out_dir(args.out)
    results, runs = {}, {}
    for n in names:
        bar = _Progress(n, int(round(sc.duration / sc.dt)))
        try:
            res = run(n, sc, model, failed_motors=failed, progress=bar)
        finally:
            bar.close()
        runs[n] = res
        results[n] = report.metrics(res)
        report.save_timeseries(res, out)
        st = "ok" if res.diverged_at is None else f"diverged at {res.diverged_at:.3f} s"
        print(f"{n}: {report.errors_summary(results[n])}, "
              f"controller {results[n]['controller_step_us']:.0f} us/step, wall {res.wall_time:.1f} s, {st}", flush=True)
    notes = []
    if failed:
        notes.append(f"Failed motors in this run: {', '.join(failed)} (the survivors carry u_I).")
    if not args.quick:
        notes += _stability_study(model, sc, names, runs, results, out)
    report.write_report(results, out, notes)
    if not args.no_figures:
        report.figures(runs, desired_trajectory(model, sc), out)
        for n in [x for x in ("rft",) if x in runs] if not args.animate_all else list(runs):
            report.animation(model, runs[n], out)
    print(f"wrote {os.path.join(out, 'report.md')}, results.json, time series" + ("" if args.no_figures else " and figures"))
    return 0


def _stability_study(model, sc, names, runs, results, out):
    """Issue 7: the paper's recursive controllers with the bus held, the loop-gain diagnostic
    along the scenario, and the slowest rate at which the paper's DFT runs."""
    from dataclasses import replace
    from . import report
    from .diagnostics import loop_gain_along
    from .runner import run
    notes = ["## Why the paper's recursive controllers diverge on the free bus", ""]
    for n in [x for x in ("rft-paper", "rpd-paper") if x in names]:
        res = run(n, sc, model, bus_held=True)
        key = f"{n} (bus held)"
        results[key] = report.metrics(res)
        free = results[n]
        notes.append(f"- `{n}`: free bus {'ok' if free['diverged_at'] is None else 'diverged at %.3f s' % free['diverged_at']}"
                     f" (tracking {free['tracking_angle_err']:.2e} rad); bus held on its desired motion: "
                     f"{'ok' if res.diverged_at is None else 'diverged at %.3f s' % res.diverged_at}"
                     f" ({report.errors_summary(results[key])}).")
        print(f"{key}: tracking {results[key]['tracking_angle_err']:.2e} rad", flush=True)
    ref = runs.get("cft") or next((r for r in runs.values() if r.diverged_at is None), None)
    if ref is not None:
        # the tracking stage only: near the equilibrium of the stable stage the K_z2 sgn(z2) term
        # makes the one-step map non-differentiable and a finite difference reads its jump as a gain
        t_end = min(sc.duration, sc.t_track)
        times = np.arange(0.02, t_end, max(0.25, t_end / 40))
        curves = {}
        for n in names:
            curves[n] = loop_gain_along(model, sc, n, ref, times)
        for n in [x for x in ("rft-paper",) if x in names]:
            curves[n + " (bus held)"] = loop_gain_along(model, sc, n, ref, times, bus_held=True)
        _plot_loop_gain(curves, out)
        notes += ["", "Loop gain: spectral radius of du_k/du_(k-1) through the plant and the sensors "
                  f"(finite differences), at the states of the `{ref.controller}` run over the tracking stage "
                  "(`loop_gain.png`; in the stable stage the sgn(z2) term makes the map non-differentiable):", "",
                  "| controller | max | at t (s) | min |", "|---|---|---|---|"]
        for n, c in curves.items():
            if len(c):
                i = int(np.argmax(c[:, 1]))
                notes.append(f"| {n} | {c[i, 1]:.4f} | {c[i, 0]:.2f} | {c[:, 1].min():.4f} |")
                results.setdefault("loop_gain", {})[n] = c.tolist()
    notes += _dft_rates(model, sc, [n for n in ("dft", "dft-coupled") if n in names], results)
    return notes


DFT_TRACKS = dict(angle=1e-2, torque=1.0)     # rad, N m: "tracks" = below both over the whole run


def _dft_rates(model, sc, names, results):
    """The DFT readings at several control rates over the whole scenario, the slowest rate at
    which each tracks, and the rate analysis that explains the divergence at 1 kHz (dft.py)."""
    from dataclasses import replace
    from sprbm_control.controllers.dft import rate_stability
    from . import report
    from .runner import desired_trajectory, run
    if not names:
        return []
    rows, lam, dt_max = rate_stability(model, _nominal(model, sc), desired_trajectory(model, sc).q, every=100)
    i = int(np.argmax(lam))
    late = dt_max[rows * sc.dt >= 3.0]
    notes = ["", "## DFT control rate", "",
             f"Rate analysis (`dft.rate_stability`): the largest eigenvalue of (Mr^-1)_II diag(M_ii), the factor by "
             f"which the diagonal inertia overstates what the robot presents to the joints, is {lam[i]:.0f} at "
             f"t = {rows[i] * sc.dt:.2f} s (flexion), so the finite-time rate term (gain "
             f"K_a1 + K_a2 nu Delta^(nu-1)) held over a period dt is stable for dt < {dt_max[i] * 1e3:.3f} ms there; "
             + (f"from t = 3 s on the bound is above {late.min() * 1e3:.1f} ms. " if len(late) else "")
             + "That is why both readings diverge at 1 kHz within a few steps from flexion.", "",
             f"Whole scenario ({sc.duration:g} s) per control period; 'tracks' = the whole run with every angle error "
             f"below {DFT_TRACKS['angle']:g} rad and every motor torque below {DFT_TRACKS['torque']:g} N m:", "",
             "| controller | dt (ms) | result | tracking angle (rad) | stable angle (rad) | peak torque (N m) |",
             "|---|---|---|---|---|---|"]
    for n in names:
        slowest = None
        for dt in (1e-3, 5e-4, 2e-4, 1e-4):
            res = run(n, replace(sc, dt=dt), model)
            m = report.metrics(res)
            peak = float(np.nanmax(np.abs(res.u_M)))
            tracks = res.diverged_at is None and np.abs(res.x1).max() < DFT_TRACKS["angle"] and peak < DFT_TRACKS["torque"]
            if tracks and slowest is None:
                slowest = dt
            status = "tracks" if tracks else ("diverges at %.4f s" % res.diverged_at if res.diverged_at is not None
                                              else "runs, out of bounds")
            notes.append(f"| `{n}` | {dt * 1e3:g} | {status} | {m['tracking_angle_err']:.2e} | "
                         f"{m['stable_angle_err']:.2e} | {peak:.3g} |")
            results.setdefault("dft_rates", {}).setdefault(n, {})[f"{dt:g}"] = dict(
                diverged_at=res.diverged_at, tracking_angle_err=m["tracking_angle_err"],
                stable_angle_err=m["stable_angle_err"], peak_torque=peak, tracks=bool(tracks))
            print(f"{n} at dt = {dt:g} s: {status}", flush=True)
        notes.append(f"| `{n}` | slowest rate that tracks: {'%g kHz' % (1e-3 / slowest) if slowest else 'none tried'} "
                     "| | | | |")
    return notes


def _nominal(model, sc):
    import sprbm_sim as ss
    return ss.load_model(model.path, scale=sc.mass_ratio)


def _plot_loop_gain(curves, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    for n, c in curves.items():
        if len(c):
            ax.plot(c[:, 0], c[:, 1], ".-", label=n)
    ax.axhline(1.0, color="k", lw=1, ls="--")
    ax.set(xlabel="t (s)", ylabel="spectral radius of du_k/du_(k-1)", title="loop gain along the scenario")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "loop_gain.png"), dpi=90)
    plt.close(fig)


_MC_MODELS = {}


def _mc_one(job):
    idx, ratio, ctrl, duration, dt, config = job
    import sprbm_sim as ss
    from sprbm_sim.scenario import Scenario
    from . import report
    from .runner import run
    if config not in _MC_MODELS:         # one model per worker: the desired motion is built once
        _MC_MODELS[config] = ss.load_model(config)
    model = _MC_MODELS[config]
    sc = Scenario(dt=dt, duration=duration, mass_ratio=ratio)
    res = run(ctrl, sc, model)
    m = report.metrics(res)
    m.update(index=idx, diss_rate=ratio, controller=ctrl)
    return m


def cmd_montecarlo(args):
    from sprbm_control.registry import CONTROLLERS
    if args.runs < 1:
        raise UsageError(f"--runs must be at least 1, got {args.runs}")
    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if not (0 < args.low < args.high):
        raise UsageError(f"need 0 < --low < --high, got {args.low}, {args.high}")
    if args.controller not in CONTROLLERS:
        raise UsageError(f"unknown controller {args.controller!r}")
    _scenario(args, 1.0)
    out = _out_dir(args.out)
    rates = np.random.default_rng(args.seed).uniform(args.low, args.high, args.runs)   # same seed, same sweep
    path = os.path.join(out, "runs.jsonl")
    meta = dict(seed=args.seed, runs=args.runs, low=args.low, high=args.high, controller=args.controller,
                duration=args.duration, dt=args.dt)
    meta_path = os.path.join(out, "sweep.json")
    done = {}
    if args.resume and os.path.exists(path):
        if os.path.exists(meta_path):
            with open(meta_path) as fh:
                old = json.load(fh)
            if old != meta:
                raise UsageError(f"--resume: {meta_path} describes another sweep ({old}); use another --out")
        with open(path) as fh:
            for line in fh:
                line = line.strip()
                if line:
                    try:
                        rec = json.loads(line)
                    except json.JSONDecodeError:
                        continue            # a line cut by an interruption is redone
                    done[rec["index"]] = rec
        # keep only complete records, so that appending cannot glue onto a cut line
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            for i in sorted(done):
                fh.write(json.dumps(done[i]) + "\n")
        os.replace(tmp, path)
    elif os.path.exists(path):
        os.remove(path)
    with open(meta_path, "w") as fh:
        json.dump(meta, fh)
    jobs = [(i, float(rates[i]), args.controller, args.duration, args.dt, args.config)
            for i in range(args.runs) if i not in done]
    print(f"montecarlo: {len(done)} runs already done, {len(jobs)} to go, {args.workers} worker(s)", flush=True)
    t0 = time.perf_counter()
    with open(path, "a") as fh:
        if args.workers == 1:
            it = map(_mc_one, jobs)
            pool = None
        else:
            pool = mp.get_context("spawn").Pool(args.workers)
            it = pool.imap_unordered(_mc_one, jobs)
        try:
            for k, rec in enumerate(it, 1):
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                done[rec["index"]] = rec
                if k % max(1, len(jobs) // 20) == 0 or k == len(jobs):
                    print(f"  {k}/{len(jobs)} runs, {time.perf_counter() - t0:.0f} s", flush=True)
        finally:
            if pool is not None:
                pool.terminate()
    wall = time.perf_counter() - t0
    recs = [done[i] for i in sorted(done)]
    _mc_summary(recs, out, wall, meta)
    return 0


def _mc_summary(recs, out, wall, meta):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    r = np.array([x["diss_rate"] for x in recs])
    keys = ("tracking_angle_err", "tracking_rate_err", "stable_angle_err", "stable_rate_err")
    vals = {k: np.array([x[k] if x[k] is not None else np.nan for x in recs], dtype=float) for k in keys}
    div = sum(1 for x in recs if x["diverged_at"] is not None)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.hist(r, bins=20)
    ax.set(xlabel="diss-rate (controller masses / Table I)", ylabel="runs", title="Fig. 16: distribution of diss-rate")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig16_diss_rate.png"), dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].semilogy(r, vals["tracking_angle_err"], ".", label="tracking")
    ax[0].semilogy(r, vals["stable_angle_err"], ".", label="stable")
    ax[1].semilogy(r, vals["tracking_rate_err"], ".", label="tracking")
    ax[1].semilogy(r, vals["stable_rate_err"], ".", label="stable")
    ax[0].set(xlabel="diss-rate", ylabel="max |angle error| (rad)")
    ax[1].set(xlabel="diss-rate", ylabel="max |rate error| (rad/s)")
    ax[0].legend()
    fig.suptitle(f"Fig. 17: {meta['controller']} over {len(recs)} Monte Carlo runs")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig17_montecarlo.png"), dpi=90)
    plt.close(fig)
    lines = [f"# Monte Carlo: {len(recs)} runs of the paper's scenario with {meta['controller']}", "",
             f"diss-rate ~ U({meta['low']}, {meta['high']}), seed {meta['seed']}; {div} diverged; "
             f"{wall:.0f} s wall for the runs done in this call.", "",
             "| error | min | median | max |", "|---|---|---|---|"]
    for k in keys:
        v = vals[k][np.isfinite(vals[k])]
        if len(v):
            lines.append(f"| {k} | {v.min():.2e} | {np.median(v):.2e} | {v.max():.2e} |")
    with open(os.path.join(out, "summary.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="sprbm-experiment", description="the paper's experiment, offline")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("paper", help="all controllers on the paper's scenario: report, figures, data")
    p.add_argument("--out", required=True)
    p.add_argument("--controller", action="append", help="run only this one (repeatable)")
    p.add_argument("--failed-motors", default="", help="comma-separated, e.g. C2 or C2,C3")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--quick", action="store_true", help="skip the stability study (bus-held runs, loop gain, DFT rates)")
    p.add_argument("--animate-all", action="store_true", help="an animation of every run (default: rft only)")
    m = sub.add_parser("montecarlo", help="the 300-run Monte Carlo over the mass ratio")
    m.add_argument("--out", required=True)
    m.add_argument("--runs", type=int, default=300)
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--workers", type=int, default=max(1, os.cpu_count() or 1))
    m.add_argument("--resume", action="store_true")
    m.add_argument("--low", type=float, default=0.5, help="diss-rate range (the paper does not print it)")
    m.add_argument("--high", type=float, default=1.5)
    m.add_argument("--controller", default="rft")
    for q in (p, m):
        q.add_argument("--dt", type=float, default=1e-3)
        q.add_argument("--duration", type=float, default=20.0)
        q.add_argument("--config", default=None)
    p.add_argument("--mass-ratio", type=float, default=5 / 6)
    m.set_defaults(mass_ratio=5 / 6)
    args = ap.parse_args(argv)
    from sprbm_sim import ModelError
    try:
        return cmd_paper(args) if args.cmd == "paper" else cmd_montecarlo(args)
    except (UsageError, ModelError, ValueError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return _fail("interrupted (finished Monte Carlo runs are kept; use --resume)")


if __name__ == "__main__":
    sys.exit(main())
