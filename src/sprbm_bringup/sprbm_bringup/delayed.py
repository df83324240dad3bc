"""The free-running graph offline: the graph's controller components (sprbm_control.components,
what its nodes run) on the plant as the simulator steps it, every message delayed
(docs/delay.md). ROS-free; the sweep engine's runs with a delay (study parameters delay_*) come
here.

Two schedules drive the same components:
- modelled (run_delayed, Delays): every step k the simulator's sensors of step k go out, each
  controller node ticks once (the bus's, the joints' root to end in the topology's order, a
  centralized one, the allocator last) on the newest message of each input that has arrived (LatestInputs' rule: one
  not newer than the newest of its kind is stale), and the plant integrates step k with the
  newest commands that have arrived (held; zero before the first). A message sent at step k of
  class c arrives at step k + d_c + j, j drawn per message from 0..jitter (seeded): d = 0 is the
  same step, for a node that ticks later in the order. So even with no delay the recursion is
  pipelined as in the free-running graph: pass 2 reaches a parent from its children's tick of
  the step before.
- recorded (replay): the ticks of a free-running graph run as its nodes logged them (tick_log:
  per tick that saw new inputs, its time on the steady clock and the step of each input), in
  their order in time, and the simulator's applied commands' steps, replayed on the same plant;
  the applied motor torques come out as the run's (tests/integration/test_realtime.py).
"""
from __future__ import annotations

import heapq
import time
from dataclasses import dataclass

import numpy as np

import sprbm_sim as ss
from sprbm_control.bus_rooted import HybridOutbound
from sprbm_control.components import SENSOR_INPUTS, Plans, build_components, routes
from sprbm_control.graph import JOINT_NODE
from sprbm_sim.topology import BUS, topology

CLASSES = ("sensors", "passes", "torques")
CLASS_OF = {"sens": "sensors", BUS: "sensors", "state": "sensors", "in": "passes", "out": "passes", "fwd": "passes",
            "tau": "torques", "map": "torques", "u_b": "torques", "u_M": "torques"}
SIMULATOR = "simulator"


@dataclass(frozen=True)
class Delays:
    """Steps of delay per message class (sensors: the simulator's to the controllers; passes:
    the recursion's between the controllers; torques: the joints' to the allocator, the commands
    to the simulator), and a jitter: 0..jitter steps more per message, drawn with `seed`.
    ft_fresh: a diagnostic no graph has: each joint's F/T readings as of the step it ticks, its
    encoders and rates as delayed (which part of a late reading costs what, docs/delay.md)."""
    sensors: int = 0
    passes: int = 0
    torques: int = 0
    jitter: int = 0
    seed: int = 0
    ft_fresh: bool = False

    def check(self):
        for name in ("sensors", "passes", "torques", "jitter"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 0):
                raise ValueError(f"delay {name}: a whole number of steps >= 0, got {v!r}")
        return self


# the sweep engine's parameters of the modelled schedule (study spec; "schedule": "free" runs here)
# (delay: every class's, added to its own)
DELAY_PARAMS = {"delay": "every class", "delay_sensors": "sensors", "delay_passes": "passes",
                "delay_torques": "torques", "delay_jitter": "jitter"}
SCHEDULES = ("lockstep", "free")
# what the graph's nodes take of a scenario beside its stages and capture (declare_scenario): the
# Scenario fields and study parameters of these names, and the capture's target settings
GRAPH_SETTINGS = ("dt", "duration", "t_track", "mass_ratio")


def delays_of(params, seed=0):
    """The Delays of a study run's parameters (DELAY_PARAMS), its jitter drawn with `seed`."""
    every = int(params["delay"])
    return Delays(**{c: every + int(params["delay_" + c]) for c in CLASSES}, jitter=int(params["delay_jitter"]),
                  seed=int(seed))


def graph_scenario(sc):
    """sc, checked to be one the graph runs: the graph's nodes take dt, duration, the mass ratio,
    the stages, t_track, a capture file and its target settings (sprbm_sim.ros.common.
    declare_scenario), nothing else (ValueError naming the first other setting moved)."""
    from dataclasses import fields, replace
    from sprbm_sim.scenario import TARGET_SETTINGS, Scenario
    ref = replace(Scenario.of_stages(sc.stages, **{k: getattr(sc, k) for k in GRAPH_SETTINGS}), capture=sc.capture,
                  noise_seed=sc.noise_seed, **{k: getattr(sc, k) for k in TARGET_SETTINGS})   # the seed: moot without noise
    for f in fields(sc):
        a, b = getattr(sc, f.name), getattr(ref, f.name)
        if not (a is b or (a is not None and b is not None and np.array_equal(np.asarray(a), np.asarray(b)))):
            raise ValueError(f"the free-running model runs the graph's scenario, which has no {f.name} "
                             f"(here {a!r}, the graph's {b!r})")
    return sc


def _copy(value):
    """A message's value as its own (a component may refill its arrays the next step)."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, HybridOutbound):
        return HybridOutbound(*(a.copy() for a in value))
    if isinstance(value, tuple):
        return tuple(_copy(v) for v in value)
    return value


class Inbox:
    """A node's inputs in the modelled schedule: messages wait until their arrival step, then the
    newest of each kind is kept (LatestInputs' rule)."""

    def __init__(self):
        self.data, self.steps, self.pending = {}, {}, []
        self._n = 0

    def post(self, arrive, kind, k, value):
        heapq.heappush(self.pending, (arrive, self._n, kind, k, value))
        self._n += 1

    def deliver(self, now):
        while self.pending and self.pending[0][0] <= now:
            _, _, kind, k, value = heapq.heappop(self.pending)
            if k > self.steps.get(kind, -1):
                self.data[kind], self.steps[kind] = value, k

    def has(self, kinds):
        return self.data.keys() >= kinds

    def age(self, k, kinds):
        return max(k - self.steps[kind] for kind in kinds)


class Snapshot(Inbox):
    """A node's inputs at one recorded tick (replay): the values of the steps it saw."""

    def __init__(self, data, steps):
        self.data, self.steps = data, steps


class GraphModel:
    """A controller's graph without ROS: its nodes' components built as the nodes build them (the
    nominal model at the scenario's mass ratio, the shared plan), and the simulator's plant,
    start and sensor layout."""

    def __init__(self, law, sc, model=None, gain_kwargs=None, failed=()):
        from sprbm_sim import contact
        self.law, self.sc = law, graph_scenario(sc.check())
        self.model = model or ss.load_model()
        self.nominal = ss.load_model(self.model.path, scale=sc.mass_ratio)
        self.plans = Plans(self.nominal, sc)
        comps = build_components(law, self.nominal, sc, gain_kwargs, failed, plans=self.plans)
        topo = topology(self.nominal)
        joints = topo.joints
        # the modelled schedule's tick order: the bus's, the joints' root to end, a centralized
        # controller's, the allocator last
        root_to_end = {JOINT_NODE + j: i for i, j in enumerate(topo.order)}
        order = ["bus_controller"] + sorted((n for n in comps if n in root_to_end), key=root_to_end.get)
        order += [n for n in comps if n not in order and n != "allocator"] + ["allocator"]
        self.comps = {n: comps[n] for n in order}
        q0 = sc.start_configuration(self.model)
        self.layout = ss.warm_up(self.model, q0, sc.dt, sc.disturbance)
        capture = contact.scenario_capture(self.model, sc)
        self.scene = None
        if capture is not None:
            contact.warm_up(self.model, q0, sc.dt)
            self.scene = contact.CaptureScene(self.model, q0, capture[0], capture[1])
        self.plant = ss.Plant(self.model, q0) if self.scene is None else self.scene.plant
        self.readings = self.layout.empty()
        self.n = int(round(sc.duration / sc.dt))
        self.sub_index = {s.joint: i for i, s in enumerate(self.layout.subsystems)}
        # who reads which of the simulator's outputs
        self.sensor_readers = [(name, kind) for name, c in self.comps.items() for kind in SENSOR_INPUTS
                               if kind in c.reads]
        self.sender = {name: getattr(c, "joint", name) for name, c in self.comps.items()}   # routes' sender
        self.iq = [self.model.q_idx[self.model.body(j)] for j in joints]
        self.iv = [self.model.v_idx[self.model.body(j)] for j in joints]

    def sensor_messages(self):
        """[(node, kind, value)] of the simulator's outputs at the plant's current step."""
        p = self.plant
        r = self.layout.read(p, self.readings)
        bus = (r.bus_q.copy(), r.bus_v.copy())
        out = []
        for name, kind in self.sensor_readers:
            if kind == "sens":
                q, v, ft = self.layout.slice(r, self.sub_index[self.comps[name].joint])
                out.append((name, kind, (q.copy(), v.copy(), ft.copy())))
            elif kind == BUS:
                out.append((name, kind, bus))
            else:
                out.append((name, kind, (p.q.copy(), p.ws.v.copy())))
        return out

    def integrate(self, u_M, u_b):
        (self.plant if self.scene is None else self.scene).step(self.sc.dt, u_M, u_b, disturbance=self.sc.disturbance)


def run_delayed(law="rft", sc=None, delays=Delays(), model=None, gain_kwargs=None, failed=(), progress=None):
    """The modelled schedule (module docstring) over the scenario: a runner.RunResult (a
    divergence ends the run and is recorded, not raised), its extra["command_age"] the applied
    motor command's age in steps (-1: none yet)."""
    from sprbm_sim.scenario import Scenario
    from .runner import DIVERGED_ANGLE, DIVERGED_TORQUE, RunResult
    delays = delays.check()
    g = GraphModel(law, sc or Scenario(), model, gain_kwargs, failed)
    if g.scene is not None:
        raise ValueError("the modelled schedule records no capture yet (the target's state): stages 1 and 2 only; "
                         "replay() takes a capture run's log")
    sc, n, nm = g.sc, g.n, len(g.model.motors)
    rng = np.random.default_rng(delays.seed)
    lag = {c: getattr(delays, c) for c in CLASSES}
    jitter = (lambda: int(rng.integers(0, delays.jitter + 1))) if delays.jitter else (lambda: 0)  # noqa: E731
    inbox = {name: Inbox() for name in list(g.comps) + [SIMULATOR]}

    def emitter(name):
        """The emit of node `name`: its outputs posted to their readers, to arrive after their delay."""
        def emit(kind, to, tag, value):
            for node, key in routes(kind, g.sender[name], to):
                if node in inbox:
                    inbox[node].post(k + lag[CLASS_OF[kind]] + jitter(), key, tag, _copy(value))
        return emit
    emits = {name: emitter(name) for name in g.comps}
    table = g.plans.open.independent_table()
    rec = dict(x1=np.zeros((n + 1, len(g.iq))), x2=np.zeros((n + 1, len(g.iq))), u_M=np.zeros((n + 1, nm)),
               u_b=np.zeros((n + 1, 6)), q=np.zeros((n + 1, g.model.nq)), v=np.zeros((n + 1, g.model.nv)),
               ctrl=np.zeros(n + 1), age=np.full(n + 1, -1, dtype=np.int64))
    diverged, failure, last = None, "", n
    t0 = time.perf_counter()
    u_M, u_b = np.zeros(nm), np.zeros(6)
    for k in range(n + 1):
        p = g.plant
        d = table[min(k, len(table) - 1)]
        rec["q"][k], rec["v"][k] = p.q, p.ws.v
        rec["x1"][k], rec["x2"][k] = p.q[g.iq] - d[:, 0], p.ws.v[g.iv] - d[:, 1]
        sensors = g.sensor_messages()
        for name, kind, value in sensors:
            inbox[name].post(k + lag["sensors"] + jitter(), kind, k, value)
        now = {name: value for name, kind, value in sensors if kind == "sens"} if delays.ft_fresh else None
        tc = time.perf_counter()
        for name, comp in g.comps.items():
            box = inbox[name]
            box.deliver(k)
            if now is not None and "sens" in box.data:          # the diagnostic: this step's F/T readings
                q, v, _ = box.data["sens"]
                box.data["sens"] = (q, v, now[name][2])
            comp.tick(box, emits[name])
        rec["ctrl"][k] = time.perf_counter() - tc
        sim = inbox[SIMULATOR]
        sim.deliver(k)
        u_M = sim.data.get("u_M", np.zeros(nm))
        u_b = sim.data.get("u_b", np.zeros(6))
        rec["age"][k] = k - sim.steps["u_M"] if "u_M" in sim.steps else -1
        rec["u_M"][k], rec["u_b"][k] = u_M, u_b
        if not (np.max(np.abs(rec["x1"][k])) <= DIVERGED_ANGLE and np.max(np.abs(u_M)) <= DIVERGED_TORQUE):   # NaN too
            diverged, failure, last = k * sc.dt, "error or torque past the divergence bound", k
            break
        if k == n:
            break
        try:
            g.integrate(u_M, u_b)
        except ss.SimulationError as exc:
            diverged, failure, last = (k + 1) * sc.dt, exc.reason, k
            break
        if progress is not None and k % 1000 == 0:
            progress(k, n)
    sl = slice(0, last + 1)
    u_I = np.full((last + 1, len(g.iq)), np.nan)      # not one vector: each joint's torque comes when it comes
    return RunResult(law, sc, np.arange(last + 1) * sc.dt, rec["x1"][sl], rec["x2"][sl], u_I, rec["u_M"][sl],
                     rec["u_b"][sl], np.zeros((last + 1, 6)), rec["ctrl"][sl], rec["q"][sl], rec["v"][sl],
                     time.perf_counter() - t0, diverged, failure, dict(command_age=rec["age"][sl], delays=delays))


# -- the recorded schedule ----------------------------------------------------------------------

def load_tick_logs(folder, names):
    """[(t, node, {kind: step})] of every listed node's log in `folder` (sprbm_sim.ticklog), in
    time order, and the simulator's record."""
    from sprbm_sim.ticklog import read_simulator_log, read_tick_log
    events = [(t, name, steps) for name in names for t, steps in read_tick_log(folder, name)]
    events.sort(key=lambda e: e[0])
    return events, read_simulator_log(folder)


def replay(folder, law="rft", sc=None, model=None, gain_kwargs=None, failed=()):
    """The recorded schedule (module docstring): the run's ticks replayed in their order on the
    same plant, up to the last step whose sensors went out (a run stopped early too). Returns
    {u_M: (n, nm) the motor torques applied per step, replayed; u_M_run: the run's; q: the
    replayed configurations}; ValueError when the log names an input step no replayed tick
    produced (a log of another run, or a lost entry). Not in the log, so not replayed: a
    failed_motors set while running (the run's start value is replayed)."""
    from sprbm_sim.scenario import Scenario
    g = GraphModel(law, sc or Scenario(), model, gain_kwargs, failed)
    events, simrec = load_tick_logs(folder, list(g.comps))
    m_step, b_step = simrec["u_M_step"], simrec["u_b_step"]
    n_done = len(m_step)                        # the steps recorded (integrated, and the end's)
    last = int(simrec["last_step"])             # the last step whose sensors went out
    nm = len(g.model.motors)
    store = {}                                  # (node, kind) -> {step: value}

    def publish_sensors(k):
        for name, kind, value in g.sensor_messages():
            store.setdefault((name, kind), {})[k] = value

    def command(key, k):
        step = int((m_step if key == "u_M" else b_step)[k])
        if step < 0:
            return np.zeros(nm if key == "u_M" else 6)
        try:
            return store[(SIMULATOR, key)][step]
        except KeyError:
            raise ValueError(f"tick log: step {k} applied {key} of step {step}, which no replayed tick sent") from None
    applied = np.full((n_done, nm), np.nan)
    q = np.full((last + 1, g.model.nq), np.nan)
    k = 0
    q[0] = g.plant.q
    publish_sensors(0)

    def advance(to):
        nonlocal k
        while k < min(to, last):
            applied[k] = command("u_M", k)
            g.integrate(applied[k], command("u_b", k))
            k += 1
            q[k] = g.plant.q
            publish_sensors(k)
    for _, name, steps in events:
        need = max((s for kind, s in steps.items() if kind in SENSOR_INPUTS), default=0)
        advance(need)
        data = {}
        for kind, s in steps.items():
            if s not in store.get((name, kind), {}):
                raise ValueError(f"tick log: {name} used {kind} of step {s}, which no replayed tick sent")
            data[kind] = store[(name, kind)][s]

        def emit(kind, to, tag, value, _joint=g.sender[name]):
            for node, key in routes(kind, _joint, to):
                store.setdefault((node, key), {})[tag] = _copy(value)
        g.comps[name].tick(Snapshot(data, steps), emit)
    advance(last)
    if n_done > last:                           # a finished run: the end's command, recorded, not applied
        applied[last] = command("u_M", last)
    return dict(u_M=applied, u_M_run=simrec["u_M"][:n_done], q=q)
