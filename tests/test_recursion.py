"""The subsystem recursion (Eqs. 25, 28) is the exact inverse dynamics of the open tree when its
commanded accelerations are the true ones; the paper's and the bus-rooted passes agree with it."""
import numpy as np
import pytest

import sprbm_sim as ss
from helpers import random_configuration
from sprbm_control.controllers.paper import RecursiveController
from sprbm_control.paper_recursion import Inbound

JOINTS = ("1", "11", "21", "31", "12B")


@pytest.fixture(scope="module")
def pin_tree(model):
    pr = pytest.importorskip("pinocchio_ref")
    return pr.PinTree(model)


def test_recursion_reproduces_applied_torques(model):
    rng = np.random.default_rng(3)
    q = random_configuration(model, rng)
    v = rng.standard_normal(model.nv)
    tau = np.zeros(model.nv)
    for j in JOINTS:
        tau[model.v_idx[model.body(j)]] = rng.standard_normal()
    tau[:6] = rng.standard_normal(6)
    f_ext = np.zeros((model.nb, 6))
    for b in set(model.cut_a.tolist()) | set(model.cut_b.tolist()):
        f_ext[b] = rng.standard_normal(6)
    qdd = ss.articulated_dynamics(model, q, v, tau, f_ext).qdd
    rc = RecursiveController(model)
    Vb = np.concatenate([v[3:6], v[0:3]])
    Vd0b = np.concatenate([qdd[3:6], qdd[0:3]])
    for j in rc.inbound_order:
        s, ps = rc.subs[j], rc.parent_sub[j]
        msg = Inbound(Vb, np.zeros(6), Vd0b) if ps is None else rc.subs[ps].message_for(s.parent_body)
        s.inbound(q, v, qdd, msg)
    wr = {b: f_ext[b] for b in range(model.nb) if np.any(f_ext[b])}
    out, u = {}, {}
    for j in rc.outbound_order:
        s = rc.subs[j]
        i = model.v_idx[model.body(j)]
        ch = [(rc.subs[c].parent_body, out[c]) for c in rc.children[j]]
        u[j], out[j] = s.outbound(wr, ch, lambda Iq, F, qrd, a=qdd[i]: Iq * a + F + qrd)
    for j in JOINTS:
        assert abs(u[j] - tau[model.v_idx[model.body(j)]]) < 1e-10
    # the schedule: #12B before #11, the legs before #1
    assert rc.outbound_order.index("12B") < rc.outbound_order.index("11") < rc.outbound_order.index("1")


def test_fused_step_equals_the_per_process_cores(model):
    """The offline runner's one-call recursion (the five subsystems' own data stacked) and the
    graph's per-process cores (same kernels, same order) give the same motor torques, for both
    laws and with a failed C motor."""
    from helpers import controller_step, step_input_of
    from sprbm_control.controllers.recursive import BusRootedRecursiveController
    from sprbm_control.allocation import combine_torques
    from sprbm_sim.topology import topology
    rng = np.random.default_rng(31)
    nominal = ss.load_model(scale=5 / 6)
    joints = topology(model).joints
    q = ss.table2_state(model, "flexion")
    plant = ss.Plant(model, q, 0.02 * rng.standard_normal(11))
    plant.step(1e-3, u_M=0.01 * rng.standard_normal(7))
    inp = step_input_of(model, plant, 1, q, np.zeros(25), np.zeros(25), 0.1 * rng.standard_normal((5, 3)),
                        0.01 * rng.standard_normal(6))
    for law, failed in (("ft", ()), ("pd", ()), ("ft", ("C2",))):
        a = BusRootedRecursiveController(nominal, law, failed, fused=True)
        b = BusRootedRecursiveController(nominal, law, failed, fused=False)
        pa, pb = controller_step(a, inp).parts, controller_step(b, inp).parts
        assert np.abs(pa - pb).max() < 1e-12
        u_a = combine_torques(nominal, dict(zip(joints, pa)), failed)
        assert np.abs(u_a).max() > 1e-4
        if failed:
            assert u_a[model.motors.index("C2")] == 0.0


def test_a_backward_pass_needs_every_childs_message(model):
    """A joint process's pass 2 waits for each child's message: one missing is an error, not a
    stale stack."""
    from sprbm_control.distributed import JointCore, warm_up_core
    from sprbm_control.bus_rooted import HybridOutbound
    core = JointCore.from_model(ss.load_model(scale=5 / 6), "1")
    assert core.children == ["11", "21", "31"]
    warm_up_core(core)
    msg = HybridOutbound(np.eye(6), np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="no pass-2 message from 31"):
        core.backward({"11": msg, "21": msg})
    out = core.backward({c: msg for c in core.children})
    assert np.all(np.isfinite(out.I_1)) and np.abs(out.I_1).max() > 0


def _bus_rooted_prediction(model, plant, qdd_true):
    """What the bus-rooted passes (rft/rpd's fused kernel) predict at the plant's state when each
    joint is commanded its true acceleration: (u_M, the bus's acceleration [omega'; v'] body)."""
    from helpers import controller_step, step_input_of
    from sprbm_control.controllers.recursive import RPD
    from sprbm_control.allocation import combine_torques
    from sprbm_sim.topology import topology
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    ctrl = RPD(model)                       # x1 = x2 = 0 below: the law commands q_d'' exactly
    des = np.stack([plant.q[iq], plant.v[iv], qdd_true[iv]], axis=1)
    parts = controller_step(ctrl, step_input_of(model, plant, 0, plant.q, plant.v, qdd_true, des, plant.bus_wrench)).parts
    root = ctrl.data.ws.root
    u_C = parts[joints.index(topology(model).passive[0]), 0]
    return combine_torques(model, dict(zip(joints, parts))), root.a0 + u_C * root.a1


def test_bus_rooted_passes_predict_the_constrained_dynamics(model, pin_tree):
    """The oracle for rft/rpd's recursion: at random closed states with random speeds, motor
    torques and bus wrench, the plant's constrained forward dynamics gives q''; commanded those
    joint accelerations, the bus-rooted passes (fed the F/T readings the plant produces with those
    torques) must return the applied motor torques and predict the bus's true acceleration, to
    1e-9. Pinocchio's mass matrix and bias confirm the plant's q'' (G^T (M q'' + h - tau) = 0)."""
    from sprbm_control.trajectory import DesiredTrajectory
    from sprbm_sim.scenario import Scenario
    rng = np.random.default_rng(5)
    traj = DesiredTrajectory(model, Scenario(duration=20.0))
    c = [model.motors.index(m) for m in model.motors if m.startswith("C")]
    for k in rng.integers(0, len(traj.q), 4):
        plant = ss.Plant(model, traj.q[k], 0.3 * rng.standard_normal(11))
        u_M = 0.2 * rng.standard_normal(len(model.motors))
        u_M[c] = u_M[c[0]]                 # the bus-rooted recursion's C motors share u_C
        plant.u_M, plant.bus_wrench = u_M, rng.standard_normal(6)
        plant.evaluate()
        qdd = plant.vdot
        d = plant.ws
        res = d.G.T @ (pin_tree.mass_matrix(plant.q) @ qdd + pin_tree.bias(plant.q, plant.v) - d.tau)
        assert np.abs(res).max() < 1e-9
        u_pred, a_bus = _bus_rooted_prediction(model, plant, qdd)
        assert np.abs(u_pred - u_M).max() < 1e-9, (u_pred, u_M)
        assert np.abs(a_bus - np.concatenate([qdd[3:6], qdd[0:3]])).max() < 1e-9
