"""The highest real rate of the free-running graph (docs/performance.md, "Free-running"): the
rft graph run free-running (start_graph.sh --realtime) at each control period asked for, multi-
process and composed; per run the real-time factor, the deadline misses of every node (share of
its ticks), the command and input ages, and the tracking error against the lockstep run at the
same period (the offline loop: graph = offline in lockstep). Prints one table row per run.

    python tools/realtime_rate.py [--duration S] [--multi 0.004,0.006] [--composed 0.001,0.002]
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(TOP, "src", "sprbm_bringup", "scripts", "start_graph.sh")


def tracking(history, duration, dt):
    """Max |theta_I - theta_d| over the run (rad), of the graph's history and of the lockstep
    (offline) run at the same period."""
    import sprbm_sim as ss
    from sprbm_bringup.runner import run
    from sprbm_control.trajectory import DesiredTrajectory
    from sprbm_sim.scenario import Scenario
    from sprbm_sim.topology import topology
    model = ss.load_model()
    sc = Scenario(dt=dt, duration=duration)
    traj = DesiredTrajectory(model, sc, table=False)
    iq = [model.q_idx[model.body(j)] for j in topology(model).joints]
    h = np.load(history)
    err = np.array([h["q"][k, iq] - traj.sparse_at(k)[0][iq] for k in range(len(h["q"]))])
    off = run("rft", sc, model)
    return float(np.abs(err).max()), float(np.abs(off.x1).max())


def one(period, duration, composed):
    d = tempfile.mkdtemp(prefix="sprbm-rt-")
    cmd = [SCRIPT, "--controller", "rft", "--duration", str(duration), "--dt", str(period), "--realtime",
           "--stats-file", f"{d}/stats.json", "--history", f"{d}/history.npz", "--log-dir", f"{d}/log"]
    if composed:
        cmd.append("--composed")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600 + 10 * duration)
    if r.returncode != 0:
        return dict(period=period, composed=composed, failed=r.stderr[-500:])
    st = json.load(open(f"{d}/stats.json"))
    misses = {}
    for path in os.listdir(f"{d}/log"):
        for line in open(f"{d}/log/{path}", errors="replace"):
            m = re.search(r"\[([\w/]+)\]: timing: ticks (\d+), misses (\d+)", line)
            if m:
                misses[m.group(1).split("/")[-1]] = int(m.group(3)) / max(1, int(m.group(2)))
    if "tick_ticks" in st:
        misses["simulator"] = st["tick_misses"] / max(1, st["tick_ticks"])
    err, err_lockstep = tracking(f"{d}/history.npz", duration, period)
    shutil.rmtree(d, ignore_errors=True)
    return dict(period=period, composed=composed, rtf=st["rtf"], worst_miss=max(misses.values()),
                worst_node=max(misses, key=misses.get), late_steps=st["late_steps"],
                no_command=st["no_command_steps"], age_p50=st["command_age_p50"], age_p99=st["command_age_p99"],
                age_max=st["command_age_max"], err=err, err_lockstep=err_lockstep,
                sim_tick=(st.get("tick_compute_p50_ms", float("nan")), st.get("tick_compute_p99_ms", float("nan"))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--multi", default="0.004,0.006,0.008,0.010")
    ap.add_argument("--composed", default="0.001,0.0015,0.002")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print("| graph | period ms | real-time factor | worst node's misses | simulator's tick p50 / p99, ms "
          "| command age p50 / p99 / max (steps) | late steps | max tracking error, rad (lockstep) |")
    print("|---|---|---|---|---|---|---|---|")
    for composed, periods in ((False, a.multi), (True, a.composed)):
        for p in [float(x) for x in periods.split(",") if x]:
            r = one(p, a.duration, composed)
            name = "composed" if composed else "multi-process"
            if "failed" in r:
                print(f"| {name} | {p * 1e3:g} | failed: {r['failed'].splitlines()[-1] if r['failed'] else '?'} |")
            else:
                print(f"| {name} | {p * 1e3:g} | {r['rtf']:.4f} | {100 * r['worst_miss']:.1f} % ({r['worst_node']}) | "
                      f"{r['sim_tick'][0]:.2f} / {r['sim_tick'][1]:.2f} | "
                      f"{r['age_p50']:g} / {r['age_p99']:g} / {r['age_max']} | {r['late_steps']} | "
                      f"{r['err']:.3g} ({r['err_lockstep']:.3g}) |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
