"""The bench's own code (tools/bench.py): one repeat at short horizons produces every key (the
start-up ratio needs a cold compile of two minutes, so here the graph starts on the warm cache
and that key is there without a figure); and the messaging-only twin of the graph
(tools/graph_twin.py) has the graph's topics and message counts but none of its computation.
No figure is judged here: speed targets belong to the bench, not to tests."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sprbm_sim.ros import topics as T

BENCH = os.path.join(os.path.dirname(__file__), "..", "tools", "bench.py")


KEYS = ("plant_fd_over_pinocchio", "plant_fd_over_pinocchio_runs", "offline_over_mujoco", "offline_over_mujoco_runs",
        "cft_over_rft_median", "printed_order", "montecarlo_300_wall_s", "montecarlo_parallel_efficiency",
        "dask_over_multiprocessing", "graph_over_twin", "graph_over_twin_runs", "composed_over_twin", "composed_over_twin_runs",
        "rss_over_bare_node", "peak_rss_mb")


@pytest.mark.slow
def test_bench_smoke_writes_every_key(tmp_path, ros_domain):
    out = tmp_path / "bench.json"
    r = subprocess.run([sys.executable, BENCH, "--out", str(out), "--run-duration", "0.05", "--mc-sample", "2", "--scaling-sample", "2",
                        "--anchor-repeats", "1", "--graph-duration", "0.2", "--graph-repeats", "1", "--warm-start",
                        "--realtime-duration", "0.5",
                        "--skip", "extras"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    for key in KEYS:
        assert res.get(key) is not None, key
    assert "startup_over_compile" in res and res["startup"]["startup_s"] > 0
    assert len(res["plant_fd_over_pinocchio_runs"]) == 3 and len(res["graph_over_twin_runs"]) == 1
    assert res["mujoco_run"]["final_gap_rad"] < 1e-6         # MuJoCo ran the same steps as ours
    rt = res["realtime"]                                       # the free-running rows, each run's figures
    assert len(rt) == 4 and all("failed" not in r and np.isfinite([r["rtf"], r["worst_miss"], r["err"]]).all()
                                for r in rt), rt
    from sprbm_control.interface import has_compiled_step
    from sprbm_control.registry import controller_class, names
    want = {n for n in names() if has_compiled_step(controller_class(n)) or controller_class(n).family}
    assert want <= set(res["controller_step_median_us"])
    assert all(v > 0 for v in res["controller_step_median_us"].values())
    assert 0 < res["montecarlo_parallel_efficiency"] <= 1.5
    assert set(res["montecarlo"]["engines"]) == {"dask", "processes"} and len(res["montecarlo"]["scaling"]) == 2
    assert all(e["runs"] == 2 for e in res["montecarlo"]["engines"].values())
    assert all(k in r.stdout for k in ("plant_fd_over_pinocchio", "offline_over_mujoco", "montecarlo_parallel_efficiency",
                                       "dask_over_multiprocessing", "Dask scaling", "graph_over_twin", "composed_over_twin", "startup_over_compile"))


def test_bare_node_anchor(ros_domain):
    sys.path.insert(0, os.path.dirname(BENCH))
    import bench
    mb = bench.bench_bare_node_rss()
    assert 10 < mb < 500


def _bag_counts(bag):
    from sprbm_bringup.bag_report import read_bag
    msgs = read_bag(bag)
    return {t: len(m) for t, m in msgs.items()}, [tuple(m.torque) for m in msgs[T.MOTOR_TORQUES]]


@pytest.mark.slow
def test_twin_has_the_graphs_messages_and_not_its_computation(tmp_path, ros_domain):
    """Composed, 0.1 s with a bag: the twin's topics and message counts are the graph's (but
    /diagnostics, whose heartbeats come once a wall second: a run's count is its wall time's);
    its motor torques are the first step's at every step, the graph's change."""
    script = os.path.join(os.path.dirname(BENCH), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
    twin = os.path.join(os.path.dirname(BENCH), "graph_twin.py")
    runs = {}
    for name, cmd in (("graph", ["bash", script]), ("twin", [sys.executable, twin, "run"])):
        bag = tmp_path / name
        r = subprocess.run(cmd + ["--composed", "--duration", "0.1", "--bag", str(bag), "--log-dir", str(tmp_path / f"{name}-logs")],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        runs[name] = _bag_counts(bag)
    (gc, gt), (tc, tt) = runs["graph"], runs["twin"]
    assert gc.pop(T.DIAGNOSTICS) > 0 and tc.pop(T.DIAGNOSTICS) > 0
    assert gc == tc and gc[T.MOTOR_TORQUES] == 101
    assert len(set(tt[1:])) == 1 and len(set(gt[1:])) > 50
