import os
import signal
import subprocess
import time

import pytest


class Procs:
    """Processes a test starts; every one is stopped by PID at the end, also on failure."""

    def __init__(self, logdir):
        self.logdir = logdir
        self.p = {}

    def start(self, name, argv, env=None):
        log = open(os.path.join(self.logdir, f"{name}.log"), "w")
        self.p[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                        env=os.environ.copy() if env is None else env)
        return self.p[name]

    def kill(self, name, sig=signal.SIGKILL):
        proc = self.p[name]
        proc.send_signal(sig)
        proc.wait(timeout=10)

    def stop_all(self):
        """SIGINT as start_graph.sh stops a graph: every process but the recorder first, then
        (once they are gone) the recorder, so that the writers' last samples reach the bag; a
        process not gone within 10 s of its SIGINT is killed."""
        rest = {n: p for n, p in self.p.items() if n != "recorder"}
        for group in (rest, {n: p for n, p in self.p.items() if n == "recorder"}):
            for proc in group.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            deadline = time.monotonic() + 10
            for proc in group.values():
                try:
                    proc.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


@pytest.fixture
def procs(tmp_path):
    pr = Procs(str(tmp_path))
    try:
        yield pr
    finally:
        pr.stop_all()


SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")


@pytest.fixture(scope="session")
def paired_graph_run(tmp_path_factory):
    """make run's graph (start_graph.sh --placement paired: the allocator in the simulator's
    process, the bus controller beside #1, every other joint controller alone), 0.2 s of rft with
    a bag, run once for the tests that read it, with an observer in this process that records every
    node's subscriptions as the graph shows them while it runs (the union over the run: all a node
    ever subscribed). A dict: result (CompletedProcess-like: returncode, stdout), bag, logs,
    stats, seen {node: topics}."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from helpers import next_domain
    tmp = tmp_path_factory.mktemp("paired")
    dom = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=dom, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    ctx = rclpy.Context()
    ctx.init(domain_id=int(dom))
    try:
        obs = rclpy.create_node("graph_observer", context=ctx)
        ex = EventsExecutor(context=ctx)
        ex.add_node(obs)
    except Exception:
        ctx.try_shutdown()
        raise
    bag, logs, stats = tmp / "bag", tmp / "logs", tmp / "stats.json"
    graph = subprocess.Popen(["bash", SCRIPT, "--duration", "0.2", "--bag", str(bag), "--log-dir", str(logs),
                              "--timeout", "3.5", "--stats-file", str(stats), "--placement", "paired"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                             start_new_session=True)
    seen = {}
    try:
        deadline = time.monotonic() + 300
        while graph.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            for name, ns in obs.get_node_names_and_namespaces():
                if ns != "/" or name == obs.get_name():
                    continue
                try:
                    topics = {t for t, _ in obs.get_subscriber_names_and_types_by_node(name, ns)}
                except Exception:                   # gone, or not discovered in full yet
                    continue
                seen.setdefault(name, set()).update(topics)
        if graph.poll() is None:
            os.killpg(graph.pid, signal.SIGINT)     # start_graph.sh stops its processes by PID
        out = graph.communicate(timeout=60)[0]
    finally:
        if graph.poll() is None:
            os.killpg(graph.pid, signal.SIGKILL)
            graph.wait()
        ex.shutdown(timeout_sec=1.0)
        obs.destroy_node()
        ctx.try_shutdown()
    return dict(returncode=graph.returncode, output=out, bag=bag, logs=logs, stats=stats, seen=seen)
