"""Fig. 6's third stage offline: the loop closed onto the target with contact (the closed loop's
CaptureLoop, sprbm_sim.contact), compiled against Python, and a capture that never touches
against no capture."""
import numpy as np
import pytest

from sprbm_bringup.experiment import main as experiment_main
from sprbm_bringup.runner import run
from sprbm_sim import contact as ct
from sprbm_sim.scenario import Scenario


def _stage3(**kw):
    """Stage 3 alone and short: from maximum extension 2 (the bus at rest at its desired pose)
    to the clamp in 1.5 s, held 0.5 s, the default stage-3 target waiting at the clamp's pose."""
    base = dict(start_state="max_extension_2", end_state="clamp", stages=(3,), t_track=1.5, duration=2.0,
                theta1_end=0.0, attitude_start=(0.0, 0.0, 0.0), capture=ct.STAGE3_CAPTURE)
    return Scenario(**{**base, **kw})


def test_stage3_closes_the_loop_onto_the_target(model):
    r = run("rft", _stage3(), model)
    assert r.diverged_at is None, r.failure
    force = np.linalg.norm(r.extra["contact_force"], axis=2)       # (N, capsules)
    touching = (force > 1e-6).sum(axis=1)
    assert touching[0] == 0 and touching[-1] >= 3                  # it starts clear and ends held
    y = r.extra["target"]
    assert np.abs(y[-1, ct.Y_V:ct.Y_V + 3]).max() < 0.05           # held, not knocked away
    assert np.abs(y[-1, ct.Y_P:ct.Y_P + 3] - y[0, ct.Y_P:ct.Y_P + 3]).max() < 0.02


def test_the_compiled_capture_loop_equals_the_python_loop(model):
    sc = _stage3(duration=1.6)
    a, b = run("rft", sc, model), run("rft", sc, model, compiled=False)
    assert np.abs(a.extra["contact_force"]).max() > 1e-3            # the contact acted
    assert np.abs(a.u_M - b.u_M).max() < 1e-9
    assert np.abs(a.extra["target"] - b.extra["target"]).max() < 1e-9


def test_a_target_that_never_touches_changes_nothing(model, tmp_path):
    """The paper's scenario with a target far from the robot: the same torques and states as
    without one (the capture loop's step is the plant's step when nothing touches)."""
    import yaml
    with open(ct.DEFAULT_CAPTURE) as fh:
        raw = yaml.safe_load(fh)
    raw["target"]["position"] = [0.0, 0.0, 50.0]
    path = tmp_path / "far.yaml"
    path.write_text(yaml.safe_dump(raw))
    sc = Scenario(duration=0.5)
    a = run("rft", sc, model)
    b = run("rft", Scenario(duration=0.5, capture=str(path)), model)
    assert np.abs(b.extra["target"][-1, ct.Y_P:ct.Y_P + 3] - [0.0, 0.0, 50.0 - 0.05]).max() < 1e-9   # free flight
    assert np.abs(a.u_M - b.u_M).max() < 1e-12
    assert np.abs(a.q - b.q).max() < 1e-12


def test_the_experiment_runs_stages_1_2_3_and_refuses_a_bad_capture_file(tmp_path, capsys):
    """sprbm-experiment paper --stages 1,2,3: the scenario through the capture (to 2 s into the
    stable stage, the 40 s scenario's first 32 s: the contact comes at 29.8 s), its figures in
    the log line and results.json, the target and the contact forces in the time series."""
    import json
    out = tmp_path / "out"
    assert experiment_main(["paper", "--controller", "rft", "--stages", "1,2,3", "--quick", "--no-figures",
                            "--duration", "32", "--out", str(out)]) == 0
    assert "capture: " in capsys.readouterr().out
    cap = json.loads((out / "results.json").read_text())["rft"]["capture"]
    assert cap["first_contact_s"] > 20.0 and cap["touching_at_end"] >= 3       # in stage 3, held
    ts = np.load(out / "timeseries_rft.npz")
    assert ts["target"].shape == (len(ts["t"]), 13) and ts["contact_force"].shape[0] == len(ts["t"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("target: {mass: -1}\n")
    assert experiment_main(["paper", "--controller", "rft", "--stages", "1,2,3", "--capture", str(bad),
                            "--out", str(tmp_path / "out")]) == 2
    assert "target.mass: must be positive" in capsys.readouterr().err
    for args, says in ((["--target-tumble", "200"], "target_tumble: expected a number from 0 to 180, got 200.0"),
                       (["--clamp-squeeze", "0.02"], "clamp_squeeze: moves a capture's target or clamp")):
        assert experiment_main(["paper", "--controller", "rft", "--out", str(tmp_path / "out")] + args) == 2
        assert says in capsys.readouterr().err
    with pytest.raises(ValueError, match="1,2,3"):
        Scenario.of_stages((1, 3))
    for hypothesis in (dict(timing="continuous"), dict(ft_reading="consistent")):   # refused before any work
        with pytest.raises(ValueError, match="not supported with a capture"):
            Scenario.of_stages((1, 2, 3), **hypothesis).check()


def test_stage3_clamps_where_the_run_reaches_maximum_extension_2(model):
    """The clamp is derived at stage 3's desired start (the base at theta1_end, the bus at its
    desired pose): the target waits there, its axis along the port's at that pose."""
    sc = Scenario.of_stages((1, 2, 3))
    target, _, clamp = ct.scenario_capture(model, sc)
    from sprbm_sim.topology import BUS, topology
    i = model.body(topology(model).children[BUS][0])
    assert np.isclose(clamp.q[model.q_idx[i]], sc.theta1_end)
    assert np.allclose(target.position, clamp.position)
