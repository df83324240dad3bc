"""sprbm-experiment sweep SPEC.yaml --out DIR: every run of a spec on Dask, one Parquet row each
(docs/studies.md). Resumable; Ctrl-C keeps every finished run."""
from __future__ import annotations

import signal
import threading
import time

import numpy as np

from .engine import FLUSH_S, Dataset, Engine, Progress
from .runs import failed_outcome, key_str, row_of, run_one


def failure_row(spec, key, exc):
    """The row of a run whose task itself failed (its worker lost too often, an error outside
    the run): its parameters and the failure, no results."""
    return row_of(spec, key, *spec.parameters(key), **failed_outcome(f"task failed: {type(exc).__name__}: {exc}"),
                  wall_time_s=np.nan, worker="", finished_unix=time.time())


def run_sweep(spec, out, engine="dask", scheduler=None, workers=None, resume=False, keep_series=False,
              log=print, label="sweep", client_engine=None, flush_s=FLUSH_S):
    """Run every run of `spec` not in the dataset at `out` yet; returns (rows written now, wall
    seconds, interrupted). client_engine: an Engine to reuse (tune's trials share one); flush_s:
    the longest the finished rows wait in memory before they are written."""
    ds = Dataset(out, spec, flush_s)
    ds.prepare(resume)
    done = ds.done_keys() if resume else set()
    jobs = [(spec.doc, key, keep_series) for key in spec.keys() if key_str(key) not in done]
    log(f"{label}: {spec.n_runs} runs ({len(spec.controllers)} controller(s) x {spec.n_points} grid point(s) x "
        f"{spec.runs} draw(s)), {len(done)} done already, {len(jobs)} to go")
    if not jobs:
        return 0, 0.0, False
    prog = Progress(len(jobs), label)
    t0 = time.perf_counter()
    eng = client_engine
    interrupted = False
    n = 0
    stop, previous = [], None
    try:
        if eng is None:
            eng = Engine(engine, scheduler, workers, log)
        # Ctrl-C as a flag, read after each run, and installed once the engine has started (a
        # KeyboardInterrupt raised inside the engine's waiting was once swallowed there: a sweep
        # interrupted after its first part ran to its end, status 0, in a clean clone's test-slow)
        if threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGINT, lambda *_: stop.append(True))
        for job, res in eng.map_unordered(run_one, jobs):
            row = res if isinstance(res, dict) else failure_row(spec, job[1], res)
            ds.add(row)
            n += 1
            prog.update(diverged=row["diverged"], failed=row["steps"] == 0)
            if stop:
                interrupted = True
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        ds.flush()
        prog.close()
        if eng is not None and client_engine is None:
            eng.close()
    wall = time.perf_counter() - t0
    if interrupted:
        log(f"{label}: interrupted; {len(done) + n} of {spec.n_runs} runs kept in {out} (run it again with --resume)")
    else:
        log(f"{label}: {n} runs in {wall:.1f} s ({prog.diverged} diverged, {prog.failed} failed to run); dataset {out}/runs")
    return n, wall, interrupted


def read_rows(folder):
    """The dataset's rows (dicts), one per run key, in key order (controller as in the spec,
    then point, then draw)."""
    t = Dataset.read_table(folder)
    if t is None:
        return []
    doc = Dataset.read_spec(folder)
    order = {c: i for i, c in enumerate(doc.get("controllers", []))}
    rows, seen = [], set()
    for r in t.to_pylist():
        if r["key"] not in seen:           # a run written twice (cannot happen; resume skips) counts once
            seen.add(r["key"])
            rows.append(r)
    rows.sort(key=lambda r: (order.get(r["controller"], len(order)), r["point"], r["draw"]))
    return rows


def montecarlo_spec(controllers, runs, seed, low, high, dt, duration, stages, body_scatter=0.0, com_offset=0.0,
                    initial_offset=0.0, ft_noise=0.0, encoder_noise=0.0, config=None, hypotheses=None):
    """The Monte Carlo of Figs. 16-17 as a spec: the diss-rate drawn U(low, high) per run, the
    other perturbation switches and the simulation's hypotheses ({name: setting}) fixed."""
    sc = dict(stages=list(stages), dt=dt, body_scatter=body_scatter, com_offset=com_offset,
              initial_offset=initial_offset, ft_noise=ft_noise, encoder_noise=encoder_noise, **(hypotheses or {}))
    if duration is not None:
        sc["duration"] = duration
    doc = dict(name="montecarlo", controllers=list(controllers), seed=int(seed), runs=int(runs), scenario=sc,
               axes=dict(mass_ratio=f"uniform({low!r}, {high!r})"))
    if config:
        doc["config"] = config
    return doc
