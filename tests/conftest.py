import os
import sys
import warnings

import pytest

# DDS on loopback, in a domain of the test run's own (README, "Network rule").
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 40))
os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.dirname(__file__))
warnings.filterwarnings("ignore", module="numba")

import sprbm_sim as ss  # noqa: E402
from helpers import next_domain  # noqa: E402


@pytest.fixture(scope="session")
def model():
    return ss.load_model()


@pytest.fixture(scope="session")
def flexion(model):
    return ss.table2_state(model, "flexion")


@pytest.fixture(scope="session")
def ext1(model):
    return ss.table2_state(model, "max_extension_1")




@pytest.fixture(scope="session", autouse=True)
def kernels_compiled():
    """The kernels compiled once, on both cores, before the first test: the whole graph's in one
    process and the offline runner's in another (sprbm_bringup.compile_once --offline). On a cold
    cache (a fresh clone, a source change) the tests would otherwise compile them one after the
    other on one core, ~4 min; a warm cache is only checked."""
    import subprocess
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=next_domain())
    r = subprocess.run([sys.executable, "-m", "sprbm_bringup.compile_once", "--controller", "rft", "--offline"],
                       capture_output=True, text=True, env=env, timeout=1200)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture(autouse=True)
def compile_log(request):
    """With SPRBM_COMPILE_LOG=FILE, every numba compilation a test pays (a kernel missing from
    the cache after compile_once) is appended to FILE: the test, the seconds, the function; what
    compile_once should compile first (docs/performance.md, "The test run's compilation")."""
    path = os.environ.get("SPRBM_COMPILE_LOG")
    if not path or os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        yield
        return
    from numba.core import event
    with event.install_recorder("numba:compile") as rec:
        yield
    depth, lines = 0, []
    for ts, ev in rec.buffer:
        if ev.is_start:
            depth += 1
            if depth == 1:
                t0, disp = ts, (ev.data or {}).get("dispatcher")
        else:
            depth -= 1
            if depth == 0:
                name = f"{disp.py_func.__module__}.{disp.py_func.__qualname__}" if disp is not None else "?"
                lines.append(f"{request.node.nodeid}\t{ts - t0:.1f}\t{name}\n")
    if lines:
        with open(path, "a") as fh:
            fh.writelines(lines)


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of the test's own, DDS on loopback."""
    dom = next_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", dom)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return dom


@pytest.fixture
def rclpy_context(ros_domain):
    import rclpy
    rclpy.init()
    try:
        yield
    finally:
        if rclpy.ok():
            rclpy.shutdown()


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a campaign of make test-slow (the colcon workspace, the bench smoke, "
                            "the studies' failure cases, the determinism reruns, the cross-host graph, ...)")
    config.addinivalue_line("markers", "alone: needs the two cores to itself, a multi-process graph or a free-running "
                            "one on the wall clock (make test runs these one at a time, after the rest on two "
                            "workers: a lockstep graph's processes must not share the cores)")


def pytest_collection_modifyitems(config, items):
    """A test that starts processes by hand (procs) starts a multi-process graph: marked alone."""
    for item in items:
        if "procs" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.alone)
