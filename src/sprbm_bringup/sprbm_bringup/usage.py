"""What the command lines of sprbm_bringup share: the usage error (one line, exit status 2) and
the output folder's check."""
from __future__ import annotations

import os


class UsageError(ValueError):
    """Bad input on a command line: its main prints it as one line and exits with status 2."""


def check_failed_motors(names, model):
    """names (a tuple of motor names), checked against the model: each a motor of it, none twice,
    and enough left to drive the independent joints (Eq. (5)); UsageError says which, without a
    prefix (the caller names its option or key)."""
    bad = [n for n in names if n not in model.motors]
    if bad:
        raise UsageError(f"unknown motor {bad[0]!r}; motors are {', '.join(model.motors)}")
    twice = [n for n in set(names) if names.count(n) > 1]
    if twice:
        raise UsageError(f"motor {twice[0]!r} listed twice")
    from sprbm_sim.topology import topology
    n_joints = len(topology(model).joints)
    if len(model.motors) - len(names) < n_joints:
        raise UsageError(f"{len(model.motors)} motors drive {n_joints} independent joints, so at most "
                         f"{len(model.motors) - n_joints} may fail (Eq. (5)), got {len(names)}")
    return names


def out_dir(path):
    """The output folder `path`, made if needed; UsageError if it cannot be made or written."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create output folder {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise UsageError(f"output folder {path} is not writable")
    return path
