"""The robot's sensors, subsystem by subsystem (docs/decentralized.md, "Sensors").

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
plant's state: the simulator node and the closed loop (sprbm_bringup/closed_loop.py) call it;
a run's layout is its Data's (Data(model).layout).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import njit
from .subsystem import SubsystemModel
from .topology import topology


class ReadingLayout(NamedTuple):
    """Where each stacked reading comes from in the plant's state (global indices)."""
    q_src: np.ndarray           # (nq_s,) configuration coordinate of each stacked q entry (-1: an encoder)
    v_src: np.ndarray           # (nv_s,) speed of each stacked v entry (-1: an encoder's rate)
    e_src: np.ndarray           # (ne,) cut joint of each cut entry (encoder and F/T sensor)
    e_q: np.ndarray             # (ne,) where the entry's encoder angle sits in the stacked q
    e_v: np.ndarray             # (ne,) and its rate in the stacked v


class SensorReadings(NamedTuple):
    q: np.ndarray               # (nq_s,) per subsystem: joint angles, C-motor encoder angles, quaternions
    v: np.ndarray               # (nv_s,) the rates, the encoder rates, the angular velocities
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
        q_src, v_src, e_src, e_q, e_v = [], [], [], [], []
        self.q_off, self.v_off, self.e_off = [0], [0], [0]
        self.n_joints = []              # per subsystem: its revolute joints and encoders, then the spherical
        for sub in self.subsystems:
            qi, vi = sub.reading_index()
            q_local, v_local = np.full(sub.nq, -1, dtype=np.int64), np.full(sub.nv, -1, dtype=np.int64)
            for k, name in enumerate(sub.bodies):
                g = model.body(name)
                q_local[qi[k]:qi[k] + model.nq_of(g)] = model.q_idx[g] + np.arange(model.nq_of(g))
                v_local[vi[k]:vi[k] + model.nv_of(g)] = model.v_idx[g] + np.arange(model.nv_of(g))
            e_q += (len(q_src) + sub.encoders).tolist()
            e_v += (len(v_src) + sub.encoders).tolist()
            q_src += q_local.tolist()
            v_src += v_local.tolist()
            e_src += [model.cut_names.index(c) for c in sub.cuts]
            self.q_off.append(len(q_src))
            self.v_off.append(len(v_src))
            self.e_off.append(len(e_src))
            self.n_joints.append(len(sub.revolute) + len(sub.cuts))
        # each subsystem's own joint: the first revolute reading of its slice
        self.joint_q = np.array(self.q_off[:-1], dtype=np.int64)
        self.joint_v = np.array(self.v_off[:-1], dtype=np.int64)
        i = lambda x: np.array(x, dtype=np.int64)
        self.arrays = ReadingLayout(i(q_src), i(v_src), i(e_src), i(e_q), i(e_v))
        self._lay_t = tuple(self.arrays)        # gather_entry's plain tuple

    def empty(self):
        a = self.arrays
        return SensorReadings(np.zeros(a.q_src.shape[0]), np.zeros(a.v_src.shape[0]), np.zeros((a.e_src.shape[0], 6)),
                              np.zeros(7), np.zeros(6))

    def read(self, plant, out=None, cut_angles=None, cut_wrenches=None):
        """The readings of every subsystem and of the bus at the plant's current state (its cut
        angles and F/T readings, when the caller has them already)."""
        out = self.empty() if out is None else out
        d = plant.ws
        angles = plant.cut_angles() if cut_angles is None else cut_angles
        ft = plant.cut_wrenches() if cut_wrenches is None else cut_wrenches
        gather_entry(self._lay_t, plant.q, d.v, angles, d.J_axis, ft, tuple(out))
        return out

    def slice(self, readings, s):
        """Subsystem s's own readings: (q, v, ft), views into `readings` (its encoders inside q
        and v: SubsystemModel.encoders)."""
        return (readings.q[self.q_off[s]:self.q_off[s + 1]], readings.v[self.v_off[s]:self.v_off[s + 1]],
                readings.ft[self.e_off[s]:self.e_off[s + 1]])


@njit(borrow=True)
def gather_readings_kernel(lay, q, v, cut_angles, J_axis, ft_all, out):
    """Every subsystem's sensor readings and the bus's navigation state (module docstring) from
    the plant's q, v, its cut angles, cut-rate rows J_axis (nc, nv) and F/T readings (nc, 6)."""
    for k in range(lay.q_src.shape[0]):
        if lay.q_src[k] >= 0:
            out.q[k] = q[lay.q_src[k]]
    for k in range(lay.v_src.shape[0]):
        if lay.v_src[k] >= 0:
            out.v[k] = v[lay.v_src[k]]
    for e in range(lay.e_src.shape[0]):
        c = lay.e_src[e]
        out.q[lay.e_q[e]] = cut_angles[c]
        acc = 0.0
        for r in range(v.shape[0]):
            acc += J_axis[c, r] * v[r]
        out.v[lay.e_v[e]] = acc
        for i in range(6):
            out.ft[e, i] = ft_all[c, i]
    for k in range(7):
        out.bus_q[k] = q[k]
    for k in range(6):
        out.bus_v[k] = v[k]


@njit(borrow=True)
def gather_entry(layt, q, v, cut_angles, J_axis, ft_all, outt):
    """gather_readings_kernel from plain tuples (numba unboxes named ones about twice as slowly)."""
    gather_readings_kernel(ReadingLayout(*layt), q, v, cut_angles, J_axis, ft_all, SensorReadings(*outt))


class SensorNoise(NamedTuple):
    """Seeded noise on the physical sensors, per step k (one draw per sensor, so that the two
    subsystems that read one cut's encoder and F/T sensor see the same reading): every revolute
    coordinate's encoder (angle, rate), every C-motor encoder (angle, rate) and F/T sensor. The
    bus's navigation state and the spherical joints' sensors are not perturbed."""
    q: np.ndarray               # (n + 1, nq) rad on the revolute coordinates, 0 elsewhere
    v: np.ndarray               # (n + 1, nv) rad/s on the revolute speeds, 0 elsewhere
    cut: np.ndarray             # (n + 1, nc, 2) the C-motor encoders' angle and rate
    ft: np.ndarray              # (n + 1, nc, 6) the F/T readings
    on: bool


def sensor_noise(model, n, ft_std=0.0, encoder_std=0.0, seed=0):
    """SensorNoise for steps 0..n: N(0, encoder_std) on the encoders, N(0, ft_std) on the F/T
    readings, from `seed`; shapes (1, ...) of zeros when both are 0."""
    if not (ft_std >= 0 and encoder_std >= 0):
        raise ValueError(f"sensor noise: the standard deviations must be non-negative, got {ft_std}, {encoder_std}")
    on = ft_std > 0 or encoder_std > 0
    rows = n + 1 if on else 1
    rng = np.random.default_rng(seed)
    q, v = np.zeros((rows, model.nq)), np.zeros((rows, model.nv))
    rev = [b for b in range(model.nb) if model.jtype[b] == 1]
    if encoder_std > 0:
        q[:, [model.q_idx[b] for b in rev]] = rng.normal(0.0, encoder_std, (rows, len(rev)))
        v[:, [model.v_idx[b] for b in rev]] = rng.normal(0.0, encoder_std, (rows, len(rev)))
    cut = rng.normal(0.0, encoder_std, (rows, model.nc, 2)) if encoder_std > 0 else np.zeros((rows, model.nc, 2))
    ft = rng.normal(0.0, ft_std, (rows, model.nc, 6)) if ft_std > 0 else np.zeros((rows, model.nc, 6))
    return SensorNoise(q, v, cut, ft, bool(on))


@njit(borrow=True, inner=True)
def add_noise_kernel(lay, noise, k, out):
    """Adds step k's sensor noise to gathered readings (each stacked reading the noise of the
    physical sensor it comes from)."""
    if not noise.on:
        return
    for i in range(lay.q_src.shape[0]):
        if lay.q_src[i] >= 0:
            out.q[i] += noise.q[k, lay.q_src[i]]
    for i in range(lay.v_src.shape[0]):
        if lay.v_src[i] >= 0:
            out.v[i] += noise.v[k, lay.v_src[i]]
    for e in range(lay.e_src.shape[0]):
        c = lay.e_src[e]
        out.q[lay.e_q[e]] += noise.cut[k, c, 0]
        out.v[lay.e_v[e]] += noise.cut[k, c, 1]
        for j in range(6):
            out.ft[e, j] += noise.ft[k, c, j]
