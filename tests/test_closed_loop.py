"""Short closed-loop runs per controller, the paper's instability and its fix (docs/control-design.md)."""
import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.diagnostics import jacobian_of_map, loop_gain_along, spectral_radius
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario


@pytest.fixture(scope="module")
def short():
    return Scenario(duration=0.3)


@pytest.mark.parametrize("name", ["cft", "rft", "rpd", "rft-paper", "rpd-paper"])
def test_short_run_stays_bounded(model, short, name):
    res = run(name, short, model)
    assert res.diverged_at is None, res.failure
    assert np.abs(res.x1).max() < 5e-3
    # the paper's readings have large transients at flexion (docs/control-design.md); ours stay small
    assert np.abs(res.u_M).max() < (10.0 if name.endswith("-paper") else 1.0)
    assert np.all(np.isfinite(res.u_M))


def test_dft_tracks_the_whole_scenario_at_10khz(model):
    """The decentralized DFT (its own encoder and a schedule tabulated before the run) at its
    slowest stable rate (docs/decentralized.md): the whole 20 s scenario, CFT-like torques."""
    res = run("dft", Scenario(dt=1e-4), model)
    assert res.diverged_at is None, res.failure
    tracking = res.t <= 10.0
    assert np.abs(res.x1[tracking]).max() < 1e-3
    assert np.abs(res.x1[res.t > 15.0]).max() < 1e-5
    assert np.abs(res.u_M).max() < 1.0


@pytest.mark.xfail(strict=True, reason="at flexion the DFT's rate feedback, scaled by the diagonal inertia, is "
                   "unstable above dt = 0.15 ms (dft.rate_stability; docs/decentralized.md)")
def test_dft_tracks_at_1khz(model, short):
    res = run("dft", short, model)
    assert res.diverged_at is None


def test_the_rate_analysis_explains_the_1khz_divergence(model):
    """lambda_max of (Mr^-1)_II diag(M_ii) is ~200 at flexion (the diagonal overstates the
    symmetric leg/Bricard mode's inertia), so the rate term's bound 2 / (g lambda) lies between
    the measured stable 0.1 ms and the unstable 0.5 ms; past 3 s, 1 ms would do."""
    from sprbm_control.controllers.dft import rate_stability
    from sprbm_control.trajectory import DesiredTrajectory
    traj = DesiredTrajectory(model, Scenario(duration=4.0))
    rows, lam, dt_max = rate_stability(model, ss.load_model(scale=5 / 6), traj.q, every=1000)
    assert 150 < lam[0] < 300 and 1e-4 < dt_max[0] < 2e-4
    assert dt_max[rows * 1e-3 >= 3.0].min() > 1e-3
    bad = run("dft", Scenario(duration=0.3, dt=5e-4), model)
    assert bad.diverged_at is not None
    # the loop gain through the real plant, sensors and controller agrees with g lambda dt
    from sprbm_control.laws import FiniteTimeGains
    g = FiniteTimeGains.paper()
    rate_gain = g.K_a1[0] + g.K_a2[0] * g.nu * g.delta_sig ** (g.nu - 1)
    for dt in (1e-3, 1e-4):
        sc = Scenario(duration=0.03, dt=dt)
        measured = loop_gain_along(model, sc, "dft", run("cft", sc, model), [0.02])[0, 1]
        predicted = rate_gain * lam[0] * dt
        assert abs(measured / predicted - 1) < 0.2
        assert (measured > 2) == (dt == 1e-3)


def test_failed_motor_is_survived(model, short):
    res = run("rft", short, model, failed_motors=("C2",))
    assert res.diverged_at is None and np.abs(res.x1).max() < 5e-3
    assert np.all(res.u_M[:, model.motors.index("C2")] == 0.0)


def test_rft_from_flexion_on_the_free_bus(model):
    """3 s from flexion (the worst-conditioned part of the scenario), free-floating bus."""
    res = run("rft", Scenario(duration=3.0), model)
    assert res.diverged_at is None
    assert np.abs(res.u_M).max() < 1.0
    assert np.abs(res.x1).max() < 1e-3


def test_diagnostic_on_a_known_map():
    A = np.array([[0.5, 2.0, 0.0], [0.0, -1.2, 0.3], [0.0, 0.0, 0.9]])   # eigenvalues 0.5, -1.2, 0.9
    J = jacobian_of_map(lambda u: A @ u + np.array([1.0, 2.0, 3.0]) + 0.0 * np.sin(u), np.ones(3))
    assert np.allclose(J, A, atol=1e-8)
    assert abs(spectral_radius(J) - 1.2) < 1e-8
    J = jacobian_of_map(lambda u: 0.5 * u ** 2, np.array([3.0]))
    assert abs(spectral_radius(J) - 3.0) < 1e-6


def test_loop_gain_at_flexion(model):
    """The finding (docs/control-design.md) and the fix: above 1 for the paper's RFT on the free bus,
    below 1 with the bus held, and below 1 for the bus-rooted rft."""
    sc = Scenario(duration=0.05)
    ref = run("cft", sc, model)
    g_paper = loop_gain_along(model, sc, "rft-paper", ref, [0.02])[0, 1]
    g_held = loop_gain_along(model, sc, "rft-paper", ref, [0.02], bus_held=True)[0, 1]
    g_fixed = loop_gain_along(model, sc, "rft", ref, [0.02])[0, 1]
    assert g_paper > 1.005
    assert g_held < 1.0
    assert g_fixed < 1.0


@pytest.mark.parametrize("name", ["rft", "rpd", "cft", "dft", "dft-coupled"])
def test_compiled_loop_equals_the_python_loop(model, name):
    """closed_loop.py runs the same kernels as runner.control_step without Python between them:
    both loops must give the same run (DFT up to its divergence)."""
    sc = Scenario(duration=0.2)
    a = run(name, sc, model)                    # compiled
    b = run(name, sc, model, compiled=False)    # the reference loop
    assert len(a.t) == len(b.t)
    assert (a.diverged_at is None) == (b.diverged_at is None)
    if a.diverged_at is not None:
        assert a.diverged_at == b.diverged_at and a.failure == b.failure
    for key in ("x1", "x2", "u_I", "u_M", "u_b", "bus_err", "q", "v"):
        x, y = getattr(a, key), getattr(b, key)
        assert np.allclose(x, y, rtol=0, atol=1e-10 * max(1.0, np.abs(y).max())), key
    assert np.all(a.ctrl_time > 0) and np.all(np.isfinite(a.ctrl_time))


def test_compiled_loop_reports_a_failed_allocation(model):
    """cft with every C motor failed cannot move theta_12B: the compiled loop stops and says so."""
    res = run("cft", Scenario(duration=0.05), model, failed_motors=("C1", "C2", "C3"))
    assert res.diverged_at == 0.0 and "allocation" in res.failure
