import os
import signal
import subprocess
import sys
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
