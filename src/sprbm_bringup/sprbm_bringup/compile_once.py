"""Compile the graph's kernels once, before its processes start (start_graph.sh runs this).

Every node compiles (or loads from numba's on-disk cache) the kernels it uses in its constructor.
Started together on a cold cache, the nine processes of the multi-process graph would each
compile the same kernels at once on two cores. This builds every node of the graph once, which
fills the cache, and stops; the graph's processes then only load it. With two cores or more the
simulator's part (with the bus controller and the allocator) compiles in a second process
meanwhile.

  python -m sprbm_bringup.compile_once --controller rft [--model FILE] [--dt S]
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _stamp(controller, model_file):
    """A file in the kernel cache saying this graph's kernels are in it. The cache folder is
    keyed by the sources' hash (sprbm_sim/_jit.py: a code change starts a new one) and numba keys
    its entries by each source file's path, so the stamp names the packages' folders too (the
    source tree and a colcon workspace's install/ copy share a folder, not entries)."""
    import hashlib
    import importlib.util
    from sprbm_sim import _jit  # noqa: F401  (sets NUMBA_CACHE_DIR)
    folder = os.environ.get("NUMBA_CACHE_DIR", "")
    where = [str(importlib.util.find_spec(p).submodule_search_locations) for p in ("sprbm_sim", "sprbm_control")]
    key = hashlib.sha256("|".join([controller, os.path.abspath(model_file) if model_file else ""] + where).encode())
    key = key.hexdigest()[:12]
    return os.path.join(folder, f"graph-{key}.compiled") if folder else None


def compile_graph(controller="rft", dt=1e-3, model_file="", part="all"):
    """Build and destroy the graph's nodes (never spun, so nothing is announced to a peer);
    the seconds it took. part: "all", "simulator" (the simulator, bus controller and allocator:
    the plant's kernels and the small laws') or "controllers" (the joint or centralized
    controllers')."""
    import rclpy
    from .composed import build_nodes
    t0 = time.monotonic()
    rclpy.init(args=["compile_once"])
    try:
        sim, nodes = build_nodes(controller, duration=10 * dt, dt=dt, model_file=model_file,
                                 simulator=part != "controllers", controllers=part != "simulator")
        nodes += [sim] if sim is not None else []
        for n in nodes:
            n.destroy_node()
    finally:
        rclpy.shutdown()
    return time.monotonic() - t0


def compile_split(controller, dt, model_file):
    """compile_graph on two cores: the simulator's part in a second process while this one builds
    the controllers' (about equal halves); the seconds it took."""
    import subprocess
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "sprbm_bringup.compile_once", "--part", "simulator", "--controller", controller,
           "--dt", repr(dt)] + (["--model", model_file] if model_file else [])
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        compile_graph(controller, dt, model_file, part="controllers")
    finally:
        _, err = child.communicate()
    if child.returncode != 0:
        raise ValueError(f"compiling the simulator's kernels failed: {err.strip().splitlines()[-1] if err.strip() else child.returncode}")
    return time.monotonic() - t0


def main(argv=None):
    from sprbm_sim.cli import OneLineParser
    ap = OneLineParser(prog="python -m sprbm_bringup.compile_once")
    ap.add_argument("--controller", default="rft")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--model", default="")
    ap.add_argument("--part", default="", choices=("", "simulator", "controllers", "all"),
                    help="one part only, no stamp (default: all of it, on two processes when there are two cores)")
    args = ap.parse_args(argv)
    if args.part:
        compile_graph(args.controller, args.dt, args.model, args.part)
        return 0
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        print("kernels: numba is disabled (NUMBA_DISABLE_JIT), nothing to compile")
        return 0
    stamp = _stamp(args.controller, args.model)
    if stamp and os.path.exists(stamp):
        print("kernels: in the cache already")
        return 0
    from sprbm_sim.ros import ParameterError
    print("kernels: compiling once for every process of the graph (a minute or two on a fresh clone)...", flush=True)
    try:
        took = (compile_split if (os.cpu_count() or 1) >= 2 else compile_graph)(args.controller, args.dt, args.model)
    except (ParameterError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if stamp:
        os.makedirs(os.path.dirname(stamp), exist_ok=True)
        open(stamp, "w").close()
    print(f"kernels: compiled in {took:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
