"""The contact's generalized force estimated from the subsystems' own readings (sprbm_control.
observer, the momentum observer (O1)-(O2)) against the plant's ground truth, and the compliant
capture (controllers/compliant.py) against the stiff rft (docs/control-design.md)."""
import numpy as np
import pytest
import yaml

import sprbm_sim as ss
from sprbm_bringup.runner import nominal_model, run
from sprbm_control.bus_rooted import fused_inbound
from sprbm_control.controllers.compliant import Compliance
from sprbm_control.observer import observer_work, subtree_momenta
from sprbm_control.registry import make_controller
from sprbm_sim import contact as ct
from sprbm_sim.api import table2_state
from sprbm_sim.scenario import Scenario
from sprbm_sim.sensors import SensorLayout
from sprbm_sim.topology import topology


def _impact_scenario(capture, model_error):
    """The scripted impact: the robot held at maximum extension 2, the default capture file's
    target (10 kg, 0.1 m/s) onto two of the Bricard's links at 0.15 s, 0.3 s in all."""
    return Scenario(start_state="max_extension_2", end_state="max_extension_2", stages=(3,), t_track=0.5,
                    duration=0.3, theta1_end=0.0, attitude_start=(0.0, 0.0, 0.0), capture=capture,
                    model_error=model_error)


def _estimate_run(model, sc):
    """The stiff rft's torques with the estimate recorded (rft-compliant with compliance off):
    (true generalized contact force on each independent joint, estimate), (N, nj) each."""
    ctrl = make_controller("rft-compliant", nominal_model(model, sc))
    ctrl.compliance = Compliance(on=False)
    r = run("rft-compliant", sc, model, controller_obj=ctrl)
    assert r.diverged_at is None, r.failure
    iv = [model.v_idx[model.body(j)] for j in topology(model).joints]
    return r.extra["contact_tau"][:, iv], r.extra["contact_estimate"]


def _errors(true, est):
    """Each joint's error of the estimate's peak, over the largest true peak, and the delay (steps)
    that best aligns the estimate with the truth."""
    peak = np.abs(true).max()
    peak_err = np.abs(np.abs(est).max(axis=0) - np.abs(true).max(axis=0)) / peak
    n = len(true) - 20
    delay = int(np.argmin([np.abs(est[k:k + n] - true[:n]).max() for k in range(20)]))
    return peak, peak_err, delay


@pytest.fixture(scope="module")
def frictionless(tmp_path_factory):
    with open(ct.DEFAULT_CAPTURE) as fh:
        raw = yaml.safe_load(fh)
    raw["contact"]["friction"] = 0.0
    path = tmp_path_factory.mktemp("capture") / "frictionless.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def test_the_estimate_follows_the_contact_force_of_an_impact(model, frictionless):
    """With the exact model: every joint's peak within 10 % of the contact's peak and a delay
    of at most 10 ms (docs/control-design.md: 8.6 % at most and 0 ms measured; held here to 2 ms)."""
    true, est = _estimate_run(model, _impact_scenario(frictionless, "none"))
    peak, peak_err, delay = _errors(true, est)
    assert peak > 0.3                                   # N m: the impact reaches the joints
    assert np.all(peak_err <= 0.10), peak_err
    assert delay <= 2                                   # steps of 1 ms
    before = slice(0, 140)                              # before the first contact at 0.149 s
    assert np.abs(true[before]).max() == 0.0 and np.abs(est[before]).max() < 1e-3 * peak


def test_the_estimate_with_friction_and_the_papers_model_error(model):
    """The default target (friction 0.3) and the controllers' model at 5/6 of the masses: the
    estimate inherits the model's error in the links' inertia (docs/control-design.md: peak
    errors up to 21 %, against 10 % with the exact model)."""
    exact = _errors(*_estimate_run(model, _impact_scenario(ct.DEFAULT_CAPTURE, "none")))
    paper = _errors(*_estimate_run(model, _impact_scenario(ct.DEFAULT_CAPTURE, "all")))
    assert exact[1].max() <= 0.12 and exact[2] <= 2
    assert paper[1].max() <= 0.25 and paper[2] <= 2
    assert paper[1].max() > exact[1].max()              # the model error shows


def test_the_momentum_balance_holds_through_a_contact(model):
    """(O1) at one instant of contact: p' (by a 1 us difference) = tau + beta + tau_c, with the
    truth tau_c from the contact model, for every joint."""
    joints = topology(model).joints
    iv = [model.v_idx[model.body(j)] for j in joints]
    target, law = ct.load_capture(ct.DEFAULT_CAPTURE)
    scene = ct.CaptureScene(model, table2_state(model, "max_extension_2"), target, law)
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 0.5, len(model.motors))
    while np.linalg.norm(scene.cd.force, axis=1).sum() < 5.0:
        scene.step(1e-3, u_M=u)
    ctrl = make_controller("rft", model)
    st, ws, lay, ow = ctrl.data.st, ctrl.data.ws, SensorLayout(model), observer_work(ctrl.data.st)

    def measure():
        scene.plant.u_M = u
        scene._evaluate()
        r = lay.read(scene.plant)
        fused_inbound(st, r, ws)
        subtree_momenta(st, ws, r, ow)
        return ow.p.copy(), ow.beta.copy(), scene.cd.tau_c[iv].copy()
    p1, b1, c1 = measure()
    h = 1e-6
    scene.step(h, u_M=u)
    p2, b2, c2 = measure()
    tau = np.array([u[list(model.motors).index(j)] if j in model.motors else 0.0 for j in joints])
    assert np.abs(c1).max() > 0.1                       # N m on the joints
    np.testing.assert_allclose((p2 - p1) / h, tau + 0.5 * (b1 + b2 + c1 + c2), atol=1e-6)


def test_a_subsystem_reads_only_its_subtree(model):
    """p and beta of a subsystem do not move when another subsystem's readings do, unless that
    one hangs from it (the estimate's information is local: its links, its children's messages)."""
    ctrl = make_controller("rft", model)
    st, ws, lay = ctrl.data.st, ctrl.data.ws, SensorLayout(model)
    plant = ss.Plant(model, table2_state(model, "max_extension_2"))
    plant.qI_dot = np.random.default_rng(1).normal(0.0, 0.3, plant.qI_dot.shape[0])
    plant.evaluate()
    joints = topology(model).joints

    def pb(readings):
        ow = observer_work(st)
        fused_inbound(st, readings, ws)
        subtree_momenta(st, ws, readings, ow)
        return ow.p.copy(), ow.beta.copy()
    r = lay.read(plant)
    p0, b0 = pb(r)
    s31 = joints.index("31")
    r.v[lay.v_off[s31]] += 0.1                          # joint 31's own rate
    r.ft[lay.e_off[s31]] += 1.0                         # and one of its F/T readings
    p1, b1 = pb(r)
    moved = np.abs(p1 - p0) + np.abs(b1 - b0) > 1e-12
    assert moved[joints.index("31")] and moved[joints.index("1")]      # its own and its parent's
    assert not moved[[joints.index(j) for j in ("11", "21", "12B")]].any()


def test_the_admittance_yields_to_the_estimate_and_faster_past_the_limit():
    """(A1): a constant estimate r settles the offset at r / K; (A2): past the joint's limit the
    damping falls, so the offset moves faster."""
    from sprbm_control.controllers.compliant import admittance_kernel
    adm = np.array([[2.0, 10.0, 10.0], [2.0, 10.0, 10.0]])
    r = np.array([0.5, 0.5])
    limit = np.array([10.0, 0.05])                      # joint 1 past its limit
    e = np.zeros((2, 3))
    for _ in range(500):                                # 0.5 s at 1 ms
        admittance_kernel(adm, limit, r, 1e-3, e)
    assert e[1, 0] > 1.5 * e[0, 0] > 0                 # the overloaded joint gave way faster
    for _ in range(20000):
        admittance_kernel(adm, np.array([10.0, 10.0]), r, 1e-3, e)
    np.testing.assert_allclose(e[:, 0], r / 10.0, rtol=1e-6)


def test_without_compliance_the_torques_are_rfts(model):
    """The observer reads and writes nothing that the control uses: rft-compliant with the
    compliance off gives rft's motor torques, the estimate recorded beside them."""
    sc = _impact_scenario(ct.DEFAULT_CAPTURE, "all")
    stiff = run("rft", sc, model)
    ctrl = make_controller("rft-compliant", nominal_model(model, sc))
    ctrl.compliance = Compliance(on=False)
    off = run("rft-compliant", sc, model, controller_obj=ctrl)
    assert np.abs(off.u_M - stiff.u_M).max() < 1e-12
    assert np.abs(off.extra["contact_estimate"]).max() > 0.1


def test_a_grip_with_preload_stops_a_spinning_target(model):
    """Stage 3 alone, the target spinning about its own axis at 0.5 rad/s: the clamp at zero
    clearance leaves it spinning; commanded 0.02 rad past the contact, the loop grips it and its
    rate relative to the bus falls by 90 % within 4 s (docs/control-design.md: 1.3 s)."""
    from sprbm_bringup.report import capture_metrics
    base = dict(t_track=2.0, duration=4.0, target_spin=0.5, target_tumble=0.0)
    loose = capture_metrics(run("rft-compliant", Scenario.of_stages((3,), **base), model))
    grip = capture_metrics(run("rft-compliant", Scenario.of_stages((3,), clamp_squeeze=0.02, **base), model))
    assert loose["relative_rate_start"] > 0.45 and loose["spin_reduction"] < 0.1
    assert grip["detumble_s"] is not None and grip["detumble_s"] < 4.0 and grip["touching_at_end"] >= 3
    assert grip["peak_contact_force_N"] < 5.0
