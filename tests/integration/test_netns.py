"""The graph across hosts (start_graph.sh --netns): the simulator and recorder, the joint
controllers, and the bus controller and allocator in three network namespaces joined by a bridge
(a fourth namespace), DDS over UDP on their own subnet. The torques are the offline run's, no DDS
packet reaches the host's interfaces, and the namespaces are gone afterwards."""
import os
import subprocess

import numpy as np
import pytest

import sprbm_sim as ss
from helpers import namespaces_unavailable
from sprbm_bringup.runner import run
from sprbm_sim.ros import topics as T
from sprbm_sim.scenario import Scenario

SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")


def _host_counters():
    """{interface: (rx packets, tx packets)} of the host's namespace, loopback aside (the
    compile step before the graph starts runs on the host, on loopback)."""
    out = {}
    with open("/proc/net/dev") as fh:
        for line in fh.readlines()[2:]:
            name, data = line.split(":", 1)
            f = data.split()
            if name.strip() != "lo":
                out[name.strip()] = (int(f[1]), int(f[9]))
    return out


def _namespaces():
    return set(subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split())


@pytest.mark.slow
def test_graph_across_three_hosts_equals_offline(ros_domain, tmp_path):
    why = namespaces_unavailable()
    if why:
        pytest.skip(why)
    from sprbm_bringup.bag_report import read_bag
    before_ns, before = _namespaces(), _host_counters()
    bag = tmp_path / "bag"
    r = subprocess.run(["bash", SCRIPT, "--netns", "--duration", "0.2", "--bag", str(bag), "--log-dir", str(tmp_path / "logs")],
                       capture_output=True, text=True, timeout=300)
    after = _host_counters()
    assert r.returncode == 0, r.stdout + r.stderr
    assert "10.213.0.2" in r.stdout
    u = np.array([m.torque for m in read_bag(str(bag))[T.MOTOR_TORQUES]])
    off = run("rft", Scenario(duration=0.2), ss.load_model())
    assert u.shape == off.u_M.shape and np.abs(u - off.u_M).max() < 1e-9
    # ~5600 DDS messages crossed the bridge; the host's interfaces saw none of them (a few
    # packets of the machine's own traffic are allowed)
    for name, (rx, tx) in after.items():
        drx, dtx = rx - before.get(name, (rx, tx))[0], tx - before.get(name, (rx, tx))[1]
        assert drx < 50 and dtx < 50, (name, drx, dtx)
    assert _namespaces() == before_ns
