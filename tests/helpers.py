"""Helpers shared by the tests."""
import itertools
import os
import subprocess

import numpy as np

import sprbm_sim as ss


def _domain_range():
    """This pytest process's ROS domains, a block of its own within 1-100 (ROS 2's safe range on
    Linux: above 101 a domain's ports can meet the ephemeral ones): xdist's N workers the first N
    blocks (their tests run side by side, over DDS too), a process without workers the last.
    (first domain, block size)."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    index = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else workers
    size = 100 // (workers + 1)
    return 1 + size * index, size


(_domain_base, _domain_size), _domain_count = _domain_range(), itertools.count(os.getpid() % 10)


def next_domain():
    """The next domain of this process's block (after the last one, its first again: this
    process's earlier tests are over); the pid moves the start, so that a second test run beside
    this one rarely meets it."""
    return str(_domain_base + next(_domain_count) % _domain_size)


def run_cli(main, argv):
    """A console script's main(argv) in this process, as its entry point runs it (its imports
    and kernels already loaded here, a process's start-up saved): (exit status, stdout, stderr)."""
    import contextlib
    import io
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:          # argparse, or a sys.exit in main: the status a process would have
            if exc.code is None or isinstance(exc.code, int):
                rc = exc.code or 0
            else:
                print(exc.code, file=err)
                rc = 1
    return rc, out.getvalue(), err.getvalue()


def random_configuration(model, rng, base=None, spread=0.4):
    """A random (open-tree) configuration: every angle perturbed, quaternions kept unit."""
    q = ss.neutral_configuration(model) if base is None else base.copy()
    q = q + spread * rng.standard_normal(model.nq)
    for i in range(model.nb):
        qi = model.q_idx[i]
        if model.jtype[i] == 2:
            q[qi:qi + 4] /= np.linalg.norm(q[qi:qi + 4])
        elif model.jtype[i] == 0:
            q[qi + 3:qi + 7] /= np.linalg.norm(q[qi + 3:qi + 7])
    return q


def namespaces_unavailable():
    """Why this machine cannot make network namespaces for a test ("" when it can)."""
    if os.geteuid() != 0:
        return "needs root (ip netns)"
    name = f"sprbm-probe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"ip netns add fails here: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return ""


def step_input_of(model, plant=None, k=0, des_q=None, des_v=None, des_a=None, joints=None, u_b=None, **given):
    """The StepInput of a control step (sprbm_control.interface): the plant's readings at its
    state (every subsystem's sensors, the whole state, the F/T readings and cut angles), the
    desired motion and the bus wrench given; zeros for what is not."""
    from sprbm_control.interface import step_input
    inp = step_input(model)
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
    if plant is not None:
        inp = inp._replace(readings=ss.Data(model).layout.read(plant), q=f(plant.q), v=f(plant.v),
                           ft=plant.cut_wrenches(), cut_angles=plant.cut_angles())
    fields = dict(des_q=des_q, des_v=des_v, des_a=des_a, joints=joints, u_b=u_b, **given)
    return inp._replace(k=int(k), **{n: f(x) for n, x in fields.items() if x is not None})


def controller_step(ctrl, inp):
    """ctrl's one step on inp: its StepOutput (u_I, parts), fresh arrays."""
    from sprbm_control.interface import step_output
    out = step_output(ctrl.model)
    ctrl.step(inp, out)
    return out


GRAPH_SCRIPT = os.path.join(os.path.dirname(__file__), "..", "src", "sprbm_bringup", "scripts", "start_graph.sh")


def graph_run_on(model_path, tmp_path, duration=0.2):
    """The multi-process rft graph run on a model file (start_graph.sh --model): the bag's
    messages by topic and the recorded motor torques, (steps, motors). Asserts the script ended well."""
    from sprbm_bringup.bag_report import read_bag
    from sprbm_sim.ros import topics as T
    bag = tmp_path / "bag"
    r = subprocess.run(["bash", GRAPH_SCRIPT, "--model", str(model_path), "--duration", str(duration), "--bag", str(bag),
                        "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    msgs = read_bag(str(bag))
    return msgs, np.array([m.torque for m in msgs[T.MOTOR_TORQUES]])
