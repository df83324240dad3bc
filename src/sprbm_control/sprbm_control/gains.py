"""Controller gains from a file or a study's axes (sprbm-experiment --gains, sweep, tune; the
graph's `gains_file` parameter).

A gains file is YAML with the gains of Eq. (40) (and (47), (49)) and of Eq. (50) by their names;
a key left out keeps the controller's own value (Section V's, or the printed reading's):

    controller: rft          # optional: the controller the gains were made for (checked)
    K_a1: 15                 # Eq. (32): one number for every joint, or a list of five
    K_a2: 15
    nu: 0.8
    K_z1: [1.2, 1, 1, 1, 1]
    K_z2: 1.0e-4
    # K_P: [30, 10, 10, 10, 30]   # Eq. (50), for rpd / rpd-paper / jpd
    # K_D: [20, 6, 6, 6, 15]

A controller takes only its law's gains: a key it has no use for is an error that names it.
"""
from __future__ import annotations

import inspect
from dataclasses import replace

import numpy as np

from .laws import FiniteTimeGains, PDGains

FT_KEYS = ("K_a1", "K_a2", "nu", "K_z1", "K_z2")      # Eq. (40)
PD_KEYS = ("K_P", "K_D")                               # Eq. (50)
KEYS = FT_KEYS + PD_KEYS


class GainsError(ValueError):
    """A bad gains file or gain value; the message names the key."""


def gain_names(cls):
    """The gains the controller class `cls` takes (a tuple of KEYS)."""
    params = inspect.signature(cls.__init__).parameters
    if "K_P" in params:                                   # a controller with plain PD arguments (jpd)
        return PD_KEYS
    law = str(getattr(cls, "law", "ft"))
    if law.startswith("pd") and "pd_gains" in params:
        return PD_KEYS
    if law == "ft" and "ft_gains" in params:
        return FT_KEYS
    return ()


def check_value(key, value, n=5):
    """value as a float array of n (a number is every joint's), checked; nu: one number in (0, 1)."""
    where = f"gain {key}"
    if key not in KEYS:
        raise GainsError(f"unknown gain {key!r}; gains are {', '.join(KEYS)}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GainsError(f"{where}: expected a number or a list of {n} numbers, got {value!r}") from None
    if key == "nu":
        if a.ndim != 0 or not (0.0 < float(a) < 1.0):
            raise GainsError(f"{where}: expected one number in (0, 1), got {value!r}")
        return float(a)
    if a.ndim > 1 or (a.ndim == 1 and len(a) != n):
        raise GainsError(f"{where}: expected a number or a list of {n} numbers, got {value!r}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise GainsError(f"{where}: expected non-negative finite numbers, got {value!r}")
    return np.broadcast_to(a, (n,)).copy()


def check_gains(values, n=5):
    """{key: checked value} from a mapping of gain names to numbers or lists."""
    if not isinstance(values, dict):
        raise GainsError(f"gains: expected a mapping of gain names to values, got {type(values).__name__}")
    return {str(k): check_value(str(k), v, n) for k, v in values.items()}


def load_gains(path):
    """The checked gains of a gains file ({key: value}), and the controller it names (or None)."""
    from sprbm_sim.cli import read_mapping
    doc = dict(read_mapping(path, GainsError, "gain names to values"))
    ctrl = doc.pop("controller", None)
    try:
        return check_gains(doc), (None if ctrl is None else str(ctrl))
    except GainsError as exc:
        raise GainsError(f"{path}: {exc}") from None


def dump_gains(values, path, controller=None, comments=()):
    """Write {key: value} as a gains file that load_gains reads back."""
    import yaml
    doc = {} if controller is None else {"controller": str(controller)}
    for k in KEYS:
        if k in values:
            v = np.asarray(values[k], dtype=float)
            doc[k] = float(v) if v.ndim == 0 else [float(x) for x in v]
    with open(path, "w") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        yaml.safe_dump(doc, fh, sort_keys=False)


def _default_ft(cls):
    d = getattr(cls, "default_gains", None)
    return d() if callable(d) else FiniteTimeGains.paper()


def controller_kwargs(cls, values, name=None):
    """The constructor arguments that give the controller class `cls` the gains `values`
    ({key: checked value}; keys left out keep the controller's own). {} for no values."""
    if not values:
        return {}
    name = name or getattr(cls, "name", cls.__name__)
    takes = gain_names(cls)
    other = [k for k in values if k not in takes]
    if other:
        has = f"its gains are {', '.join(takes)}" if takes else "it takes no gains"
        raise GainsError(f"gain {other[0]}: controller {name!r} has no such gain ({has})")
    params = inspect.signature(cls.__init__).parameters
    if "K_P" in params:
        return {k: values[k] for k in PD_KEYS if k in values}
    if takes == PD_KEYS:
        base = PDGains.paper()
        return dict(pd_gains=replace(base, **{k: values[k] for k in PD_KEYS if k in values}))
    base = _default_ft(cls)
    return dict(ft_gains=replace(base, **{k: values[k] for k in FT_KEYS if k in values}))


def effective(cls, values):
    """Every gain the controller class runs with, given the overrides `values` ({key: array or
    float}): what a report prints beside the paper's."""
    params = inspect.signature(cls.__init__).parameters
    takes = gain_names(cls)
    kw = controller_kwargs(cls, values)
    if "K_P" in params:
        return {k: np.broadcast_to(np.asarray(kw.get(k, params[k].default), dtype=float), (5,)).copy() for k in PD_KEYS}
    if takes == PD_KEYS:
        g = kw.get("pd_gains", PDGains.paper())
        return dict(K_P=np.asarray(g.K_P, dtype=float), K_D=np.asarray(g.K_D, dtype=float))
    if takes == FT_KEYS:
        g = kw.get("ft_gains", _default_ft(cls))
        return {k: (float(getattr(g, k)) if k == "nu" else np.asarray(getattr(g, k), dtype=float)) for k in FT_KEYS}
    return {}
