"""make faults: the fault campaign on the multi-process graph (docs/faults.md is its output).

Each case starts `start_graph.sh --respawn` (rft, a bag, a 1 s command timeout), does one thing
to one process mid-run, waits for the script to end and records what was observed: the script's
exit status and messages, the simulator's timeouts and steps, processes left behind, and what the
bag kept (recovered with sprbm-bag-recover when the recorder could not close it).

  python tools/faults.py [--out docs/faults.md] [--duration S] [--only NAME,...]
  python tools/faults.py node KIND --delay-ms D [--ros-args ...]   (a node with a slow update())
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid

TOP = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
SCRIPT = os.path.join(TOP, "src", "sprbm_bringup", "scripts", "start_graph.sh")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
def _joints():
    import sprbm_sim as ss
    from sprbm_sim.topology import topology
    return topology(ss.load_model()).joints


JOINTS = _joints()
PROCS = ["simulator"] + [f"joint_controller_{j}" for j in JOINTS] + ["bus_controller", "allocator", "recorder"]


def _marked(marker):
    """PIDs of the live processes whose environment carries this run's marker."""
    out = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/environ", "rb") as fh:
                if f"SPRBM_FAULT_RUN={marker}".encode() in fh.read().split(b"\0"):
                    out.append(int(pid))
        except OSError:
            continue
    return out


def _cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _find(marker, name):
    """The PID of the graph's process `name` (its node executable, not the script)."""
    for pid in _marked(marker):
        cmd = _cmdline(pid)
        if "start_graph.sh" in cmd:
            continue
        if name.startswith("joint_controller_") and f"__node:={name} " in cmd + " ":
            return pid
        if not name.startswith("joint_controller_") and f"/{name} " in cmd.split(" --ros-args")[0] + " ":
            return pid
    return None


def _wait_started(logdir, limit=400):
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        try:
            with open(os.path.join(logdir, "simulator.log")) as fh:
                if "ready: starting" in fh.read():
                    return True
        except OSError:
            pass
        time.sleep(0.2)
    return False


def _bag_counts(bag):
    from sprbm_bringup.bag_report import read_bag
    return {t: len(m) for t, m in read_bag(bag).items()}


def run_case(name, action, duration, workdir, bin_dir=None, bag_parent=None, limit=240):
    """One case: start the graph, `action(marker, logdir)` once it runs, observe. A dict row."""
    marker = uuid.uuid4().hex[:12]
    d = os.path.join(workdir, name)
    os.makedirs(d)
    logdir, stats = os.path.join(d, "logs"), os.path.join(d, "stats.json")
    bag = os.path.join(bag_parent or d, "bag")
    env = dict(os.environ, SPRBM_FAULT_RUN=marker, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if bin_dir:
        env["SPRBM_BIN"] = bin_dir
    t0 = time.monotonic()
    # SIGINT back to its default in the script: a campaign started in the background of a shell
    # without job control inherits SIGINT ignored, and bash cannot trap a signal ignored on entry
    # (the slow allocator's stop then never began: 2026-12-24, docs/faults.md)
    proc = subprocess.Popen(["bash", SCRIPT, "--duration", str(duration), "--timeout", "1.0", "--respawn",
                             "--bag", bag, "--log-dir", logdir, "--stats-file", stats],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    row = dict(case=name)
    try:
        if not _wait_started(logdir):
            row["did"] = "nothing: the graph did not start"
        else:
            row["did"] = action(marker, logdir)
        try:
            out, err = proc.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            t_int = time.monotonic()
            row["stopped"] = f"the campaign stopped the script (SIGINT) after {limit} s"
            try:
                out, err = proc.communicate(timeout=30)
                row["stopped"] += f"; it ended {time.monotonic() - t_int:.1f} s later"
            except subprocess.TimeoutExpired:
                row["stopped"] += "; it did not end within 30 s of SIGINT, so the campaign killed its processes"
                for pid in _marked(marker):
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except OSError:
                        pass
                out, err = proc.communicate(timeout=30)
        row["wall_s"] = time.monotonic() - t0
        row["status"] = proc.returncode
        row["script"] = [ln for ln in (out + err).splitlines() if ln.startswith("start_graph.sh:") and
                         ("exited" in ln or "started again" in ln or "error" in ln or "done" in ln)]
        time.sleep(0.5)
        left = _marked(marker)
        row["orphans"] = len(left)
        for pid in left:                         # ours: stop them
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        if os.path.exists(stats):
            with open(stats) as fh:
                st = json.load(fh)
            row.update(steps=st["steps"], timeouts=st["timeouts"], rtf=st["rtf"])
        else:
            row.update(steps=None, timeouts=None, rtf=None)
        row["bag"] = "none"
        if os.path.isdir(bag):
            recovered = False
            if not os.path.exists(os.path.join(bag, "metadata.yaml")):
                # recovered in place, or (a bag on another, full disk) into the case's folder
                into = [] if bag_parent is None else ["--out", os.path.join(d, "recovered")]
                r = subprocess.run([os.path.join(os.path.dirname(sys.executable), "sprbm-bag-recover"), bag] + into,
                                   capture_output=True, text=True)
                recovered = r.returncode == 0
                if recovered and into:
                    bag = into[1]
                if not recovered:
                    row["bag"] = f"unreadable: {r.stderr.strip()}"
            if os.path.exists(os.path.join(bag, "metadata.yaml")):
                from sprbm_sim.ros import topics as T
                c = _bag_counts(bag)
                row["bag_torques"] = c.get(T.MOTOR_TORQUES, 0)
                row["bag_states"] = c.get(T.MECHANISM, 0)
                row["bag"] = ("recovered" if recovered else "closed") + \
                    f": {row['bag_states']} states, {row['bag_torques']} motor torques"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _marked(marker):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    return row


def kill(name, sig=signal.SIGKILL, after=3.0):
    def action(marker, logdir):
        time.sleep(after)
        pid = _find(marker, name)
        if pid is None:
            return f"{name}: not found"
        os.kill(pid, sig)
        return f"SIG{signal.Signals(sig).name[3:]} {name} {after:g} s after the start"
    return action


def freeze(name, seconds=3.0, after=2.0):
    def action(marker, logdir):
        time.sleep(after)
        pid = _find(marker, name)
        if pid is None:
            return f"{name}: not found"
        os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)
        os.kill(pid, signal.SIGCONT)
        return f"SIGSTOP {name} for {seconds:g} s, then SIGCONT"
    return action


def nothing(note):
    return lambda marker, logdir: note


def slow_bin(folder, kind, delay_ms):
    import graph_twin
    return graph_twin.wrapper_bin(folder, {kind: [sys.executable, os.path.abspath(__file__), "node", kind,
                                                  "--delay-ms", str(delay_ms)]})


def slow_node_main(kind, delay_ms, argv):
    """One node whose update() sleeps delay_ms first (the slow-node fault)."""
    from sprbm_control.ros import nodes
    cls = {"joint_controller": nodes.JointControllerNode, "bus_controller": nodes.BusControllerNode,
           "allocator": nodes.AllocatorNode}[kind]
    real = cls.update

    def update(self):
        time.sleep(delay_ms / 1000.0)
        return real(self)
    cls.update = update
    return getattr(nodes, f"{kind}_main")([f"slow_{kind}"] + argv)


def full_disk_parent(workdir, size_kb=2048):
    """A small tmpfs for the bag, or None where it cannot be mounted (not root)."""
    mnt = os.path.join(workdir, "small-disk")
    os.makedirs(mnt)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", mnt], capture_output=True, text=True)
    return mnt if r.returncode == 0 else None


def table(rows, duration):
    head = ("| case | what was done | observed | lost |\n|---|---|---|---|")
    lines = [head]
    for r in rows:
        script = "; ".join(s.replace("start_graph.sh: ", "") for s in r.get("script", []))
        obs = (f"exit {r.get('status')} after {r.get('wall_s', 0):.0f} s"
               + (f" ({r['stopped']})" if r.get("stopped") else "") + "; "
               + (f"{r['steps']} of {int(round(duration / 1e-3)) + 1} steps, {r['timeouts']} timeouts (safe policy); "
                  if r.get("steps") is not None else "no simulator stats; ")
               + f"{script or 'no messages'}; orphans {r.get('orphans')}")
        lost = r.get("bag", "")
        if r.get("steps") is not None and "bag_torques" in r:
            lost += f"; {max(0, r['steps'] - r['bag_torques'])} steps' torques missing from the bag"
        lines.append(f"| {r['case']} | {r['did']} | {obs} | {lost} |")
    return "\n".join(lines)


def write_section(path, tag, text):
    """Replace what stands between `<!-- TAG: begin -->` and `<!-- TAG: end -->` in the doc."""
    with open(path) as fh:
        doc = fh.read()
    begin, end = f"<!-- {tag}: begin -->", f"<!-- {tag}: end -->"
    doc = doc[:doc.index(begin) + len(begin)] + "\n" + text + "\n" + doc[doc.index(end):]
    with open(path, "w") as fh:
        fh.write(doc)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["node"]:
        ap = argparse.ArgumentParser()
        ap.add_argument("kind")
        ap.add_argument("--delay-ms", type=float, required=True)
        a, rest = ap.parse_known_args(argv[1:])
        return slow_node_main(a.kind, a.delay_ms, rest)
    ap = argparse.ArgumentParser(prog="tools/faults.py")
    ap.add_argument("--out", default=os.path.join(TOP, "docs", "faults.md"))
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds of each run")
    ap.add_argument("--only", default="", help="comma-separated case names")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(70 + os.getpid() % 20))
    work = tempfile.mkdtemp(prefix="sprbm-faults-")
    cases = [("baseline", nothing("nothing"), {})]
    cases += [(f"kill {p}", kill(p), {}) for p in PROCS]
    cases += [("freeze joint_controller_11", freeze("joint_controller_11"), {}),
              ("slow joint_controller_11 (2 ms)", nothing("a 2 ms sleep before each update() of #11"),
               dict(slow=("joint_controller", 2))),
              ("slow allocator (1.5 s)", nothing("a 1.5 s sleep before each update() of the allocator, past the timeout"),
               dict(slow=("allocator", 1500), limit=45)),
              ("full disk", nothing("the bag on a 2 MB tmpfs"), dict(disk=True))]
    only = set(filter(None, args.only.split(",")))
    rows = []
    try:
        for name, action, opt in cases:
            if only and name not in only:
                continue
            print(f"faults: {name} ...", flush=True)
            bin_dir = parent = None
            if "slow" in opt:
                bin_dir = slow_bin(tempfile.mkdtemp(dir=work), *opt["slow"])
            if opt.get("disk"):
                parent = full_disk_parent(work)
                if parent is None:
                    rows.append(dict(case=name, did="skipped: a tmpfs cannot be mounted here (needs root)"))
                    continue
            try:
                rows.append(run_case(name.replace(" ", "_").replace("(", "").replace(")", ""), action,
                                     args.duration, work, bin_dir, parent, opt.get("limit", 240)))
                rows[-1]["case"] = name
            finally:
                if parent:
                    subprocess.run(["umount", parent], capture_output=True)
            print(f"faults: {name}: {json.dumps({k: v for k, v in rows[-1].items() if k != 'case'})}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    text = table(rows, args.duration)
    write_section(args.out, "faults table", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
