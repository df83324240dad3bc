"""Reading the graph's sensor messages straight from their serialized bytes (ROS-free).

rclpy turns every message it takes into Python objects, sub-message by sub-message: a
nav_msgs/Odometry costs ~70 us to deserialize here, a SubsystemSensors ~45 us, while the
controllers need a few numbers of each. A subscription made with raw=True hands over the CDR
bytes instead (sprbm_sim.ros.common.data_subscription), and these readers take the fields at their
offsets in about a fifth of that. The layout is the ROS 2 default, XCDR1: a 4-byte
encapsulation header (its second byte 1: little-endian, 0: big-endian), then each field aligned
to its own size, counted from the end of that header. Tested against rclpy's serialization.
"""
from __future__ import annotations

import struct

import numpy as np


class CDRError(ValueError):
    pass


_LE = (struct.Struct("<I").unpack_from, struct.Struct("<iII").unpack_from, struct.Struct("<Q").unpack_from, "<f8")
_BE = (struct.Struct(">I").unpack_from, struct.Struct(">iII").unpack_from, struct.Struct(">Q").unpack_from, ">f8")


def _order(b):
    if len(b) < 4:
        raise CDRError("shorter than the encapsulation header")
    return _LE if b[1] & 1 else _BE


def _pad(o, n):
    return o + (-(o - 4)) % n


def _string(b, o, f):
    o = _pad(o, 4)
    n = f[0](b, o)[0]
    if n == 0 or o + 4 + n > len(b):
        raise CDRError("string past the end of the message")
    return bytes(b[o + 4:o + 3 + n]).decode(), o + 4 + n


def _strings(b, o, f):
    o = _pad(o, 4)
    k = f[0](b, o)[0]
    o += 4
    out = []
    for _ in range(k):
        s, o = _string(b, o, f)
        out.append(s)
    return out, o


def _doubles(b, o, f, n=None):
    """n doubles (a fixed-size array), or a sequence (its length first) when n is None."""
    if n is None:
        o = _pad(o, 4)
        n = f[0](b, o)[0]
        o += 4
    if n == 0:
        return np.zeros(0), o
    o = _pad(o, 8)
    if o + 8 * n > len(b):
        raise CDRError("array past the end of the message")
    return np.frombuffer(b, dtype=f[3], count=n, offset=o), o + 8 * n


def _header(b, o, f):
    """A std_msgs/Header: ((sec, nanosec), offset after it); its frame_id is skipped."""
    o = _pad(o, 4)
    if o + 12 > len(b):
        raise CDRError("header past the end of the message")
    sec, nsec, n = f[1](b, o)
    if o + 12 + n > len(b):
        raise CDRError("frame_id past the end of the message")
    return (sec, nsec), o + 12 + n


def odometry(data):
    """(stamp (sec, nanosec), bus_q (7): position and quaternion [w, x, y, z], bus_v (6): the
    twist [linear; angular] in the child frame) of a serialized nav_msgs/Odometry."""
    f = _order(data)
    st, o = _header(data, 4, f)
    _, o = _string(data, o, f)                      # child_frame_id
    pose, o = _doubles(data, o, f, 7)               # position xyz, orientation xyzw
    o += 8 * 36 + (-(o - 4)) % 8                    # pose covariance
    twist, o = _doubles(data, o, f, 6)
    return st, np.array([pose[0], pose[1], pose[2], pose[6], pose[3], pose[4], pose[5]]), np.array(twist)


def subsystem_sensors(data):
    """The fields of a serialized sprbm_interfaces/SubsystemSensors, as a tuple: (step,
    subsystem, joint names, position, velocity, spherical, orientation, angular_velocity,
    ft_sensors, ft); the arrays are views into `data`."""
    f = _order(data)
    _, o = _header(data, 4, f)
    o = _pad(o, 8)
    if o + 8 > len(data):
        raise CDRError("step past the end of the message")
    step = f[2](data, o)[0]
    sub, o = _string(data, o + 8, f)
    _, o = _header(data, o, f)                      # joints: sensor_msgs/JointState
    names, o = _strings(data, o, f)
    pos, o = _doubles(data, o, f)
    vel, o = _doubles(data, o, f)
    _, o = _doubles(data, o, f)                     # effort
    sph, o = _strings(data, o, f)
    ori, o = _doubles(data, o, f)
    av, o = _doubles(data, o, f)
    fts, o = _strings(data, o, f)
    ft, o = _doubles(data, o, f)
    return step, sub, names, pos, vel, sph, ori, av, fts, ft


class Patched:
    """A serialized message of fixed layout, rewritten in place: its stamps and doubles at the
    offsets its template writer recorded, so that a publisher sends this step's bytes (rclpy's
    publish takes bytes) without building Python message objects; the simulator's /tf and
    /joint_states (robot_state.py) are built so, ~20 transforms a step. The templates are written
    here (tf_message, joint_state), padding zeroed: rclpy's serialize_message leaves its padding
    bytes as they were in memory, and a message's bytes must be the same in every run."""

    def __init__(self, template, stamps, doubles):
        self.buf = bytearray(template)
        self._u32 = np.frombuffer(self.buf, dtype="<u4", count=len(self.buf) // 4)
        self._f64 = np.frombuffer(self.buf, dtype="<f8", offset=4, count=(len(self.buf) - 4) // 8)
        self._sec = np.asarray(stamps, dtype=np.int64) // 4
        offsets = np.asarray(doubles, dtype=np.int64).ravel()
        if np.any((offsets - 4) % 8) or np.any(self._sec * 4 != np.asarray(stamps)):
            raise CDRError("a field off its alignment")
        self._dbl = (offsets - 4) // 8

    def fill(self, sec, nanosec, values):
        """The message's bytes with every stamp (sec, nanosec) and the doubles `values` (in the
        order of the template's offsets)."""
        self._u32[self._sec] = sec
        self._u32[self._sec + 1] = nanosec
        self._f64[self._dbl] = values
        return bytes(self.buf)


class _Writer:
    """Little-endian XCDR1 with zeroed padding, recording where the stamps and doubles go."""

    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")
        self.stamps, self.double_at = [], []

    def _align(self, n):
        self.b += bytes((-(len(self.b) - 4)) % n)

    def u32(self, v):
        self._align(4)
        self.b += struct.pack("<I", v)

    def string(self, text):
        data = text.encode() + b"\x00"
        self.u32(len(data))
        self.b += data

    def header(self, frame_id):
        self._align(4)
        self.stamps.append(len(self.b))
        self.b += bytes(8)
        self.string(frame_id)

    def doubles(self, n, sequence):
        if sequence:
            self.u32(n)
        if n:
            self._align(8)
        self.double_at.append(np.arange(len(self.b), len(self.b) + 8 * n, 8))
        self.b += bytes(8 * n)


def tf_message(frames):
    """A Patched tf2_msgs/TFMessage of one transform per (parent, child) frame pair; its doubles
    per transform: translation x y z, rotation x y z w."""
    w = _Writer()
    w.u32(len(frames))
    for parent, child in frames:
        w.header(parent)
        w.string(child)
        w.doubles(7, sequence=False)
    return Patched(bytes(w.b), w.stamps, np.concatenate(w.double_at))


def joint_state(names):
    """A Patched sensor_msgs/JointState of `names`; its doubles: the positions, then the velocities
    (no efforts)."""
    w = _Writer()
    w.header("")
    w.u32(len(names))
    for n in names:
        w.string(n)
    w.doubles(len(names), sequence=True)
    w.doubles(len(names), sequence=True)
    w.doubles(0, sequence=True)
    return Patched(bytes(w.b), w.stamps, np.concatenate(w.double_at))
