"""What the command lines of sprbm_bringup share: the usage error (one line, exit status 2) and
the output folder's check."""
from __future__ import annotations

import os


class UsageError(ValueError):
    """Bad input on a command line: its main prints it as one line and exits with status 2."""


def out_dir(path):
    """The output folder `path`, made if needed; UsageError if it cannot be made or written."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create output folder {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise UsageError(f"output folder {path} is not writable")
    return path
