"""The robot's sensors, subsystem by subsystem (README, "Sensors"; docs/decentralized.md).

Each subsystem reads the sensors on its own links, nothing else:
- an encoder at every revolute joint of its links (angle and rate, passive joints included);
- a three-axis joint sensor at every spherical joint of its links (the child link's orientation
  relative to its parent link, as a unit quaternion, and its angular velocity in the child frame);
- at every cut joint of its links, the C-motor encoder (the cut angle and its rate) and the
  six-axis F/T sensor ([moment; force] that side a exerts on side b, side a's cut frame). A cut
  joins two subsystems' links; both read its encoder and its F/T sensor.
The bus has its navigation sensors (star tracker, gyro, GNSS): its pose and twist, shared as
nav_msgs/Odometry; in the bus-rooted recursion #1 needs its twist, the bus controller the rest.

SensorReadings holds all subsystems' readings stacked in the order of the subsystems (the
layout of subsystem.stack), so one array set serves the offline loops, and a subsystem's slice
is what the simulator publishes to its joint process. gather_readings_kernel fills it from the
plant's state: the simulator node, runner.control_step and the compiled loop call it.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import njit
from .subsystem import SubsystemModel
from .topology import topology


class ReadingLayout(NamedTuple):
    """Where each stacked reading comes from in the plant's state (global indices)."""
    q_src: np.ndarray           # (nq_s,) configuration coordinate of each stacked q entry
    v_src: np.ndarray           # (nv_s,) speed of each stacked v entry
    e_src: np.ndarray           # (ne,) cut joint of each cut entry (encoder and F/T sensor)


class SensorReadings(NamedTuple):
    q: np.ndarray               # (nq_s,) joint angles, then spherical quaternions, subsystem after subsystem
    v: np.ndarray               # (nv_s,) the rates and angular velocities
    enc: np.ndarray             # (ne,) cut angles (C-motor encoders), per cut entry
    enc_rate: np.ndarray        # (ne,)
    ft: np.ndarray              # (ne, 6) F/T readings [moment; force], per cut entry
    bus_q: np.ndarray           # (7,) bus position (inertial) and quaternion [w, x, y, z]
    bus_v: np.ndarray           # (6,) bus [v_b; omega_b], bus frame


class SensorLayout:
    """The subsystems' sensors of a model: what each reads and where it sits in the stack."""

    def __init__(self, model, subsystems=None):
        topo = topology(model)
        self.model = model
        self.joints = topo.joints
        self.subsystems = [SubsystemModel.from_model(model, j) for j in self.joints] if subsystems is None \
            else list(subsystems)
        q_src, v_src, e_src = [], [], []
        self.q_off, self.v_off, self.e_off = [0], [0], [0]
        for sub in self.subsystems:
            qi, vi = sub.reading_index()
            q_local, v_local = np.zeros(sub.nq, dtype=np.int64), np.zeros(sub.nv, dtype=np.int64)
            for k, name in enumerate(sub.bodies):
                g = model.body(name)
                q_local[qi[k]:qi[k] + model.nq_of(g)] = model.q_idx[g] + np.arange(model.nq_of(g))
                v_local[vi[k]:vi[k] + model.nv_of(g)] = model.v_idx[g] + np.arange(model.nv_of(g))
            q_src += q_local.tolist()
            v_src += v_local.tolist()
            e_src += [model.cut_names.index(c) for c in sub.cuts]
            self.q_off.append(len(q_src))
            self.v_off.append(len(v_src))
            self.e_off.append(len(e_src))
        # each subsystem's own joint: the first revolute reading of its slice
        self.joint_q = np.array(self.q_off[:-1], dtype=np.int64)
        self.joint_v = np.array(self.v_off[:-1], dtype=np.int64)
        self.arrays = ReadingLayout(np.array(q_src, dtype=np.int64), np.array(v_src, dtype=np.int64),
                                    np.array(e_src, dtype=np.int64))

    def empty(self):
        n = lambda a: np.zeros(a.shape[0])
        a = self.arrays
        return SensorReadings(n(a.q_src), n(a.v_src), n(a.e_src), n(a.e_src), np.zeros((a.e_src.shape[0], 6)),
                              np.zeros(7), np.zeros(6))

    def read(self, plant, out=None):
        """The readings of every subsystem and of the bus at the plant's current state."""
        out = self.empty() if out is None else out
        d = plant.data
        gather_readings_kernel(self.arrays, plant.q, d.v, plant.cut_angles(), d.J_axis, plant.cut_wrenches(), out)
        return out

    def slice(self, readings, s):
        """Subsystem s's own readings: (q, v, enc, enc_rate, ft), views into `readings`."""
        q0, q1 = self.q_off[s], self.q_off[s + 1]
        v0, v1 = self.v_off[s], self.v_off[s + 1]
        e0, e1 = self.e_off[s], self.e_off[s + 1]
        return (readings.q[q0:q1], readings.v[v0:v1], readings.enc[e0:e1], readings.enc_rate[e0:e1],
                readings.ft[e0:e1])


@njit(borrow=True)
def gather_readings_kernel(lay, q, v, cut_angles, J_axis, ft_all, out):
    """Every subsystem's sensor readings and the bus's navigation state (module docstring) from
    the plant's q, v, its cut angles, cut-rate rows J_axis (nc, nv) and F/T readings (nc, 6)."""
    for k in range(lay.q_src.shape[0]):
        out.q[k] = q[lay.q_src[k]]
    for k in range(lay.v_src.shape[0]):
        out.v[k] = v[lay.v_src[k]]
    for e in range(lay.e_src.shape[0]):
        c = lay.e_src[e]
        out.enc[e] = cut_angles[c]
        acc = 0.0
        for r in range(v.shape[0]):
            acc += J_axis[c, r] * v[r]
        out.enc_rate[e] = acc
        for i in range(6):
            out.ft[e, i] = ft_all[c, i]
    for k in range(7):
        out.bus_q[k] = q[k]
    for k in range(6):
        out.bus_v[k] = v[k]
