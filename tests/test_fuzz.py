"""Property-based fuzzing of the two inputs a user writes: the model file and the experiment's
command line (Hypothesis, 200 cases each). Bad input must give a one-line error that names
what is wrong and a non-zero exit status, never a traceback."""
import copy
import os

import yaml

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402  (requirements.txt)

from helpers import run_cli  # noqa: E402
from sprbm_sim.model import DEFAULT_MODEL  # noqa: E402

with open(DEFAULT_MODEL) as fh:
    RAW = yaml.safe_load(fh)


def _paths(node, path=()):
    """Every key path of the model file (through dicts and lists)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield path + (k,)
            yield from _paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, path + (i,))


PATHS = sorted(set(_paths(RAW)), key=str)
JUNK = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                 st.text(max_size=4), st.lists(st.floats(-2, 2), max_size=4), st.just({}), st.just([[]]))


def _mutated(path, value, delete):
    raw = copy.deepcopy(RAW)
    node = raw
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return raw


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(path=st.sampled_from(PATHS), value=JUNK, delete=st.booleans())
def test_a_damaged_model_file_is_a_one_line_error_naming_the_key(tmp_path, path, value, delete):
    from sprbm_sim.cli import main
    raw = _mutated(path, value, delete)
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(raw))
    rc, _, err = run_cli(main, ["check", "--config", str(f)])
    if rc == 0:
        return                                  # the value happened to be a valid one
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    # "<file>: <key>: what is wrong", the key a place in the file: the damaged one, or the one
    # that a damage breaks (cut_joints removed: "motors: unknown joint 'C1'")
    where = err.split(f"{f}: ", 1)[1].split(":", 1)[0]
    assert where.split(".")[0].split("[")[0] in set(RAW), (path, err)


OPTIONS = {
    "paper": {"--dt": "float>0", "--duration": "float>0", "--mass-ratio": "float>0", "--stages": "stages",
              "--controller": "controller", "--failed-motors": "motors", "--config": "file"},
    "montecarlo": {"--runs": "int>0", "--workers": "int>0", "--low": "float>0", "--high": "float>0",
                   "--body-scatter": "frac", "--com-offset": "float>=0", "--initial-offset": "float>=0",
                   "--ft-noise": "float>=0", "--encoder-noise": "float>=0", "--dt": "float>0",
                   "--duration": "float>0", "--controller": "controller", "--stages": "stages", "--config": "file"},
}
BAD = {
    "float>0": st.sampled_from(["0", "-1", "nan", "inf", "-inf", "x", "", "1e999"]),
    "float>=0": st.sampled_from(["-1e-9", "-3", "nan", "inf", "abc", ""]),
    "frac": st.sampled_from(["-0.1", "1.0", "1.5", "nan", "inf", "q"]),
    "int>0": st.sampled_from(["0", "-2", "1.5", "x", ""]),
    "stages": st.sampled_from(["", "0", "2,3", "1,1", "2,1", "a", "1,,2", "-1"]),
    "controller": st.text(alphabet="abcxyz-_!", min_size=1, max_size=6).filter(lambda s: not s.startswith("-")),
    "motors": st.sampled_from(["X9", "C1,C1", "1,11,21,31,C1,C2,C3", ",,", "c2"]),
    "file": st.sampled_from(["/nonexistent.yaml", "/etc", "/dev/null"]),
}


@st.composite
def bad_command(draw):
    cmd = draw(st.sampled_from(sorted(OPTIONS)))
    opt = draw(st.sampled_from(sorted(OPTIONS[cmd])))
    return cmd, opt, draw(BAD[OPTIONS[cmd][opt]])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=bad_command())
def test_a_bad_experiment_option_is_a_one_line_error(tmp_path, case):
    from sprbm_bringup.experiment import main
    cmd, opt, value = case
    out = tmp_path / f"out-{abs(hash(case))}"
    rc, _, err = run_cli(main, [cmd, "--out", str(out), f"{opt}={value}"])
    assert rc not in (0, None), (case, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, (case, err)
    assert opt.lstrip("-").split("-")[0] in lines[0] or value in lines[0] or "controller" in lines[0], (case, err)
    assert not os.path.exists(out / "report.md")
