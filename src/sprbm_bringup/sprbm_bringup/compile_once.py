"""Compile the graph's kernels once, before its processes start (start_graph.sh runs this).

Every node compiles (or loads from numba's on-disk cache) the kernels it uses in its constructor.
Started together on a cold cache, the nine processes of the multi-process graph would each
compile the same kernels at once on two cores. This builds every node of the graph once, which
fills the cache, and stops; the graph's processes then only load it. With two cores or more the
simulator's part (with the bus controller and the allocator) compiles in a second process
meanwhile.

  python -m sprbm_bringup.compile_once --controller rft [--model FILE] [--dt S] [--offline]
  python -m sprbm_bringup.compile_once --part plant|steps
  python -m sprbm_bringup.compile_once --part graph-simulator|graph-controllers [--controller rft]

--part plant compiles the simulator's plant and sensor kernels without ROS (sprbm_sim.warm_up,
as the simulator's start calls it; first those the controllers' configurations share), then
the closed loops (their types only); --part steps every compiled controller's step (no plant
kernel among them), then the closed loops: each part compiles the loops the other is not at
(compile_loops), so both end about together whichever finishes first. make test starts
the plant's as soon as the packages are installed, and the steps' after the test tools' install
and the messages' build, so that the configurations find the shared kernels in the cache, the two
processes end about together, and the test run's compilation finds most of its kernels in the
cache (docs/performance.md, "The test run's compilation").

--part graph-simulator and --part graph-controllers compile the graph's kernels without ROS,
the simulator node's and the controller nodes' (compile_graph_kernels): make run starts them as
soon as the packages are installed, beside the rest's install and the messages' build.

--offline adds the offline runner's kernels (closed_loop.py): its loops' parts in the second
process while this one builds the capture's loop and the whole graph; the test session starts
with it (tests/conftest.py).
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _cache_file(kind, suffix, *parts):
    """A file of this source tree's kernel cache folder named by `parts` (None without a cache
    folder). The cache folder is keyed by the sources' hash (sprbm_sim/_jit.py: a code change
    starts a new one) and numba keys its entries by each source file's path, so the name hashes
    the packages' folders too (the source tree and a colcon workspace's install/ copy share a
    folder, not entries)."""
    import hashlib
    import importlib.util
    from sprbm_sim import _jit  # noqa: F401  (sets NUMBA_CACHE_DIR)
    folder = os.environ.get("NUMBA_CACHE_DIR", "")
    if not folder:
        return None
    where = [str(importlib.util.find_spec(p).submodule_search_locations) for p in ("sprbm_sim", "sprbm_control")]
    key = hashlib.sha256("|".join(list(parts) + where).encode()).hexdigest()[:12]
    return os.path.join(folder, f"{kind}-{key}{suffix}")


def _stamp(controller, model_file):
    """A file in the kernel cache saying this graph's kernels are in it (_cache_file)."""
    return _cache_file("graph", ".compiled", controller, os.path.abspath(model_file) if model_file else "")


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


def _timed_runs(cases, dt, model_file):
    """Three steps of runner.run for each (controller, compiled) in `cases`; the seconds it took."""
    import sprbm_sim as ss
    from sprbm_sim.scenario import Scenario
    from .runner import run
    t0 = time.monotonic()
    model = ss.load_model(model_file or None)
    for name, compiled in cases:
        run(name, Scenario(duration=3 * dt, dt=dt), model, compiled=compiled)
    return time.monotonic() - t0


def compile_plant(dt=1e-3, model_file=""):
    """The simulator's plant and sensor kernels and the capture's contact kernels (no rclpy, no
    messages needed); first those that the controllers' configurations share with the plant (the
    closure, the desired motion, the reduced dynamics), which --part steps then finds in the
    cache; the seconds it took."""
    import numpy as np
    import sprbm_sim as ss
    from sprbm_control.reduced import ReducedModel
    from sprbm_sim import contact
    from sprbm_sim.scenario import Scenario
    from .runner import desired_trajectory
    t0 = time.monotonic()
    model = ss.load_model(model_file or None)
    sc = Scenario(dt=dt, duration=10 * dt)
    q0 = sc.start_configuration(model)
    desired_trajectory(model, sc)
    ReducedModel(model).terms(q0, np.zeros(model.nv))
    ss.warm_up(model, q0, dt, sc.disturbance)
    contact.warm_up(model, q0, dt)
    return time.monotonic() - t0


def compile_graph_kernels(controller="rft", dt=1e-3, model_file="", part="graph-simulator"):
    """compile_graph's kernels without ROS (no rclpy, no messages needed): "graph-simulator" the
    simulator node's (sprbm_sim.warm_up, as its configure calls it), "graph-controllers" the
    controller nodes' (their components, sprbm_control.components.build_components, as the nodes
    build them, the shared plan's desired motion included). make run compiles them in two
    processes beside the rest's install, so that the graph's compilation then finds them in the
    cache; the seconds it took."""
    import sprbm_sim as ss
    from sprbm_sim.scenario import Scenario
    t0 = time.monotonic()
    model = ss.load_model(model_file or None)
    sc = Scenario(duration=10 * dt, dt=dt)
    if part == "graph-simulator":
        ss.warm_up(model, sc.start_configuration(model), dt, sc.disturbance)
    else:
        from sprbm_control.components import build_components
        build_components(controller, ss.load_model(model.path, scale=sc.mass_ratio), sc)
    return time.monotonic() - t0


def _compiled_controllers():
    from sprbm_control.interface import has_compiled_step
    from sprbm_control.registry import controller_class, names
    return [name for name in names() if has_compiled_step(controller_class(name))]


def _capture_scenario(model, dt):
    """Stage 3 alone, three steps (the capture's loop, closed_loop.CaptureLoop), or None for a
    model without the clamp configuration."""
    from sprbm_sim.scenario import STAGES, Scenario
    return Scenario.of_stages((3,), t_track=1.0, duration=3 * dt, dt=dt) if STAGES[3][0] in model.states else None


def compile_steps(dt=1e-3, model_file=""):
    """Every compiled controller's step, after every controller's configuration (its tables), by
    the run's stack without a plant or a step run (--part steps: make test compiles it beside the
    plant's kernels); the seconds it took."""
    import sprbm_sim as ss
    from sprbm_control.interface import step_signature
    from sprbm_sim.scenario import Scenario
    from .runner import desired_trajectory, make_stack
    t0 = time.monotonic()
    model = ss.load_model(model_file or None)
    sc = Scenario(duration=3 * dt, dt=dt)
    traj = desired_trajectory(model, sc)
    ctrls = [make_stack(name, sc, model, traj=traj)[1] for name in _compiled_controllers()]
    for ctrl in ctrls:
        form = ctrl.compiled()              # None: this configuration runs in Python
        if form is not None:
            form[0].compile(step_signature(form[1], model).args)
    return time.monotonic() - t0


def _claim(item, model_file, dt, held, wait=False):
    """True when this process may compile `item` (a closed loop or a loop's part) now: an
    exclusive lock, taken without waiting (wait: waited for), on a file of its own in the kernel
    cache folder (_cache_file, with the model and the step), kept in `held` until the caller lets
    go of it, so that the other part, beside, skips the item meanwhile. A process that dies lets
    go of its locks; a part that comes after the other has finished takes the item again and
    finds it in numba's cache (a load, not a compilation). Without a cache folder, always True."""
    import fcntl
    path = _cache_file("loop", ".lock", item, os.path.abspath(model_file) if model_file else "", repr(dt))
    if path is None:
        return True
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fh = open(path, "w")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except OSError:                            # the other part has it
        fh.close()
        return False
    held.append(fh)
    return True


# The controllers whose capture loop (stage 3: closed_loop.CaptureLoop) is compiled ahead: rft's
# (the experiment's, the studies', the graph's) and the compliant rft's (the capture's own
# controller: its tests and the envelope study). Another controller's compiles on its first capture.
CAPTURE_CONTROLLERS = ("rft", "rft-compliant")


def compile_loops(dt=1e-3, model_file=""):
    """The closed loops (closed_loop.compile_loop: the types only, neither the steps nor the
    loop's parts) of every compiled controller, then the captures' (CAPTURE_CONTROLLERS), shared
    between --part plant and --part steps: each process, once its own part is done, takes the
    loops that the other is not at (_claim), so that the two end about together whichever
    finishes first. A run's data need the plant's closure kernels and the controllers'
    configurations their table kernels (both in the cache by then), the captures' their contact
    kernels (last: the plant's part has compiled them by then). Returns (the seconds it took,
    the loops it took)."""
    import sprbm_sim as ss
    from sprbm_sim.scenario import Scenario
    from .closed_loop import compile_loop
    from .runner import desired_trajectory, prepare
    t0, taken, held = time.monotonic(), 0, []
    model = ss.load_model(model_file or None)
    traj = None
    try:
        for item in _compiled_controllers() + [f"capture:{c}" for c in CAPTURE_CONTROLLERS]:
            if not _claim(item, model_file, dt, held):
                continue
            taken += 1
            if item.startswith("capture:"):
                sc = _capture_scenario(model, dt)
                if sc is None:
                    continue
                pr = prepare(item.split(":", 1)[1], sc, model)
            else:
                sc = Scenario(duration=3 * dt, dt=dt)
                traj = traj if traj is not None else desired_trajectory(model, sc)   # one desired motion for all
                pr = prepare(item, sc, model, trajectory=traj)
            form = pr.ctrl.compiled()
            if form is not None:
                compile_loop(form[1], pr.lp, model)
    finally:
        for fh in held:                         # closing a file lets go of its lock
            fh.close()
    return time.monotonic() - t0, taken


def compile_parts(dt=1e-3, model_file="", reverse=False):
    """The closed loops' parts (closed_loop.PARTS, and the capture's capture_plant) by their
    signatures, shared between compile_once --offline's two processes as compile_loops shares
    the loops: each takes, in its own order (reverse: the other end), the parts that the other is
    not at (_claim), then waits for the other's (a blocking lock) and loads them, so that no part
    compiles twice and each process's runs after it find them all in the cache. The seconds it
    took."""
    import sprbm_sim as ss
    from .closed_loop import CAPTURE_PARTS, PARTS, _part_signatures
    from .runner import prepare
    from sprbm_sim.scenario import Scenario
    t0 = time.monotonic()
    model = ss.load_model(model_file or None)
    lp = prepare("rft", Scenario(duration=3 * dt, dt=dt), model).lp
    items = [(p, sig) for p, sig in zip(PARTS, _part_signatures(lp))]
    sc = _capture_scenario(model, dt)
    if sc is not None:
        cap = prepare("rft", sc, model).lp
        items.append((CAPTURE_PARTS[3], _part_signatures(cap)[3]))
    held = []

    def compiled(part, sig, wait):
        """Whether this process compiled (or loaded) part: not when the other is at it (unless wait)."""
        mark = len(held)
        if not _claim("part:" + part.py_func.__name__, model_file, dt, held, wait=wait):
            return False
        part.compile(sig.args)
        for fh in held[mark:]:                  # let go: the other may load it now
            fh.close()
        del held[mark:]
        return True
    try:
        waiting = [(part, sig) for part, sig in (items[::-1] if reverse else items) if not compiled(part, sig, False)]
        for part, sig in waiting:               # the other's: wait until it has them, then load them
            compiled(part, sig, True)
    finally:
        for fh in held:
            fh.close()
    return time.monotonic() - t0


def compile_offline(dt=1e-3, model_file=""):
    """The compiled closed loop (closed_loop.py: one version per type of controller data) with
    its parts (compile_parts, shared with the other process) and every compiled controller step,
    by a run of each registered controller that has one; the seconds it took. Most of their
    callees are the graph's kernels too."""
    return compile_parts(dt, model_file) + _timed_runs([(name, True) for name in _compiled_controllers()], dt, model_file)


def compile_capture(dt=1e-3, model_file=""):
    """The capture's loop (closed_loop.CaptureLoop, stage 3) and its parts, by an rft run of it;
    the seconds it took."""
    import sprbm_sim as ss
    from .runner import run
    t0 = time.monotonic()
    model = ss.load_model(model_file or None)
    sc = _capture_scenario(model, dt)
    if sc is not None:
        run("rft", sc, model)
    return time.monotonic() - t0


def compile_python_loop(dt=1e-3, model_file=""):
    """The kernels that only the closed loop run by Python calls (the printed recursions'), by runs
    of rft in it and of rft-paper; the seconds it took."""
    return _timed_runs([("rft", False), ("rft-paper", False)], dt, model_file)


def compile_split(controller, dt, model_file, offline=False):
    """compile_graph on two cores: the simulator's part in a second process while this one builds
    the controllers' (about equal halves). With offline: the offline runner's loops' parts and
    runs in the second process (compile_offline), and here the whole graph, then the parts from
    the other end (compile_parts: each process compiles those the other is not at), then the
    capture's loop (compile_capture) and the Python loop's runs, which find the parts in the cache
    by then. The seconds it took."""
    import subprocess
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "sprbm_bringup.compile_once", "--part", "offline" if offline else "simulator",
           "--controller", controller, "--dt", repr(dt)] + (["--model", model_file] if model_file else [])
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        compile_graph(controller, dt, model_file, part="all" if offline else "controllers")
        if offline:
            compile_parts(dt, model_file, reverse=True)
            compile_capture(dt, model_file)
            compile_python_loop(dt, model_file)
    finally:
        _, err = child.communicate()
    if child.returncode != 0:
        what = "offline runner's" if offline else "simulator's"
        raise ValueError(f"compiling the {what} kernels failed: {err.strip().splitlines()[-1] if err.strip() else child.returncode}")
    return time.monotonic() - t0


def main(argv=None):
    from sprbm_sim.cli import OneLineParser
    ap = OneLineParser(prog="python -m sprbm_bringup.compile_once")
    ap.add_argument("--controller", default="rft")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--model", default="")
    ap.add_argument("--part", default="", choices=("", "plant", "steps", "simulator", "controllers", "all", "offline",
                                                   "graph-simulator", "graph-controllers"),
                    help="one part only, no stamp (default: all of it, on two processes when there are two cores)")
    ap.add_argument("--offline", action="store_true",
                    help="the offline runner's kernel too (runner.run, the experiment's runs; the tests compile it first)")
    args = ap.parse_args(argv)
    if args.part == "offline":
        compile_offline(args.dt, args.model)
        return 0
    if args.part in ("plant", "steps") and os.environ.get("NUMBA_DISABLE_JIT", "0") in ("", "0"):
        if args.part == "plant":
            what = f"the plant's in {compile_plant(args.dt, args.model):.1f} s"
        else:
            what = f"the controllers' steps in {compile_steps(args.dt, args.model):.1f} s"
        loops, n = compile_loops(args.dt, args.model)
        print(f"kernels: {what}, {n} closed loops in {loops:.1f} s (the other part, beside, the rest)", flush=True)
        return 0
    if args.part in ("plant", "steps"):
        return 0
    if args.part.startswith("graph-"):
        took = compile_graph_kernels(args.controller, args.dt, args.model, args.part)
        print(f"kernels: {args.part} (without ROS) in {took:.1f} s", flush=True)
        return 0
    if args.part:
        compile_graph(args.controller, args.dt, args.model, args.part)
        return 0
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        print("kernels: numba is disabled (NUMBA_DISABLE_JIT), nothing to compile")
        return 0
    stamp = _stamp(args.controller + ("+offline" if args.offline else ""), args.model)
    if stamp and os.path.exists(stamp):
        print("kernels: in the cache already")
        return 0
    with _cache_lock(stamp):                    # another compile_once at work: wait for it, then look again
        if stamp and os.path.exists(stamp):
            print("kernels: in the cache already (compiled by another process meanwhile)")
            return 0
        return _compile(args, stamp)


def _cache_lock(stamp):
    """An exclusive lock on the kernel cache's folder (a file in it), so that two compile_once
    started together (make test's pytest workers, two graphs) compile once between them."""
    import contextlib
    import fcntl
    if not stamp:
        return contextlib.nullcontext()
    os.makedirs(os.path.dirname(stamp), exist_ok=True)

    @contextlib.contextmanager
    def held():
        with open(os.path.join(os.path.dirname(stamp), "compile_once.lock"), "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)
    return held()


def _compile(args, stamp):
    from sprbm_sim.ros.common import ParameterError
    print("kernels: compiling once for every process of the graph (a minute or two on a fresh clone)...", flush=True)
    try:
        if (os.cpu_count() or 1) >= 2:
            took = compile_split(args.controller, args.dt, args.model, offline=args.offline)
        else:
            took = compile_graph(args.controller, args.dt, args.model)
            if args.offline:
                took += (compile_offline(args.dt, args.model) + compile_capture(args.dt, args.model)
                         + compile_python_loop(args.dt, args.model))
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
