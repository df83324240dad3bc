"""Helpers shared by the tests."""
import os
import subprocess

import numpy as np

import sprbm_sim as ss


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
