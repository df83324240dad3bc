"""The subsystem recursion (Eqs. 25, 28) is the exact inverse dynamics of the open tree when its
commanded accelerations are the true ones; the paper's and the bus-rooted passes agree with it."""
import numpy as np
import pytest

import sprbm_sim as ss
from helpers import random_configuration
from sprbm_control.controllers.paper import RecursiveController
from sprbm_control.paper_recursion import Inbound

JOINTS = ("1", "11", "21", "31", "12B")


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
    from sprbm_control.controllers.recursive import BusRootedRecursiveController
    from sprbm_control.interface import Desired, Measurement
    from sprbm_sim.sensors import SensorLayout
    rng = np.random.default_rng(31)
    nominal = ss.load_model(scale=5 / 6)
    q = ss.table2_state(model, "flexion")
    plant = ss.Plant(model, q, 0.02 * rng.standard_normal(11))
    plant.step(1e-3, u_M=0.01 * rng.standard_normal(7))
    meas = Measurement(1, 1e-3, plant.q, plant.v, plant.cut_wrenches(), plant.cut_angles(),
                       readings=SensorLayout(model).read(plant))
    des = Desired(q, np.zeros(25), np.zeros(25), 0.1 * rng.standard_normal((5, 3)))
    u_b = 0.01 * rng.standard_normal(6)
    for law, failed in (("ft", ()), ("pd", ()), ("ft", ("C2",))):
        a = BusRootedRecursiveController(nominal, law, failed, fused=True)
        b = BusRootedRecursiveController(nominal, law, failed, fused=False)
        a.update(meas, des, u_b)
        b.update(meas, des, u_b)
        assert np.abs(a.motor_torques - b.motor_torques).max() < 1e-12
        assert np.abs(a.motor_torques).max() > 1e-4
        if failed:
            assert a.motor_torques[model.motors.index("C2")] == 0.0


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
