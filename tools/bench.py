"""make bench: speed figures measured side by side in one run (docs/performance.md).

Prints a table and writes bench.json. Cold JIT compilation happens before any timing.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
import warnings

import numpy as np

warnings.filterwarnings("ignore")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

import sprbm_sim as ss  # noqa: E402


def _time(fn, n, repeat=5):
    """Best of `repeat` batches of n calls, in microseconds per call."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def bench_plant(model):
    # from maximum extension 1: a free drift from flexion reaches the singular asymmetric tilt
    # of the Bricard within a second (docs/model.md, "Singularities")
    q = ss.table2_state(model, "max_extension_1")
    rng = np.random.default_rng(0)
    plant = ss.Plant(model, q, 0.01 * rng.standard_normal(11))
    fd_us = _time(plant.evaluate, 300)
    q0, v0 = plant.q.copy(), plant.qI_dot.copy()

    def step():
        plant.step(1e-3)
    step_us = _time(step, 200)
    plant.q, plant.qI_dot = q0, v0
    return fd_us, step_us


def bench_pinocchio(model):
    try:
        import pinocchio as pin
        import pinocchio_ref as pr
    except ImportError:
        return None, None
    T = pr.PinTree(model)
    q = ss.table2_state(model, "flexion")
    rng = np.random.default_rng(1)
    pq, pv, ptau = T.q(q), rng.standard_normal(model.nv) * 0.01, np.zeros(model.nv)
    data = T.pm.createData()
    aba_us = _time(lambda: pin.aba(T.pm, data, pq, pv, ptau), 2000)
    # the three cut revolute joints as two point contacts each (along the joint axis), as MuJoCo's
    # two `connect`s; Pinocchio's proximal solver handles the redundant rows
    R, p, _ = ss.kinematics(model, q)
    jid = {i: T.order.index(i) + 1 for i in range(model.nb)}
    cms = pin.StdVec_RigidConstraintModel()
    for c in range(model.nc):
        a, b = model.cut_a[c], model.cut_b[c]
        for off in (0.0, 0.05):
            pa = model.cut_p_a[c] + off * (model.cut_R_a[c] @ model.cut_axis[c])
            world = p[a] + R[a] @ pa
            pb = R[b].T @ (world - p[b])
            cms.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, T.pm, jid[a], pin.SE3(np.eye(3), pa),
                                                jid[b], pin.SE3(np.eye(3), pb), pin.ReferenceFrame.LOCAL))
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(T.pm, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 1e-10, 3)
    cd_us = _time(lambda: pin.constraintDynamics(T.pm, data, pq, pv, ptau, cms, cds, prox), 2000)
    return aba_us, cd_us


def bench_paper_runs(model, duration, repeats=3):
    """Whole offline runs (plant + bus law + controller + allocation, 1 kHz, RK4)."""
    from sprbm_bringup.report import metrics
    from sprbm_bringup.runner import desired_trajectory, run
    from sprbm_sim.scenario import Scenario
    sc = Scenario(duration=duration)
    desired_trajectory(model, sc)                      # built once, shared (not in the figures)
    out = {}
    # the DFT readings diverge at 1 kHz within a few steps from flexion (docs/decentralized.md):
    # their cost per step is measured over as many steps at their stable rate
    fast = Scenario(duration=duration / 10, dt=sc.dt / 10)
    desired_trajectory(model, fast)
    from sprbm_control.interface import has_compiled_step
    from sprbm_control.registry import controller_class, names
    # every registered controller with a compiled step (the others run the loop in Python, whose
    # cost is the interpreter's)
    # and the paper's recursions, which run in Python over the whole model (1 s: they diverge
    # on the free bus at 1.2-2.1 s)
    short = Scenario(duration=min(duration, 1.0), dt=sc.dt)
    chosen = [n for n in names() if has_compiled_step(controller_class(n)) or controller_class(n).family is not None]
    kinds = {}
    for name in chosen:
        compiled = has_compiled_step(controller_class(name))
        kinds[name] = fast if name.startswith("dft") else sc if compiled else short
        run(name, Scenario(duration=0.01, dt=kinds[name].dt), model)      # warm-up
    # `repeats` rounds over every controller (a slow spell of the machine hits all of them
    # alike); per controller the run with the median per-step median is reported, with the spread
    runs = {name: [] for name in chosen}
    for _ in range(repeats):
        for name in chosen:
            res = run(name, kinds[name], model)
            runs[name].append((float(np.median(res.ctrl_time) * 1e6), res))
    for name in chosen:
        rs = sorted(runs[name], key=lambda r: r[0])
        med, res = rs[len(rs) // 2]
        out[name] = dict(wall_s=res.wall_time, controller_step_us=metrics(res)["controller_step_us"],
                         run=f"{kinds[name].duration:g} s at {kinds[name].dt * 1e3:g} ms",
                         controller_step_median_us=med, controller_step_median_rounds=[r[0] for r in runs[name]],
                         diverged_at=res.diverged_at, steps=len(res.t))
    return out


def bench_mujoco(model, duration, repeats=3):
    """offline_over_mujoco: the offline rft run's wall time (plant, bus law, controller and
    allocation; the compiled loop) over MuJoCo's run of the exported model on the same steps (RK4,
    the same dt, the stiff loop constraints, our recorded motor torques, bus wrench and
    disturbance from a table built before the clock starts), side by side `repeats` times. Also
    the largest hinge-angle gap between the two runs (MuJoCo is open loop on our torques)."""
    try:
        import mujoco
    except ImportError:
        return None
    from sprbm_bringup.runner import run
    from sprbm_sim.mjcf import input_table, to_mjcf, velocity_map
    from sprbm_sim.scenario import Scenario
    sc = Scenario(duration=duration)
    mm = mujoco.MjModel.from_xml_string(to_mjcf(model, timestep=sc.dt))
    hinge = [model.q_idx[i] for i in range(model.nb) if model.jtype[i] == 1]
    pairs, gap = [], None
    for _ in range(repeats):
        res = run("rft", sc, model)
        n = len(res.t)
        dist = np.array([sc.disturbance(t) for t in res.t])
        qfrc, xfrc = input_table(model, mm, res.q, res.u_M, res.u_b + dist)
        d = mujoco.MjData(mm)
        T, qperm = velocity_map(model, res.q[0])
        d.qpos[:] = res.q[0][qperm]
        d.qvel[:] = T @ res.v[0]
        t0 = time.perf_counter()
        for k in range(n - 1):
            d.qfrc_applied[:] = qfrc[k]
            d.xfrc_applied[:] = xfrc[k]
            mujoco.mj_step(mm, d)
        mj_wall = time.perf_counter() - t0
        q = np.empty(model.nq)
        q[qperm] = d.qpos
        gap = float(np.abs(q[hinge] - res.q[-1][hinge]).max())
        pairs.append((res.wall_time / mj_wall, res.wall_time, mj_wall))
    pairs.sort()
    return dict(ratio=pairs[len(pairs) // 2][0], runs=[p[0] for p in pairs], ours_s=pairs[len(pairs) // 2][1],
                mujoco_s=pairs[len(pairs) // 2][2], steps=n - 1, final_gap_rad=gap, version=mujoco.__version__)


def _mc_cli(runs, workers, engine):
    """One Monte Carlo of `runs` runs through the CLI on `engine`: (the command's wall time,
    start-up included, and its rows)."""
    import shutil
    import subprocess
    import tempfile
    from sprbm_bringup.study.sweep import read_rows
    d = tempfile.mkdtemp(prefix="sprbm-mc-")
    try:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "sprbm_bringup.experiment", "montecarlo", "--runs", str(runs),
                        "--workers", str(workers), "--engine", engine, "--out", d], check=True, capture_output=True)
        wall = time.perf_counter() - t0
        rows = read_rows(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    return wall, rows


def bench_montecarlo(sample, workers, scaling_sample=60):
    """The Monte Carlo on Dask (a LocalCluster of `workers` process workers) and on plain
    multiprocessing, side by side: each command's wall time (start-up included), the 300-run
    figure (measured when sample is 300, else projected linearly, and said so), the parallel
    efficiency (sample x the median run's wall / workers) / the sweep's wall, the engines'
    per-run overhead (wall x workers - the runs' own time) / runs, and the scaling: runs per
    second on 1 and on `workers` Dask workers over `scaling_sample` runs."""
    out = {}
    for engine in ("processes", "dask"):
        wall, rows = _mc_cli(sample, workers, engine)
        own = np.array([r["wall_time_s"] for r in rows])
        out[engine] = dict(wall_s=wall, runs=len(rows), median_run_s=float(np.median(own)),
                           overhead_ms_per_run=(wall * workers - own.sum()) / len(rows) * 1e3)
    d = out["dask"]
    res = dict(engines=out, dask_over_processes=d["wall_s"] / out["processes"]["wall_s"],
               wall_300_s=d["wall_s"] * 300 / sample, projected=sample != 300,
               efficiency=(sample * d["median_run_s"] / workers) / d["wall_s"])
    res["scaling"] = {}
    for w in sorted({1, workers}):
        if w == workers and scaling_sample == sample:       # that command ran above
            wall, n = d["wall_s"], d["runs"]
        else:
            wall, rows = _mc_cli(scaling_sample, w, "dask")
            n = len(rows)
        res["scaling"][w] = dict(wall_s=wall, runs_per_s=n / wall)
    return res


def bench_bare_node_rss():
    """Peak RSS (MB) of a bare rclpy node in a fresh process: the anchor of the graph processes'."""
    import subprocess
    code = ("import rclpy\nrclpy.init()\nn = rclpy.create_node('bench_bare_node')\n"
            "rclpy.spin_once(n, timeout_sec=0.1)\nn.destroy_node()\nrclpy.shutdown()\n"
            "print([int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')][0] / 1024)\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    return float(out.stdout.strip().splitlines()[-1])


def bench_offline_rss(duration):
    """Peak RSS of a fresh process that runs the four offline runs (what `make paper` runs per
    controller), so that the benchmark's own imports (Pinocchio) do not count. VmHWM, not
    ru_maxrss: Linux carries ru_maxrss across exec, so a child would report its parent's peak."""
    import subprocess
    code = ("import sprbm_sim as ss\n"
            "from sprbm_bringup.runner import run\n"
            "from sprbm_sim.scenario import Scenario\n"
            "m = ss.load_model()\n"
            f"[run(c, Scenario(duration={duration}), m) for c in ('rft', 'cft', 'rpd', 'dft')]\n"
            "print([int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')][0] / 1024)\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def bench_graph(duration, controller, composed, dds=False, twin=False):
    """One run of the graph (or of its messaging-only twin, tools/graph_twin.py): the simulator's
    stats and each process's peak RSS."""
    import subprocess
    import tempfile
    script = os.path.join(os.path.dirname(__file__), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
    d = tempfile.mkdtemp(prefix="sprbm-graph-")
    stats = os.path.join(d, "stats.json")
    start = [sys.executable, os.path.join(os.path.dirname(__file__), "graph_twin.py"), "run"] if twin else ["bash", script]
    args = start + ["--controller", controller, "--duration", str(duration), "--stats-file", stats,
            "--log-dir", os.path.join(d, "logs")] + (["--composed"] if composed else []) + (["--dds"] if dds else [])
    import glob
    import re
    import shutil
    try:
        t0 = time.time()
        subprocess.run(args, check=True, capture_output=True, env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
        with open(stats) as fh:
            st = json.load(fh)
        st["startup_s"] = st["started_unix"] - t0 if st.get("started_unix") else None   # script start to first step
        rss = {}
        for log in glob.glob(os.path.join(d, "logs", "*.log")):
            for line in open(log):
                mm = re.match(r"(\S+): peak RSS (\d+) MB", line.strip())
                if mm:
                    rss[mm.group(1)] = int(mm.group(2))
    finally:
        shutil.rmtree(d, ignore_errors=True)           # the run's stats and logs, read
    st["peak_rss_mb"] = rss
    return st


def bench_startup(duration=0.5, controller="rft"):
    """startup_over_compile: a cold-cache start of the multi-process graph, from the script's
    start to the simulator's first step, over the one compilation in it (start_graph.sh compiles
    the kernels in one process before the others start, sprbm_bringup/compile_once.py). The
    cache is a new empty folder (XDG_CACHE_HOME, sprbm_sim/_jit.py). With --warm-start (the
    smoke test) it is not run: the first graph run's start-up stands in, with no ratio."""
    import re
    import shutil
    import subprocess
    import tempfile
    script = os.path.join(os.path.dirname(__file__), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
    d = tempfile.mkdtemp(prefix="sprbm-cold-")
    stats = os.path.join(d, "stats.json")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", XDG_CACHE_HOME=os.path.join(d, "cache"))
    env.pop("NUMBA_CACHE_DIR", None)
    try:
        t0 = time.time()
        out = subprocess.run(["bash", script, "--controller", controller, "--duration", str(duration), "--stats-file",
                              stats, "--log-dir", os.path.join(d, "logs")], check=True, capture_output=True,
                             text=True, env=env).stdout
        with open(stats) as fh:
            started = json.load(fh)["started_unix"]
        found = re.search(r"kernels: compiled in ([0-9.]+) s", out)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    compiled = float(found.group(1)) if found else None
    return dict(startup_s=started - t0, compile_s=compiled, cold=True,
                ratio=(started - t0) / compiled if compiled else None)


def bench_traffic(duration, controller="rft"):
    """Per node of the multi-process graph: the messages and bytes it receives per control step.
    Its subscriptions are read by introspection while the graph runs, the traffic of each topic
    from the run's bag (the serialized CDR bytes); announcements (latched, once) are left out."""
    import subprocess
    import tempfile
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rosbags.rosbag2 import Reader
    from sprbm_sim.ros import topics as T
    script = os.path.join(os.path.dirname(__file__), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
    d = tempfile.mkdtemp(prefix="sprbm-traffic-")
    bag = os.path.join(d, "bag")
    graph = subprocess.Popen(["bash", script, "--controller", controller, "--duration", str(duration), "--bag", bag,
                              "--log-dir", os.path.join(d, "logs")], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    once = {T.resolve(t) for t in (T.FAILED_MOTORS, T.READY, T.GRAPH, T.PARAMS, T.DIAGNOSTICS)}   # the graph runs in /
    rclpy.init()
    subs = {}
    try:
        node = rclpy.create_node("traffic_observer")
        ex = EventsExecutor()
        ex.add_node(node)
        t0 = time.monotonic()
        while graph.poll() is None and time.monotonic() - t0 < 300:
            ex.spin_once(timeout_sec=0.1)
            names = [n for n in node.get_node_names() if n not in ("traffic_observer", "recorder")]
            for n in names:
                try:           # the union over the polls: a node's graph entries come and go one by one
                    found = {t for t, _ in node.get_subscriber_names_and_types_by_node(n, "/")} - once
                except Exception:
                    continue
                subs[n] = subs.get(n, set()) | found
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    finally:
        rclpy.shutdown()
        graph.wait()
    import shutil
    count, size = {}, {}
    try:
        with Reader(bag) as reader:
            for conn, _, raw in reader.messages():
                count[conn.topic] = count.get(conn.topic, 0) + 1
                size[conn.topic] = size.get(conn.topic, 0) + len(raw)
    finally:
        shutil.rmtree(d, ignore_errors=True)           # the run's bag and logs, read
    steps = count.get(T.resolve(T.MOTOR_TORQUES), 1)
    return {n: dict(messages=sum(count.get(t, 0) for t in ts) / steps, bytes=sum(size.get(t, 0) for t in ts) / steps,
                    topics=sorted(ts)) for n, ts in sorted(subs.items())}


# the free-running graph's rows: at the goal periods (docs/performance.md, "Free-running": at most
# 1 % missed deadlines, multi-process at 4 ms, composed at 1 ms) and at the shortest periods that
# held here (8 ms, 2.5 ms)
REALTIME = (("multi-process", False, 0.004, True), ("multi-process", False, 0.008, False),
            ("composed", True, 0.001, True), ("composed", True, 0.0025, False))


def bench_realtime(res, duration):
    """The rft graph free-running (tools/realtime_rate.py's run) at each REALTIME period: per run
    its real-time factor, the worst node's share of missed deadlines, the applied command's age
    and the tracking error against lockstep at the same period; rows, and res["realtime"]."""
    import realtime_rate
    rows, runs = [], []
    for name, composed, period, goal in REALTIME:
        try:
            r = realtime_rate.one(period, duration, composed)
        except Exception as exc:                # noqa: BLE001 - a row that says so, the bench goes on
            r = dict(period=period, composed=composed, failed=repr(exc))
        runs.append(dict(r, graph=name))
        label = f"free-running {name} rft at {period * 1e3:g} ms, {duration:g} s"
        if "failed" in r:
            rows.append((label, "failed: " + (r["failed"].splitlines() or ["?"])[-1], "<= 1 % missed" if goal else ""))
            continue
        rows.append((f"{label}: worst node's missed deadlines (real-time factor; command age p50 / p99 / max, steps; "
                     "max tracking error, lockstep's)",
                     f"{100 * r['worst_miss']:.1f} % {r['worst_node']} ({r['rtf']:.4f}; {r['age_p50']:g} / {r['age_p99']:g} / "
                     f"{r['age_max']}; {r['err']:.2g} rad, {r['err_lockstep']:.2g})", "<= 1 % missed" if goal else ""))
    res["realtime"] = runs
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="bench.json")
    ap.add_argument("--run-duration", type=float, default=20.0, help="simulated seconds of each offline run")
    ap.add_argument("--graph-duration", type=float, default=3.0)
    ap.add_argument("--graph-repeats", type=int, default=3, help="runs of each graph target row (the median is reported)")
    ap.add_argument("--mc-sample", type=int, default=300, help="Monte Carlo runs measured (fewer: projected to 300)")
    ap.add_argument("--scaling-sample", type=int, default=60, help="Monte Carlo runs of the Dask scaling rows")
    ap.add_argument("--anchor-repeats", type=int, default=3, help="pairs of each ratio against an anchor")
    ap.add_argument("--warm-start", action="store_true",
                    help="start the graph on the current kernel cache (no cold start, no startup_over_compile)")
    ap.add_argument("--realtime-duration", type=float, default=20.0,
                    help="simulated seconds of each free-running run (the real-time rows)")
    ap.add_argument("--skip", default="", help="comma-separated: runs, montecarlo, graph, realtime, extras (the graph rows "
                    "without a target, and the traffic count)")
    args = ap.parse_args(argv)
    for flag in ("graph_repeats", "anchor_repeats"):
        if getattr(args, flag) < 1:
            ap.error(f"--{flag.replace('_', '-')} must be at least 1, got {getattr(args, flag)}")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    skip = set(filter(None, args.skip.split(",")))
    model = ss.load_model()
    t0 = time.perf_counter()
    bench_plant(model)                      # warm-up: JIT compile (or load the cache)
    warm = time.perf_counter() - t0
    # the plant against its anchor, Pinocchio's constraintDynamics, side by side three times: the
    # ratio of each pair, its median and spread
    pairs = []
    for _ in range(3):
        fd_us, step_us = bench_plant(model)
        aba_us, cd_us = bench_pinocchio(model)
        pairs.append((fd_us, step_us, aba_us, cd_us))
    pairs.sort(key=lambda p: p[0] / p[3] if p[3] else 0.0)
    fd_us, step_us, aba_us, cd_us = pairs[1]
    ratios = [p[0] / p[3] for p in pairs] if cd_us else []
    res = dict(plant_fd_us=fd_us, plant_rk4_step_us=step_us, pinocchio_aba_us=aba_us,
               pinocchio_constraint_fd_us=cd_us, plant_fd_over_constraint_fd=(fd_us / cd_us) if cd_us else None,
               plant_fd_over_pinocchio=(fd_us / cd_us) if cd_us else None, plant_fd_over_pinocchio_runs=ratios,
               jit_warmup_s=warm)
    rows = [("plant forward dynamics (closed loop, one call)", f"{fd_us:.1f} us", ""),
            ("plant RK4 step (3 stage evaluations, projection, sensor evaluation)", f"{step_us:.1f} us", ""),
            ("Pinocchio aba, open tree", f"{aba_us:.1f} us" if aba_us else "n/a", ""),
            ("Pinocchio constraintDynamics, 6 point contacts", f"{cd_us:.1f} us" if cd_us else "n/a", ""),
            ("plant_fd_over_pinocchio: plant / constraintDynamics (median of 3 pairs)",
             f"{res['plant_fd_over_pinocchio']:.2f}x ({min(ratios):.2f}-{max(ratios):.2f})" if cd_us else "n/a", "<= 1.0")]
    if "runs" not in skip:
        runs = bench_paper_runs(model, args.run_duration, args.anchor_repeats)
        res["paper_run_wall_s"] = {k: v["wall_s"] for k, v in runs.items()}
        res["controller_step_us"] = {k: v["controller_step_us"] for k, v in runs.items()}
        res["controller_step_median_us"] = {k: v["controller_step_median_us"] for k, v in runs.items()}
        res["paper_run_diverged_at"] = {k: v["diverged_at"] for k, v in runs.items()}
        for k, v in runs.items():
            note = "" if v["diverged_at"] is None else f" (diverged at {v['diverged_at']:.3f} s)"
            rows.append((f"offline run {v['run']}, {k}: wall", f"{v['wall_s']:.2f} s{note}", ""))
            rows.append((f"controller per step, {k} (mean / median)",
                         f"{v['controller_step_us']:.1f} / {v['controller_step_median_us']:.1f} us", ""))
        res["cft_over_rft"] = res["controller_step_us"]["cft"] / res["controller_step_us"]["rft"]
        order = sorted(("dft", "rpd", "rft", "cft"), key=lambda k: res["controller_step_median_us"][k])
        med = res["controller_step_median_us"]
        # Table IV's order on the printed set too (its recursions are Python, the rest compiled)
        printed = {"DFT": "dft-paper", "RPD": "rpd-paper", "RFT": "rft-paper", "CFT": "cft-paper"}
        if all(v in med for v in printed.values()):
            p_order = sorted(printed, key=lambda f: med[printed[f]])
            res["printed_order"] = " < ".join(p_order)
            rows.append(("controller time order by medians, printed set (recursions in Python)",
                         " < ".join(f"{f} {med[printed[f]]:.1f}" for f in p_order) + " us", "DFT < RPD < RFT < CFT"))
        res["cft_over_rft_median"] = med["cft"] / med["rft"]       # steadier: a preempted step inflates a mean
        res["cft_over_rft_runs"] = [c / r for c, r in zip(runs["cft"]["controller_step_median_rounds"],
                                                          runs["rft"]["controller_step_median_rounds"])]
        res["controller_step_median_rounds"] = {k: v["controller_step_median_rounds"] for k, v in runs.items()}
        rows.append(("controller time ratio CFT / RFT (means)", f"{res['cft_over_rft']:.2f}", ""))
        cr = res["cft_over_rft_runs"]
        rows.append((f"controller time ratio CFT / RFT (medians; {len(cr)} rounds)",
                     f"{res['cft_over_rft_median']:.2f} ({min(cr):.2f}-{max(cr):.2f})", ">= 2"))
        res["improved_order"] = " < ".join(order).upper()
        rows.append(("controller time order by medians (fastest first), improved set",
                     " < ".join(f"{k.upper()} {med[k]:.1f}" for k in order) + " us", "DFT < RPD < RFT < CFT"))
        mj = bench_mujoco(model, args.run_duration, repeats=args.anchor_repeats)
        if mj is not None:
            res["offline_over_mujoco"], res["offline_over_mujoco_runs"] = mj["ratio"], mj["runs"]
            res["mujoco_run"] = mj
            rows.append((f"offline_over_mujoco: rft {args.run_duration:g} s run / MuJoCo {mj['version']} on the same "
                         f"{mj['steps']} steps (median of {len(mj['runs'])} pairs)",
                         f"{mj['ratio']:.2f} ({min(mj['runs']):.2f}-{max(mj['runs']):.2f}; {mj['ours_s']:.2f} / "
                         f"{mj['mujoco_s']:.2f} s; end gap {mj['final_gap_rad']:.1e} rad)", "<= 1.0"))
    if "montecarlo" not in skip:
        workers = max(1, os.cpu_count() or 1)
        mc = bench_montecarlo(args.mc_sample, workers, args.scaling_sample)
        res["montecarlo"] = mc
        res["montecarlo_sample_runs"] = args.mc_sample
        res["montecarlo_300_wall_s"] = mc["wall_300_s"]
        res["montecarlo_300_projected"] = mc["projected"]
        res["montecarlo_parallel_efficiency"] = mc["efficiency"]
        res["dask_over_multiprocessing"] = mc["dask_over_processes"]
        how = "measured" if args.mc_sample == 300 else f"projected from {args.mc_sample}, start-up included"
        e = mc["engines"]
        rows.append((f"Monte Carlo 300 runs on a {workers}-worker Dask LocalCluster ({how})", f"{mc['wall_300_s']:.0f} s", ""))
        rows.append(("montecarlo_parallel_efficiency: (runs x one run's wall / workers) / the sweep's wall",
                     f"{mc['efficiency']:.2f}", ">= 0.9"))
        rows.append((f"dask_over_multiprocessing: the same {args.mc_sample} runs, Dask / multiprocessing, side by side",
                     f"{mc['dask_over_processes']:.3f} ({e['dask']['wall_s']:.0f} / {e['processes']['wall_s']:.0f} s)",
                     "<= 1.10"))
        rows.append(("engine overhead per run ((wall x workers - the runs' time) / runs), Dask / multiprocessing",
                     f"{e['dask']['overhead_ms_per_run']:.0f} / {e['processes']['overhead_ms_per_run']:.0f} ms", ""))
        sc = mc["scaling"]
        rows.append((f"Dask scaling: runs per second over {args.scaling_sample} runs, "
                     + " / ".join(f"{w} worker(s)" for w in sc),
                     " / ".join(f"{v['runs_per_s']:.2f}" for v in sc.values())
                     + (f" ({sc[workers]['runs_per_s'] / sc[1]['runs_per_s']:.2f}x)" if workers in sc and workers != 1 else ""), ""))
    if "graph" not in skip:
        # composed_dds: the composed graph with its data topics through DDS, for comparison with
        # the in-process delivery of `composed` (intra_process.py)
        configs = (("graph", "rft", False, False), ("graph_cft", "cft", False, False),
                   ("composed", "rft", True, False), ("composed_cft", "cft", True, False),
                   ("composed_dds", "rft", True, True))
        for key, ctrl, comp, dds in configs:
            if "extras" in skip and key not in ("graph", "composed"):
                continue
            paired = key in ("graph", "composed")
            # the two target rows: the median of the repeats (the machine's noise moves one run by
            # up to +-40 %), with the spread beside it; each run paired with a run of its
            # messaging-only twin (tools/graph_twin.py), the pair's ratio the target figure
            sts, ratios = [], []
            for _ in range(args.graph_repeats if paired else 1):
                sts.append(bench_graph(args.graph_duration, ctrl, comp, dds))
                if paired:
                    tw = bench_graph(args.graph_duration, ctrl, comp, dds, twin=True)
                    ratios.append((sts[-1]["rtf"] / tw["rtf"], tw["rtf"]))
            sts.sort(key=lambda s: s["rtf"])
            st = sts[len(sts) // 2]
            res[f"{key}_rtf"], res[f"{key}_step_p50_ms"], res[f"{key}_step_p99_ms"] = st["rtf"], st["step_p50_ms"], st["step_p99_ms"]
            res[f"{key}_rtf_runs"] = [s["rtf"] for s in sts]
            res[f"{key}_timeouts"] = sum(s["timeouts"] for s in sts)
            res[f"{key}_peak_rss_mb"] = st["peak_rss_mb"]
            res[f"{key}_startup_s"] = sts[0]["startup_s"]
            how = ", one process, data through DDS" if dds else ", one process" if comp else ", one process per node"
            spread = f" (median of {len(sts)}: {sts[0]['rtf']:.3f}-{sts[-1]['rtf']:.3f})" if len(sts) > 1 else ""
            rows.append((f"{key.replace('_', ' ')} ({ctrl}{how}): real-time factor",
                         f"{st['rtf']:.3f}{spread}", ""))
            if ratios:
                ratios.sort()
                mid = ratios[len(ratios) // 2]
                res[f"{key}_over_twin"], res[f"{key}_over_twin_runs"] = mid[0], [r for r, _ in ratios]
                res[f"{key}_twin_rtf_runs"] = [t for _, t in ratios]
                rows.append((f"{key}_over_twin: its real-time factor / its messaging-only twin's (median of "
                             f"{len(ratios)} pairs)", f"{mid[0]:.2f} ({ratios[0][0]:.2f}-{ratios[-1][0]:.2f}; twin "
                             f"{mid[1]:.3f})", ">= 0.8"))
            rows.append((f"{key.replace('_', ' ')}: step latency p50 / p99{' (the median run)' if spread else ''}", f"{st['step_p50_ms']:.2f} / {st['step_p99_ms']:.2f} ms",
                         ""))
        rows.append(("graph processes: peak RSS", ", ".join(f"{k} {v}" for k, v in sorted(res["graph_peak_rss_mb"].items())) + " MB", ""))
        if args.warm_start:         # no compilation to compare with: the first graph run's start
            cold = dict(startup_s=res["graph_startup_s"], compile_s=None, cold=False, ratio=None)
        else:
            cold = bench_startup()
        res["startup_over_compile"], res["startup"] = cold["ratio"], cold
        rows.append(("startup_over_compile: cold-cache graph start (first process to first step) / its one compilation",
                     f"{cold['ratio']:.2f} ({cold['startup_s']:.0f} / {cold['compile_s']:.0f} s; one run)" if cold["ratio"]
                     else f"not measured (warm cache: start {cold['startup_s']:.1f} s)", "<= 1.5"))
        bare = bench_bare_node_rss()
        res["bare_node_peak_rss_mb"] = bare
        if res["graph_peak_rss_mb"]:
            res["rss_over_bare_node"] = max(res["graph_peak_rss_mb"].values()) / bare
            rows.append(("rss_over_bare_node: the largest graph process's peak RSS / a bare rclpy node's",
                         f"{res['rss_over_bare_node']:.2f} ({max(res['graph_peak_rss_mb'].values())} / {bare:.0f} MB)", "<= 2"))
        if "extras" not in skip:
            traffic = bench_traffic(min(args.graph_duration, 1.0))
            res["graph_received_per_step"] = traffic
            for n, t in traffic.items():
                rows.append((f"graph (rft): {n} receives per step", f"{t['messages']:.0f} messages, {t['bytes']:.0f} bytes", ""))
    if "realtime" not in skip:
        rows += bench_realtime(res, args.realtime_duration)
    res["peak_rss_mb"] = bench_offline_rss(args.run_duration)
    res["bench_process_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append(("peak RSS, offline runs (a fresh process, the four controllers)", f"{res['peak_rss_mb']:.0f} MB", ""))
    rows.append(("peak RSS of the benchmark process (with Pinocchio)", f"{res['bench_process_peak_rss_mb']:.0f} MB", ""))
    rows.append(("JIT warm-up (cold compile or cache load)", f"{warm:.1f} s", ""))
    w = max(len(r[0]) for r in rows)
    print("| figure | measured | target |\n|---|---|---|")
    for name, val, tgt in rows:
        print(f"| {name.ljust(w)} | {val} | {tgt} |")
    with open(args.out, "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
