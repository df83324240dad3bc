import os
import sys
import warnings

import numpy as np
import pytest

# DDS on loopback, in a domain of the test run's own (README, "Network rule").
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 40))
os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.dirname(__file__))
warnings.filterwarnings("ignore", module="numba")

import sprbm_sim as ss  # noqa: E402


@pytest.fixture(scope="session")
def model():
    return ss.load_model()


@pytest.fixture(scope="session")
def flexion(model):
    return ss.table2_state(model, "flexion")


@pytest.fixture(scope="session")
def ext1(model):
    return ss.table2_state(model, "max_extension_1")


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
