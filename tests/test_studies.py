"""Studies on Dask distributed (docs/studies.md): specs checked before any work, the same table on
1 worker or 2, after an interruption and a resume, after a worker killed mid-sweep, and across two
network namespaces; failures as rows; the report from the dataset alone; gains files; tuning."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from helpers import namespaces_unavailable
from sprbm_bringup.study.spec import SpecError, load_spec
from sprbm_bringup.study.sweep import read_rows

EXP = [sys.executable, "-m", "sprbm_bringup.experiment"]
TIMING = ("wall_time_s", "worker", "finished_unix", "controller_step_us")

SMALL = dict(name="small", controllers=["rft", "cft"], seed=5, runs=2, scenario=dict(duration=0.05),
             axes=dict(dt=[5e-4, 1e-3], mass_ratio="uniform(0.5, 1.5)"))


def _write(tmp_path, doc, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return str(p)


def _sweep(spec, out, *extra, timeout=600):
    r = subprocess.run(EXP + ["sweep", spec, "--out", str(out), *extra], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def _table(folder):
    """The rows without the fields that depend on the machine's timing (NaN as a word, so that
    equal rows compare equal)."""
    nan = lambda v: "NaN" if isinstance(v, float) and v != v else v
    return [{k: nan(v) for k, v in r.items() if k not in TIMING} for r in read_rows(str(folder))]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small sweep on one Dask worker: (spec path, dataset folder)."""
    d = tmp_path_factory.mktemp("ref")
    spec = _write(d, SMALL)
    _sweep(spec, d / "one", "--workers", "1", "--no-report")
    return spec, d / "one"


# -- specs ----------------------------------------------------------------------------------

@pytest.mark.parametrize("change, words", [
    (dict(axes=dict(speed=[1, 2])), "axes.speed: unknown axis"),
    (dict(axes=dict(mass_ratio="gauss(0, 1)")), "axes.mass_ratio: unknown distribution 'gauss'"),
    (dict(axes=dict(mass_ratio="uniform(1.5, 0.5)")), "axes.mass_ratio: uniform(low, high) needs low < high"),
    (dict(axes=dict(mass_ratio="uniform(-1, 2)")), "axes.mass_ratio: expected a positive number"),
    (dict(axes=dict(dt=[])), "axes.dt: an empty grid"),
    (dict(axes=dict(dt=[1e-3, -1e-3])), "axes.dt[1]: expected a positive number"),
    (dict(axes=dict(failed_motors=["", "C9"])), "axes.failed_motors[1]: unknown motor 'C9'"),
    (dict(axes=dict(K_P=[10, 20])), "axes.K_P: gain K_P: controller 'rft' has no such gain"),
    (dict(controllers=["rft", "nope"]), "controllers: unknown controller 'nope'"),
    (dict(runs=0), "runs: expected a positive integer"),
    (dict(repeat=3), "unknown key 'repeat'"),
    (dict(scenario=dict(stages=[2])), "scenario.stages: expected [1], [1, 2], [1, 2, 3]"),
])
def test_a_bad_spec_is_one_line_naming_the_key_before_any_work(tmp_path, capsys, change, words):
    """sprbm-experiment sweep (its main, in this process): exit status 2, one line on stderr that
    names the key, no output folder."""
    from sprbm_bringup.experiment import main
    spec = _write(tmp_path, {**SMALL, **change})
    assert main(["sweep", spec, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()                  # nothing started


def test_a_run_is_a_pure_function_of_the_spec_and_its_key():
    spec = load_spec(SMALL)
    assert spec.n_points == 2 and spec.n_runs == 8
    p, d = spec.parameters(("rft", 1, 0))
    assert p["dt"] == 1e-3 and 0.5 <= p["mass_ratio"] <= 1.5
    assert spec.parameters(("cft", 1, 0)) == (p, d)                 # every controller meets the same draws
    assert spec.parameters(("rft", 1, 1))[0]["mass_ratio"] != p["mass_ratio"]
    assert load_spec(dict(SMALL)).parameters(("rft", 1, 0)) == (p, d)
    assert load_spec(dict(SMALL, seed=6)).parameters(("rft", 1, 0))[0]["mass_ratio"] != p["mass_ratio"]
    with pytest.raises(KeyError):
        spec.parameters(("rft", 2, 0))
    with pytest.raises(SpecError, match="axes.dt"):
        load_spec(dict(SMALL, axes=dict(dt="loguniform(0, 1)")))


# -- the same table -------------------------------------------------------------------------

def test_same_seed_same_table_on_one_worker_and_two(reference, tmp_path):
    spec, one = reference
    _sweep(spec, tmp_path / "two", "--workers", "2", "--no-report")
    a, b = _table(one), _table(tmp_path / "two")
    assert len(a) == 8 and [r["key"] for r in a] == [r["key"] for r in b]
    assert a == b
    assert len({r["worker"] for r in read_rows(str(tmp_path / "two"))}) == 2
    assert all(np.isfinite(r["tracking_angle_err"]) and not r["diverged"] for r in a)


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_runs_and_resumes_to_the_same_table(tmp_path):
    """Ctrl-C (SIGINT) mid-sweep: exit status 130, a resumable dataset with the finished runs;
    --resume completes it to the table of an uninterrupted sweep."""
    doc = dict(SMALL, runs=12, scenario=dict(duration=1.5, dt=1e-4), axes=dict(mass_ratio="uniform(0.5, 1.5)"))
    spec = _write(tmp_path, doc)
    out = tmp_path / "cut"
    # runs of ~1 s, a part written every 0.2 s: the interruption comes after the first part, with
    # ~10 s of runs still to go (the workers' start-up, which can take longer than all the runs
    # of a shorter sweep, comes before the first part)
    p = subprocess.Popen(EXP + ["sweep", spec, "--out", str(out), "--workers", "2", "--no-report",
                                "--flush-seconds", "0.2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not list((out / "runs").glob("part-*.parquet")) and time.monotonic() - t0 < 240:
            assert p.poll() is None, p.communicate()
            time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        so, se = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, so + se
    assert "--resume" in se and "Traceback" not in se, se
    kept = read_rows(str(out))
    assert 0 < len(kept) < 24, len(kept)
    r = _sweep(spec, out, "--workers", "2", "--resume", "--no-report")
    assert f"{len(kept)} done already, {24 - len(kept)} to go" in r.stdout
    _sweep(spec, tmp_path / "whole", "--workers", "2", "--no-report")
    assert _table(out) == _table(tmp_path / "whole")


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_and_repeats_no_row(reference, tmp_path):
    """SIGKILL of one LocalCluster worker process while it runs: its runs are done elsewhere (its
    nanny starts it again), every key once, the table the one-worker sweep's."""
    import psutil
    spec, one = reference
    doc = yaml.safe_load(open(spec))
    doc["scenario"]["duration"] = 0.4                       # runs long enough to be caught running
    spec2 = _write(tmp_path, doc)
    out = tmp_path / "killed"
    p = subprocess.Popen(EXP + ["sweep", spec2, "--out", str(out), "--workers", "2", "--no-report"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    import threading
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(p.stdout.readline, "")), daemon=True)
    reader.start()
    killed = None
    try:
        t0 = time.monotonic()
        while not any("dask: LocalCluster" in x for x in lines) and time.monotonic() - t0 < 120:
            assert p.poll() is None, p.stderr.read()
            time.sleep(0.1)
        while killed is None and time.monotonic() - t0 < 240:
            assert p.poll() is None, p.stderr.read()
            # a worker process (the nannies run in the client's process and start one each) busy
            # with its first run (loading the kernels): the only busy descendants
            for w in psutil.Process(p.pid).children(recursive=True):
                try:
                    busy = w.cpu_percent(interval=0.1) > 50
                except psutil.NoSuchProcess:
                    continue
                if busy:
                    killed = w.pid
                    os.kill(w.pid, signal.SIGKILL)
                    break
            time.sleep(0.2)
        se = p.communicate(timeout=400)[1]
        reader.join(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert killed is not None
    assert p.returncode == 0, "".join(lines) + se
    rows = read_rows(str(out))
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)) == 8
    ref = subprocess.run(EXP + ["sweep", spec2, "--out", str(tmp_path / "ref"), "--workers", "1", "--no-report",
                                "--engine", "processes"], capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr
    assert _table(out) == _table(tmp_path / "ref")           # the processes engine: the same rows too


def test_a_run_that_diverges_or_raises_is_a_row(tmp_path):
    doc = dict(name="bad", controllers=["dft-paper", "rft"], seed=1, runs=1, scenario=dict(duration=0.3),
               axes=dict(failed_motors=["", "1"]))
    spec = _write(tmp_path, doc)
    _sweep(spec, tmp_path / "o", "--workers", "1", "--engine", "processes", "--keep-series")
    rows = {r["key"]: r for r in read_rows(str(tmp_path / "o"))}
    assert len(rows) == 4
    for key, r in rows.items():                              # --keep-series: a run's arrays, when it ran
        path = tmp_path / "o" / "series" / (key.replace("/", "_") + ".npz")
        assert path.exists() == (r["steps"] > 0), key
        if r["steps"]:
            assert np.load(path)["u_M"].shape == (r["steps"], 7)
    div = rows["dft-paper/0/0"]                              # the printed DFT diverges at 1 kHz
    assert div["diverged"] and 0 < div["diverged_at"] < 0.3 and div["steps"] > 0 and div["failure"]
    assert not rows["rft/0/0"]["diverged"] and rows["rft/0/0"]["failure"] == ""
    # motor 1 failed leaves joint #1 unactuated: rft's constructor raises, the printed DFT's
    # allocation fails at its first step
    bad = rows["rft/1/0"]
    assert bad["steps"] == 0 and "ValueError" in bad["failure"] and "unactuated" in bad["failure"]
    assert np.isnan(bad["tracking_angle_err"]) and bad["diverged"]
    assert rows["dft-paper/1/0"]["diverged_at"] == 0.0 and "allocation" in rows["dft-paper/1/0"]["failure"]
    text = (tmp_path / "o" / "report" / "report.md").read_text()
    assert "Runs that could not be made (1)" in text and "rft/1/0" in text


# -- the report -----------------------------------------------------------------------------

def test_boundary_edges_separate_diverged_cells():
    from sprbm_bringup.study.report import boundary_edges
    frac = np.array([[0.0, 0.0, 1.0],
                     [0.0, 1.0, 1.0]])
    edges = sorted(boundary_edges(frac))
    assert edges == sorted([((1.5, -0.5), (1.5, 0.5)),       # row 0: between x = 1 and x = 2
                            ((0.5, 0.5), (0.5, 1.5)),        # row 1: between x = 0 and x = 1
                            ((0.5, 0.5), (1.5, 0.5))])       # x = 1: between y = 0 and y = 1


def test_sweep_report_rebuilds_a_heat_map_from_the_dataset_alone(tmp_path):
    doc = dict(name="map", controllers=["rft", "dft-paper"], seed=0, runs=1, scenario=dict(duration=0.15),
               axes=dict(dt=[2e-4, 1e-3], mass_ratio=[0.8, 1.2]))
    spec = _write(tmp_path, doc)
    _sweep(spec, tmp_path / "o", "--workers", "1", "--engine", "processes", "--no-report")
    assert not (tmp_path / "o" / "report").exists()
    os.remove(spec)                                          # the dataset alone
    r = subprocess.run(EXP + ["sweep-report", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = tmp_path / "o" / "report"
    assert (rep / "heatmap_dt_mass_ratio.png").stat().st_size > 10_000
    text = (rep / "report.md").read_text()
    assert "## dt x mass_ratio" in text
    # rft tracks at both periods; the printed DFT diverges at 1 kHz and at 0.2 ms runs out of
    # bounds (its torques pass 1 N m in the first steps): it tracks nowhere
    assert "| 0.8 | 0.0002, 0.001 | none |" in text and "| 1.2 | 0.0002, 0.001 | none |" in text, text
    assert "| `rft` | 4 | 4 | 0 | 0 |" in text and "| `dft-paper` | 4 | 0 | 2 | 0 |" in text, text  # runs, track, diverged, failed
    r = subprocess.run(EXP + ["sweep-report", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no spec.yaml" in r.stderr


# -- gains ------------------------------------------------------------------------------------

def test_gains_files_reach_the_controller_and_bad_ones_name_the_key(tmp_path, model):
    from sprbm_bringup.runner import run
    from sprbm_control.gains import GainsError, dump_gains, effective, load_gains
    from sprbm_control.registry import controller_class
    from sprbm_sim.scenario import Scenario
    sc = Scenario(duration=0.3)
    own = effective(controller_class("rft"), {})
    assert own["nu"] == 0.8 and list(own["K_z1"]) == [1.2, 1, 1, 1, 1]
    dump_gains(own, tmp_path / "own.yaml", controller="rft")
    values, made_for = load_gains(tmp_path / "own.yaml")
    assert made_for == "rft"
    base, same = run("rft", sc, model), run("rft", sc, model, gains=values)
    assert np.array_equal(base.u_M, same.u_M)                 # the file's gains are the controller's own
    stiff = run("rft", sc, model, gains=dict(values, K_a1=np.full(5, 40.0)))
    assert np.abs(stiff.u_M - base.u_M).max() > 1e-4
    for text, words in (("K_a1: [1, 2]", "gain K_a1: expected a number or a list of 5"),
                        ("nu: 1.5", "gain nu: expected one number in (0, 1)"),
                        ("K_q: 3", "unknown gain 'K_q'"), ("[1, 2]", "expected a mapping")):
        (tmp_path / "bad.yaml").write_text(text)
        with pytest.raises(GainsError, match=r"bad\.yaml: .*" + words.split(":")[0]):
            load_gains(tmp_path / "bad.yaml")
    r = subprocess.run(EXP + ["paper", "--out", str(tmp_path / "p"), "--controller", "cft", "--quick", "--no-figures",
                              "--duration", "0.05", "--gains", str(tmp_path / "own.yaml")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "holds gains for 'rft'" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_graph_runs_a_gains_file(tmp_path, ros_domain, model):
    """start_graph.sh --gains: the joint processes run the file's gains; the torques are the
    offline run's with the same gains (and not the default gains' run)."""
    from sprbm_bringup.bag_report import read_bag
    from sprbm_bringup.runner import run
    from sprbm_control.gains import dump_gains
    from sprbm_sim.ros import topics as T
    from sprbm_sim.scenario import Scenario
    g = dict(K_a1=30.0, K_a2=5.0, nu=0.7)
    dump_gains(g, tmp_path / "g.yaml", controller="rft")
    script = os.path.join(os.path.dirname(__file__), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")
    r = subprocess.run(["bash", script, "--composed", "--duration", "0.1", "--gains", str(tmp_path / "g.yaml"),
                        "--bag", str(tmp_path / "bag"), "--log-dir", str(tmp_path / "logs")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    u = np.array([m.torque for m in read_bag(str(tmp_path / "bag"))[T.MOTOR_TORQUES]])
    sc = Scenario(duration=0.1)
    tuned = run("rft", sc, model, gains={k: np.full(5, v) if k != "nu" else v for k, v in g.items()})
    assert np.abs(u - tuned.u_M[:len(u)]).max() < 1e-9
    assert np.abs(u - run("rft", sc, model).u_M[:len(u)]).max() > 1e-6
    (tmp_path / "pd.yaml").write_text("K_P: 10\n")
    r = subprocess.run(["bash", script, "--composed", "--duration", "0.05", "--gains", str(tmp_path / "pd.yaml"),
                        "--log-dir", str(tmp_path / "logs2")], capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "gain K_P: controller 'rft' has no such gain" in r.stdout + r.stderr


def test_tune_writes_gains_that_the_experiment_accepts(tmp_path):
    out = tmp_path / "t"
    r = subprocess.run(EXP + ["tune", "--controller", "rft", "--out", str(out), "--trials", "3", "--batch", "2",
                              "--validate", "2", "--duration", "0.2", "--workers", "1", "--engine", "processes"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("tune: trial ") == 3
    from sprbm_control.gains import load_gains
    values, made_for = load_gains(out / "best_gains.yaml")
    assert made_for == "rft" and set(values) == {"K_a1", "K_a2", "nu", "K_z1"}
    text = (out / "report.md").read_text()
    assert "| K_a1 | 15 |" in text and "Held-out batch (2 runs, seed 1)" in text
    import optuna
    st = optuna.load_study(study_name="tune", storage=f"sqlite:///{out / 'optuna.db'}")
    assert st.trials[0].params["K_a1"] == 15.0 and len(st.trials) == 3      # trial 0: Section V's gains
    assert st.best_value <= st.trials[0].value
    r = subprocess.run(EXP + ["paper", "--out", str(tmp_path / "p"), "--controller", "rft", "--quick", "--no-figures",
                              "--duration", "0.05", "--gains", str(out / "best_gains.yaml")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(EXP + ["tune", "--controller", "rft", "--out", str(out), "--trials", "3"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--resume" in r.stderr


# -- across machines --------------------------------------------------------------------------

@pytest.mark.slow
def test_a_sweep_through_a_scheduler_in_another_namespace(reference, tmp_path):
    """A scheduler in one network namespace, a worker in another (a veth pair, 10.214.0.1-2), the
    sweep's client beside the scheduler: the table is the local one's; all removed afterwards."""
    why = namespaces_unavailable()
    if why:
        pytest.skip(why)
    spec, one = reference
    tag = f"{os.getpid() % 10000}"
    a, b = f"sprbm-dask-a{tag}", f"sprbm-dask-b{tag}"
    procs = []
    bindir = os.path.dirname(sys.executable)
    env = dict(os.environ)

    def sh(*cmd):
        r = subprocess.run(list(cmd), capture_output=True, text=True)
        assert r.returncode == 0, f"{cmd}: {r.stderr}"
    try:
        sh("ip", "netns", "add", a)
        sh("ip", "netns", "add", b)
        sh("ip", "link", "add", f"va{tag}", "netns", a, "type", "veth", "peer", "name", f"vb{tag}", "netns", b)
        sh("ip", "-n", a, "addr", "add", "10.214.0.1/24", "dev", f"va{tag}")
        sh("ip", "-n", b, "addr", "add", "10.214.0.2/24", "dev", f"vb{tag}")
        for ns, dev in ((a, f"va{tag}"), (b, f"vb{tag}")):
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        procs.append(subprocess.Popen(["ip", "netns", "exec", a, os.path.join(bindir, "dask"), "scheduler", "--host",
                                       "10.214.0.1", "--port", "8786", "--no-dashboard"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        procs.append(subprocess.Popen(["ip", "netns", "exec", b, os.path.join(bindir, "dask"), "worker",
                                       "tcp://10.214.0.1:8786", "--host", "10.214.0.2", "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        r = subprocess.run(["ip", "netns", "exec", a, *EXP, "sweep", spec, "--out", str(tmp_path / "remote"),
                            "--scheduler", "tcp://10.214.0.1:8786", "--no-report"],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        rows = read_rows(str(tmp_path / "remote"))
        assert {x["worker"].split("://")[1].split(":")[0] for x in rows} == {"10.214.0.2"}
        assert _table(tmp_path / "remote") == _table(one)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
    assert not {a, b} & set(subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split())


def test_a_capture_study_reports_its_envelope(tmp_path):
    """Stage 3 alone over the target's spin and tumble: every row has the capture's figures, the
    report its envelope (the fraction captured per cell, the highest spin captured); a bad
    target axis is refused before any work."""
    doc = dict(name="cap", controllers=["rft"], seed=0, runs=1,
               scenario=dict(stages=[3], t_track=1.0, duration=2.0, clamp_squeeze=0.02),
               axes=dict(target_spin=[0.2, 0.5], target_tumble=[0, 90]))
    spec = _write(tmp_path, doc)
    _sweep(spec, tmp_path / "o", "--workers", "1", "--engine", "processes")
    rows = read_rows(str(tmp_path / "o"))
    assert len(rows) == 4 and all(r["steps"] == 2001 for r in rows)
    assert all(np.isfinite(r["peak_contact_force_N"]) and r["touching_at_end"] >= 3 for r in rows)
    axial = [r for r in rows if r["target_tumble"] == 0]
    assert all(r["spin_reduction"] > 0.9 and r["captured"] for r in axial)        # gripped and stopped
    rep = tmp_path / "o" / "report"
    assert (rep / "capture_target_spin_target_tumble.png").stat().st_size > 10_000
    text = (rep / "report.md").read_text()
    assert "## The capture envelope" in text and "| `rft` | 4 |" in text
    with pytest.raises(SpecError, match="axes.target_tumble"):
        load_spec(dict(doc, axes=dict(target_tumble=[0, 200])))
    with pytest.raises(SpecError, match="scenario.stages"):
        load_spec(dict(doc, scenario=dict(stages=[2, 3])))
