"""sprbm-bag-report BAG --out DIR: Table III's row, figures and time series from a recorded bag
(the same metrics and figures as the offline experiment), computed from what the graph sent.

  sprbm-bag-report BAG --out DIR [--controller NAME] [--config MODEL_FILE] [--stats FILE] [--tick-log DIR]
"""
from __future__ import annotations

import os
import sys
import warnings

import numpy as np

warnings.filterwarnings("ignore", module="numba")


def _by_graph_name(reader):
    """[(graph name, connection)] of an open rosbag2 Reader: each topic by its name relative to
    the robot's namespace (sprbm_sim.ros.topics), whichever namespace the bag was recorded in."""
    from sprbm_sim.ros import topics as T
    ns = T.namespace_of(c.topic for c in reader.connections)
    return [(T.graph_name(c.topic, ns), c) for c in reader.connections]


def read_bag(path, topics=None):
    """{topic: [message]} from a rosbag2 folder (MCAP or sqlite3), of `topics` only (None: all);
    topics by their graph names (sprbm_sim.ros.topics: relative to the robot's namespace, whichever
    namespace the bag was recorded in)."""
    from rosbags.rosbag2 import Reader
    from .recorder import typestore
    ts = typestore()
    out = {}
    with Reader(path) as reader:
        named = {c.id: name for name, c in _by_graph_name(reader) if topics is None or name in topics}
        conns = [c for c in reader.connections if c.id in named]
        if not conns:                       # (rosbags reads an empty list as no filter at all)
            return out
        for conn, _, raw in reader.messages(connections=conns):
            out.setdefault(named[conn.id], []).append(ts.deserialize_cdr(raw, conn.msgtype))
    return out


def message_counts(path):
    """{topic: message count} of every topic in a rosbag2 folder (from its index, nothing read),
    by graph names as read_bag gives them."""
    from rosbags.rosbag2 import Reader
    counts = {}
    with Reader(path) as reader:
        for name, conn in _by_graph_name(reader):
            counts[name] = counts.get(name, 0) + conn.msgcount
    return counts


def load_run(path, controller="rft", config=None):
    """Rebuild a RunResult from the bag: joint errors from the mechanism states against the
    scenario's desired motion, torques from the allocator's messages."""
    import sprbm_sim as ss
    from sprbm_sim.ros import topics as T
    from sprbm_control.bus import attitude_error
    from sprbm_control.trajectory import DesiredTrajectory
    from sprbm_sim.scenario import Scenario
    from sprbm_sim.spatial import quat_to_rot
    from .runner import RunResult
    msgs = read_bag(path, (T.MECHANISM, T.MOTOR_TORQUES))
    counts = message_counts(path)
    mech = {int(m.step): m for m in msgs.get(T.MECHANISM, [])}
    tau = {int(m.step): m for m in msgs.get(T.MOTOR_TORQUES, [])}
    if not mech:
        raise ValueError(f"{path}: no {T.MECHANISM} messages")
    steps = sorted(mech)
    k0, k1 = steps[0], steps[-1]
    t_of = lambda m: m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    dt = (t_of(mech[k1]) - t_of(mech[k0])) / (k1 - k0) if k1 > k0 else 1e-3
    model = ss.load_model(config)
    sc = Scenario(dt=dt, duration=k1 * dt)
    traj = DesiredTrajectory(model, sc, table=False)
    from sprbm_sim.topology import topology
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    n, nj, nm = len(steps), len(joints), len(model.motors)
    x1, x2, u_M, bus = np.zeros((n, nj)), np.zeros((n, nj)), np.full((n, nm), np.nan), np.zeros((n, 6))
    Q = np.array([mech[k].q for k in steps])
    from sprbm_control.allocation import G_IM
    from sprbm_sim.data import Data
    u_I = np.full((n, nj), np.nan)
    data = Data(model)
    A_ed = traj.bus_many(np.array(steps) * dt)[0]
    for r, k in enumerate(steps):
        q, v = np.array(mech[k].q), np.array(mech[k].v)
        qd, vd, _ = traj.sparse_at(k)
        x1[r], x2[r] = q[iq] - qd[iq], v[iv] - vd[iv]
        bus[r, :3] = q[:3]
        bus[r, 3:] = attitude_error(A_ed[r], quat_to_rot(q[3:7]))[0]
        if k in tau:
            u_M[r] = tau[k].torque
            u_I[r] = G_IM(model, q, data=data) @ u_M[r]
    res = RunResult(controller, sc, np.array(steps) * dt, x1, x2, u_I, u_M, np.zeros((n, 6)), bus, np.zeros(n), Q)
    return res, counts, traj


TIMING = ("ticks", "misses", "recent_compute_p99_ms", "recent_compute_max_ms", "recent_input_age_max")
# a controller node's own computation (sprbm_sim.ros.common.ComputeClock), µs a step
COMPUTE = ("compute_steps", "compute_mean_us", "recent_compute_p50_us", "recent_compute_p99_us")
NOT_CONTROLLERS = ("simulator", "recorder")


def controller_compute(status):
    """{node: its mean computation a step, µs} of the controller nodes (all but the simulator and
    the recorder) that say it in their last heartbeat, from node_status."""
    out = {}
    for name, (_, v) in status.items():
        if name.rsplit("/", 1)[-1] not in NOT_CONTROLLERS and "compute_mean_us" in v:
            out[name] = float(v["compute_mean_us"])
    return out


def node_status(path):
    """Each node's last heartbeat in the bag (/diagnostics, about once a wall second: its state,
    its fault counts and, free-running, its timing so far; sprbm_sim.ros.common.Diagnostics):
    {node's full name: (state, {key: value})}."""
    from sprbm_sim.ros import topics as T
    last = {}
    for m in read_bag(path, (T.DIAGNOSTICS,)).get(T.DIAGNOSTICS, []):
        for st in m.status:
            if st.message in ("running", "inactive") and ": " not in st.name:
                last[st.name] = (st.message, {kv.key: kv.value for kv in st.values})
    return last


def status_lines(status):
    """The report's table of the run's nodes from node_status: faults counted, and for a
    free-running run the timing columns (TIMING)."""
    if not status:
        return ["The bag has no heartbeat of the nodes (/diagnostics)."]
    timed = any("ticks" in v for _, v in status.values())
    computed = any("compute_steps" in v for _, v in status.values())
    cols = (TIMING if timed else ()) + (COMPUTE if computed else ())
    out = ["The run's nodes, from their last heartbeat in the bag (up to a second before the end)"
           + (": free-running, its ticks and misses so far, its last 500 ticks' compute (ms, publishing included) "
              "and oldest input (steps)" if timed else "")
           + ("; a controller node's own computation a step (µs, its messages' building and publishing left out): "
              "its steps so far, their mean, the last 500 steps' p50 and p99" if computed else "") + ".", "",
           "| " + " | ".join(("node", "state", "counted") + cols) + " |", "|---" * (3 + len(cols)) + "|"]
    for name, (state, v) in sorted(status.items()):
        counted = ", ".join(f"{k} {x}" for k, x in v.items() if k not in TIMING + COMPUTE) or "none"
        out.append("| " + " | ".join([name, state, counted] + [v.get(k, "-") for k in cols]) + " |")
    return out


def run_lines(stats, counts, bag):
    """The run's own figures: the simulator's stats (start_graph.sh --stats-file: real-time
    factor, the step's latency in lockstep, timeouts; free-running, the command ages and late
    steps), and the messages and bag bytes per step."""
    n = max(1, int(stats.get("steps", 0)))
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag) if f.endswith(".mcap"))
    out = [f"The run: {stats.get('steps')} steps of {stats.get('sim_time_s', float('nan')):g} s simulated in "
           f"{stats.get('wall_s', float('nan')):.1f} s of wall time (real-time factor {stats.get('rtf', float('nan')):.3f}), "
           f"{stats.get('timeouts', 0)} command timeouts (steps on the safe policy); "
           f"{sum(counts.values()) / n:.1f} messages and {size / n / 1e3:.1f} kB of bag a step."]
    if stats.get("mode") == "realtime":
        out.append(f"Free-running: the motor command applied {stats['command_age_p50']:g} / {stats['command_age_p99']:g} "
                   f"/ {stats['command_age_max']} steps old (p50 / p99 / max), {stats['no_command_steps']} steps "
                   f"without a fresh command, {stats['late_steps']} steps integrated late.")
    else:
        out.append(f"Lockstep: from a step's sensors to its last command {stats['step_p50_ms']:.2f} / "
                   f"{stats['step_p99_ms']:.2f} / {stats['step_max_ms']:.2f} ms (p50 / p99 / max).")
    return out


def tick_lines(folder, out=None):
    """A free-running run's tick logs (start_graph.sh --realtime --tick-log DIR; sprbm_sim.ticklog):
    per node, over the ticks that stepped, the compute time and the age of the oldest input used,
    p50 / p99 / max, as report lines; with `out`, their histograms there (tick_histograms.png)."""
    from sprbm_sim.ticklog import read_tick_timing
    names = sorted(f[:-4] for f in os.listdir(folder) if f.endswith(".npz") and f != "simulator.npz")
    if not names:
        return [f"No tick log in {folder}."]
    rows, data = [], {}
    for name in names:
        c, a = read_tick_timing(folder, name)
        if not len(c):
            rows.append(f"| {name} | 0 | - | - |")
            continue
        c = c * 1e3
        data[name] = (c, a)
        p = lambda x, q: float(np.percentile(x, q))       # noqa: E731
        rows.append(f"| {name} | {len(c)} | {p(c, 50):.3f} / {p(c, 99):.3f} / {c.max():.3f} | "
                    f"{p(a, 50):g} / {p(a, 99):g} / {a.max()} |")
    lines = ["The nodes' ticks, from the run's tick logs (each tick that stepped: its compute, publishing "
             "included, and the age of the oldest input it used" + ("; histograms: tick_histograms.png" if out else "")
             + ").", "", "| node | ticks | compute ms p50 / p99 / max | oldest input, steps p50 / p99 / max |",
             "|---|---|---|---|"] + rows
    if out and data:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        for name, (c, a) in data.items():
            ax1.hist(c, bins=np.logspace(np.log10(max(c.min(), 1e-3)), np.log10(c.max() + 1e-9), 40),
                     histtype="step", label=name)
            ax2.hist(a, bins=np.arange(a.max() + 2) - 0.5, histtype="step", label=name)
        ax1.set(xscale="log", yscale="log", xlabel="tick compute, ms", ylabel="ticks")
        ax2.set(yscale="log", xlabel="oldest input used, steps", ylabel="ticks")
        ax1.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, "tick_histograms.png"), dpi=90)
        plt.close(fig)
    return lines


def ss_model():
    import sprbm_sim as ss
    return ss.load_model()


def main(argv=None):
    from sprbm_sim.cli import OneLineParser
    ap = OneLineParser(prog="sprbm-bag-report")
    ap.add_argument("bag")
    ap.add_argument("--out", required=True)
    ap.add_argument("--controller", default="rft")
    ap.add_argument("--config", default=None, help="the model file the graph ran (default: the package's)")
    ap.add_argument("--no-figures", action="store_true", help="the report, results.json and time series only")
    ap.add_argument("--stats", default=None, help="the simulator's stats of the run (start_graph.sh --stats-file): "
                    "its real-time factor, latency, timeouts in the report")
    ap.add_argument("--tick-log", default=None, help="a free-running run's tick logs (start_graph.sh --tick-log): "
                    "each node's tick compute and input ages, p50 / p99 / max and histograms")
    args = ap.parse_args(argv)
    from . import report
    if not os.path.isdir(args.bag) or not os.path.exists(os.path.join(args.bag, "metadata.yaml")):
        print(f"sprbm-bag-report: error: {args.bag} is not a rosbag2 folder (no metadata.yaml)", file=sys.stderr)
        return 2
    if args.tick_log is not None and not os.path.isdir(args.tick_log):
        print(f"sprbm-bag-report: error: --tick-log: no such folder {args.tick_log}", file=sys.stderr)
        return 2
    try:
        os.makedirs(args.out, exist_ok=True)
        res, counts, traj = load_run(args.bag, args.controller, args.config)
        stats = None
        if args.stats:
            import json
            with open(args.stats) as fh:
                stats = json.load(fh)
    except (OSError, ValueError) as exc:
        print(f"sprbm-bag-report: error: {exc}", file=sys.stderr)
        return 2
    m = report.metrics(res)
    # Table IV from the controller nodes' heartbeats: the sum of their mean computation a step
    # (their messages left out); "not measured" when the bag has none (an older graph's)
    status = node_status(args.bag)
    compute = controller_compute(status)
    step_us = sum(compute.values()) if compute else None
    m.update(source=os.path.abspath(args.bag), messages=counts, controller_time_s=None, controller_step_us=step_us,
             controller_step_median_us=None, wall_time_s=None)      # a sum of means, no median
    timing = (f"Controller time (Table IV): {step_us:.1f} µs a step, the sum of the {len(compute)} controller nodes' "
              "mean computation a step from their last heartbeat (" + ", ".join(f"{n.rsplit('/', 1)[-1]} {u:.1f}"
                                                                                for n, u in sorted(compute.items()))
              + "; the bus controller's with its law), their messages' building and publishing left out; the "
              "offline run's figure is one process's step without the bus law." if compute else "Controller time: no controller node's heartbeat in the bag says it: Table IV "
              "says 'not measured' (the offline report and `make bench` measure it).")
    report.write_report({args.controller: m}, args.out,
                        [f"Source: the bag {os.path.abspath(args.bag)} ({sum(counts.values())} messages on "
                         f"{len(counts)} topics). {timing}", ""]
                        + (run_lines(stats, counts, args.bag) + [""] if stats else [])
                        + status_lines(status)
                        + (["", *tick_lines(args.tick_log, None if args.no_figures else args.out)] if args.tick_log
                           else []))
    report.save_timeseries(res, args.out)
    if not args.no_figures:
        report.figures({args.controller: res}, traj, args.out)
        report.animation(ss_model(), res, args.out)
    print(f"{args.controller} (from bag): {report.errors_summary(m)}; "
          f"wrote {os.path.join(args.out, 'report.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
