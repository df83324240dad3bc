"""Decentralized for real (docs/decentralized.md): the subsystems come from the model file, each
reads its own sensors only, and a joint core is built from its own announced parameters alone."""
import os

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_sim.sensors import SensorLayout, gather_readings_kernel
from sprbm_sim.subsystem import SubsystemError, SubsystemModel
from sprbm_sim.topology import topology

REFERENCE = os.path.join(os.path.dirname(__file__), "data", "recursion_reference.npz")


def test_the_subsystems_come_from_the_model_file(model):
    t = topology(model)
    assert t.joints == ("1", "11", "21", "31", "12B")
    assert t.bodies == {"1": ("1",), "11": ("11", "12", "12A"), "21": ("21", "22", "22A", "22B"),
                        "31": ("31", "32", "32A", "32B"), "12B": ("12B",)}
    assert t.parent == {"1": "bus", "11": "1", "21": "1", "31": "1", "12B": "11"}
    assert t.children["bus"] == ("1",) and t.children["1"] == ("11", "21", "31") and t.children["11"] == ("12B",)
    assert {j: tuple(model.cut_names[c] for c in t.cuts[j]) for j in t.joints} == \
        {"1": (), "11": ("C3",), "21": ("C1", "C2"), "31": ("C2", "C3"), "12B": ("C1",)}
    assert [j for j in t.joints if not t.actuated[j]] == ["12B"]
    assert t.order.index("12B") > t.order.index("11") > t.order.index("1")


def test_each_subsystem_reads_its_own_sensors_only(model):
    """Each subsystem's slice of the readings holds its own links' joint coordinates and its own
    cuts' sensors, and the five slices together hold every joint of the mechanism once."""
    lay = SensorLayout(model)
    own_q = {}
    for s, sub in enumerate(lay.subsystems):
        src = lay.arrays.q_src[lay.q_off[s]:lay.q_off[s + 1]]
        expect = []
        for k in sub.revolute:                  # the reading layout: revolute, encoders, spherical
            expect.append(model.q_idx[model.body(sub.bodies[k])])
        expect += [-1] * len(sub.cuts)
        for k in sub.spherical:
            b = model.body(sub.bodies[k])
            expect += list(range(model.q_idx[b], model.q_idx[b] + 4))
        assert src.tolist() == expect, sub.joint
        own_q[sub.joint] = set(src.tolist()) - {-1}
        cuts = lay.arrays.e_src[lay.e_off[s]:lay.e_off[s + 1]]
        assert [model.cut_names[c] for c in cuts] == list(sub.cuts)
    assert sorted(q for qs in own_q.values() for q in qs) == list(range(7, model.nq))    # all but the bus pose
    assert own_q["11"] == {model.q_idx[model.body(b)] + i for b, n in (("11", 1), ("12", 1), ("12A", 4))
                           for i in range(n)}


def test_readings_are_the_plants_sensors(model, flexion):
    rng = np.random.default_rng(4)
    plant = ss.Plant(model, flexion, 0.05 * rng.standard_normal(11))
    plant.step(1e-3, 0.02 * rng.standard_normal(7))
    lay = SensorLayout(model)
    r = lay.read(plant)
    ang, rate = plant.encoders()
    cut_motor = {c: model.motors.index(c) for c in model.cut_names}
    ft = plant.cut_wrenches()
    for s, sub in enumerate(lay.subsystems):
        q, v, fts = lay.slice(r, s)
        assert q[0] == plant.q[model.q_idx[model.body(sub.joint)]]
        assert v[0] == plant.v[model.v_idx[model.body(sub.joint)]]
        enc, enc_rate = q[sub.encoders], v[sub.encoders]
        for e, c in enumerate(sub.cuts):
            assert abs(enc[e] - ang[cut_motor[c]]) < 1e-12 and abs(enc_rate[e] - rate[cut_motor[c]]) < 1e-12
            assert np.array_equal(fts[e], ft[model.cut_names.index(c)])
    assert np.array_equal(r.bus_q, plant.q[:7]) and np.array_equal(r.bus_v, plant.v[:6])


def _reference_readings(model, case, ref):
    """The stacked readings of a reference case (its whole q, v, F/T and cut angles)."""
    lay = SensorLayout(model)
    r = lay.empty()
    gather_readings_kernel(lay.arrays, ref[f"c{case}_q"], ref[f"c{case}_v"], ref[f"c{case}_angles"],
                           np.zeros((model.nc, model.nv)), np.ascontiguousarray(ref[f"c{case}_ft"]), r)
    return lay, r


def test_a_core_built_from_its_announced_parameters_alone(model, monkeypatch):
    """The locality test: every joint core built from its SubsystemParameters message alone (the
    serialized bytes, with the model file out of reach) gives the pass outputs and torques of the
    cores built from the whole model before this change (tests/data/recursion_reference.npz:
    commit a84eccc's distributed.JointCore at five fixed states, both laws and a failed C2) to
    1e-12; its pass-1 twists equal the whole model's kinematics."""
    import sprbm_sim.model as sm
    from rclpy.serialization import deserialize_message, serialize_message
    from sprbm_control.allocation import allocate_into, allocation_data
    from sprbm_control.distributed import BusRootCore, JointCore, gains_row
    from sprbm_control.ros.nodes import parameters_message, subsystem_from_message
    from sprbm_interfaces.msg import SubsystemParameters
    ref = dict(np.load(REFERENCE))
    nominal = ss.load_model(scale=5 / 6)
    joints = topology(model).joints
    wire = {j: serialize_message(parameters_message(SubsystemModel.from_model(nominal, j))) for j in joints + ("bus",)}
    cases = []
    for c in range(5):
        lay, r = _reference_readings(model, c, ref)
        twists = ss.body_velocities(model, ref[f"c{c}_q"], ref[f"c{c}_v"])[0]
        cases.append((lay, r, twists))

    def no_model_file(*_a, **_k):
        raise AssertionError("a joint core must not read the model file")
    monkeypatch.setattr(sm, "load_model", no_model_file)
    monkeypatch.setattr(ss, "load_model", no_model_file)
    monkeypatch.setattr(sm, "DEFAULT_MODEL", "/nonexistent/sprbm.yaml")
    subs = {j: subsystem_from_message(deserialize_message(b, SubsystemParameters)) for j, b in wire.items()}
    root = BusRootCore(subs["bus"])
    order = ["1", "11", "21", "31", "12B"]
    worst = 0.0
    for c, (lay, r, twists) in enumerate(cases):
        law, failed = str(ref[f"c{c}_law"]), [f for f in str(ref[f"c{c}_failed"]).split(",") if f]
        cores = {j: JointCore(subs[j], law, gains_row(law, i), failed) for i, j in enumerate(joints)}
        des = ref[f"c{c}_des"]
        x_in = {}
        for j in order:
            s = joints.index(j)
            q, v, ft = lay.slice(r, s)
            core = cores[j]
            core.measure(q, v, des[s])
            core.sense(ft)
            V, V_t = root.twist(r.bus_v) if core.parent is None else x_in[j]
            out = core.inbound(V, V_t)
            for ch, (a, b) in out.items():
                got = np.concatenate([a, b])
                worst = max(worst, np.abs(got - ref[f"c{c}_in_{ch}"]).max())
                body = model.body(subs[ch].parent_body)               # the whole model's kinematics
                assert np.abs(a - twists[body]).max() < 1e-12
            x_in.update(out)
        back = {}
        for j in reversed(order):
            back[j] = cores[j].backward(back)
            o = back[j]
            worst = max(worst, np.abs(np.concatenate([o.I_1.ravel(), o.F0, o.F1]) - ref[f"c{c}_out_{j}"]).max())
        fwd = {"1": root.accelerations(r.bus_v, ref[f"c{c}_u_b"], back["1"])}
        parts = {}
        for j in order:
            msgs, parts[j] = cores[j].forward(*fwd[j])
            for ch, (a0, a1) in msgs.items():
                worst = max(worst, np.abs(np.concatenate([a0, a1]) - ref[f"c{c}_fwd_{ch}"]).max())
            fwd.update(msgs)
        table = np.array([parts[j] for j in joints])
        assert np.abs(table - ref[f"c{c}_parts"]).max() < 1e-12
        u_M = np.zeros(7)
        allocate_into(allocation_data("recursion", nominal, failed), np.zeros((5, 7)), 0, np.zeros(5), table, u_M)
        assert np.abs(u_M - ref[f"c{c}_u_M"]).max() < 1e-12 * max(1.0, np.abs(ref[f"c{c}_u_M"]).max())
        assert np.abs(ref[f"c{c}_u_M"]).max() > 0.1
    assert worst < 1e-12


def test_bad_subsystem_parameters_are_one_line_errors(model):
    from sprbm_control.ros.nodes import parameters_message, subsystem_from_message
    msg = parameters_message(SubsystemModel.from_model(model, "21"))
    msg.mass = msg.mass[:-1]
    with pytest.raises(SubsystemError, match="mass has 3 numbers, expected 4"):
        subsystem_from_message(msg)
    msg = parameters_message(SubsystemModel.from_model(model, "21"))
    msg.child_attach = [9]
    msg.children = ["x"]
    with pytest.raises(SubsystemError, match="child_attach: every entry must be a link"):
        subsystem_from_message(msg)
    msg = parameters_message(SubsystemModel.from_model(model, "11"))
    msg.inertia = [float("nan")] + list(msg.inertia[1:])
    with pytest.raises(SubsystemError, match="J_C: non-finite"):
        subsystem_from_message(msg)
    with pytest.raises(SubsystemError, match="unknown subsystem 'x'"):
        SubsystemModel.from_model(model, "x")


def test_the_cdr_readers_read_what_rclpy_writes():
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sprbm_interfaces.msg import SubsystemSensors
    from sprbm_sim.ros import cdr
    od = Odometry()
    od.header.stamp.sec, od.header.stamp.nanosec = 12, 345_000_000
    od.header.frame_id, od.child_frame_id = "world", "bus_frame_with_a_longer_name"
    p, o, t = od.pose.pose.position, od.pose.pose.orientation, od.twist.twist
    p.x, p.y, p.z, o.w, o.x, o.y, o.z = 0.1, -0.2, 0.3, 0.5, 0.5, -0.5, 0.5
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = 1.5, 2.5, 3.5, -4.5, 5.5, 6.5
    od.pose.covariance = [9.0] * 36
    st, q, v = cdr.odometry(serialize_message(od))
    assert st == (12, 345_000_000)
    assert q.tolist() == [0.1, -0.2, 0.3, 0.5, 0.5, -0.5, 0.5] and v.tolist() == [1.5, 2.5, 3.5, -4.5, 5.5, 6.5]
    m = SubsystemSensors(step=2 ** 40 + 3, subsystem="21", spherical=["S2"], ft_sensors=["C1", "C2"])
    m.header.frame_id = "odd"
    m.joints.name = ["#21", "#22", "#22B", "C1", "C2"]
    m.joints.position, m.joints.velocity = [1.0, 2.0, 3.0, 4.0, 5.0], [-1.0, -2.0, -3.0, -4.0, -5.0]
    m.orientation, m.angular_velocity, m.ft = [1.0, 0.0, 0.0, 0.0], [7.0, 8.0, 9.0], [float(i) for i in range(12)]
    got = cdr.subsystem_sensors(serialize_message(m))
    assert got[:3] == (2 ** 40 + 3, "21", ["#21", "#22", "#22B", "C1", "C2"])
    assert got[3].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0] and got[4].tolist() == [-1.0, -2.0, -3.0, -4.0, -5.0]
    assert got[5] == ["S2"] and got[6].tolist() == [1.0, 0.0, 0.0, 0.0] and got[7].tolist() == [7.0, 8.0, 9.0]
    assert got[8] == ["C1", "C2"] and got[9].tolist() == list(range(12))
    with pytest.raises(cdr.CDRError):
        cdr.subsystem_sensors(serialize_message(m)[:60])
    with pytest.raises(cdr.CDRError):
        cdr.odometry(b"\x00\x01")


def test_a_patched_message_reads_back_in_rclpy_and_is_what_rosbags_writes():
    """cdr.Patched (the simulator's /tf and /joint_states): the written template rewritten with a
    step's stamp and values reads back with those values in rclpy, and is byte for byte what
    rosbags' serializer (another writer, zero padding) writes for the message read back."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage
    from sprbm_bringup.recorder import typestore
    from sprbm_sim.ros import cdr
    store = typestore()
    rng = np.random.default_rng(3)
    names = ["a", "bb", "ccc", "dddd", "e"]               # names of every length mod 4: the paddings
    frames = [("w" + n, n) for n in names]
    values = rng.normal(size=(len(names), 7))
    data = cdr.tf_message(frames).fill(7, 999_999_999, values.ravel())
    back = deserialize_message(data, TFMessage)
    assert [(t.header.frame_id, t.child_frame_id) for t in back.transforms] == frames
    for t, x in zip(back.transforms, values):
        tr, ro = t.transform.translation, t.transform.rotation
        assert [tr.x, tr.y, tr.z, ro.x, ro.y, ro.z, ro.w] == x.tolist()
        assert (t.header.stamp.sec, t.header.stamp.nanosec) == (7, 999_999_999)
    name = "tf2_msgs/msg/TFMessage"
    assert bytes(store.serialize_cdr(store.deserialize_cdr(data, name), name)) == data
    pos, vel = rng.normal(size=5), rng.normal(size=5)
    data = cdr.joint_state(names).fill(3, 4, np.r_[pos, vel])
    back = deserialize_message(data, JointState)
    assert list(back.name) == names and list(back.position) == pos.tolist() and list(back.velocity) == vel.tolist()
    assert len(back.effort) == 0 and (back.header.stamp.sec, back.header.stamp.nanosec) == (3, 4)
    name = "sensor_msgs/msg/JointState"
    assert bytes(store.serialize_cdr(store.deserialize_cdr(data, name), name)) == data
    with pytest.raises(cdr.CDRError, match="alignment"):
        cdr.Patched(data, [4], [8])
