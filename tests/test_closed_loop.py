"""Short closed-loop runs per controller, the paper's instability and its fix (docs/control-design.md)."""
from dataclasses import replace

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_bringup.diagnostics import jacobian_of_map, loop_gain_along, spectral_radius
from sprbm_bringup.runner import run
from sprbm_sim.scenario import Scenario


@pytest.mark.parametrize("name", ["cft", "cft-paper", "cft-paper-free", "rft", "rpd"])
def test_tracks_from_flexion_through_the_first_stage(model, name):
    """3 s from flexion (the worst-conditioned part of the scenario, the largest speeds of the
    4-3-4 plan), free-floating bus, at 1 kHz: bounded errors and torques."""
    res = run(name, Scenario(duration=3.0), model)
    assert res.diverged_at is None, res.failure
    assert np.abs(res.x1).max() < 1e-3
    assert np.abs(res.u_M).max() < 1.0


@pytest.mark.parametrize("name, t_div", [("rft-paper", 2.12), ("rpd-paper", 1.19), ("rpd-paper-rd", 1.19)])
def test_paper_recursion_diverges_on_the_free_bus_when_the_docs_say(model, name, t_div):
    """The paper's recursion on the free bus: the sampled loop through the F/T readings has gain
    above 1 (test_loop_gain_at_flexion), and the run diverges at the time docs/control-design.md
    gives (rft-paper 2.12 s, rpd-paper and rpd-paper-rd 1.19 s), not before, not never."""
    res = run(name, Scenario(duration=t_div + 0.3), model)
    assert res.diverged_at is not None, f"{name} no longer diverges: docs/control-design.md says it does"
    assert abs(res.diverged_at - t_div) < 0.01, res.diverged_at


def test_paper_rft_runs_with_the_bus_held(model):
    """The printed scheme's assumption restored (the bus on its desired motion, a diagnostic
    plant): rft-paper then runs past the 2.1 s where it diverges on the free bus."""
    res = run("rft-paper", Scenario(duration=2.5, bus="held"), model)
    assert res.diverged_at is None, res.failure
    assert np.abs(res.x1).max() < 0.2


@pytest.mark.slow
def test_dft_tracks_the_whole_scenario_at_10khz(model):
    """The decentralized DFT (its own encoder and a schedule tabulated before the run) at its
    slowest stable rate (docs/decentralized.md): the whole 20 s scenario, CFT-like torques."""
    res = run("dft", Scenario(dt=1e-4), model)
    assert res.diverged_at is None, res.failure
    tracking = res.t <= 10.0
    assert np.abs(res.x1[tracking]).max() < 1e-3
    assert np.abs(res.x1[res.t > 15.0]).max() < 1e-5
    assert np.abs(res.u_M).max() < 1.0


@pytest.mark.parametrize("name, dt, t_div", [("dft", 1e-3, 0.007), ("dft-paper", 1e-3, 0.007),
                                            ("dft-paper-whole", 1e-3, None), ("dft", 5e-4, 0.005)])
def test_dft_diverges_at_a_slow_rate_when_the_docs_say(model, name, dt, t_div):
    """At flexion the DFT's rate feedback, scaled by the diagonal inertia, is unstable above dt =
    0.15 ms (dft.rate_stability): at 1 and 0.5 ms the run diverges within the first few
    milliseconds (docs/decentralized.md: 7 ms and 5 ms)."""
    res = run(name, Scenario(duration=0.3, dt=dt), model)
    assert res.diverged_at is not None, f"{name} at dt = {dt} no longer diverges"
    assert res.diverged_at < 0.05 if t_div is None else abs(res.diverged_at - t_div) < 1.5 * dt, res.diverged_at


def test_dft_paper_tracks_at_10khz(model):
    """The printed DFT at the rate the rate analysis asks for: 1 s from flexion."""
    res = run("dft-paper", Scenario(duration=1.0, dt=1e-4), model)
    assert res.diverged_at is None, res.failure
    assert np.abs(res.x1).max() < 2e-3 and np.abs(res.u_M).max() < 1.0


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
    # the loop gain through the real plant, sensors and controller: proportional to dt and at
    # least g lambda dt (the analysis leaves out the slope K_z1 nu |z2|^(nu-1) of sig(z2)^nu, which
    # adds at the state: 1.39 and 1.53 times the prediction at 1 and 0.1 ms, at the cft run's 20 ms state)
    from sprbm_control.laws import FiniteTimeGains
    g = FiniteTimeGains.paper()
    rate_gain = g.K_a1[0] + g.K_a2[0] * g.nu * g.delta_sig ** (g.nu - 1)
    measured = {}
    for dt in (1e-3, 1e-4):
        sc = Scenario(duration=0.03, dt=dt)
        measured[dt] = loop_gain_along(model, sc, "dft", run("cft", sc, model), [0.02])[0, 1]
        predicted = rate_gain * lam[0] * dt
        assert 0.9 < measured[dt] / predicted < 1.7
    assert 8.5 < measured[1e-3] / measured[1e-4] < 11.5
    assert measured[1e-3] > 2 * 2          # far past the bound 2 at 1 kHz


def test_failed_motor_is_survived(model):
    res = run("rft", Scenario(duration=3.0), model, failed_motors=("C2",))
    assert res.diverged_at is None and np.abs(res.x1).max() < 5e-3
    assert np.all(res.u_M[:, model.motors.index("C2")] == 0.0)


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
    g_held = loop_gain_along(model, replace(sc, bus="held"), "rft-paper", ref, [0.02])[0, 1]
    g_fixed = loop_gain_along(model, sc, "rft", ref, [0.02])[0, 1]
    assert g_paper > 1.005
    assert g_held < 1.0
    assert g_fixed < 1.0


@pytest.mark.parametrize("name", ["rft", "rpd", "cft", "cft-paper", "cft-paper-free", "dft", "dft-paper",
                                  "dft-paper-whole"])
def test_compiled_loop_equals_the_python_loop(model, name):
    """closed_loop.closed_loop compiled (the controller's compiled step behind a function pointer)
    and the same function run by Python (its step() from Python): the same run (DFT up to its
    divergence)."""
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


def test_compiled_loop_equals_the_python_loop_with_noise_and_model_errors(model):
    """The Monte Carlo's perturbations (per-body scatter, CoM offsets, an initial offset, F/T and
    encoder noise) reach both loops alike, and change the run."""
    rng = np.random.default_rng(8)
    sc = Scenario(duration=0.2, body_scale=tuple(1 + 0.2 * rng.uniform(-1, 1, model.nb)),
                  com_offset=tuple(map(tuple, rng.uniform(-5e-3, 5e-3, (model.nb, 3)))),
                  initial_offset=tuple(rng.uniform(-1e-3, 1e-3, 5)), ft_noise=1e-3, encoder_noise=1e-5, noise_seed=3)
    for name in ("rft", "cft", "dft-paper"):
        a, b = run(name, sc, model), run(name, sc, model, compiled=False)
        clean = run(name, Scenario(duration=0.2), model)
        assert np.allclose(a.u_M, b.u_M, rtol=0, atol=1e-9 * max(1.0, np.abs(b.u_M).max())), name
        n = min(len(a.t), len(clean.t))
        assert np.abs(a.u_M[:n] - clean.u_M[:n]).max() > 1e-3, name
        assert np.abs(a.x1[0]).max() > 1e-4          # the initial offset


def test_the_second_stage_desired_motion(model):
    """Scenario.of_stages((1, 2)): the same planner from maximum extension 1 to maximum extension
    2 (Table II) over 10-20 s, at rest at 10 s and from 20 s on; theta_1 held."""
    from sprbm_bringup.runner import desired_trajectory
    from sprbm_sim.topology import topology
    sc = Scenario.of_stages((1, 2))
    assert (sc.t_track, sc.duration) == (20.0, 30.0)
    tr = desired_trajectory(model, sc)
    joints = topology(model).joints
    for k, state in ((10000, "max_extension_1"), (20000, "max_extension_2")):
        th = tr.independent_at(k)
        want = [sc.theta1_end if j == "1" else model.states[state][j] for j in joints]
        assert np.allclose(th[:, 0], want, atol=1e-12) and np.abs(th[:, 1:]).max() < 1e-12
    mid = tr.independent_at(15000)
    assert np.abs(mid[1:, 1]).min() > 1e-3 and mid[0, 1] == 0.0
    with pytest.raises(ValueError, match="stages"):
        Scenario.of_stages((2,))


def test_a_step_compiled_without_its_c_wrapper_is_refused_by_name(model):
    """The closed loop takes a controller's step as a function pointer: a step written with
    sprbm_sim._jit.njit but without first_class=True (no C-callable wrapper) is refused with its
    name and the fix, before anything compiles or runs."""
    from sprbm_bringup.closed_loop import _Loop
    from sprbm_bringup.runner import prepare
    from sprbm_sim._jit import njit

    @njit(borrow=True)
    def plain_step(data, inp, out):
        out.u_I[0] = 0.0
    pr = prepare("cft", Scenario(duration=0.003), model)
    with pytest.raises(ValueError, match="plain_step.*first_class=True"):
        _Loop(plain_step, pr.ctrl.compiled()[1], pr.lp, model)
