"""The studies' commands of sprbm-experiment: sweep, sweep-report, tune (docs/studies.md)."""
from __future__ import annotations

import os
import sys

from .engine import FLUSH_S

COMMANDS = ("sweep", "sweep-report", "tune")


def _engine_args(q):
    q.add_argument("--scheduler", default=None,
                   help="a Dask scheduler's address, e.g. tcp://10.0.0.1:8786 (default: a LocalCluster on this machine)")
    q.add_argument("--workers", type=int, default=max(1, os.cpu_count() or 1),
                   help="the LocalCluster's process workers (default: one per core)")
    q.add_argument("--engine", default="dask", choices=("dask", "processes"),
                   help="dask (default) or plain multiprocessing (no --scheduler)")


def add_parsers(sub):
    s = sub.add_parser("sweep", help="every run of a study spec on Dask, one Parquet row each")
    s.add_argument("spec", help="the study's spec (YAML; docs/studies.md)")
    s.add_argument("--out", required=True)
    s.add_argument("--resume", action="store_true", help="skip the runs already in the dataset")
    s.add_argument("--keep-series", action="store_true", help="each run's time series too (DIR/series/*.npz)")
    s.add_argument("--no-report", action="store_true", help="do not write DIR/report at the end")
    s.add_argument("--flush-seconds", type=float, default=FLUSH_S,
                   help=f"the longest finished runs wait in memory before they are written (default {FLUSH_S:g})")
    _engine_args(s)
    r = sub.add_parser("sweep-report", help="a study's figures and tables from its dataset alone")
    r.add_argument("folder")
    r.add_argument("--out", default=None, help="default: FOLDER/report")
    t = sub.add_parser("tune", help="Optuna over a controller's gains, each trial a small Monte Carlo batch")
    t.add_argument("--controller", default="rft")
    t.add_argument("--out", required=True)
    t.add_argument("--trials", type=int, default=20)
    t.add_argument("--batch", type=int, default=8, help="Monte Carlo runs per trial (the same draws every trial)")
    t.add_argument("--validate", type=int, default=32, help="runs of the held-out batch for best vs paper gains")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--low", type=float, default=0.5, help="mass ratio range of the batches")
    t.add_argument("--high", type=float, default=1.5)
    t.add_argument("--duration", type=float, default=None, help="s (default: the paper's 20 s)")
    t.add_argument("--dt", type=float, default=1e-3)
    t.add_argument("--torque-limit", type=float, default=1.0, help="N m: a trial past it on any run is infeasible")
    t.add_argument("--resume", action="store_true", help="continue the study in OUT (its trials are kept)")
    _engine_args(t)


def dispatch(args):
    from ..usage import UsageError
    from .engine import EngineError
    from .spec import SpecError
    try:
        if args.cmd == "sweep-report":
            return cmd_report(args)
        _check_engine(args)
        if args.cmd == "sweep":
            return cmd_sweep(args)
        from .tune import cmd_tune
        return cmd_tune(args)
    except (SpecError, EngineError) as exc:
        raise UsageError(str(exc)) from None


def _check_engine(args):
    from ..usage import UsageError
    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler and args.engine != "dask":
        raise UsageError("--scheduler goes with --engine dask")


def cmd_sweep(args):
    from ..usage import UsageError, out_dir
    from .report import write_report
    from .spec import load_spec
    from .sweep import run_sweep
    if not (args.flush_seconds > 0 and args.flush_seconds < float("inf")):
        raise UsageError(f"--flush-seconds must be a positive number, got {args.flush_seconds}")
    spec = load_spec(args.spec)                    # every check before any work
    out = out_dir(args.out)
    _, _, interrupted = run_sweep(spec, out, engine=args.engine, scheduler=args.scheduler, workers=args.workers,
                                  resume=args.resume, keep_series=args.keep_series, flush_s=args.flush_seconds)
    if interrupted:
        raise KeyboardInterrupt
    if not args.no_report:
        print(f"report: {write_report(out)}")
    return 0


def cmd_report(args):
    from ..usage import UsageError
    from .report import write_report
    if not os.path.isfile(os.path.join(args.folder, "spec.yaml")):
        raise UsageError(f"{args.folder}: not a study's folder (no spec.yaml)")
    print(f"report: {write_report(args.folder, args.out)}", file=sys.stdout)
    return 0
