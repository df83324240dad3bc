"""Where a study's runs execute, and where their rows go (docs/studies.md).

- Engine: Dask distributed, a LocalCluster of process workers on this machine by default (bound
  to loopback) or any scheduler by address (the same code on SSH, Slurm via dask-jobqueue or
  Kubernetes); "processes" is plain multiprocessing, kept for the bench's side-by-side figure.
- Dataset: one row per run in a Parquet dataset (DIR/runs/part-*.parquet), written as results
  arrive: a part every FLUSH_ROWS rows or FLUSH_S seconds (--flush-seconds) and whenever the sweep stops, each
  part written whole and then renamed, so an interrupted sweep keeps every finished run (Ctrl-C:
  all of them; a SIGKILL of the client: all but the last FLUSH_S seconds') and --resume skips them.
"""
from __future__ import annotations

import glob
import logging
import os
import sys
import time
import uuid

import numpy as np

FLUSH_ROWS = 64
FLUSH_S = 5.0


class EngineError(RuntimeError):
    pass


class Engine:
    """Runs fn(*args) for many argument tuples on workers, results as they arrive.

    kind "dask": scheduler None starts a LocalCluster of `workers` process workers (one thread
    each) on 127.0.0.1; an address ("tcp://host:8786") joins that scheduler's cluster.
    kind "processes": a multiprocessing pool of `workers`."""

    def __init__(self, kind="dask", scheduler=None, workers=None, log=print):
        self.log = log
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.client = self.cluster = self.pool = None
        if kind == "dask":
            self._start_dask(scheduler)
        elif kind == "processes":
            if scheduler:
                raise EngineError("--scheduler goes with the dask engine")
            import multiprocessing as mp
            self.pool = mp.get_context("spawn").Pool(self.workers)
        else:
            raise EngineError(f"unknown engine {kind!r}: dask or processes")

    def _start_dask(self, scheduler):
        try:
            from distributed import Client, LocalCluster
        except ImportError:                                      # pragma: no cover
            raise EngineError("dask distributed is not installed (pip install -r requirements.txt)") from None
        import importlib.util
        logging.getLogger("distributed").setLevel(logging.ERROR)
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise EngineError(f"--scheduler {scheduler}: cannot reach it ({exc})") from None
            n = len(self.client.scheduler_info().get("workers", {}))
            self.log(f"dask: scheduler {scheduler}, {n} worker(s) now")
        else:
            board = "127.0.0.1:0" if importlib.util.find_spec("bokeh") else None
            self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                        host="127.0.0.1", dashboard_address=board, silence_logs=logging.CRITICAL,
                                        worker_dashboard_address=None)
            self.client = Client(self.cluster)
            self.log(f"dask: LocalCluster of {self.workers} process worker(s) on 127.0.0.1, scheduler "
                     f"{self.cluster.scheduler_address}")
        if self.client.dashboard_link and self._has_dashboard():
            self.log(f"dask: dashboard at {self.client.dashboard_link}")

    def _has_dashboard(self):
        try:
            return "dashboard" in self.client.scheduler_info().get("services", {})
        except Exception:          # noqa: BLE001 (an old scheduler without services)
            return False

    def n_workers(self):
        if self.client is not None:
            return max(1, len(self.client.scheduler_info().get("workers", {})))
        return self.workers

    def map_unordered(self, fn, jobs, window=None):
        """Yield (job, result or exception) for every job (a tuple of fn's arguments), in the
        order they finish; at most `window` in flight (default 4 per worker). A job whose task
        raises (a worker lost three times, an error in fn) yields its exception: the caller makes
        it a row."""
        jobs = list(jobs)
        if self.pool is not None:
            for job, out in self.pool.imap_unordered(_call, [(fn, j) for j in jobs]):
                yield job, out
            return
        from distributed import as_completed
        window = window or max(16, 4 * self.n_workers())
        it = iter(jobs)
        pending = {}
        ac = as_completed()
        def submit(job):
            f = self.client.submit(fn, *job, pure=False)
            pending[f.key] = (f, job)
            ac.add(f)
        for job in it:
            submit(job)
            if len(pending) >= window:
                break
        try:
            for f in ac:
                _, job = pending.pop(f.key)
                try:
                    out = f.result()
                except Exception as exc:       # noqa: BLE001 (a task's failure becomes a row)
                    out = exc
                f.release()
                nxt = next(it, None)
                if nxt is not None:
                    submit(nxt)
                yield job, out
        finally:
            if pending:                         # stopped early (Ctrl-C, an error): drop the rest
                self.client.cancel([f for f, _ in pending.values()], force=True)

    def close(self):
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
        if self.client is not None:
            try:
                self.client.close(timeout=10)
            except Exception:       # noqa: BLE001 (closing after a lost scheduler)
                pass
        if self.cluster is not None:
            try:
                self.cluster.close(timeout=20)
            except Exception:       # noqa: BLE001
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _call(arg):
    fn, job = arg
    try:
        return job, fn(*job)
    except Exception as exc:          # noqa: BLE001 (the same contract as the dask branch)
        return job, exc


class Dataset:
    """The Parquet dataset of a study: DIR/spec.yaml (the spec's normal form), DIR/runs/*.parquet
    (one row per run), DIR/series/*.npz (--keep-series)."""

    def __init__(self, folder, spec, flush_s=FLUSH_S):
        from .runs import schema
        self.folder, self.spec, self.flush_s = folder, spec, float(flush_s)
        self.runs_dir = os.path.join(folder, "runs")
        self.schema = schema(spec)
        self.buffer, self.last_flush = [], time.monotonic()

    # -- reading
    @staticmethod
    def read_table(folder):
        """Every row written so far (a pyarrow Table); parts cut by a crash are skipped."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        tables = []
        for p in sorted(glob.glob(os.path.join(folder, "runs", "part-*.parquet"))):
            try:
                tables.append(pq.read_table(p))
            except (OSError, pa.ArrowInvalid):
                continue
        if not tables:
            return None
        return pa.concat_tables(tables, promote_options="default")

    @staticmethod
    def read_spec(folder):
        """The spec's normal form in the dataset (DIR/spec.yaml, with its digest)."""
        import yaml
        with open(os.path.join(folder, "spec.yaml")) as fh:
            return yaml.safe_load(fh) or {}

    def done_keys(self):
        t = self.read_table(self.folder)
        return set() if t is None else set(t.column("key").to_pylist())

    # -- writing
    def prepare(self, resume):
        """Make the folders; with resume, check the folder belongs to this spec; without, refuse
        a folder that has runs of a sweep already (nothing is overwritten)."""
        from .spec import spec_yaml
        os.makedirs(self.runs_dir, exist_ok=True)
        path = os.path.join(self.folder, "spec.yaml")
        have = glob.glob(os.path.join(self.runs_dir, "part-*.parquet"))
        if os.path.exists(path):
            old = self.read_spec(self.folder)
            if old.get("digest") != self.spec.digest():
                raise EngineError(f"{self.folder} holds another study (spec.yaml differs); use another --out")
            if have and not resume:
                raise EngineError(f"{self.folder} has {len(have)} part(s) of this study already: --resume continues it, "
                                  "or use another --out")
        elif have:
            raise EngineError(f"{self.folder}/runs has parts but no spec.yaml; use another --out")
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            fh.write(f"# the study's spec in its normal form (sprbm-experiment sweep); digest {self.spec.digest()}\n")
            fh.write(spec_yaml(self.spec))
            fh.write(f"digest: {self.spec.digest()}\n")
        os.replace(tmp, path)

    def add(self, row):
        series = row.pop("_series", None)
        if series is not None:
            d = os.path.join(self.folder, "series")
            os.makedirs(d, exist_ok=True)
            np.savez_compressed(os.path.join(d, row["key"].replace("/", "_") + ".npz"), **series)
        self.buffer.append(row)
        if len(self.buffer) >= FLUSH_ROWS or time.monotonic() - self.last_flush >= self.flush_s:
            self.flush()

    def flush(self):
        import pyarrow as pa
        import pyarrow.parquet as pq
        self.last_flush = time.monotonic()
        if not self.buffer:
            return
        cols = {f.name: [r.get(f.name) for r in self.buffer] for f in self.schema}
        table = pa.Table.from_pydict(cols, schema=self.schema)
        name = f"part-{int(time.time() * 1000):013d}-{uuid.uuid4().hex[:8]}.parquet"
        tmp = os.path.join(self.runs_dir, "." + name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, os.path.join(self.runs_dir, name))
        self.buffer = []


class Progress:
    """runs done / failed / ETA: a bar on a terminal (tqdm), a line every `every` s otherwise."""

    def __init__(self, total, label="sweep", every=10.0, stream=None):
        self.total, self.label, self.every = total, label, every
        self.stream = stream or sys.stderr
        self.done = self.failed = self.diverged = 0
        self.t0 = self.last = time.monotonic()
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=label, unit="run", file=self.stream, mininterval=0.5)

    def eta(self):
        el = time.monotonic() - self.t0
        return el / self.done * (self.total - self.done) if self.done else float("nan")

    def line(self):
        eta = self.eta()
        return (f"{self.label}: {self.done}/{self.total} runs, {self.diverged} diverged, {self.failed} failed, "
                f"{time.monotonic() - self.t0:.0f} s, ETA " + ("?" if not np.isfinite(eta) else f"{eta:.0f} s"))

    def update(self, diverged=False, failed=False):
        """One run more: diverged (a result), failed (the run could not be made: a row with its failure)."""
        self.done += 1
        self.failed += bool(failed)
        self.diverged += bool(diverged) and not failed
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(diverged=self.diverged, failed=self.failed, refresh=False)
        elif time.monotonic() - self.last >= self.every or self.done == self.total:
            self.last = time.monotonic()
            print(self.line(), file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
