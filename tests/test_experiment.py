"""sprbm-experiment: bad input, the paper command's outputs against the reference runner, and
the Monte Carlo's resume and reproducibility (short horizons; the full runs are `make paper` /
`make montecarlo`)."""
import json

import pytest

from helpers import run_cli
from sprbm_bringup.experiment import main as experiment_main


def exp(args):
    """sprbm-experiment ARGS in this process: (exit status, stdout, stderr)."""
    return run_cli(experiment_main, [str(a) for a in args])


@pytest.mark.parametrize("args, words", [
    (["paper", "--out", "{tmp}/o", "--controller", "xyz"], "unknown controller"),
    (["paper", "--out", "{tmp}/o", "--dt", "-1"], "--dt"),
    (["paper", "--out", "{tmp}/o", "--failed-motors", "C9"], "unknown motor"),
    (["paper", "--out", "/proc/nope/out"], "cannot create output folder"),
    (["montecarlo", "--out", "{tmp}/m", "--runs", "0"], "--runs"),
])
def test_bad_input_one_line_error(tmp_path, args, words):
    args = [a.format(tmp=tmp_path) for a in args]
    rc, _, err = exp(args)
    assert rc != 0 and words in err and len(err.strip().splitlines()) == 1, err


def test_paper_command_writes_report_data_and_figures(tmp_path, model):
    """1 s from flexion with the printed and the fair CFT and rft: results.json holds the errors of
    the same runs through the Python reference loop (runner.run(compiled=False)), and the report
    puts both sets beside the paper's figures."""
    import numpy as np
    from sprbm_bringup.report import metrics
    from sprbm_bringup.runner import run
    from sprbm_sim.scenario import Scenario
    out = tmp_path / "paper"
    names = ("cft-paper", "cft", "rft")
    rc, _, err = exp(["paper", "--out", out, "--duration", "1.0", "--quick"] + [a for n in names for a in ("--controller", n)])
    assert rc == 0, err
    res = json.loads((out / "results.json").read_text())
    for name in names:
        ref = metrics(run(name, Scenario(duration=1.0), model, compiled=False))
        for key in ("tracking_angle_err", "tracking_rate_err"):
            assert np.isclose(res[name][key], ref[key], rtol=1e-9, atol=0), (name, key)
        assert res[name]["diverged_at"] is None and np.isnan(res[name]["stable_angle_err"])
        assert res[name]["tracking_angle_err"] > 1e-6
    assert res["cft-paper"]["tracking_angle_err"] != res["cft"]["tracking_angle_err"]
    text = (out / "report.md").read_text()
    assert "Table III, side by side" in text and "9.06e-04 / " in text and "Table IV" in text
    assert "What the improved set changes" in text and "| `cft` | the bus enters" in text
    assert "**`cft-paper`** (printed CFT)" in text
    for f in ("fig07_desired.png", "fig08_torque_cft-paper.png", "fig08_torque_cft.png", "fig15_errors_rft.png",
              "motors_rft.png", "timeseries_rft.npz", "animation_rft.gif"):
        assert (out / f).stat().st_size > 1000, f


def test_montecarlo_is_reproducible_and_resumes(tmp_path):
    """The Monte Carlo is a preset spec of the sweep engine: the same seed gives the same rows,
    and a sweep made longer by --resume keeps the runs it has and adds the rest."""
    from sprbm_bringup.study.sweep import read_rows
    a, b = tmp_path / "a", tmp_path / "b"
    base = ["montecarlo", "--duration", "0.03", "--seed", "7", "--workers", "1", "--engine", "processes"]
    rc, _, err = exp(base + ["--runs", "3", "--out", a])
    assert rc == 0, err
    rc, _, err = exp(base + ["--runs", "3", "--out", b])
    assert rc == 0, err
    rc, out, err = exp(base + ["--runs", "3", "--out", b, "--resume"])
    assert rc == 0, err
    assert "3 done already, 0 to go" in out, out
    ra, rb = read_rows(str(a)), read_rows(str(b))
    assert [x["key"] for x in ra] == ["rft/0/0", "rft/0/1", "rft/0/2"] == [x["key"] for x in rb]
    for x, y in zip(ra, rb):                          # same seed, same diss-rate, same result
        assert x["mass_ratio"] == y["mass_ratio"] and x["tracking_angle_err"] == y["tracking_angle_err"]
    assert len({x["mass_ratio"] for x in ra}) == 3 and all(0.5 <= x["mass_ratio"] <= 1.5 for x in ra)
    # without --resume a folder with runs is not overwritten
    rc, _, err = exp(base + ["--runs", "3", "--out", b])
    assert rc == 2 and "--resume" in err and len(err.strip().splitlines()) == 1, err
    assert (b / "fig16_diss_rate.png").exists() and (b / "fig17_montecarlo.png").exists() and (b / "summary.md").exists()


def test_errors_summary_says_when_a_run_has_no_stable_stage():
    from sprbm_bringup.report import errors_summary
    assert errors_summary(dict(tracking_angle_err=1e-4, stable_angle_err=2e-5)) == \
        "tracking 1.00e-04 rad, stable 2.00e-05 rad"
    assert errors_summary(dict(tracking_angle_err=1e-4, stable_angle_err=float("nan"))) == \
        "tracking 1.00e-04 rad, stable none (the run ends within the tracking stage)"


def test_perturbation_draws_are_a_function_of_the_seed_and_the_run():
    from sprbm_bringup.study.spec import perturbations
    p = dict(body_scatter=0.2, com_offset=0.01, initial_offset=0.003)
    a, b, c = perturbations(p, 4, 0, 3, nb=30), perturbations(p, 4, 0, 3, nb=30), perturbations(p, 4, 0, 4, nb=30)
    assert a == b and a["body_scale"] != c["body_scale"]
    assert perturbations(p, 4, 1, 3, nb=30)["body_scale"] != a["body_scale"]      # another grid point
    import numpy as np
    assert np.all(np.abs(np.array(a["body_scale"]) - 1) <= 0.2) and np.ptp(a["body_scale"]) > 0.1
    assert np.abs(np.array(a["com_offset"])).max() <= 0.01 and np.array(a["com_offset"]).shape == (30, 3)
    assert np.abs(np.array(a["initial_offset"])).max() <= 0.003
    off = perturbations(dict(body_scatter=0.0, com_offset=0.0, initial_offset=0.0), 4, 0, 3, nb=30)
    assert off["body_scale"] is None and off["com_offset"] is None and off["initial_offset"] is None


def test_montecarlo_switches_change_the_runs_and_are_listed(tmp_path, model):
    """Each switch of `montecarlo` reaches the run: per-body scatter and CoM offsets of the
    controllers' model, the plant's initial offset, F/T and encoder noise; the summary states
    the ranges and lists the worst runs; two controllers see the same draws."""
    base = ["montecarlo", "--duration", "0.3", "--seed", "2", "--workers", "1", "--runs", "1", "--engine", "processes"]
    plain, pert = tmp_path / "plain", tmp_path / "pert"
    rc, _, err = exp(base + ["--out", plain])
    assert rc == 0, err
    rc, _, err = exp(base + ["--out", pert, "--body-scatter", "0.2", "--com-offset", "0.005", "--initial-offset", "0.001",
                             "--ft-noise", "1e-3", "--encoder-noise", "1e-5", "--controller", "rft", "--controller", "cft"])
    assert rc == 0, err
    from sprbm_bringup.study.sweep import read_rows
    p0 = read_rows(str(plain))[0]
    recs = {x["controller"]: x for x in read_rows(str(pert))}
    assert set(recs) == {"rft", "cft"}
    assert recs["rft"]["body_scales"] == recs["cft"]["body_scales"] and len(recs["rft"]["body_scales"]) == model.nb
    assert recs["rft"]["mass_ratio"] == p0["mass_ratio"]
    assert recs["rft"]["tracking_angle_err"] > 2 * p0["tracking_angle_err"]    # the initial offset at least
    text = (pert / "summary.md").read_text()
    for words in ("U(0.8, 1.2)", "U(-0.005, 0.005) m", "U(-0.001, 0.001) rad", "N(0, 0.001)", "N(0, 1e-05)",
                  "Worst runs", "## cft"):
        assert words in text, words
    assert (pert / "fig17_montecarlo_rft.png").exists() and (pert / "fig17_montecarlo_cft.png").exists()
    rc, _, err = exp(base + ["--out", tmp_path / "x", "--body-scatter", "1.5"])
    assert rc == 2 and "--body-scatter" in err and len(err.strip().splitlines()) == 1, err


def test_paper_command_runs_the_second_stage(tmp_path):
    """--stages 1,2: Fig. 6's stages 1 and 2 in a row (30 s: 20 s tracking, 10 s stable)."""
    out = tmp_path / "s12"
    rc, _, err = exp(["paper", "--out", out, "--stages", "1,2", "--controller", "rft", "--quick", "--no-figures"])
    assert rc == 0, err
    res = json.loads((out / "results.json").read_text())["rft"]
    assert res["duration"] == 30.0 and res["diverged_at"] is None
    assert 1e-6 < res["tracking_angle_err"] < 1e-3 and res["stable_angle_err"] < 1e-4
    rc, _, err = exp(["paper", "--out", out, "--stages", "2"])
    assert rc == 2 and "stages" in err and len(err.strip().splitlines()) == 1, err
