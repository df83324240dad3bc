"""make soak: a long composed run (default 10 minutes of wall time), its resident memory sampled
every 5 s from outside and its step times from the simulator's statistics; writes the figures
into docs/faults.md ("Soak") and prints them.

  python tools/soak.py [--minutes M] [--out docs/faults.md]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

TOP = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
SCRIPT = os.path.join(TOP, "src", "sprbm_bringup", "scripts", "start_graph.sh")


def _rss_mb(pid):
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _composed_pid(script_pid):
    r = subprocess.run(["pgrep", "-P", str(script_pid), "-f", "sprbm-graph-composed"], capture_output=True, text=True)
    return int(r.stdout.split()[0]) if r.stdout.split() else None


def main(argv=None):
    ap = argparse.ArgumentParser(prog="tools/soak.py")
    ap.add_argument("--minutes", type=float, default=10.0, help="wall minutes (the run's length follows from the "
                    "composed graph's real-time factor, measured in a 20 s run first)")
    ap.add_argument("--out", default=os.path.join(TOP, "docs", "faults.md"))
    ap.add_argument("--warm-up", type=float, default=60.0, help="wall seconds before the memory baseline")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(90 + os.getpid() % 9))
    d = tempfile.mkdtemp(prefix="sprbm-soak-")
    probe = os.path.join(d, "probe.json")
    subprocess.run(["bash", SCRIPT, "--composed", "--duration", "20", "--stats-file", probe, "--log-dir",
                    os.path.join(d, "probe-logs")], check=True, capture_output=True)
    with open(probe) as fh:
        rtf = json.load(fh)["rtf"]
    duration = round(args.minutes * 60 * rtf)
    stats = os.path.join(d, "stats.json")
    print(f"soak: {duration} s of simulated time (real-time factor {rtf:.2f} in a 20 s probe)", flush=True)
    proc = subprocess.Popen(["bash", SCRIPT, "--composed", "--duration", str(duration), "--stats-file", stats,
                             "--log-dir", os.path.join(d, "logs")], stdout=subprocess.DEVNULL)
    samples, t0, pid = [], time.monotonic(), None
    while proc.poll() is None:
        pid = pid or _composed_pid(proc.pid)
        if pid:
            mb = _rss_mb(pid)
            if mb is not None:
                samples.append((time.monotonic() - t0, mb))
        time.sleep(5)
    if proc.returncode != 0:
        print(f"soak: the run failed with status {proc.returncode} (logs in {d})", file=sys.stderr)
        return 1
    with open(stats) as fh:
        st = json.load(fh)
    shutil.rmtree(d, ignore_errors=True)                # the runs' stats and logs, read (kept on a failure)
    base = [mb for t, mb in samples if t >= args.warm_up]
    # growth: the largest sample after the warm-up over the first one (the last samples fall in
    # the shutdown, where memory is being given back)
    growth = (max(base) - base[0]) / base[0] if len(base) > 1 else float("nan")
    text = (f"One composed `rft` run of {st['sim_time_s']:.0f} s simulated ({st['steps']} steps, "
            f"{st['wall_s'] / 60:.1f} min of wall time, real-time factor {st['rtf']:.3f}), "
            f"{time.strftime('%Y-%m-%d')}: command timeouts {st['timeouts']}; resident memory "
            f"{base[0]:.0f} MB after {args.warm_up:.0f} s, at most {max(base):.0f} MB after that "
            f"(growth after warm-up {100 * growth:+.2f} %; target < 5 %); step time (publish of the sensors to the "
            f"last command) p50 {st['step_p50_ms']:.2f} ms, p99 {st['step_p99_ms']:.2f} ms, "
            f"p99.9 {st.get('step_p999_ms', float('nan')):.2f} ms, max {st.get('step_max_ms', float('nan')):.2f} ms.")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from faults import write_section
    write_section(args.out, "soak", text)
    print(text)
    return 0 if growth < 0.05 and st["timeouts"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
