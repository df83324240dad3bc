"""A study's spec (docs/studies.md): the controllers, the scenario, the axes and how many runs,
read from YAML and checked before any work starts; and each run's parameters, a pure function
of (spec, run key).

    controllers: [rft, cft]          # registered controllers (python -m sprbm_control.registry)
    seed: 0
    runs: 10                         # draws per grid point (default 1)
    scenario: {stages: [1], duration: 20}   # fixed settings: any parameter below, and stages
    axes:
      dt: [2.0e-4, 5.0e-4, 1.0e-3]          # a grid: every value, crossed with the other grids
      mass_ratio: uniform(0.5, 1.5)         # a distribution: one draw per run
      K_a1: loguniform(5, 50)               # a gain (sprbm_control.gains), every joint alike
      failed_motors: ["", C2]               # a grid of failed-motor sets ("C2,C3": two)

A run key is (controller, point, draw): `point` numbers the grid's crossings (the axes in the
order written, the last fastest), `draw` counts 0..runs-1. A run's random numbers come from
numpy's generator seeded with (seed, point, draw), so every controller meets the same draws and
the same seed gives the same table on any number of workers.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass

import numpy as np

from sprbm_sim.scenario import TARGET_SETTINGS, setting_range

# the parameters a spec may set (scenario) or vary (axes): name -> (check, what it is)
_pos = (lambda x: x > 0, "a positive number")
_nonneg = (lambda x: x >= 0, "a non-negative number")
PARAMS = {
    "dt": (*_pos, "control period, s"),
    "duration": (*_pos, "simulated time, s (default: 10 s per stage + 10 s)"),
    "mass_ratio": (*_pos, "the controllers' masses / Table I (the diss-rate)"),
    "body_scatter": (lambda x: 0 <= x < 1, "a number in [0, 1)",
                     "each body's mass and inertia in the controllers' model x U(1-s, 1+s) of its own"),
    "com_offset": (*_nonneg, "each body's centre of mass in the controllers' model moved U(-d, d) m per axis"),
    "initial_offset": (*_nonneg, "each independent joint's initial angle U(-a, a) rad off the desired start"),
    "ft_noise": (*_nonneg, "F/T readings' noise, std in N m and N"),
    "encoder_noise": (*_nonneg, "encoders' noise, std in rad (rad/s for rates)"),
    "disturbance": (*_nonneg, "the bus disturbance's amplitude, times the paper's (5e-3 N, 1e-3 N m)"),
    "t_track": (*_pos, "the tracking stage's end, s (default: 10 s per stage)"),
}
# the capture's target and clamp (stage 3), with their ranges (sprbm_sim.scenario.TARGET_SETTINGS)
PARAMS.update({name: (lambda x, lo=lo, hi=hi: lo <= x <= hi, setting_range(lo, hi), what)
               for name, (lo, hi, what) in TARGET_SETTINGS.items()})
# the free-running graph's model (sprbm_bringup.delayed): the schedule, the delays per message class
from ..delayed import DELAY_PARAMS, GRAPH_SETTINGS, SCHEDULES  # noqa: E402
PARAMS["schedule"] = (lambda x: x in SCHEDULES, "one of " + ", ".join(SCHEDULES),
                      "lockstep (the offline loop, as the lockstep graph) or free (the free-running graph's model, "
                      "with the delays below: docs/delay.md)")
PARAMS.update({name: (lambda x: x >= 0 and float(x).is_integer(), "a whole number of steps >= 0",
                      "schedule free: 0..this many steps more per message, drawn per run" if field == "jitter" else
                      f"schedule free: the delay of {field if field == 'every class' else 'the ' + field}, steps")
               for name, field in DELAY_PARAMS.items()})
DEFAULTS = dict(dt=1e-3, duration=None, mass_ratio=5 / 6, body_scatter=0.0, com_offset=0.0, initial_offset=0.0,
                ft_noise=0.0, encoder_noise=0.0, disturbance=1.0, t_track=None, target_spin=None, target_tumble=0.0,
                target_offset=0.0, clamp_squeeze=0.0, schedule="lockstep", **{name: 0.0 for name in DELAY_PARAMS})


def _hypotheses():
    """The simulation's hypotheses as parameters too (sprbm_sim.scenario.HYPOTHESES): {name:
    (check, what it is, help)} and {name: default}; a choice of words, true/false, or a positive
    number, their defaults this project's simulation."""
    from sprbm_sim.scenario import HYPOTHESES, Scenario
    params = {}
    for name, (kind, what) in HYPOTHESES.items():
        if kind is bool:
            params[name] = (lambda x: isinstance(x, bool), "true or false", what)
        elif kind is float:
            params[name] = (*_pos, what)
        else:
            params[name] = (lambda x, kind=kind: x in kind, "one of " + ", ".join(kind), what)
    return params, {name: getattr(Scenario(), name) for name in HYPOTHESES}


PARAMS.update(_hypotheses()[0])
DEFAULTS.update(_hypotheses()[1])
# the parameters whose values are not numbers (the dataset's string and bool columns)
WORDS = {n for n, v in DEFAULTS.items() if isinstance(v, str)}
FLAGS = {n for n, v in DEFAULTS.items() if isinstance(v, bool)}
TOP_KEYS = ("name", "controllers", "seed", "runs", "scenario", "axes", "config", "gains")
DISTRIBUTIONS = ("uniform", "loguniform", "choice")
FAILED = "failed_motors"
MAX_RUNS = 10_000_000


class SpecError(ValueError):
    """A bad spec; the message names the key."""


@dataclass(frozen=True)
class Axis:
    name: str
    kind: str                    # "grid" or a distribution
    values: tuple                # the grid's values, or the distribution's arguments


@dataclass(frozen=True)
class Spec:
    """A checked spec. doc: its normal form (what spec.yaml in the dataset holds)."""
    doc: dict
    controllers: tuple
    seed: int
    runs: int
    fixed: dict                  # parameter -> value (the scenario's settings)
    axes: tuple                  # Axis, in the order written
    stages: tuple
    config: str | None
    gains: dict                  # the spec's gains file's values ({} for none); an axis overrides them
    nb: int                      # the model's bodies and independent joints (the draws' sizes)
    n_joints: int

    @property
    def grid(self):
        return [a for a in self.axes if a.kind == "grid"]

    @property
    def n_points(self):
        return int(np.prod([len(a.values) for a in self.grid])) if self.grid else 1

    @property
    def n_runs(self):
        return len(self.controllers) * self.n_points * self.runs

    def keys(self):
        """Every run key (controller, point, draw), in a stable order."""
        return [(c, p, d) for c in self.controllers for p in range(self.n_points) for d in range(self.runs)]

    def digest(self):
        """A short hash of the normal form: a dataset belongs to one spec."""
        return hashlib.sha256(json.dumps(self.doc, sort_keys=True).encode()).hexdigest()[:16]

    def param_names(self):
        """The parameters a row records: every scenario parameter, the gains named, failed motors."""
        gains = [a.name for a in self.axes if _is_gain(a.name)] + [k for k in self.fixed if _is_gain(k)]
        return list(PARAMS) + [FAILED] + sorted(set(gains))

    def parameters(self, key):
        """The run's parameters and perturbation draws: (params, draws), a pure function of the
        spec and the key. params: {name: value} of param_names(); draws: the per-body and
        per-joint perturbations (lists, or None when their switch is 0) and the noise seed."""
        controller, point, draw = key
        if controller not in self.controllers or not (0 <= point < self.n_points) or not (0 <= draw < self.runs):
            raise KeyError(f"run key {key!r} is not in this spec")
        params = dict(DEFAULTS, **{FAILED: ""})
        params.update(self.fixed)
        # the grid point: the axes in order, the last fastest
        rest = point
        sizes = [len(a.values) for a in self.grid]
        for a, size, stride in zip(self.grid, sizes, _strides(sizes)):
            params[a.name] = a.values[(rest // stride) % size]
        rng = np.random.default_rng([self.seed, point, draw, 0])
        for a in self.axes:
            if a.kind != "grid":
                params[a.name] = _draw(a, rng)
        return params, perturbations(params, self.seed, point, draw, self.nb, self.n_joints)


def _strides(sizes):
    out, s = [], 1
    for n in reversed(sizes):
        out.append(s)
        s *= n
    return list(reversed(out))


def perturbations(params, seed, point, draw, nb, n_joints=5):
    """The per-body and per-joint draws of a run (the Monte Carlo's switches), from their own
    stream (seed, point, draw, 1): each body's mass/inertia factor U(1 - s, 1 + s), each body's
    centre-of-mass offset U(-d, d) per axis (m), each independent joint's initial angle offset
    U(-a, a) (rad), the sensor noise's seed. nb, n_joints: the model's bodies and independent
    joints."""
    rng = np.random.default_rng([seed, point, draw, 1])
    s, d, a = params["body_scatter"], params["com_offset"], params["initial_offset"]
    return dict(body_scale=(1.0 + rng.uniform(-s, s, nb)).tolist() if s > 0 else None,
                com_offset=rng.uniform(-d, d, (nb, 3)).tolist() if d > 0 else None,
                initial_offset=rng.uniform(-a, a, n_joints).tolist() if a > 0 else None,
                noise_seed=int(rng.integers(2 ** 31)))


def _draw(axis, rng):
    if axis.kind == "uniform":
        lo, hi = axis.values
        return float(rng.uniform(lo, hi))
    if axis.kind == "loguniform":
        lo, hi = axis.values
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return axis.values[int(rng.integers(len(axis.values)))]       # choice


def _is_gain(name):
    from sprbm_control.gains import KEYS
    return name in KEYS


# -- reading and checking ---------------------------------------------------------------------

def _number(where, x):
    if isinstance(x, bool) or not isinstance(x, (int, float, str)):
        raise SpecError(f"{where}: expected a number, got {x!r}")
    try:
        v = float(x)
    except ValueError:
        raise SpecError(f"{where}: expected a number, got {x!r}") from None
    if not math.isfinite(v):
        raise SpecError(f"{where}: expected a finite number, got {x!r}")
    return v


def _check_value(name, where, x, model):
    """One value of parameter `name`, checked and in its normal form."""
    if name == FAILED:
        return _failed_set(where, x, model)
    if _is_gain(name):
        from sprbm_control.gains import GainsError, check_value
        v = _number(where, x)
        try:
            check_value(name, v)
        except GainsError as exc:
            raise SpecError(f"{where}: {str(exc).split(': ', 1)[-1]}") from None
        return v
    check, what = PARAMS[name][0], PARAMS[name][1]
    if name in WORDS or name in FLAGS:
        if not check(x):
            raise SpecError(f"{where}: expected {what}, got {x!r}")
        return x
    v = _number(where, x)
    if not check(v):
        raise SpecError(f"{where}: expected {what}, got {x!r}")
    return v


def _failed_set(where, x, model):
    if x is None:
        x = ""
    if isinstance(x, (list, tuple)):
        x = ",".join(str(i) for i in x)
    if not isinstance(x, str):
        raise SpecError(f"{where}: expected motor names like \"C2\" or \"C2,C3\" (\"\" for none), got {x!r}")
    from ..usage import UsageError, check_failed_motors
    try:
        return ",".join(check_failed_motors(tuple(s.strip().lstrip("#") for s in x.split(",") if s.strip()), model))
    except UsageError as exc:
        raise SpecError(f"{where}: {exc}") from None


_DIST = re.compile(r"^\s*([a-z_]+)\s*\((.*)\)\s*$")


def distribution(text):
    """(name, [argument texts]) of a distribution like "uniform(0.5, 1.5)", None if it is not one."""
    m = _DIST.match(text) if isinstance(text, str) else None
    return (m.group(1), [a.strip() for a in m.group(2).split(",")]) if m else None


def _axis(name, raw, model):
    where = f"axes.{name}"
    if name not in PARAMS and name != FAILED and not _is_gain(name):
        raise SpecError(f"{where}: unknown axis {name!r}; axes are {', '.join(list(PARAMS) + [FAILED])} "
                        "and the gains K_a1, K_a2, nu, K_z1, K_z2, K_P, K_D")
    if isinstance(raw, list):
        if not raw:
            raise SpecError(f"{where}: an empty grid")
        vals = tuple(_check_value(name, f"{where}[{i}]", x, model) for i, x in enumerate(raw))
        if len(set(vals)) != len(vals):
            raise SpecError(f"{where}: a value listed twice")
        return Axis(name, "grid", vals)
    if isinstance(raw, str) and name != FAILED:
        parsed = distribution(raw)
        if parsed is None:
            raise SpecError(f"{where}: expected a list (a grid), a number, or a distribution "
                            f"({', '.join(d + '(...)' for d in DISTRIBUTIONS)}), got {raw!r}")
        kind, args = parsed
        if kind not in DISTRIBUTIONS:
            raise SpecError(f"{where}: unknown distribution {kind!r}; one of {', '.join(DISTRIBUTIONS)}")
        if name in DELAY_PARAMS and kind != "choice":
            raise SpecError(f"{where}: a delay is a whole number of steps: a grid or choice(...), not {kind}()")
        if kind == "choice":
            if not args or args == [""]:
                raise SpecError(f"{where}: choice() needs at least one value")
            return Axis(name, kind, tuple(_check_value(name, where, a, model) for a in args))
        if len(args) != 2:
            raise SpecError(f"{where}: {kind}(low, high) takes two numbers, got {raw!r}")
        lo, hi = (_number(where, a) for a in args)
        if not lo < hi:
            raise SpecError(f"{where}: {kind}(low, high) needs low < high, got {raw!r}")
        if kind == "loguniform" and lo <= 0:
            raise SpecError(f"{where}: loguniform(low, high) needs low > 0, got {raw!r}")
        for v in (lo, hi):
            _check_value(name, where, v, model)       # the whole range is allowed
        return Axis(name, kind, (lo, hi))
    return None                      # a single value: a fixed setting


def load_spec(path_or_doc):
    """A checked Spec from a YAML file or its mapping; SpecError names the bad key."""
    from sprbm_sim.cli import read_mapping
    if isinstance(path_or_doc, dict):
        doc, where = path_or_doc, "spec"
    else:
        where = str(path_or_doc)
        doc = read_mapping(path_or_doc, SpecError, "controllers, seed, runs, scenario, axes")
    try:
        return _check(doc)
    except SpecError as exc:
        raise SpecError(f"{where}: {exc}") from None


def _check(doc):
    import sprbm_sim as ss
    from sprbm_control.gains import GainsError, check_gains, controller_kwargs, load_gains
    from sprbm_control.registry import controller_class, names
    from sprbm_sim.scenario import valid_stages
    unknown = [k for k in doc if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f"unknown key {unknown[0]!r}; a spec has {', '.join(TOP_KEYS)}")
    config = doc.get("config")
    if config is not None and not isinstance(config, str):
        raise SpecError(f"config: expected a model file's path, got {config!r}")
    try:
        model = ss.load_model(config)
    except ss.ModelError as exc:
        raise SpecError(f"config: {exc}") from None
    ctrls = doc.get("controllers")
    if isinstance(ctrls, str):
        ctrls = [ctrls]
    if not isinstance(ctrls, list) or not ctrls:
        raise SpecError("controllers: expected a list of registered controllers, e.g. [rft, cft]")
    for c in ctrls:
        if not isinstance(c, str) or c not in names():
            raise SpecError(f"controllers: unknown controller {c!r}; choose from {', '.join(names())}")
    if len(set(ctrls)) != len(ctrls):
        raise SpecError("controllers: a controller listed twice")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"seed: expected a non-negative integer, got {seed!r}")
    runs = doc.get("runs", 1)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SpecError(f"runs: expected a positive integer (draws per grid point), got {runs!r}")
    sc = doc.get("scenario") or {}
    if not isinstance(sc, dict):
        raise SpecError(f"scenario: expected a mapping of settings, got {sc!r}")
    axes_doc = doc.get("axes") or {}
    if not isinstance(axes_doc, dict):
        raise SpecError(f"axes: expected a mapping of axis names to grids or distributions, got {axes_doc!r}")
    stages = sc.get("stages", [1])
    if isinstance(stages, int):
        stages = [stages]
    if not isinstance(stages, list) or not valid_stages(stages):
        raise SpecError(f"scenario.stages: expected [1], [1, 2], [1, 2, 3] (Fig. 6's stages in order) or [3] (the "
                        f"capture alone), got {sc.get('stages')!r}")
    fixed = {}
    for k, v in sc.items():
        if k == "stages":
            continue
        if k not in PARAMS and k != FAILED and not _is_gain(k):
            raise SpecError(f"scenario.{k}: unknown setting; settings are stages, {', '.join(list(PARAMS) + [FAILED])} "
                            "and the gains")
        fixed[k] = _check_value(k, f"scenario.{k}", v, model)
    axes = []
    for k, v in axes_doc.items():
        k = str(k)
        if k in fixed:
            raise SpecError(f"axes.{k}: also set in scenario")
        a = _axis(k, v, model)
        if a is None:
            fixed[k] = _check_value(k, f"axes.{k}", v, model)
        else:
            axes.append(a)
    named = list(fixed) + [a.name for a in axes]          # what the spec sets or varies, in its order
    delayed = [k for k in DELAY_PARAMS if k in named]
    free = fixed.get("schedule") == "free" or any(a.name == "schedule" for a in axes)
    if delayed and not free:
        raise SpecError(f"scenario.{delayed[0]}: a message delay needs scenario.schedule: free")
    if free:                            # the graph's scenario: no perturbation the graph does not run
        graph_takes = set(GRAPH_SETTINGS) | set(TARGET_SETTINGS) | set(DELAY_PARAMS) | {"schedule", FAILED}
        moved = [k for k in named if k in PARAMS and k not in graph_takes and (k not in fixed or fixed[k] != DEFAULTS[k])]
        if moved:
            raise SpecError(f"scenario.{moved[0]}: the free-running model runs the graph's scenario, which has no "
                            f"{moved[0]} (schedule free)")
        offline = [c for c in ctrls if controller_class(c).graph == "offline"]
        if offline:
            raise SpecError(f"controllers: {offline[0]} runs offline only, not in the graph (schedule free)")
    moved = [k for k in TARGET_SETTINGS if k in named]
    if moved and 3 not in stages:
        raise SpecError(f"scenario.{moved[0]}: moves the capture's target or clamp; scenario.stages must include 3")
    gains_file = doc.get("gains")          # a gains file, or (the normal form) its values
    file_gains = {}
    try:
        if isinstance(gains_file, dict):
            file_gains = check_gains(gains_file)
        elif gains_file is not None:
            file_gains, _ = load_gains(str(gains_file))
    except GainsError as exc:
        raise SpecError(f"gains: {exc}") from None
    # every gain named must be one the controllers take
    named = {k: 1.0 for k in list(fixed) + [a.name for a in axes] if _is_gain(k)}
    for c in ctrls:
        try:
            controller_kwargs(controller_class(c), {**file_gains, **{k: 1.0 if k != "nu" else 0.8 for k in named}}, c)
        except GainsError as exc:
            where = next((f"axes.{k}" for k in named if k in str(exc)), "gains")
            raise SpecError(f"{where}: {exc}") from None
    norm = dict(controllers=list(ctrls), seed=seed, runs=runs, config=config,
                gains={k: np.asarray(v).tolist() for k, v in file_gains.items()} or None,
                scenario=dict(stages=list(stages), **fixed),
                axes={a.name: ([*a.values] if a.kind == "grid" else f"{a.kind}({', '.join(map(repr, a.values))})")
                      for a in axes})
    if doc.get("name") is not None:
        norm["name"] = str(doc["name"])
    from sprbm_sim.topology import topology
    spec = Spec(doc=norm, controllers=tuple(ctrls), seed=seed, runs=runs, fixed=fixed, axes=tuple(axes),
                stages=tuple(stages), config=config, gains=file_gains, nb=model.nb,
                n_joints=len(topology(model).joints))
    if spec.n_runs > MAX_RUNS:
        raise SpecError(f"runs: the spec makes {spec.n_runs} runs, more than {MAX_RUNS}")
    return spec


def spec_yaml(spec):
    """The normal form as YAML (what a dataset's spec.yaml holds)."""
    import yaml
    return yaml.safe_dump(spec.doc, sort_keys=False)
