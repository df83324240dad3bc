"""What each controller node of the graph computes, and when, without ROS: one component per
node (after Drake's LeafSystem and ros2_control's controllers: it declares the inputs it reads and
the outputs it writes; update() is its lockstep step, tick() its free-running one). The nodes
(sprbm_control/ros/nodes.py) turn messages into a component's inputs and its outputs into
messages; the free-running model (sprbm_bringup/delayed.py) runs the same components on modelled
or recorded message delays, so that the two cannot drift apart.

A component's inputs are a view of its inputs by kind: lockstep, one step's (k, data, has(kinds):
sprbm_sim.ros.common.StepInputs); free-running, the newest of each kind (data, steps: the step of
each, has(kinds), age(k, kinds): LatestInputs). Its outputs go out through emit(kind, to, k,
value), tagged with the step of the sensors they came from:

  kind   to          value                         read by (its input kind there)
  in     child       (V, V_t) of its attach link   the child joint ("in")
  out    parent      HybridOutbound (Eq. (25))     the parent joint or the bus ("out" + sender)
  fwd    child       (a0, a1)                      the child joint ("fwd")
  tau    joint       (u0, u1)                      the allocator (the joint's name)
  map    -           G_IM (nj, n_motors)           the allocator ("map")
  u_b    -           the bus wrench (6)            the simulator and the centralized node ("u_b")
  u_M    -           the motor torques             the simulator ("u_M")

The simulator's outputs, every step: "sens" (each joint's own readings (q, v, ft)), BUS (the
bus's navigation state (bus_q, bus_v)), "state" (the whole (q, v), the ground truth).
tick() returns the age in steps of the oldest input it used, or None when it did not step; a
component counts what goes wrong on its `diag` (count(kind), report(kind, message, level)), the
node's Diagnostics in a node.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from sprbm_sim.spatial import quat_to_rot
from sprbm_sim.topology import BUS, topology

from .bus_rooted import HybridOutbound
from .distributed import BusRootCore, JointCore, gains_row, warm_up_core
from .registry import controller_class

SENSOR_INPUTS = ("sens", BUS, "state")       # what the simulator sends (module docstring)


class Counts:
    """A component's diagnostics outside a node: counts by kind, the last report's message."""

    def __init__(self):
        self.counts, self.last = Counter(), {}

    def count(self, kind, n=1):
        self.counts[kind] += n

    def report(self, kind, message, level=1, stamp=None):
        self.counts[kind] += 1
        self.last[kind] = message


class Plans:
    """The mission plan as the nodes build it from the nominal model and the scenario, once for
    every component that reads it: `open` (the desired motion of the independent joints and of
    the bus) and `closed` (every joint's desired configuration, the closure solved: the
    schedules tabulated before the run)."""

    def __init__(self, nominal, sc):
        self.nominal, self.sc = nominal, sc
        self._open = self._closed = None

    @property
    def open(self):
        from .trajectory import DesiredTrajectory
        if self._open is None:
            self._open = DesiredTrajectory(self.nominal, self.sc, table=False)
        return self._open

    @property
    def closed(self):
        from .trajectory import DesiredTrajectory
        if self._closed is None:
            self._closed = DesiredTrajectory(self.nominal, self.sc)
        return self._closed


class JointComponent:
    """An independent joint's controller (joint_controller): a recursive law's three passes on
    its JointCore, or a distributed law's JointPart; its own subsystem's parameters (`sub`) and
    its own joint's desired motion only."""

    def __init__(self, sub, nominal, plans, law, gain_kwargs=None, failed=()):
        joints = topology(nominal).joints
        self.joint, self.sub, self.law = sub.joint, sub, law
        index = joints.index(self.joint)
        self.recursive = controller_class(law).graph == "recursive"
        self.desired = np.ascontiguousarray(plans.open.independent_table()[:, index, :])    # (n, 3)
        self.diag = Counts()
        self.k, self.passes = -1, 0             # the step update() works on, its passes done (1-3)
        if self.recursive:
            kind = controller_class(law).law
            self.core = JointCore(sub, kind, gains_row(kind, index, **(gain_kwargs or {})), failed)
            warm_up_core(self.core)
            self.p1 = frozenset(["sens", BUS if self.core.parent is None else "in"])
            self.p2 = frozenset([f"out{ch}" for ch in self.core.children] + ["sens"])
            self.p3 = frozenset(["fwd"])
            self.reads = self.p1 | self.p2 | self.p3
        else:
            # the DFT: its columns of M_ii and F*, tabulated before the run along the closed plan
            self.part = controller_class(law).joint_part(nominal, self.joint, plans.closed, **(gain_kwargs or {}))
            self.reads = frozenset(["sens"])

    def _desired(self, k):
        return self.desired[min(k, len(self.desired) - 1)]

    @property
    def _passes(self):
        return ((self.p1, self._inbound), (self.p2, self._outbound), (self.p3, self._forward))

    def update(self, inp, emit):
        """lockstep: as far as step k's inputs allow (each pass once its inputs are in)."""
        d, k = inp.data, inp.k
        if k != self.k:                         # a new step (its sensors opened it)
            self.k, self.passes = k, 0
        if self.passes == 3 or "sens" not in d:
            return
        if not self.recursive:
            self._distributed(k, d, emit)
            self.passes = 3
            return
        for n, (keys, run) in enumerate(self._passes):
            if self.passes > n:
                continue
            if not inp.has(keys):
                return
            run(k, d, emit)
            self.passes = n + 1

    def tick(self, inp, emit):
        """free-running: the three passes at once on the newest messages (each from whatever step
        it came), once new sensors are in; a pass whose input has not come yet waits for the next
        new sensors (counted "input missing"), and the last torque holds."""
        if "sens" not in inp.data or inp.steps["sens"] == self.k:
            return None
        self.k = k = inp.steps["sens"]
        if not self.recursive:
            self._distributed(k, inp.data, emit)
            return 0
        for keys, run in self._passes:
            if not inp.has(keys):
                self.diag.count("input missing")
                return None
            run(k, inp.data, emit)
        return inp.age(k, self.reads)

    def _distributed(self, k, d, emit):
        q, v, ft = d["sens"]
        emit("tau", self.joint, k, (float(self.part.update(k, q, v, ft, self._desired(k))), 0.0))

    def _inbound(self, k, d, emit):             # pass 1, root -> end: the twists
        core = self.core
        q, v, _ = d["sens"]
        core.measure(q, v, self._desired(k))
        V, V_t = BusRootCore.twist(d[BUS][1]) if core.parent is None else d["in"]
        for ch, value in core.inbound(V, V_t).items():
            emit("in", ch, k, value)

    def _outbound(self, k, d, emit):            # pass 2, end -> root (Eq. (25))
        core = self.core
        core.sense(d["sens"][2])
        emit("out", core.parent or BUS, k, core.backward({ch: d["out" + ch] for ch in core.children}))

    def _forward(self, k, d, emit):             # pass 3, root -> end: the accelerations, the torque
        msgs, (u0, u1) = self.core.forward(*d["fwd"])
        for ch, value in msgs.items():
            emit("fwd", ch, k, value)
        emit("tau", self.joint, k, (float(u0), float(u1)))


class BusComponent:
    """The bus's controller (bus_controller): Eqs. (44)-(45) on its navigation state and, for a
    recursive law, the recursion's root (pass 2 -> pass 3) with this step's u_b; the bus's own
    parameters (`bus`, its SubsystemModel) only."""

    def __init__(self, bus, plans, recursive):
        from .bus import BusController
        self.bus_table = plans.open.bus_table()
        self.law = BusController(float(bus.mass[0]), bus.J_C[0].copy())
        self.root = BusRootCore(bus)
        self.recursive = recursive
        self.children = list(bus.children)
        self.outs = frozenset("out" + ch for ch in self.children) if recursive else frozenset()
        self.reads = frozenset([BUS]) | self.outs
        self.diag = Counts()
        self.k, self.sent_fwd, self.u_b = -1, -1, None
        eye, z = np.eye(3), np.zeros(3)         # the kernels' warm-up (compile or cache load)
        u_b = self.law.update(z, eye, z, z, self._desired(0))
        self.root.accelerations(np.zeros(6), u_b, HybridOutbound(np.eye(6), np.zeros(6), np.zeros(6)))

    def _desired(self, k):
        k = min(k, len(self.bus_table[0]) - 1)
        return tuple(x[k] for x in self.bus_table)

    def update(self, inp, emit):
        """lockstep: the step's bus wrench as soon as its state is in, the root's pass once the
        outbound passes are."""
        k, d = inp.k, inp.data
        if k != self.k:
            self._wrench(k, d[BUS], emit)
        if self.recursive and self.sent_fwd != k and inp.has(self.outs):
            self._forward(k, d, emit)

    def tick(self, inp, emit):
        """free-running: the bus wrench on the newest navigation state, once a new one is in, and
        the root's forward pass on the newest outbound passes."""
        if BUS not in inp.data or inp.steps[BUS] == self.k:
            return None
        self._wrench(inp.steps[BUS], inp.data[BUS], emit)
        if not self.recursive:
            return 0
        if not inp.has(self.outs):
            self.diag.count("input missing")
            return None
        self._forward(self.k, inp.data, emit)
        return inp.age(self.k, self.outs)

    def _wrench(self, k, state, emit):          # Eqs. (44)-(45)
        self.k = k
        bq, bv = state
        self.u_b = self.law.update(bq[:3], quat_to_rot(bq[3:7]), bv[:3], bv[3:6], self._desired(k))
        emit("u_b", None, k, self.u_b)

    def _forward(self, k, d, emit):
        a0, a1 = self.root.root.accelerations(BusRootCore.twist(d[BUS][1])[0], self.u_b,
                                              [d["out" + ch] for ch in self.children])
        for ch in self.children:
            emit("fwd", ch, k, (a0, a1))
        self.sent_fwd = k


class AllocatorComponent:
    """The allocator: u_I (or the recursion's torque parts) to the motors u_M by the controller's
    declared allocation (allocation.allocate_into, as the offline loop); the joints' torques only
    (and a centralized controller's G_IM of the step)."""

    def __init__(self, nominal, plans, law, failed=()):
        self.mode = controller_class(law).allocation
        self.model, self.joints, self.motors = nominal, topology(nominal).joints, nominal.motors
        self.table = None
        if self.mode == "desired":              # Eq. (5) along the desired motion, tabulated before the run
            from .allocation import allocation_table
            self.table = allocation_table(nominal, plans.closed.q)
        self.set_failed(failed)
        self.reads = frozenset(self.joints) | (frozenset(["map"]) if self.mode == "measured" else frozenset())
        self.diag = Counts()
        self.sent = -1
        self._A = np.zeros((len(self.joints), len(self.motors)))
        nj, nm = len(self.joints), len(self.motors)          # the kernel's warm-up
        from .allocation import allocate_into
        allocate_into(self.al, np.eye(nj, nm), 0, np.zeros(nj), np.ones((nj, 2)), np.zeros(nm))

    def set_failed(self, failed):
        """The allocation without the failed motors from the next step (ValueError, nothing
        changed, when they leave a joint unactuated)."""
        from .allocation import allocation_data
        self.al = allocation_data(self.mode, self.model, [f for f in failed if f], table=self.table)
        self.failed = [f for f in failed if f]

    def update(self, inp, emit):
        if self.sent != inp.k and inp.has(self.reads):
            self._allocate(inp.k, inp.data, emit)

    def tick(self, inp, emit):
        """free-running: the newest torque of every joint (and map), from whichever steps they
        came, as step k = the newest of them, once one is new."""
        if not inp.has(self.reads):
            return None
        k = max(inp.steps[j] for j in self.joints)
        if k == self.sent:
            return None
        self._allocate(k, inp.data, emit)
        return inp.age(k, self.reads)

    def _allocate(self, k, d, emit):
        from .allocation import allocate_into
        parts = np.array([d[j] for j in self.joints])
        u_M = np.zeros(len(self.motors))
        if not allocate_into(self.al, d.get("map", self._A), k, np.ascontiguousarray(parts[:, 0]), parts, u_M):
            self.diag.report("allocation failure", f"step {k}: the working motors do not span the joints", level=2)
            return
        emit("u_M", None, k, u_M)
        self.sent = k


class CentralizedComponent:
    """A centralized controller (centralized_controller; cft, Eqs. (46)-(47)): the whole state
    (the ground truth) and the whole nominal model; it sends the allocator the step's G_IM of
    Eq. (5) with the torques. One that reads "bus_wrench" steps once this step's u_b is in too."""

    def __init__(self, nominal, plans, law, gain_kwargs=None, failed=()):
        from sprbm_sim.data import Data, motor_map
        from .interface import step_input, step_output
        self.model, self.law = nominal, law
        self.joints = topology(nominal).joints
        self.plan = plans.closed
        self.ctrl = controller_class(law)(nominal, failed_motors=failed, **(gain_kwargs or {})).configure(self.plan)
        self.motor_map = motor_map(nominal)
        self.A = np.zeros((len(self.joints), len(nominal.motors)))
        self.reads = frozenset(["state"]) | (frozenset(["u_b"]) if "bus_wrench" in self.ctrl.reads else frozenset())
        self._data = Data(nominal)              # G_IM's workspace
        self._inp, self._out = step_input(nominal), step_output(nominal)
        self.diag = Counts()
        self.last = -1
        self.step(0, self.plan.q0, np.zeros(nominal.nv))     # the kernels' warm-up

    def step(self, k, q, v, u_b=None):
        """u_I of step k (the controller's own step, as offline) and, in self.A, the G_IM of
        Eq. (5) at q."""
        from .allocation import G_IM_kernel, closure_terms
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)    # noqa: E731
        des_q, des_v, des_a = self.plan.sparse_at(k)
        inp = self._inp._replace(k=int(k), q=f(q), v=f(v), des_q=des_q, des_v=des_v, des_a=des_a,
                                 joints=f(self.plan.independent_at(k)), u_b=np.zeros(6) if u_b is None else f(u_b))
        self.ctrl.step(inp, self._out)
        G, J_axis = closure_terms(self.model, q, self._data)
        G_IM_kernel(G, J_axis, *self.motor_map, self.A)
        return self._out.u_I

    def update(self, inp, emit):
        if self.last != inp.k and inp.has(self.reads):
            self._run(inp.k, inp.data, emit)

    def tick(self, inp, emit):
        """free-running: a step on the newest state (and bus wrench), once a new state is in."""
        if not inp.has(self.reads) or inp.steps["state"] == self.last:
            return None
        self._run(inp.steps["state"], inp.data, emit)
        return inp.age(self.last, self.reads)

    def _run(self, k, d, emit):
        self.last = k
        q, v = d["state"]
        u = self.step(k, q, v, d.get("u_b"))
        emit("map", None, k, self.A)
        for i, j in enumerate(self.joints):
            emit("tau", j, k, (float(u[i]), 0.0))


def routes(kind, sender, to):
    """The (node, input kind) pairs an output of `sender` (a joint's name for a joint controller)
    reaches (module docstring's table); node names as sprbm_control.graph names them, the
    simulator "simulator"."""
    from .graph import JOINT_NODE
    if kind in ("in", "fwd"):
        return [(JOINT_NODE + to, kind)]
    if kind == "out":
        return [("bus_controller" if to == BUS else JOINT_NODE + to, "out" + sender)]
    if kind == "tau":
        return [("allocator", to)]
    if kind == "map":
        return [("allocator", "map")]
    if kind == "u_b":
        return [("simulator", "u_b"), ("centralized_controller", "u_b")]
    if kind == "u_M":
        return [("simulator", "u_M")]
    raise ValueError(f"unknown output kind {kind!r}")


def build_components(law, nominal, sc, gain_kwargs=None, failed=(), plans=None):
    """{node name: component} of `law`'s graph on the nominal model (sprbm_control.graph's
    description), as its nodes build them (each joint's from its own subsystem's slice of the
    model); plans: the shared Plans (default: made here)."""
    from sprbm_sim.subsystem import SubsystemModel
    from .graph import controller_nodes
    plans = plans or Plans(nominal, sc)
    kind = controller_class(law).graph
    sub = lambda j: SubsystemModel.from_model(nominal, j)    # noqa: E731
    out = {}
    for n in controller_nodes(law, nominal):
        if n.executable == "joint_controller":
            out[n.name] = JointComponent(sub(n.parameters["joint"]), nominal, plans, law, gain_kwargs, failed)
        elif n.executable == "bus_controller":
            out[n.name] = BusComponent(sub(BUS), plans, kind == "recursive")
        elif n.executable == "allocator":
            out[n.name] = AllocatorComponent(nominal, plans, law, failed)
        else:
            out[n.name] = CentralizedComponent(nominal, plans, law, gain_kwargs, failed)
    return out
