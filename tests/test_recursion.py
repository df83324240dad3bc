"""The subsystem recursion (Eqs. 25, 28) is the exact inverse dynamics of the open tree when its
commanded accelerations are the true ones; the paper's and the bus-rooted passes agree with it."""
import numpy as np
import pytest

import sprbm_sim as ss
from helpers import random_configuration
from sprbm_control.controllers import JOINTS, RecursiveController
from sprbm_control.recursion import Inbound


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
    """The offline runner's one-call recursion and the graph's per-process cores (same kernels,
    same order) give the same motor torques, for both laws and with a failed C motor."""
    from sprbm_control.controllers import BusRootedRecursiveController, Desired, Measurement
    from helpers import random_configuration
    rng = np.random.default_rng(31)
    nominal = ss.load_model(scale=5 / 6)
    q = ss.table2_state(model, "flexion")
    plant = ss.Plant(model, q, 0.02 * rng.standard_normal(11))
    plant.step(1e-3, u_M=0.01 * rng.standard_normal(7))
    meas = Measurement(1, 1e-3, plant.q, plant.v, plant.cut_wrenches(), plant.cut_angles())
    des = Desired(q, np.zeros(25), 0.1 * rng.standard_normal(25))
    u_b = 0.01 * rng.standard_normal(6)
    for law, failed in (("ft", ()), ("pd", ()), ("ft", ("C2",))):
        a = BusRootedRecursiveController(nominal, law, failed, fused=True)
        b = BusRootedRecursiveController(nominal, law, failed, fused=False)
        a.update(meas, des, u_b)
        b.update(meas, des, u_b)
        assert np.abs(a.motor_torques - b.motor_torques).max() < 1e-12
        assert np.abs(a.motor_torques).max() > 1e-4


def test_a_backward_pass_needs_one_message_per_child(model):
    """The joint process's pass 2 (HybridBackward) fills its children's stacks by position: a
    missing or extra child message is an error, not a stale stack."""
    from sprbm_control.distributed import JointCore
    from sprbm_control.recursion import HybridOutbound
    core = JointCore(ss.load_model(scale=5 / 6), "1")
    assert len(core.children) == 3
    core.measure(ss.table2_state(model, "flexion"), np.zeros(model.nv), (0.0, 0.0, 0.0))
    core.inbound(np.zeros(6), np.zeros(6))
    msg = HybridOutbound(np.eye(6), np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="2 child messages for 3 children"):
        core._backward(core.wrenches, core.motor_w, [msg, msg], False, core.gains_row, 0.0, 0.0, 0.0, True)
    out = core._backward(core.wrenches, core.motor_w, [msg] * 3, False, core.gains_row, 0.0, 0.0, 0.0, True)
    assert np.all(np.isfinite(out.I_1)) and np.abs(out.I_1).max() > 0
