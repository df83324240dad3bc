"""A free-running node's tick log (the nodes' tick_log parameter; sprbm_bringup.delayed.replay
reads it): one .npz per node, <folder>/<node>.npz, with keys (K,) the input kinds, t (n,) each
logged tick's start on the steady clock (time.monotonic, one clock for every process of the
machine), steps (n, K) the step of each input it saw then (-1: none yet), compute (n,) the
tick's seconds and age (n,) the age in steps of the oldest input it used (-1: it did not step).
A tick is logged when its inputs differ from the last logged tick's (every tick that steps is). The simulator's <folder>/simulator.npz has, per
integrated step, u_M_step and u_b_step (the steps of the commands applied, -1: none or past
command_timeout) and u_M, u_b (the commands applied; a finished run's last row is the end's,
recorded, not integrated), and last_step (the last step whose sensors went out)."""
import os

import numpy as np


def write_tick_log(folder, node, log):
    """log: [(t, {kind: step}, compute, age)] of the node's ticks."""
    keys = sorted({k for _, steps, _, _ in log for k in steps})
    np.savez(os.path.join(folder, node + ".npz"), keys=np.array(keys, dtype=str),
             t=np.array([e[0] for e in log], dtype=float),
             steps=np.array([[e[1].get(k, -1) for k in keys] for e in log], dtype=np.int64).reshape(len(log), len(keys)),
             compute=np.array([e[2] for e in log], dtype=float), age=np.array([e[3] for e in log], dtype=np.int64))


def read_tick_log(folder, node):
    """[(t, {kind: step})] of the node's log (ValueError naming a missing file)."""
    path = os.path.join(folder, node + ".npz")
    if not os.path.isfile(path):
        raise ValueError(f"tick log: no {path} (run the graph free-running with tick_log:={folder})")
    z = np.load(path)
    keys = [str(k) for k in z["keys"]]
    return [(float(t), {k: int(s) for k, s in zip(keys, row) if s >= 0}) for t, row in zip(z["t"], z["steps"])]


def read_tick_timing(folder, node):
    """(compute seconds, input age in steps) of the node's logged ticks that stepped."""
    z = np.load(os.path.join(folder, node + ".npz"))
    stepped = z["age"] >= 0
    return z["compute"][stepped], z["age"][stepped]


def write_simulator_log(folder, **arrays):
    np.savez(os.path.join(folder, "simulator.npz"), **arrays)


def read_simulator_log(folder):
    path = os.path.join(folder, "simulator.npz")
    if not os.path.isfile(path):
        raise ValueError(f"tick log: no {path} (run the graph free-running with tick_log:={folder})")
    z = np.load(path)
    return {k: z[k] for k in z.files}
