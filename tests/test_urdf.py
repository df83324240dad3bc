"""The URDF export (sprbm_sim.urdf; docs/model.md, "URDF export") read by Pinocchio's URDF parser
(urdfdom), an independent reader: the same bodies, poses and mass properties as our model."""
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

import sprbm_sim as ss
from sprbm_sim import api
from sprbm_sim.cli import main as sim_cli
from sprbm_sim.urdf import CUT_NAMESPACE, TreeState, to_urdf

STATES = ("flexion", "max_extension_1", "max_extension_2")


@pytest.fixture(scope="module")
def model():
    return ss.load_model()


@pytest.fixture(scope="module")
def pin_model(model):
    return pin.buildModelFromXML(to_urdf(model), pin.JointModelFreeFlyer())


def _pin_q(model, pm, q):
    """Pinocchio's configuration for ours: the bus pose on its free flyer (quaternion x y z w),
    each URDF joint's angle from TreeState.positions (continuous joints: cos, sin)."""
    x = pin.neutral(pm)
    root = pm.joints[pm.getJointId("root_joint")]
    x[root.idx_q:root.idx_q + 3] = q[:3]
    x[root.idx_q + 3:root.idx_q + 7] = np.r_[q[4:7], q[3]]
    tree = TreeState(model)
    for name, angle in zip(tree.names, tree.positions(q)):
        j = pm.joints[pm.getJointId(name)]
        assert j.nq == 2, name                       # continuous: (cos, sin)
        x[j.idx_q:j.idx_q + 2] = np.cos(angle), np.sin(angle)
    return x


def _state(model, name):
    # a bus pose off the identity, so that the free flyer's mapping counts
    return api.table2_state(model, name, bus_position=(0.3, -0.2, 0.1),
                            bus_quaternion=tuple(np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])))


def test_every_body_has_our_mass_centre_of_mass_and_inertia(model, pin_model):
    pm = pin_model
    for i, name in enumerate(model.body_names):
        f = pm.frames[pm.getFrameId(name)]
        inertia = pm.inertias[f.parentJoint]        # the body's joint carries it (massless links around)
        assert inertia.mass == pytest.approx(model.mass[i], abs=1e-14), name
        assert np.abs(f.placement.translation).max() < 1e-15 and np.allclose(f.placement.rotation, np.eye(3))
        assert np.abs(inertia.lever - model.com[i]).max() < 1e-15, name
        assert np.abs(inertia.inertia - model.J_C[i]).max() < 1e-15, name
    assert pin.computeTotalMass(pm) == pytest.approx(float(np.sum(model.mass)), abs=1e-12)


@pytest.mark.parametrize("state", STATES)
def test_every_body_pose_and_the_mass_properties_agree_at_the_table2_states(model, pin_model, state):
    pm = pin_model
    pd = pm.createData()
    q = _state(model, state)
    x = _pin_q(model, pm, q)
    pin.forwardKinematics(pm, pd, x)
    pin.updateFramePlacements(pm, pd)
    R, p, _ = api.kinematics(model, q)
    for i, name in enumerate(model.body_names):
        M = pd.oMf[pm.getFrameId(name)]
        assert np.abs(M.rotation - R[i]).max() < 1e-12, name
        assert np.abs(M.translation - p[i]).max() < 1e-12, name
    mass, com, J = api.mass_properties(model, q)
    pin.ccrba(pm, pd, x, np.zeros(pm.nv))
    assert abs(pin.computeTotalMass(pm) - mass) < 1e-10
    assert np.abs(pd.com[0] - com).max() < 1e-10
    assert np.abs(pd.Ig.inertia - J).max() < 1e-10
    # the cut frames: both sides of each closed cut at one point, their axes along one line
    for c, cn in enumerate(model.cut_names):
        a, b = pd.oMf[pm.getFrameId(f"{cn}_a")], pd.oMf[pm.getFrameId(f"{cn}_b")]
        assert np.abs(a.translation - b.translation).max() < 1e-9, cn
        axis = model.cut_axis[c]
        assert np.abs(a.rotation @ axis - b.rotation @ axis).max() < 1e-9, cn


def test_the_tree_is_a_tree_and_the_cut_joints_are_named_in_it(model):
    root = ET.fromstring(to_urdf(model))
    parents = {}
    for j in root.findall("joint"):
        child = j.find("child").get("link")
        assert child not in parents, f"{child} has two parents"
        parents[child] = j.find("parent").get("link")
    links = {x.get("name") for x in root.findall("link")}
    assert set(model.body_names) <= links and set(parents) == links - {model.body_names[0]}
    cuts = root.findall(f"{{{CUT_NAMESPACE}}}cut_joint")
    assert [c.get("name") for c in cuts] == list(model.cut_names)
    for c, el in enumerate(cuts):
        assert (el.get("link_a"), el.get("link_b")) == (model.body_names[model.cut_a[c]], model.body_names[model.cut_b[c]])
    # one JointState name per URDF joint that moves
    moving = [j.get("name") for j in root.findall("joint") if j.get("type") == "continuous"]
    assert sorted(moving) == sorted(TreeState(model).names)


def test_export_writes_the_urdf_and_refuses_two_forms(tmp_path, capsys):
    out = tmp_path / "sprbm.urdf"
    assert sim_cli(["export", "--urdf", str(out)]) == 0
    assert out.read_text() == to_urdf(ss.load_model())
    with pytest.raises(SystemExit):
        sim_cli(["export", "--urdf", str(out), "--mjcf", str(tmp_path / "x.xml")])
    assert sim_cli(["export", "--urdf", str(tmp_path / "no" / "such" / "dir.urdf")]) != 0


def test_the_tf_transforms_compose_to_our_body_poses_and_the_joint_rates_to_our_speeds(model):
    from sprbm_sim.spatial import quat_to_rot
    from sprbm_sim.urdf import static_transforms
    q = _state(model, "max_extension_1")
    pose = {"world": (np.eye(3), np.zeros(3))}
    tree = TreeState(model)
    moving = [(parent, child, t, quat) for (parent, child), t, quat in zip(tree.frames, *tree.transforms(q))]
    for parent, child, t, quat in moving + static_transforms(model):
        R0, p0 = pose[parent]                       # every parent comes before its children
        pose[child] = (R0 @ quat_to_rot(quat), p0 + R0 @ t)
    R, p, _ = api.kinematics(model, q)
    for i, name in enumerate(model.body_names):
        assert np.abs(pose[name][0] - R[i]).max() < 1e-12 and np.abs(pose[name][1] - p[i]).max() < 1e-12, name
    # the joint rates: a small step along (q, v) moves the positions by their velocities
    from sprbm_sim.kinematics import integrate_config
    v = api.velocity_from_independent(model, q, np.linspace(0.1, -0.2, len(model.independent_v)))
    h = 1e-6
    q2 = np.empty_like(q)
    integrate_config(model.kd, q, h * v, q2)
    rates = (tree.positions(q2) - tree.positions(q)) / h
    assert np.abs(rates - tree.velocities(q, v)).max() < 1e-5


def test_the_rviz_config_and_the_foxglove_layout_show_topics_the_graph_publishes(model):
    """Both files parse, and every topic they subscribe to is one the graph has (a renamed topic
    fails here); the RViz view's fixed frame is the TF tree's root."""
    import json
    import os
    import re
    import yaml
    from sprbm_sim.ros import topics as T
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src", "sprbm_bringup", "config")
    known = {T.resolve(t) for t, _ in T.all_topics(model)}      # as a graph in the root namespace has them
    rviz = yaml.safe_load(open(os.path.join(here, "sprbm.rviz")))
    manager = rviz["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    topics = [d[k]["Value"] for d in manager["Displays"] for k in ("Topic", "Description Topic") if k in d]
    assert T.resolve(T.ROBOT_DESCRIPTION) in topics and set(topics) <= known, topics
    fox = json.load(open(os.path.join(here, "sprbm.foxglove.json")))
    used = set(re.findall(r'"(/[a-z_/]+)[".]', json.dumps(fox)))
    assert T.resolve(T.JOINT_STATES) in used and used <= known, used - known
