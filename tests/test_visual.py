"""Pictures, animations, markers and MJCF export: the geometry behind the pictures,
files written, and MuJoCo as an independent reader of the export."""
import subprocess
import sys

import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_sim import drawing, render
from helpers import random_configuration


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
    r = subprocess.run([sys.executable, "-m", "sprbm_sim.cli", "show", "--all", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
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


@pytest.mark.parametrize("args, words", [
    (["show", "--state", "nope", "--out", "x.png"], "unknown state"),
    (["show", "--state", "flexion", "--out", "/nonexistent/x.png"], "cannot write"),
    (["export", "--mjcf", "/nonexistent/m.xml"], "cannot write"),
    (["show", "--state", "flexion", "--config", "/nonexistent.yaml", "--out", "x.png"], "file not found"),
])
def test_bad_input_is_a_one_line_error(tmp_path, args, words):
    r = subprocess.run([sys.executable, "-m", "sprbm_sim.cli"] + args, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode != 0 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_markers_are_drawn_from_the_same_geometry(model, ext1):
    pytest.importorskip("visualization_msgs")
    from sprbm_sim.markers import marker_array
    from builtin_interfaces.msg import Time
    arr = marker_array(model, ext1, Time())
    links = arr.markers[0]
    assert links.header.frame_id == "world"
    assert len(links.points) == 2 * len(drawing.link_cylinders(model, ext1))
    assert len(arr.markers[2].points) == 3                # C1-C3


def test_mjcf_export_against_mujoco(tmp_path, model):
    mujoco = pytest.importorskip("mujoco")
    from sprbm_sim.mjcf import velocity_map
    out = tmp_path / "sprbm.xml"
    r = subprocess.run([sys.executable, "-m", "sprbm_sim.cli", "export", "--mjcf", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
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
