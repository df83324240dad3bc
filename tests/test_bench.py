"""The bench's own code (tools/bench.py): one repeat at short horizons produces every key of the
offline, Monte Carlo and memory parts (the graph part is exercised by the graph tests and by
`make bench`; no figure is judged here: speed targets belong to the bench, not to tests)."""
import json
import os
import subprocess
import sys

BENCH = os.path.join(os.path.dirname(__file__), "..", "tools", "bench.py")


def test_bench_smoke_writes_every_key(tmp_path):
    out = tmp_path / "bench.json"
    r = subprocess.run([sys.executable, BENCH, "--out", str(out), "--skip", "graph", "--run-duration", "0.05",
                        "--mc-sample", "2"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    for key in ("plant_fd_over_pinocchio", "plant_fd_over_pinocchio_runs", "cft_over_rft_median", "printed_order",
                "montecarlo_300_wall_s", "montecarlo_parallel_efficiency", "peak_rss_mb"):
        assert res.get(key) is not None, key
    assert len(res["plant_fd_over_pinocchio_runs"]) == 3
    from sprbm_control.registry import controller_class, names
    want = {n for n in names() if controller_class(n).compiled_kind is not None or controller_class(n).family}
    assert want <= set(res["controller_step_median_us"])
    assert all(v > 0 for v in res["controller_step_median_us"].values())
    assert 0 < res["montecarlo_parallel_efficiency"] <= 1.5
    assert "plant_fd_over_pinocchio" in r.stdout and "montecarlo_parallel_efficiency" in r.stdout


def test_bare_node_anchor(ros_domain):
    sys.path.insert(0, os.path.dirname(BENCH))
    import bench
    mb = bench.bench_bare_node_rss()
    assert 10 < mb < 500
