"""The simulation's hypotheses (sprbm_sim.scenario.HYPOTHESES; docs/control-design.md, "Which
simulation gives Table III"): the consistent F/T reading's algebraic loop, the controller inside
the integrator, and each switch reaching the plant."""
from dataclasses import replace

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.experiment import main as experiment
from sprbm_bringup.runner import run
from sprbm_sim.scenario import HYPOTHESES, Scenario


@pytest.fixture(scope="module")
def model():
    return ss.load_model()


def _plant_readings(model, res, k):
    """What the plant's F/T sensors read at step k's state with the torques the run applied at k."""
    sc = res.scenario
    plant = ss.Plant(model, res.q[k], res.v[k][ss.Plant(model, res.q[k]).ind])
    plant.u_M, plant.bus_wrench = res.u_M[k].copy(), res.u_b[k].copy()
    plant.evaluate(disturbance=sc.disturbance(res.t[k]))
    return plant.cut_wrenches()


@pytest.mark.parametrize("name", ["rft", "rft-paper"])
def test_consistent_readings_are_the_plants_for_the_torque_returned(model, name):
    """With ft_reading "consistent" the F/T readings the controller used are what the sensors
    read with the torques it returned (to 1e-9 N m and N); with "held" they are not (they hold
    the last step's torques), so the comparison can tell the two apart."""
    sc = Scenario(duration=0.03, ft_reading="consistent")
    res = run(name, sc, model)
    assert res.diverged_at is None
    held = run(name, replace(sc, ft_reading="held"), model)
    gaps, held_gaps = [], []
    for k in range(1, len(res.t), 5):
        gaps.append(np.abs(res.extra["ft"][k] - _plant_readings(model, res, k)).max())
        held_gaps.append(np.abs(held.extra["ft"][k] - _plant_readings(model, held, k)).max())
    assert max(gaps) < 1e-9, gaps
    assert min(held_gaps) > 1e-6, held_gaps
    # how the loop converged: a few Newton iterations a step, each residual below the tolerance
    assert 2 <= res.extra["alg_iters"][1:].max() <= 5
    assert res.extra["alg_residual"][1:].max() <= 1e-10


def test_the_algebraic_loop_is_affine_for_a_controller_linear_in_the_readings(model):
    """rft-paper's torques are affine in the F/T readings: with dG/du by differences at every step
    one Newton step closes the loop (iteration 2 only confirms it), the Jacobian hardly moves along
    a short run, and reusing the last step's Jacobian gives the same torques."""
    sc = Scenario(duration=0.01, ft_reading="consistent")
    fresh = run("rft-paper", sc, model, loop_options=dict(alg_fresh=True))
    reused = run("rft-paper", sc, model)
    assert fresh.extra["alg_iters"][1:].max() == 2
    J = fresh.extra["alg_J"]
    assert np.abs(J[1]).max() > 1e-3                       # the readings feed back
    assert np.abs(J[-1] - J[1]).max() < 1e-2 * np.abs(J[1]).max()
    assert np.abs(fresh.u_M - reused.u_M).max() < 1e-8
    assert reused.extra["alg_iters"][1:].max() <= 3


def test_continuous_control_tends_to_the_zero_order_hold_as_dt_shrinks(model):
    """The controller at every RK4 stage against once a step: for a smooth controller (joint PD)
    the two runs' gap shrinks at least in proportion to dt."""
    gaps = []
    for dt in (2e-3, 5e-4):
        base = Scenario(duration=0.2, dt=dt)
        a = run("jpd", base, model)
        b = run("jpd", replace(base, timing="continuous"), model)
        gaps.append(np.abs(a.x1[-1] - b.x1[-1]).max())
    assert gaps[0] > 0
    assert gaps[1] < gaps[0] / 3, gaps


def _gap(model, name, sc, **hypothesis):
    a = run(name, sc, model)
    b = run(name, replace(sc, **hypothesis), model)
    n = min(len(a.t), len(b.t))
    return np.abs(a.u_M[:n] - b.u_M[:n]).max()


# every hypothesis and setting but the default, with a controller it acts on
SWITCHES = [("rft", dict(bus="held")), ("rft", dict(bus_gain=4.0)),
            ("rft", dict(disturbance_on="joints")), ("rft", dict(disturbance_on="none")),
            ("rft", dict(disturbance_stable=False)),
            ("rft", dict(model_error="links")), ("rft", dict(model_error="none")),
            ("rft", dict(ft_reading="consistent")), ("rft", dict(timing="continuous")),
            ("dft-paper", dict(dft_inertia="tree")), ("dft-paper", dict(dft_inertia="free")),
            ("dft-paper", dict(dft_inertia="flexion"))]


def test_every_setting_is_tested():
    listed = {(k, v) for _, h in SWITCHES for k, v in h.items()}
    for name, (kind, _) in HYPOTHESES.items():
        others = [c for c in kind if c != getattr(Scenario(), name)] if isinstance(kind, tuple) else [None]
        for c in others:
            assert any(k == name and (c is None or v == c) for k, v in listed), (name, c)


@pytest.mark.parametrize("name, hypothesis", SWITCHES, ids=[f"{n}-{list(h.items())[0]}" for n, h in SWITCHES])
def test_each_switch_reaches_the_plant(model, name, hypothesis):
    """A run under the switch differs from the default run (the stable-stage disturbance: a run
    into the stable stage, 0.1 s past the tracking stage's 10 s)."""
    dt = 1e-4 if name.startswith("dft") else 1e-3
    duration = 10.1 if "disturbance_stable" in hypothesis else 0.1 if name.startswith("rft") else 0.05
    sc = Scenario(duration=duration, dt=dt)
    assert _gap(model, name, sc, **hypothesis) > 1e-9


def test_bad_settings_are_one_line_errors(capsys):
    with pytest.raises(ValueError, match="ft_reading: 'both' is not one of held, consistent"):
        Scenario(ft_reading="both").check()
    with pytest.raises(ValueError, match="bus_gain: must be positive"):
        Scenario(bus_gain=0.0).check()
    with pytest.raises(SystemExit) as exc:
        experiment(["paper", "--out", "/nonexistent/x", "--timing", "sometimes"])
    assert exc.value.code == 2
    assert "--timing" in capsys.readouterr().err


def test_the_options_reach_the_scenario(tmp_path, capsys):
    """sprbm-experiment paper --bus held --ft-reading consistent ... runs with those hypotheses
    (its results.json has the scenario it ran)."""
    import json
    out = tmp_path / "p"
    assert experiment(["paper", "--out", str(out), "--controller", "rft", "--duration", "0.02", "--quick",
                       "--no-figures", "--bus", "held", "--ft-reading", "consistent", "--no-disturbance-stable",
                       "--bus-gain", "2"]) == 0
    sc = json.loads((out / "results.json").read_text())["rft"]["hypotheses"]
    assert (sc["bus"], sc["ft_reading"], sc["disturbance_stable"], sc["bus_gain"]) == ("held", "consistent", False, 2.0)


def _m(err=None, diverged=None):
    return dict(tracking_angle_err=err if err is not None else float("nan"), stable_angle_err=float("nan"),
                diverged_at=diverged)


def test_closeness_counts_divergences_first_and_a_set_takes_the_default_run_where_it_does_not_apply():
    from sprbm_bringup import reconcile
    from sprbm_bringup.report import PAPER_TABLE_III
    paper = {f: PAPER_TABLE_III[f.lower()][0] for f in reconcile.PAPER_TABLE_III_FAMILIES}
    default = dict(CFT=_m(paper["CFT"] * 2), DFT=_m(diverged=0.007), RPD=_m(paper["RPD"] / 3),
                   RFT=_m(diverged=2.1))
    bus = dict(CFT=_m(paper["CFT"] * 2), RPD=_m(paper["RPD"] / 3), RFT=_m(paper["RFT"] * 1.5))
    dft_only = dict(DFT=_m(paper["DFT"] * 5))
    c = reconcile.closeness(default, default)
    assert c.diverged == ("DFT", "RFT") and c.factor == pytest.approx(3.0) and c.worst == "RPD"
    c = reconcile.closeness(bus, default)            # DFT from the default's run: still diverged
    assert c.diverged == ("DFT",) and c.factor == pytest.approx(3.0)
    c = reconcile.closeness(dft_only, default)       # the others from the default's runs
    assert c.diverged == ("RFT",) and c.factor == pytest.approx(5.0) and c.worst == "DFT"
    label, c = reconcile.best({"default": default, "bus": bus, "dft": dft_only})
    assert label == "bus"                            # one divergence beats two; then the factor
    assert reconcile.order(bus, default) == ("CFT < RPD < RFT; DFT diverges", False)   # RFT 1.5x: above RPD / 3
    assert "diverges at 0.007 s" in "\n".join(reconcile.table({"default": default}))


def test_the_reconcile_command_writes_the_table_with_the_default_and_the_sets_asked_for(tmp_path, capsys):
    import json
    out = tmp_path / "r"
    assert experiment(["reconcile", "--out", str(out), "--duration", "0.02", "--set", "bus held"]) == 0
    rows = json.loads((out / "reconcile.json").read_text())
    assert list(rows) == ["default", "bus held"]
    assert set(rows["default"]) == {"CFT", "DFT", "RPD", "RFT"}
    assert rows["bus held"]["RFT"]["hypotheses"]["bus"] == "held"
    text = (out / "report.md").read_text()
    assert "| bus held | bus held |" in text and "Closest: **" in text
    with pytest.raises(SystemExit):
        experiment(["reconcile", "--out", str(tmp_path / "x"), "--set"])
    assert experiment(["reconcile", "--out", str(tmp_path / "y"), "--set", "bus on the moon"]) == 2
    assert "unknown 'bus on the moon'" in capsys.readouterr().err
