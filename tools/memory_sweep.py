"""Memory of a long study in one worker process: N runs of a sweep spec executed one after the
other in this process, as a Dask worker executes them (sprbm_bringup.study.runs.run_one), each on
the controllers' model drawn anew (mass ratio and per-body scatter). Prints the resident set size
after run 50 and after the last, and the growth between them.

  python tools/memory_sweep.py [--runs 1000] [--duration 0.02] [--json FILE]

docs/performance.md, "Memory of a long study" has the figures before and after the Model/Data split.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def rss_mb():
    """The process's resident set size now (not its peak), MB."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def spec_doc(runs, duration):
    from sprbm_bringup.study.spec import load_spec
    return load_spec(dict(name="memory", controllers=["rft", "cft"], seed=0, runs=runs // 2,
                          scenario=dict(stages=[1], duration=duration, body_scatter=0.1),
                          axes=dict(mass_ratio="uniform(0.5, 1.5)"))).doc


def main(argv=None):
    ap = argparse.ArgumentParser(prog="memory_sweep.py", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=0.02, help="seconds of the scenario per run")
    ap.add_argument("--json", default="", help="write the figures to this file too")
    args = ap.parse_args(argv)
    if args.runs < 100:
        print("memory_sweep.py: error: --runs must be at least 100 (the figure is taken after run 50)", file=sys.stderr)
        return 2
    from sprbm_bringup.study.runs import run_one
    from sprbm_bringup.study.spec import load_spec
    doc = spec_doc(args.runs, args.duration)
    keys = load_spec(doc).keys()
    # the two controllers' runs interleaved, as a sweep's workers take them
    keys = [k for pair in zip(keys[:len(keys) // 2], keys[len(keys) // 2:]) for k in pair]
    t0, at50, failed = time.monotonic(), None, 0
    for i, key in enumerate(keys, 1):
        row = run_one(doc, key)
        failed += bool(row["failure"])
        if i == 50:
            at50 = rss_mb()
        if i % 200 == 0:
            print(f"run {i}: RSS {rss_mb():.1f} MB ({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    end = rss_mb()
    out = dict(runs=len(keys), rss_after_50_mb=round(at50, 1), rss_end_mb=round(end, 1),
               growth_pct=round(100 * (end - at50) / at50, 2), failed_runs=failed,
               seconds=round(time.monotonic() - t0, 1))
    print(json.dumps(out))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
