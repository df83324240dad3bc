"""What every controller of the independent joints implements (docs/controllers.md: how to add one).

After ros2_control's ControllerInterface and Drake's LeafSystem: a controller is built from the
nominal model (its on_configure), may tabulate what it needs before the run
(configure(trajectory)), and DECLARES what it reads and how its torques reach the motors:

- `reads`: a subset of READS, the inputs of its step that it uses:
    "readings"    every subsystem's own sensors and the bus's navigation state (decentralized)
    "state"       the whole state q, v (centralized: one place that sees the whole robot)
    "ft"          the F/T readings and cut angles at the cut joints, beside the whole state
    "bus_wrench"  this step's bus wrench u_b (Eq. (45))
- `allocation`: one of ALLOCATIONS, how its output becomes the motor torques u_M:
    "measured"    Eq. (5) at the measured state, u_M = G_IM(q)^+ u_I
    "desired"     Eq. (5) along the desired motion, tabulated before the run (what a distributed
                  allocator can know)
    "recursion"   the bus-rooted recursion's torque parts (u0, u1) combined, u = u0 + u_C u1
  (sprbm_control.allocation.allocate_into does all three, for the offline loop and the graph's
  allocator alike, so that offline and graph agree by construction.)

and provides ONE control step, `step(inp, out)`: inp a StepInput, out a StepOutput (u_I, or the
parts for "recursion"). Where it pays, also its compiled form, `compiled()` -> (kernel, data):
kernel(data, inp, out) is a numba function with the one signature of step_signature(data); the
compiled closed loop calls it (sprbm_bringup/closed_loop.py) and so does step(). Where it runs in
the node graph (`graph`) follows from the declaration:
- "recursive"   (allocation "recursion"): the recursion's cores in the joint processes (rft, rpd)
- "offline"     (reads "ft"): no node has every cut's F/T readings beside the state (the paper's recursion);
                or a controller that says so (offline_only: its nodes are not written yet)
- "centralized" (reads "state"): one node reads the whole state (cft, jpd)
- "distributed" (reads "readings" only): a JointPart in each joint process (dft; DistributedController)
A controller registers itself under its name with sprbm_control.registry.register.
"""
from __future__ import annotations

import inspect
from typing import NamedTuple

import numpy as np

from sprbm_sim.data import Data
from sprbm_sim.sensors import SensorReadings
from sprbm_sim.topology import topology

READS = ("readings", "state", "ft", "bus_wrench")
ALLOCATIONS = ("measured", "desired", "recursion")


class StepInput(NamedTuple):
    """One control step's inputs (the loop and the nodes fill what the controller reads; the rest
    is zeros). The whole state and the F/T readings are as measured (sensor noise included)."""
    k: int                      # the step
    readings: SensorReadings    # every subsystem's own sensors, stacked (sprbm_sim.sensors)
    q: np.ndarray               # (nq,) the whole configuration
    v: np.ndarray               # (nv,) the whole velocity
    ft: np.ndarray              # (nc, 6) the F/T readings at the cut joints ([moment; force], side a)
    cut_angles: np.ndarray      # (nc,) the cut joints' encoder angles
    des_q: np.ndarray           # (nq,) the desired configuration (closed)
    des_v: np.ndarray           # (nv,)
    des_a: np.ndarray           # (nv,) desired accelerations; bus entries: the bus's desired q_b'
    joints: np.ndarray          # (nj, 3) each independent joint's (theta_d, theta_d', theta_d'')
    u_b: np.ndarray             # (6,) this step's bus wrench


class StepOutput(NamedTuple):
    u_I: np.ndarray             # (nj,) the independent-joint torques (allocations "measured", "desired")
    parts: np.ndarray           # (nj, 2) each joint's torque parts (u0, u1) (allocation "recursion")


def step_input(model, readings=None):
    """A StepInput of zeros sized for `model` (readings: its layout's empty readings, or given)."""
    nj = len(topology(model).joints)
    if readings is None:
        readings = Data(model).layout.empty()
    z = np.zeros
    return StepInput(0, readings, z(model.nq), z(model.nv), z((model.nc, 6)), z(model.nc), z(model.nq), z(model.nv),
                     z(model.nv), z((nj, 3)), z(6))


def step_output(model):
    nj = len(topology(model).joints)
    return StepOutput(np.zeros(nj), np.zeros((nj, 2)))


def step_signature(data, model):
    """The one signature of every compiled step: void(data, StepInput, StepOutput), for the type
    of `data` (numba types carry no sizes, so any model's arrays give the same signature)."""
    from numba import typeof, types
    return types.void(typeof(data), typeof(step_input(model)), typeof(step_output(model)))


def independent_errors(model, inp):
    """x1 = theta_I - theta_d,I, x2 = q_I - q_d,I (Section III-C) and q_d,I'', in the subsystems'
    order, from the whole state."""
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    return inp.q[iq] - inp.des_q[iq], inp.v[iv] - inp.des_v[iv], inp.des_a[iv]


class Controller:
    """The base of every controller (module docstring). Subclasses declare `reads` and
    `allocation` and implement step(); __init__(model_nominal, failed_motors=()) is its
    configuration from the model."""

    reads = frozenset({"state"})
    allocation = "measured"
    # what the report says of it (sprbm_bringup/report.py): which of the paper's four it is
    # ("CFT", "DFT", "RPD", "RFT" or None), its set ("printed": the equations as printed;
    # "alternative": another reading of an ambiguous printed equation; "improved"), the readings
    # of the printed equations it uses, and its changes from them as (what, why, equation)
    family = None
    variant = None
    reading = ""
    changes = ()

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        bad = set(cls.reads) - set(READS)
        if bad:
            raise TypeError(f"{cls.__name__}.reads: unknown input(s) {sorted(bad)}; choose from {READS}")
        if cls.allocation not in ALLOCATIONS:
            raise TypeError(f"{cls.__name__}.allocation = {cls.allocation!r}: one of {ALLOCATIONS}")
        cls.graph = graph_kind(cls)

    def __init__(self, model_nominal, failed_motors=()):
        self.model = model_nominal
        self.failed_motors = tuple(failed_motors)

    def configure(self, trajectory):
        """Before the run: tabulate whatever the controller knows in advance (default: nothing)."""
        return self

    def step(self, inp: StepInput, out: StepOutput):
        """One control step: write out.u_I (or out.parts, allocation "recursion")."""
        raise NotImplementedError

    def compiled(self):
        """(kernel, data) of the compiled step, or None (the loop then runs step() from Python)."""
        return None

    def records(self):
        """{name: (n, ...) array}: what the controller recorded at each step of the run (its
        estimates), which the run's results carry beside the loop's records (default: none)."""
        return {}


def has_compiled_step(cls):
    """Whether a controller class provides a compiled form of its step (overrides compiled())."""
    return cls.compiled is not Controller.compiled


def graph_kind(cls):
    """Where a controller class runs in the node graph, from its declaration (module docstring)."""
    if getattr(cls, "offline_only", False):
        return "offline"
    if cls.allocation == "recursion":
        return "recursive"
    if "ft" in cls.reads:               # no node has every cut's F/T readings in one place
        return "offline"
    if "state" in cls.reads:
        return "centralized"
    return "distributed"


Controller.graph = graph_kind(Controller)


class KernelController(Controller):
    """A controller whose step is its compiled kernel: subclasses set self.kernel and self.data
    (a NamedTuple of its arrays) in __init__ or configure; step() calls the same kernel."""

    kernel = None

    def step(self, inp, out):
        self.compiled()[0](self.data, inp, out)

    def compiled(self):
        # the class's kernel as it is (a numba dispatcher read through an instance is a bound method)
        k = inspect.getattr_static(self, "kernel")
        return (k.__func__ if isinstance(k, staticmethod) else k), self.data


class JointPart:
    """A distributed controller's share in one joint process: update(k, q, v, ft, desired) ->
    the joint's torque u_i, from its own subsystem's readings (sprbm_sim.subsystem's layout: q[0],
    v[0] are its own joint's angle and rate; ft its cuts' F/T readings) and its own desired
    (theta, theta', theta'')."""

    def update(self, k, q, v, ft, desired):
        raise NotImplementedError


class DistributedController(Controller):
    """A controller that is a JointPart per independent joint (the graph's joint processes run one
    each; the offline step runs them all on the same slices of the readings). A subclass writes
    joint_part (a static method) and nothing else; its torques are allocated along the desired
    motion (allocation "desired"), as the graph's allocator can."""

    reads = frozenset({"readings"})
    allocation = "desired"

    @staticmethod
    def joint_part(model_nominal, joint, trajectory, **gains):
        """The JointPart of `joint`, built from the nominal model and the desired motion (before
        the run); gains: the controller's constructor gains (ft_gains=...), when it takes any."""
        raise NotImplementedError

    def part_gains(self):
        """The gains to hand joint_part (the constructor's), {} for its own."""
        return {}

    def configure(self, trajectory):
        joints = topology(self.model).joints
        self.parts = [self.joint_part(self.model, j, trajectory, **self.part_gains()) for j in joints]
        self.layout = Data(self.model).layout
        return self

    def step(self, inp, out):
        if getattr(self, "parts", None) is None:
            raise RuntimeError(f"{type(self).__name__}: configure(trajectory) first (its joint parts are built from it)")
        for s, part in enumerate(self.parts):
            q, v, ft = self.layout.slice(inp.readings, s)
            out.u_I[s] = part.update(inp.k, q, v, ft, inp.joints[s])
