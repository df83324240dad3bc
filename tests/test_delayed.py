"""The free-running graph's model (sprbm_bringup.delayed, docs/delay.md): the graph's components
on the plant, every message class delayed. The recorded schedule against a free-running graph
run is tests/integration/test_realtime.py's."""
from dataclasses import replace

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.delayed import Delays, run_delayed
from sprbm_bringup.runner import run
from sprbm_bringup.study.spec import SpecError, load_spec
from sprbm_sim.scenario import Scenario

SC = Scenario(dt=1e-3, duration=0.3)


def test_a_centralized_controller_without_delay_is_the_lockstep_loop():
    """cft, no delay: each node ticks on this step's messages (the state, the bus wrench, then
    the torques), so the model is the offline loop's step for step; the commands are fresh."""
    off = run("cft", SC, ss.load_model())
    free = run_delayed("cft", SC, Delays())
    assert free.u_M.shape == off.u_M.shape
    assert np.abs(free.u_M - off.u_M).max() < 1e-9 and np.abs(free.q - off.q).max() < 1e-9
    assert (free.extra["command_age"] == 0).all()


def test_the_recursion_without_delay_is_pipelined_and_stays_near_lockstep():
    """rft, no delay: pass 2 reaches each parent from its children's tick of the step before
    (the nodes tick root to end), so the torques differ from lockstep, a little."""
    off = run("rft", SC, ss.load_model())
    free = run_delayed("rft", SC, Delays())
    d = np.abs(free.u_M - off.u_M).max()
    assert 1e-9 < d < 0.05 * np.abs(off.u_M).max(), d
    assert np.abs(free.x1).max() < 2 * np.abs(off.x1).max()


@pytest.mark.parametrize("law", ["cft", "rft"])
def test_a_delay_ages_every_command_by_its_hops(law):
    """Sensors 2 steps late, torques 1: the motors apply, from their first command on, the one
    made from the sensors 2 + 2 x 1 steps old (sensors -> controller, controller -> allocator
    -> simulator); none before."""
    free = run_delayed(law, SC, Delays(sensors=2, torques=1))
    age = free.extra["command_age"]
    first = int(np.argmax(age >= 0))
    assert first >= 4 and (age[:first] == -1).all() and (age[first:] == 4).all(), age[:12]
    assert np.abs(free.u_M[:first]).max() == 0.0


def test_jitter_is_drawn_per_message_from_the_seed():
    """A jitter of 0-3 steps per message: the commands' ages vary at least 4 steps (the sum of
    three hops' jitter), the same seed gives the same run, another seed another."""
    a = run_delayed("cft", SC, Delays(jitter=3, seed=1))
    b = run_delayed("cft", SC, Delays(jitter=3, seed=1))
    c = run_delayed("cft", SC, Delays(jitter=3, seed=2))
    age = a.extra["command_age"][a.extra["command_age"] >= 0]
    assert age.min() >= 0 and age.max() - age.min() >= 4, np.bincount(age)
    assert np.array_equal(a.u_M, b.u_M) and not np.array_equal(a.u_M, c.u_M)


def test_rft_bears_late_sensors_when_its_ft_readings_are_fresh():
    """rft with its sensors 2 steps late diverges within 0.4 s (at 0.21 s); with the same
    encoders and rates late but its F/T readings as of each step it ticks (the model's
    diagnostic, ft_fresh), it tracks as without delay (docs/delay.md: the F/T readings' loop)."""
    sc = replace(SC, duration=0.4)
    late = run_delayed("rft", sc, Delays(sensors=2))
    fresh = run_delayed("rft", sc, Delays(sensors=2, ft_fresh=True))
    none = run_delayed("rft", sc, Delays())
    assert late.diverged_at is not None and late.diverged_at < 0.3, late.diverged_at
    assert fresh.diverged_at is None and np.abs(fresh.x1).max() < 2 * np.abs(none.x1).max()


@pytest.mark.parametrize("bad, words", [
    (dict(delays=Delays(sensors=-1)), "delay sensors"),
    (dict(delays=Delays(passes=1.5)), "delay passes"),
    (dict(sc=replace(SC, encoder_noise=1e-5)), "no encoder_noise"),
    (dict(sc=replace(SC, bus="held")), "no bus"),
    (dict(law="rft-paper"), "runs offline only"),
])
def test_what_the_model_does_not_run_is_refused_by_name(bad, words):
    kw = dict(law="rft", sc=SC, delays=Delays()) | bad
    with pytest.raises(ValueError, match=words):
        run_delayed(kw.pop("law"), **kw)


@pytest.mark.parametrize("change, words", [
    (dict(scenario=dict(delay=2)), "scenario.delay: a message delay needs scenario.schedule: free"),
    (dict(scenario=dict(schedule="free"), controllers=["rft-paper"]), "rft-paper runs offline only"),
    (dict(scenario=dict(schedule="free", delay_jitter=0.5)), "a whole number of steps"),
    (dict(scenario=dict(schedule="async")), "one of lockstep, free"),
    (dict(scenario=dict(schedule="free", ft_noise=1e-3)), "graph's scenario, which has no ft_noise"),
    (dict(scenario=dict(schedule="free"), axes=dict(delay="uniform(0, 8)")), "a grid or choice"),
])
def test_a_study_spec_with_a_bad_delay_names_it(change, words):
    doc = dict(name="d", controllers=["rft"], seed=0, runs=1, scenario=dict(duration=0.01), axes=dict(dt=[1e-3, 2e-3]))
    doc = {**doc, **change, "scenario": {**doc["scenario"], **change.get("scenario", {})}}
    with pytest.raises(SpecError, match=words):
        load_spec(doc)


def test_a_study_run_with_schedule_free_runs_the_model():
    """A study run (the sweep engine's run_one) with schedule free is the model's run with the
    run's delays: its row's error is the model's."""
    from sprbm_bringup.study.runs import run_one
    from sprbm_bringup.report import metrics
    doc = dict(name="d", controllers=["cft"], seed=0, runs=1, scenario=dict(duration=0.1, schedule="free"),
               axes=dict(delay=[0, 3]))
    spec = load_spec(doc)
    rows = [run_one(spec.doc, ("cft", p, 0)) for p in range(2)]
    direct = metrics(run_delayed("cft", Scenario.of_stages((1,), dt=1e-3, duration=0.1), Delays(sensors=3, passes=3,
                                                                                                    torques=3)))
    assert rows[1]["tracking_angle_err"] == pytest.approx(direct["tracking_angle_err"], rel=1e-12)
    assert rows[0]["tracking_angle_err"] != rows[1]["tracking_angle_err"]
    assert not rows[1]["diverged"] and rows[1]["failure"] == ""
