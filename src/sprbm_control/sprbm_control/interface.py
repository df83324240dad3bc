"""What every controller of the five independent joints (theta_1, theta_11, theta_21, theta_31,
theta_12B) implements, and what it is given (docs/controllers.md: how to add one).

After ros2_control's ControllerInterface and Pinocchio's (model, data) split: a controller is
built from the nominal model (its on_configure), may tabulate what it needs before the run
(configure(trajectory)), and computes each control step in update(measurement, desired, u_b),
returning u_I (5, the independent-joint torques of Eq. 5). Where it runs in the node graph is
its `graph`:
- "centralized": the whole controller in one node that reads the whole state (`cft`);
- "distributed": a per-joint part in each joint process, built by joint_part() and fed its own
  subsystem's sensors only; u_I goes to the allocator's Eq. (5) along the desired motion (`dft`);
- "recursive": the bus-rooted recursion's cores in the joint processes and the bus node (`rft`);
- "offline": not in the graph (the paper's recursion, which needs the whole model and the F/T
  readings in one place).
A controller registers itself under its name with sprbm_control.registry.register.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sprbm_sim.sensors import SensorReadings
from sprbm_sim.topology import topology


@dataclass
class Measurement:
    """What the controllers get at a control step (Section II-B). `readings`: every subsystem's
    own sensors and the bus's navigation state (sprbm_sim.sensors), what the decentralized
    controllers read. q, v, ft, cut_angles: the whole state and the F/T readings at C1-C3
    ([moment; force], side a's cut frame), what a centralized controller (and the paper's
    recursion, which runs the whole model's kinematics) reads."""
    k: int
    t: float
    q: np.ndarray          # (29,)
    v: np.ndarray          # (25,)
    ft: np.ndarray         # (3, 6)
    cut_angles: np.ndarray = None   # (3,) C1-C3 encoder angles (from q by kinematics when None)
    independent_forces: object = None  # u_M -> u_I (Eq. 5) at this state, for reporting u_I
    readings: SensorReadings = None


@dataclass
class Desired:
    q: np.ndarray          # (29,) desired configuration (closed)
    v: np.ndarray          # (25,)
    a: np.ndarray          # (25,) desired accelerations; bus entries: the bus's desired q_b'
    joints: np.ndarray = None   # (5, 3) each independent joint's (theta_d, theta_d', theta_d'')


def independent_errors(model, meas, des):
    """x1 = theta_I - theta_d,I, x2 = q_I - q_d,I (Section III-C), in the subsystems' order."""
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    return meas.q[iq] - des.q[iq], meas.v[iv] - des.v[iv], des.a[iv]




class Controller:
    """The base of every controller (module docstring). Subclasses set `graph` and implement
    update(); __init__(model_nominal, failed_motors=()) is its configuration from the model."""

    graph = "centralized"
    returns_motor_torques = False       # True: update() also sets self.motor_torques (u_M)
    compiled_kind = None                # a branch of the compiled offline loop, for the built-ins
    needs_bus_wrench = False            # True: update() needs this step's u_b (the graph waits for it)
    # what the report says of it (sprbm_bringup/report.py): which of the paper's four it is
    # ("CFT", "DFT", "RPD", "RFT" or None), its set ("printed": the equations as printed;
    # "alternative": another reading of an ambiguous printed equation; "improved"), the readings
    # of the printed equations it uses, and its changes from them as (what, why, equation)
    family = None
    variant = None
    reading = ""
    changes = ()

    def __init__(self, model_nominal, failed_motors=()):
        self.model = model_nominal
        self.failed_motors = tuple(failed_motors)

    def configure(self, trajectory):
        """Before the run: tabulate whatever the controller knows in advance (default: nothing)."""
        return self

    def update(self, meas: Measurement, des: Desired, u_b=None):
        """u_I (5) of this step."""
        raise NotImplementedError


class JointPart:
    """A distributed controller's share in one joint process: update(k, q, v, ft, desired) ->
    the joint's torque u_i, from its own subsystem's readings (sprbm_sim.subsystem's layout: q[0],
    v[0] are its own joint's angle and rate) and its own desired (theta, theta', theta'')."""

    def update(self, k, q, v, ft, desired):
        raise NotImplementedError
