"""sprbm-experiment: bad input, the paper command's outputs, and the Monte Carlo's resume and
reproducibility (tiny horizons; the full runs are `make paper` / `make montecarlo`)."""
import json
import os
import subprocess
import sys

import pytest

EXP = [sys.executable, "-m", "sprbm_bringup.experiment"]


@pytest.mark.parametrize("args, words", [
    (["paper", "--out", "{tmp}/o", "--controller", "xyz"], "unknown controller"),
    (["paper", "--out", "{tmp}/o", "--dt", "-1"], "--dt"),
    (["paper", "--out", "{tmp}/o", "--failed-motors", "C9"], "unknown motor"),
    (["paper", "--out", "/proc/nope/out"], "cannot create output folder"),
    (["montecarlo", "--out", "{tmp}/m", "--runs", "0"], "--runs"),
])
def test_bad_input_one_line_error(tmp_path, args, words):
    args = [a.format(tmp=tmp_path) for a in args]
    r = subprocess.run(EXP + args, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_paper_command_writes_report_data_and_figures(tmp_path):
    out = tmp_path / "paper"
    r = subprocess.run(EXP + ["paper", "--out", str(out), "--duration", "0.05", "--controller", "cft",
                              "--controller", "rft", "--quick"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "results.json").read_text())
    for name in ("cft", "rft"):
        for key in ("tracking_angle_err", "tracking_rate_err", "stable_angle_err", "stable_rate_err",
                    "controller_time_s", "wall_time_s"):
            assert key in res[name]
        assert res[name]["diverged_at"] is None and res[name]["tracking_angle_err"] < 1e-3
    text = (out / "report.md").read_text()
    assert "Table III" in text and "9.06e-04" in text and "Table IV" in text
    for f in ("fig07_desired.png", "fig08_torque_cft.png", "fig15_errors_rft.png", "motors_rft.png",
              "timeseries_rft.npz", "animation_rft.gif"):
        assert (out / f).stat().st_size > 1000, f


def test_montecarlo_is_reproducible_and_resumes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    base = ["montecarlo", "--duration", "0.03", "--seed", "7", "--workers", "1"]
    r = subprocess.run(EXP + base + ["--runs", "2", "--out", str(a)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # an interrupted sweep: 2 of 3 runs done, one line cut half-way
    (b).mkdir()
    lines = (a / "runs.jsonl").read_text().splitlines()
    meta = json.loads((a / "sweep.json").read_text())
    meta["runs"] = 3
    (b / "sweep.json").write_text(json.dumps(meta))
    (b / "runs.jsonl").write_text("\n".join(lines) + "\n" + lines[0][:20])
    r = subprocess.run(EXP + base + ["--runs", "3", "--out", str(b), "--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "2 runs already done, 1 to go" in r.stdout
    recs = [json.loads(x) for x in (b / "runs.jsonl").read_text().splitlines() if x.strip().startswith("{") and x.strip().endswith("}")]
    assert sorted(x["index"] for x in recs) == [0, 1, 2]
    first = {x["index"]: x for x in (json.loads(x) for x in lines)}
    again = {x["index"]: x for x in recs}
    for i in (0, 1):                                   # same seed, same diss-rate, same result
        assert first[i]["diss_rate"] == again[i]["diss_rate"]
        assert first[i]["tracking_angle_err"] == again[i]["tracking_angle_err"]
    assert (b / "fig16_diss_rate.png").exists() and (b / "fig17_montecarlo.png").exists() and (b / "summary.md").exists()


def test_errors_summary_says_when_a_run_has_no_stable_stage():
    from sprbm_bringup.report import errors_summary
    assert errors_summary(dict(tracking_angle_err=1e-4, stable_angle_err=2e-5)) == \
        "tracking 1.00e-04 rad, stable 2.00e-05 rad"
    assert errors_summary(dict(tracking_angle_err=1e-4, stable_angle_err=float("nan"))) == \
        "tracking 1.00e-04 rad, stable none (the run ends within the tracking stage)"
