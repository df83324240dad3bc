"""The model file: defaults, scale, and a clear error for each kind of bad input."""
import copy
import subprocess
import sys

import numpy as np
import pytest
import yaml

import sprbm_sim as ss


def _raw():
    with open(ss.DEFAULT_MODEL) as fh:
        return yaml.safe_load(fh)


def _write(tmp_path, raw, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw))
    return p


def test_default_model_matches_table_1(model):
    assert model.body_names == ("b", "1", "11", "21", "31", "12", "22", "32", "12A", "22A", "32A", "12B", "22B", "32B")
    assert (model.nb, model.nq, model.nv, model.nc) == (14, 29, 25, 3)
    assert model.mass[0] == 12.5 and model.mass[1] == 1.2 and np.all(model.mass[2:] == 0.6)
    assert np.allclose(np.diag(model.J_C[0]), [1.2, 1.2, 0.8])
    assert sorted(np.diag(model.J_C[1])) == sorted([0.025, 0.045, 0.025])
    assert sorted(np.diag(model.J_C[5])) == sorted([0.017, 0.017, 0.0003])
    assert model.motors == ("1", "11", "21", "31", "C1", "C2", "C3")
    assert list(model.independent_v) == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 22]
    assert len(model.dependent_v) == 14


def test_scale_multiplies_every_mass_and_inertia(model):
    m56 = ss.load_model(scale=5 / 6)
    assert np.allclose(m56.mass, model.mass * 5 / 6)
    assert np.allclose(m56.J_C, model.J_C * 5 / 6)
    q = ss.table2_state(model, "flexion")
    assert np.allclose(ss.mass_matrix(m56, q), ss.mass_matrix(model, q) * 5 / 6)


@pytest.mark.parametrize("mutate, key, words", [
    (lambda r: r["bodies"][3].pop("mass"), "bodies[21].mass", "missing"),
    (lambda r: r["bodies"][2].__setitem__("com", [0.25, 0]), "bodies[11].com", "expected 3 numbers"),
    (lambda r: r["bodies"][4].__setitem__("com", [0.25, float("nan"), 0]), "bodies[31].com", "non-finite"),
    (lambda r: r["bodies"][5].__setitem__("inertia", [0.017, -0.017, 0.0003]), "bodies[12].inertia", "positive definite"),
    (lambda r: r["bodies"][5].__setitem__("parent", "99"), "bodies[12].parent", "unknown parent"),
    (lambda r: r["bodies"][2].__setitem__("parent", "12"), "bodies[11].parent", "cycle"),
    (lambda r: r["bodies"][6].__setitem__("parent", "22"), "bodies[22].parent", "cycle"),
    (lambda r: r["cut_joints"][1].__setitem__("body_b", "42A"), "cut_joints[C2].body_b", "unknown body"),
    (lambda r: r["bodies"][7]["joint"].__setitem__("type", "prismatic"), "bodies[32].joint.type", "unknown joint type"),
    (lambda r: r["bodies"][1]["joint"].__setitem__("axis", [0, 0, 0]), "bodies[1].joint.axis", "zero axis"),
    (lambda r: r.__setitem__("motors", ["1", "C9"]), "motors", "unknown joint"),
])
def test_bad_model_gives_clear_error(tmp_path, mutate, key, words):
    raw = copy.deepcopy(_raw())
    mutate(raw)
    path = _write(tmp_path, raw)
    with pytest.raises(ss.ModelError) as exc:
        ss.load_model(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and words in msg, msg


def test_unreadable_and_non_yaml_files(tmp_path):
    with pytest.raises(ss.ModelError, match="file not found"):
        ss.load_model(tmp_path / "nope.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("bodies: [\n")
    with pytest.raises(ss.ModelError, match="not valid YAML"):
        ss.load_model(p)
    with pytest.raises(ss.ModelError, match="scale"):
        ss.load_model(scale=-1)


def test_cli_reports_one_line_error_and_nonzero_exit(tmp_path):
    raw = copy.deepcopy(_raw())
    raw["bodies"][5]["inertia"] = [1, 1, -1]
    path = _write(tmp_path, raw)
    r = subprocess.run([sys.executable, "-m", "sprbm_sim.cli", "check", "--config", str(path)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr and "bodies[12].inertia" in lines[0]
    ok = subprocess.run([sys.executable, "-m", "sprbm_sim.cli", "check"], capture_output=True, text=True)
    assert ok.returncode == 0 and "ok" in ok.stdout
