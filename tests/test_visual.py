"""Pictures, animations, markers and MJCF export: the geometry behind the pictures,
files written, and MuJoCo as an independent reader of the export."""

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_sim import drawing, render
from helpers import random_configuration, run_cli
from sprbm_sim.cli import main as cli_main


def test_drawn_joint_points_are_the_kinematics_joint_positions(model, flexion):
    pts = drawing.joint_points(model, flexion)
    R, p, _ = ss.kinematics(model, flexion)
    for i in range(1, model.nb):
        assert np.allclose(pts[model.joint_names[i]], p[i], atol=0)
    assert set(["S1", "S2", "S3", "#12B", "#1"]) <= set(pts)
    # the S centres are where the Bricard's #iB joints are (same point, two joints)
    assert np.allclose(pts["S1"], pts["#12B"])


@pytest.mark.parametrize("state", ["flexion", "max_extension_1", "max_extension_2"])
def test_cut_joint_halves_meet_on_closed_states(model, state):
    q = ss.table2_state(model, state)
    for name, (pa, pb) in drawing.cut_points(model, q).items():
        assert np.linalg.norm(pa - pb) < 1e-9, name
    # and they do not on an open-tree configuration
    q_open = random_configuration(model, np.random.default_rng(0))
    gaps = [np.linalg.norm(pa - pb) for pa, pb in drawing.cut_points(model, q_open).values()]
    assert max(gaps) > 1e-2


def test_links_have_their_lengths(model, ext1):
    for name, a, b, r in drawing.link_cylinders(model, ext1):
        if name != "1":
            assert abs(np.linalg.norm(b - a) - 0.5) < 1e-12 and r == 0.02


def test_show_all_and_animation_files(tmp_path, model, ext1, flexion):
    out = tmp_path / "fig6.png"
    rc, _, err = run_cli(cli_main, ["show", "--all", "--out", str(out)])
    assert rc == 0, err
    assert out.stat().st_size > 30_000
    from PIL import Image
    img = Image.open(out)
    assert img.size[0] > 2 * img.size[1]                 # three panels side by side
    arr = np.asarray(img.convert("L"))
    assert arr.std() > 10                                 # not blank
    Q = np.array([flexion + (ext1 - flexion) * s for s in np.linspace(0, 1, 6)])
    gif = render.animate(model, np.linspace(0, 1, 6), Q, str(tmp_path / "a.gif"), fps=5)
    g = Image.open(gif)
    assert g.n_frames == 6 and (tmp_path / "a.gif").stat().st_size > 10_000
    # drawn by two processes (the report's way), the same frames, and each frame its own state
    render.animate(model, np.linspace(0, 1, 6), Q, str(tmp_path / "b.gif"), fps=5, workers=2)
    h = Image.open(tmp_path / "b.gif")
    frames = []
    for k in range(6):
        g.seek(k)
        h.seek(k)
        a, b = np.asarray(g.convert("RGB")), np.asarray(h.convert("RGB"))
        assert np.array_equal(a, b), k
        frames.append(a)
    assert not np.array_equal(frames[0], frames[5])


@pytest.mark.parametrize("args, words", [
    (["show", "--state", "nope", "--out", "x.png"], "unknown state"),
    (["show", "--state", "flexion", "--out", "/nonexistent/x.png"], "cannot write"),
    (["export", "--mjcf", "/nonexistent/m.xml"], "cannot write"),
    (["export", "--mjcf", "m.xml", "--timestep", "0"], "timestep must be a positive number"),
    (["show", "--state", "flexion", "--config", "/nonexistent.yaml", "--out", "x.png"], "file not found"),
])
def test_bad_input_is_a_one_line_error(tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(cli_main, args)
    assert rc != 0 and words in err and len(err.strip().splitlines()) == 1, err


def test_markers_are_drawn_from_the_same_geometry(model, ext1):
    pytest.importorskip("visualization_msgs")
    from sprbm_sim.ros.markers import marker_array
    from builtin_interfaces.msg import Time
    arr = marker_array(model, ext1, Time())
    links = arr.markers[0]
    assert links.header.frame_id == "world"
    assert len(links.points) == 2 * len(drawing.link_cylinders(model, ext1))
    assert len(arr.markers[2].points) == 3                # C1-C3


def test_the_animation_draws_a_captures_target(model):
    """drawing.target_axis: the target's axis, its length, about its centre along its own z; a
    frame with the target differs from the same frame without it."""
    from sprbm_sim import contact as ct
    target, _ = ct.load_capture(ct.DEFAULT_CAPTURE)
    y = target.state()
    a, b = drawing.target_axis(y, 0.5 * target.length)
    assert np.isclose(np.linalg.norm(b - a), target.length) and np.allclose(0.5 * (a + b), y[:3])
    assert np.allclose((b - a) / target.length, [1.0, 0.0, 0.0], atol=1e-9)       # the file's: along x
    Y = np.array([y, y])
    ext2 = ss.table2_state(model, "max_extension_2")        # where the file places the target, in view
    plain = render._frames(model, np.zeros(2), np.array([ext2, ext2]), [0], 10.0)[0]
    with_target = render._frames(model, np.zeros(2), np.array([ext2, ext2]), [0], 10.0,
                                 target=(Y, target.radius, 0.5 * target.length))[0]
    assert np.abs(np.asarray(plain.convert("L"), dtype=float) - np.asarray(with_target.convert("L"), dtype=float)).max() > 50


def test_markers_show_the_target_and_the_contact_forces(model):
    """A capture scene's markers: the target as a cylinder at its pose and size, a line per
    touching capsule from its contact point along its force."""
    pytest.importorskip("visualization_msgs")
    from sprbm_sim import contact as ct
    from sprbm_sim.api import table2_state
    from sprbm_sim.ros.markers import CONTACT_SCALE, marker_array
    from builtin_interfaces.msg import Time
    target, law = ct.load_capture(ct.DEFAULT_CAPTURE)
    scene = ct.CaptureScene(model, table2_state(model, "max_extension_2"), target, law)
    while scene.n_contacts == 0:
        scene.step(1e-3)
    arr = marker_array(model, scene.plant.q, Time(), scene)
    cyl, lines = arr.markers[4], arr.markers[5]
    p, o = cyl.pose.position, cyl.pose.orientation
    assert np.allclose([p.x, p.y, p.z, o.w, o.x, o.y, o.z], scene.y[:7])
    assert np.allclose([cyl.scale.x, cyl.scale.z], [2 * target.radius, target.length])
    touching = np.flatnonzero(scene.cd.depth > 0)
    assert len(lines.points) == 2 * len(touching) > 0
    j = touching[0]
    a, b = lines.points[0], lines.points[1]
    assert np.allclose([b.x - a.x, b.y - a.y, b.z - a.z], CONTACT_SCALE * scene.cd.force[j])


def test_mjcf_export_against_mujoco(tmp_path, model):
    mujoco = pytest.importorskip("mujoco")
    from sprbm_sim.mjcf import velocity_map
    out = tmp_path / "sprbm.xml"
    rc, _, err = run_cli(cli_main, ["export", "--mjcf", str(out)])
    assert rc == 0, err
    mm = mujoco.MjModel.from_xml_path(str(out))
    d = mujoco.MjData(mm)
    assert (mm.nq, mm.nv, mm.neq) == (29, 25, 6) and np.allclose(mm.opt.gravity, 0)
    rng = np.random.default_rng(21)
    for _ in range(4):
        q = random_configuration(model, rng)
        T, qperm = velocity_map(model, q)
        d.qpos[:] = q[qperm]
        d.eq_active[:] = 0
        mujoco.mj_forward(mm, d)
        M = np.zeros((mm.nv, mm.nv))
        mujoco.mj_fullM(mm, d, M)
        assert np.abs(T.T @ M @ T - ss.mass_matrix(model, q)).max() < 1e-9
    for state in model.states:
        q = ss.table2_state(model, state)
        T, qperm = velocity_map(model, q)
        d.qpos[:] = q[qperm]
        d.eq_active[:] = 1
        mujoco.mj_forward(mm, d)
        assert d.ne == 18 and np.abs(d.efc_pos[:d.ne]).max() < 1e-9


def _mujoco_run(model, xml, q0, v0, run, u_M, bus_wrench):
    """MuJoCo's run of the exported model from (q0, v0) with our inputs of `run`'s steps; the
    largest hinge-angle gap to our run over the steps."""
    mujoco = pytest.importorskip("mujoco")
    from sprbm_sim.mjcf import input_table, velocity_map
    mm = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(mm)
    T, qperm = velocity_map(model, q0)
    d.qpos[:] = q0[qperm]
    d.qvel[:] = T @ v0
    n = len(run.t)
    qfrc, xfrc = input_table(model, mm, run.q, np.tile(u_M, (n, 1)), np.tile(bus_wrench, (n, 1)))
    hinge = [model.q_idx[i] for i in range(model.nb) if model.jtype[i] == 1]
    gap, q = 0.0, np.empty(model.nq)
    for k in range(n - 1):
        d.qfrc_applied[:] = qfrc[k]
        d.xfrc_applied[:] = xfrc[k]
        mujoco.mj_step(mm, d)
        q[qperm] = d.qpos
        gap = max(gap, np.abs(q[hinge] - run.q[k + 1][hinge]).max())
    return gap


@pytest.mark.parametrize("driven", [False, True])
def test_exported_mjcf_runs_with_the_plant_for_one_second(model, driven):
    """The default (stiff) export follows ss.simulate over 1 s at the 1 ms step: to 1e-8 rad
    torque-free; with motor torques and a bus wrench (the cut motors' torque pair held in the
    world frame over a step in MuJoCo, turning with the body in ours) to 1e-6 rad over a 0.37 rad
    motion. MuJoCo's soft default constraints (stiff=False) do not."""
    from sprbm_sim.mjcf import to_mjcf
    q0 = ss.table2_state(model, "max_extension_1")
    v0 = ss.Plant(model, q0, 0.01 * np.random.default_rng(3).standard_normal(11)).v.copy()
    u = 0.02 * np.random.default_rng(4).standard_normal(7) if driven else np.zeros(7)
    w = np.array([0.01, -0.02, 0.01, 0.003, 0.002, -0.001]) if driven else np.zeros(6)
    run = ss.simulate(model, q0, v0, 1.0, dt=1e-3, motor_torques=u, bus_wrench=w)
    hinge = [model.q_idx[i] for i in range(model.nb) if model.jtype[i] == 1]
    assert np.abs(run.q[-1][hinge] - q0[hinge]).max() > (0.3 if driven else 0.03)      # it moves
    tol = 1e-6 if driven else 1e-8
    assert _mujoco_run(model, to_mjcf(model, 1e-3), q0, v0, run, u, w) < tol
    assert _mujoco_run(model, to_mjcf(model, 1e-3, stiff=False), q0, v0, run, u, w) > 10 * tol
