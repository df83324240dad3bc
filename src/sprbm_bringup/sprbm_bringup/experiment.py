"""sprbm-experiment: the paper's experiment (Section V) and its Monte Carlo, offline.

  sprbm-experiment paper --out DIR [--controller NAME ...] [--dt S] [--duration S]
                         [--failed-motors C2[,C3]] [--mass-ratio R] [--no-figures]
                         [--bus held] [--ft-reading consistent] [--timing continuous] ... (the hypotheses)
  sprbm-experiment montecarlo --out DIR [--runs 300] [--seed S] [--workers N] [--resume]
                         [--low 0.5] [--high 1.5] [--controller rft] [--duration S] [--scheduler ADDR]
  sprbm-experiment reconcile --out DIR [--set LABEL ...] [--dt S] [--duration S] [hypotheses]
  sprbm-experiment sweep SPEC.yaml --out DIR [--scheduler ADDR] [--workers N] [--resume] [--keep-series]
  sprbm-experiment sweep-report DIR
  sprbm-experiment tune --controller rft --out DIR [--trials 20] [--batch 8] [--scheduler ADDR]
(docs/experiment.md; the studies: docs/studies.md)
"""
from __future__ import annotations

import math
import os
import sys
import warnings

import numpy as np

warnings.filterwarnings("ignore", module="numba")

from .usage import UsageError, check_failed_motors, out_dir as _out_dir  # noqa: E402

# `paper` runs every registered controller (sprbm_control.registry): the paper's four as printed,
# the improved four, then the rest (the alternative readings, jpd, any added controller)
PAPER_ORDER = ("cft-paper", "dft-paper", "rpd-paper", "rft-paper", "cft", "dft", "rpd", "rft")


def paper_set():
    from sprbm_control.registry import names
    return tuple(n for n in PAPER_ORDER if n in names()) + tuple(n for n in names() if n not in PAPER_ORDER)


def _fail(msg):
    print(f"sprbm-experiment: error: {msg}", file=sys.stderr)
    return 2


def _stages(text):
    try:
        return tuple(int(x) for x in str(text).split(","))
    except ValueError:
        raise UsageError(f"--stages: expected 1, 1,2, 1,2,3 or 3 (the capture alone), got {text!r}") from None


def _scenario(args, mass_ratio=None):
    from sprbm_sim.scenario import HYPOTHESES, TARGET_SETTINGS, Scenario
    if not (args.dt > 0 and np.isfinite(args.dt)):
        raise UsageError(f"--dt must be a positive number of seconds, got {args.dt}")
    if args.duration is not None and not (args.duration > 0 and np.isfinite(args.duration)):
        raise UsageError(f"--duration must be positive, got {args.duration}")
    r = args.mass_ratio if mass_ratio is None else mass_ratio
    if not (r > 0 and np.isfinite(r)):
        raise UsageError(f"--mass-ratio must be a positive number, got {r}")
    try:
        capture = getattr(args, "capture", "")
        if capture:
            from sprbm_sim.contact import load_capture
            load_capture(capture)                  # its errors now, naming the key
        target = {k: getattr(args, k) for k in TARGET_SETTINGS if hasattr(args, k)}
        return Scenario.of_stages(args.stages, dt=args.dt, duration=args.duration, mass_ratio=r, capture=capture,
                                  **target, **{h: getattr(args, h) for h in HYPOTHESES}).check()
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def add_hypotheses(parser):
    """The simulation's hypotheses (sprbm_sim.scenario.HYPOTHESES) as options, defaults this
    project's simulation: --bus, --bus-gain, --disturbance-on, --[no-]disturbance-stable, ..."""
    import argparse
    from sprbm_sim.scenario import HYPOTHESES, Scenario
    g = parser.add_argument_group("the simulation's hypotheses (docs/control-design.md, \"Which simulation gives Table III\")")
    base = Scenario()
    for name, (kind, what) in HYPOTHESES.items():
        flag, default = "--" + name.replace("_", "-"), getattr(base, name)
        if kind is bool:
            g.add_argument(flag, action=argparse.BooleanOptionalAction, default=default,
                           help=what + f" (default {'on' if default else 'off'})")
        elif kind is float:
            g.add_argument(flag, type=float, default=default, help=what + f" (default {default:g})")
        else:
            g.add_argument(flag, choices=kind, default=default, help=what + f" (default {default})")


def _failed(text, model):
    if not text:
        return ()
    try:
        return check_failed_motors(tuple(s.strip().lstrip("#") for s in text.split(",")), model)
    except UsageError as exc:
        raise UsageError(f"--failed-motors: {exc}") from None


class _Progress:
    def __init__(self, label, total):
        try:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=label, unit="step", mininterval=1.0, file=sys.stderr,
                            disable=not sys.stderr.isatty() and os.environ.get("SPRBM_PROGRESS", "0") in ("", "0"))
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


def _gains_for(path, names):
    """The gains file's values for the controllers `names` (checked against each), None for none."""
    from sprbm_control.gains import GainsError, controller_kwargs, load_gains
    from sprbm_control.registry import controller_class
    if not path:
        return None
    try:
        values, made_for = load_gains(path)
        if made_for is not None and list(names) != [made_for]:
            raise UsageError(f"--gains: {path} holds gains for {made_for!r}; run it alone (--controller {made_for})")
        for n in names:
            controller_kwargs(controller_class(n), values, n)
    except GainsError as exc:
        raise UsageError(f"--gains: {exc}") from None
    return values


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
    gains = _gains_for(args.gains, names)
    sc = _scenario(args)
    out = _out_dir(args.out)
    results, runs = {}, {}
    for n in names:
        bar = _Progress(n, int(round(sc.duration / sc.dt)))
        try:
            res = run(n, sc, model, failed_motors=failed, progress=bar, gains=gains)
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
        if set(printed_controllers().values()) <= set(names):
            notes += _reconciliation(model, sc, results, out)
    report.write_report(results, out, notes)
    if not args.no_figures:
        report.figures(runs, desired_trajectory(model, sc), out)
        for n in [x for x in ("rft",) if x in runs] if not args.animate_all else list(runs):
            report.animation(model, runs[n], out)
    print(f"wrote {os.path.join(out, 'report.md')}, results.json, time series" + ("" if args.no_figures else " and figures"))
    return 0


def _reconciliation(model, sc, results, out, sets=None):
    """Which simulation gives Table III (reconcile.py): the report's section, reconcile.json."""
    import json
    from . import reconcile
    print("which simulation gives Table III (the printed controllers under each hypothesis):", flush=True)
    sets = sets or reconcile.SETS
    rows = reconcile.reconcile(model, sc, sets, progress=lambda line: print(line, flush=True))
    results["reconciliation"] = rows
    with open(os.path.join(out, "reconcile.json"), "w") as fh:
        json.dump(rows, fh, indent=2)
    return ["", "## Which simulation gives Table III", "",
            "The printed controllers under each simulation hypothesis (`--bus`, `--ft-reading`, ...; "
            "docs/control-design.md): tracking / stable angle error, rad, each with its ratio to the paper's; "
            "factor: the worst tracking-angle error's factor from the paper's among the controllers that run, "
            "and those that diverge (a set that does not touch a controller takes its default run).", "",
            *reconcile.table(rows, sets), "", *reconcile.verdict(rows)]


def cmd_reconcile(args):
    """sprbm-experiment reconcile: the reconciliation table alone (report.md, reconcile.json)."""
    import sprbm_sim as ss
    from . import reconcile
    model = ss.load_model(args.config)
    sets = reconcile.SETS
    if args.set:
        known = dict(reconcile.SETS)
        bad = [x for x in args.set if x not in known]
        if bad:
            raise UsageError(f"--set: unknown {bad[0]!r}; choose from {', '.join(known)}")
        sets = tuple((x, known[x]) for x in ["default"] + [x for x in args.set if x != "default"])
    out = _out_dir(args.out)
    lines = _reconciliation(model, _scenario(args), {}, out, sets)
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write("\n".join(["# SPRBM: which simulation gives Table III"] + lines[2:]) + "\n")
    print(f"wrote {os.path.join(out, 'report.md')} and reconcile.json")
    return 0


def printed_controllers():
    from .reconcile import printed_controllers as pc
    return pc()


def _stability_study(model, sc, names, runs, results, out):
    """The stability study: the paper's recursive controllers with the bus held, the loop-gain diagnostic
    along the scenario, and the slowest rate at which the paper's DFT runs."""
    from dataclasses import replace
    from . import report
    from .diagnostics import loop_gain_along
    from .runner import run
    notes = ["## Why the paper's recursive controllers diverge on the free bus", ""]
    from .report import set_members
    for n in [x for x in ("rft-paper", "rpd-paper", "rpd-paper-rd") if x in names]:
        res = run(n, replace(sc, bus="held"), model)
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
        members = set_members({n: None for n in names})       # the two sets' eight
        for n in [x for x in names if any(x in m.values() for m in members.values())]:
            curves[n] = loop_gain_along(model, sc, n, ref, times)
        for n in [x for x in ("rft-paper",) if x in names]:
            curves[n + " (bus held)"] = loop_gain_along(model, replace(sc, bus="held"), n, ref, times)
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
    notes += _dft_rates(model, sc, [n for n in ("dft-paper", "dft") if n in names], results)
    return notes


from .study.report import TRACKS as DFT_TRACKS  # noqa: E402  ("tracks": below both over the whole run)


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


def cmd_montecarlo(args):
    """The Monte Carlo of Figs. 16-17: a preset spec (study.sweep.montecarlo_spec) run by the
    sweep engine, then its summary and figures."""
    from .study.engine import EngineError
    from .study.report import write_montecarlo
    from .study.spec import SpecError, load_spec
    from .study.sweep import montecarlo_spec, run_sweep
    if args.runs < 1:
        raise UsageError(f"--runs must be at least 1, got {args.runs}")
    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if not (0 < args.low < args.high and np.isfinite(args.high)):
        raise UsageError(f"need 0 < --low < --high, finite, got {args.low}, {args.high}")
    from sprbm_control.registry import CONTROLLERS
    for c in args.controller or ["rft"]:
        if c not in CONTROLLERS:
            raise UsageError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}")
    if not (0 <= args.body_scatter < 1):
        raise UsageError(f"--body-scatter must be in [0, 1), got {args.body_scatter}")
    for name in ("com_offset", "initial_offset", "ft_noise", "encoder_noise"):
        v = getattr(args, name)
        if not (v >= 0 and np.isfinite(v)):
            raise UsageError(f"--{name.replace('_', '-')} must be a non-negative number, got {v}")
    from sprbm_sim.scenario import HYPOTHESES
    sc = _scenario(args, 1.0)
    try:
        spec = load_spec(montecarlo_spec(args.controller or ["rft"], args.runs, args.seed, args.low, args.high, sc.dt,
                                         args.duration, sc.stages, args.body_scatter, args.com_offset,
                                         args.initial_offset, args.ft_noise, args.encoder_noise, args.config,
                                         {h: getattr(sc, h) for h in HYPOTHESES}))
    except SpecError as exc:
        raise UsageError(str(exc).split(": ", 1)[-1]) from None
    out = _out_dir(args.out)
    try:
        _, _, interrupted = run_sweep(spec, out, engine=args.engine, scheduler=args.scheduler, workers=args.workers,
                                      resume=args.resume, label="montecarlo")
    except EngineError as exc:
        raise UsageError(str(exc)) from None
    if interrupted:
        raise KeyboardInterrupt
    write_montecarlo(out)
    return 0


def main(argv=None):
    from sprbm_sim.cli import OneLineParser
    ap = OneLineParser(prog="sprbm-experiment", description="the paper's experiment, offline")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("paper", help="all controllers on the paper's scenario: report, figures, data")
    p.add_argument("--out", required=True)
    p.add_argument("--controller", action="append", help="run only this one (repeatable)")
    p.add_argument("--failed-motors", default="", help="comma-separated, e.g. C2 or C2,C3")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--quick", action="store_true", help="skip the stability study (bus-held runs, loop gain, DFT rates)")
    p.add_argument("--animate-all", action="store_true", help="an animation of every run (default: rft only)")
    r = sub.add_parser("reconcile", help="which simulation gives Table III: the printed controllers under each hypothesis")
    r.add_argument("--out", required=True)
    r.add_argument("--set", action="append", help="only this set of reconcile.SETS (repeatable; the default runs too)")
    r.set_defaults(mass_ratio=5 / 6)
    m = sub.add_parser("montecarlo", help="the 300-run Monte Carlo over the mass ratio")
    m.add_argument("--out", required=True)
    m.add_argument("--runs", type=int, default=300)
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--workers", type=int, default=max(1, os.cpu_count() or 1))
    m.add_argument("--resume", action="store_true")
    m.add_argument("--scheduler", default=None, help="a Dask scheduler's address (default: a LocalCluster here)")
    m.add_argument("--engine", default="dask", choices=("dask", "processes"),
                   help="dask (default) or plain multiprocessing")
    m.add_argument("--low", type=float, default=0.5, help="diss-rate range (the paper does not print it)")
    m.add_argument("--high", type=float, default=1.5)
    m.add_argument("--controller", action="append", help="repeatable (default rft); each runs every draw")
    m.add_argument("--body-scatter", type=float, default=0.0,
                   help="each body's mass and inertia in the controllers' model times U(1-s, 1+s) of its own")
    m.add_argument("--com-offset", type=float, default=0.0,
                   help="each body's centre of mass in the controllers' model moved by U(-d, d) m per axis")
    m.add_argument("--initial-offset", type=float, default=0.0,
                   help="each independent joint's initial angle off the desired start by U(-a, a) rad")
    m.add_argument("--ft-noise", type=float, default=0.0, help="F/T readings' noise, std in N·m and N")
    m.add_argument("--encoder-noise", type=float, default=0.0, help="encoders' noise, std in rad (rad/s for rates)")
    for q in (p, m, r):
        q.add_argument("--dt", type=float, default=1e-3)
        q.add_argument("--duration", type=float, default=None, help="s (default: 10 per stage + 10 stable)")
        q.add_argument("--stages", type=_stages, default=(1,), help="Fig. 6's stages: 1 (the paper's), 1,2 (then "
                       "to maximum extension 2), 1,2,3 (then the capture: the loop closed onto a target, "
                       "with contact) or 3 (the capture alone, from maximum extension 2)")

        q.add_argument("--config", default=None)
        add_hypotheses(q)
    p.add_argument("--capture", default="", help="a capture file (target and contact; default with stage 3: "
                   "sprbm_sim/scenarios/stage3.yaml)")
    from sprbm_sim.scenario import TARGET_SETTINGS, Scenario
    for name, (_, _, what) in TARGET_SETTINGS.items():       # the capture's target and clamp, as a study sets them
        p.add_argument("--" + name.replace("_", "-"), type=float, default=getattr(Scenario, name), help=what)
    p.add_argument("--mass-ratio", type=float, default=5 / 6)
    p.add_argument("--gains", default=None, help="a gains file (sprbm-experiment tune writes one) for every controller run")
    m.set_defaults(mass_ratio=5 / 6)
    from .study import cli as study_cli
    study_cli.add_parsers(sub)
    args = ap.parse_args(argv)
    if hasattr(sys.stdout, "reconfigure"):      # progress lines as they come, also into a log file
        sys.stdout.reconfigure(line_buffering=True)
    from sprbm_sim import ModelError
    try:
        if args.cmd in study_cli.COMMANDS:
            return study_cli.dispatch(args)
        return {"paper": cmd_paper, "reconcile": cmd_reconcile, "montecarlo": cmd_montecarlo}[args.cmd](args)
    except (UsageError, ModelError, ValueError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        print("sprbm-experiment: interrupted (finished runs are kept; run it again with --resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
