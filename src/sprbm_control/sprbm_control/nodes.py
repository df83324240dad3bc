"""The controllers' nodes (the package's only rclpy import): thin adapters between messages and
the ROS-free cores of distributed.py, dft.py and controllers.py (docs/decentralized.md has, per
node, what it reads and sends).

Which nodes a controller needs is its `graph` (sprbm_control.interface; the registry names it):
joint_controller (parameter joint: 1, 11, 21, 31 or 12B; law: a recursive or distributed
                 controller, e.g. rft, rpd, dft): reads its own subsystem's sensors, the bus's
                 navigation state (#1, recursive) and its neighbours' pass messages; holds its
                 subsystem's parameters only
bus_controller   (Eqs. (44)-(45) on the bus's navigation state, and the root of the bus-rooted
                  recursion for a recursive law)
allocator        (combine u0 + u_C u1 for a recursive law, Eq. (5) along the desired motion for
                  a distributed one, Eq. (5) with the centralized node's G_IM for a centralized
                  one; failed_motors can change at run time and is announced on /failed_motors)
centralized_controller (parameter law: a centralized controller, e.g. cft, in place of the five;
                 it alone reads the ground truth)
"""
from __future__ import annotations

import math
import sys

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import String
from sprbm_interfaces.msg import (ForwardRecursion, InboundRecursion, JointTorque, MechanismState, MotorMap,
                                  MotorTorques, OutboundRecursion, SubsystemParameters, SubsystemSensors)

from sprbm_control.interface import step_input, step_output
from sprbm_control.registry import controller_class, names as controller_names
from sprbm_control.distributed import BusRootCore, JointCore, gains_row, warm_up_core
from sprbm_control.bus_rooted import HybridOutbound
from sprbm_sim.data import Data
from sprbm_sim.spatial import quat_to_rot
from sprbm_sim.subsystem import SubsystemError, SubsystemModel
from sprbm_sim.topology import BUS, topology

from sprbm_sim import cdr, topics as T
from sprbm_sim.ros import (LATCHED_QOS, Diagnostics, Loan, ParameterError, Readiness, as_sequence, data_publisher,
                            data_subscription, declare, finite, publisher, spin_node, stamp_of, step_of,
                            subscription)

def _graph(name):
    """The graph kind of a registered controller (ParameterError for an unknown one)."""
    try:
        return controller_class(name).graph
    except ValueError as exc:
        raise ParameterError(f"parameter 'law' = {name!r} is invalid: {exc}") from None


def _common(node, need_law=True, gains=False, failed_on_set=None):
    """Parameters shared by the controllers' nodes, validated at start; the nominal model (the
    node keeps only the part it needs) and the scenario. failed_on_set: failed_motors is dynamic
    (the allocator's; ros.declare's on_set)."""
    import os
    import sprbm_sim as ss
    from sprbm_sim.scenario import Scenario
    dt = declare(node, "dt", 1e-3, lambda x: x > 0, "a positive step in seconds",
                 description="the control period (the simulator's step), s")
    duration = declare(node, "duration", 20.0, lambda x: x > 0, "positive seconds",
                       description="the scenario's simulated length, s")
    ratio = declare(node, "mass_ratio", 5.0 / 6.0, lambda x: x > 0, "positive",
                    description="the nominal model's masses and inertias over the plant's (the model error)")
    model_file = declare(node, "model_file", "", lambda p: p == "" or os.path.isfile(p), "no such file",
                         description="the robot's model file (empty: the package's sprbm.yaml)")
    law = declare(node, "law", "rft", lambda x: x in controller_names(), f"one of {', '.join(controller_names())}",
                  description="the registered controller") if need_law else None
    nominal = ss.load_model(model_file or None, scale=ratio)
    # the motors' names checked at start and at every set while running (declare's check)
    failed = [f for f in declare(node, "failed_motors", [""],
                                 lambda v: all(f.lstrip("#") in nominal.motors for f in v if f),
                                 f"each one of the model's motors ({', '.join(nominal.motors)})",
                                 description="the failed motors (names, e.g. C2)"
                                 + ("; a set takes effect at the next step" if failed_on_set else ""),
                                 on_set=failed_on_set) if f]
    sc = Scenario(dt=dt, duration=duration, mass_ratio=ratio)
    out = dict(dt=dt, nominal=nominal, law=law, failed=failed, sc=sc, graph=_graph(law) if law else None)
    if gains:                   # the controllers' nodes: their gains (a gains file, sprbm_control.gains)
        out["gains"] = _gains(declare(node, "gains_file", "", lambda p: p == "" or os.path.isfile(p), "no such file",
                                      description="the controllers' gains (sprbm-experiment tune; empty: the defaults)"))
    return out


def _gains(path):
    """(values, controller named) of the gains file (sprbm_control.gains), ({}, None) for none."""
    from .gains import GainsError, load_gains
    if not path:
        return {}, None
    try:
        return load_gains(path)
    except GainsError as exc:
        raise ParameterError(f"parameter 'gains_file': {exc}") from None


def _gain_kwargs(name, gains):
    """The constructor arguments that give controller `name` the node's gains file."""
    from .gains import GainsError, controller_kwargs
    values, made_for = gains
    if made_for is not None and made_for != name:
        raise ParameterError(f"parameter 'gains_file': the file's gains are for {made_for!r}, this node runs {name!r}")
    try:
        return controller_kwargs(controller_class(name), values, name)
    except GainsError as exc:
        raise ParameterError(f"parameter 'gains_file': {exc}") from None


def _plan(nominal, sc):
    """The mission plan (desired motion of every independent joint and of the bus), known before
    the run; built from the model file's Table II states."""
    from sprbm_control.trajectory import DesiredTrajectory
    return DesiredTrajectory(nominal, sc, table=False)


# -- SubsystemParameters <-> SubsystemModel --------------------------------------------------

def parameters_message(sub: SubsystemModel):
    """The SubsystemParameters message that announces `sub` (every field of it)."""
    f = lambda a: as_sequence(np.asarray(a, dtype=np.float64).ravel())
    origin = np.concatenate([sub.R_place.reshape(-1, 9), sub.p_place], axis=1)
    cut_origin = np.concatenate([sub.cut_R.reshape(-1, 9), sub.cut_p.reshape(-1, 3)], axis=1)
    return SubsystemParameters(
        joint=sub.joint, actuated=bool(sub.actuated), parent_joint=sub.parent_joint, parent_body=sub.parent_body,
        bodies=list(sub.bodies), joint_names=list(sub.joint_names),
        joint_type=bytes(int(t) for t in sub.joint_type), parent=[int(p) for p in sub.parent], axis=f(sub.axis),
        origin=f(origin), mass=f(sub.mass), com=f(sub.com), inertia=f(sub.J_C), children=list(sub.children),
        child_attach=[int(a) for a in sub.child_attach], cuts=list(sub.cuts),
        cut_side_a=[bool(a) for a in sub.cut_side_a], cut_body=[int(b) for b in sub.cut_body],
        cut_origin=f(cut_origin), cut_axis=f(sub.cut_axis), cut_motor=[bool(m) for m in sub.cut_motor])


def subsystem_from_message(msg) -> SubsystemModel:
    """The SubsystemModel a SubsystemParameters message announces (SubsystemError, one line,
    when a field has the wrong size)."""
    n, m = len(msg.bodies), len(msg.cuts)
    where = f"subsystem parameters of {msg.joint!r}"

    def arr(name, shape, dtype=np.float64):
        a = np.array(getattr(msg, name), dtype=dtype)
        if a.size != int(np.prod(shape)):
            raise SubsystemError(f"{where}: {name} has {a.size} numbers, expected {int(np.prod(shape))}")
        return a.reshape(shape)
    origin, cut_origin = arr("origin", (n, 12)), arr("cut_origin", (m, 12))
    return SubsystemModel(
        joint=str(msg.joint), actuated=bool(msg.actuated), parent_joint=str(msg.parent_joint),
        parent_body=str(msg.parent_body), bodies=tuple(msg.bodies), joint_names=tuple(msg.joint_names),
        joint_type=np.frombuffer(bytes(msg.joint_type), dtype=np.uint8).astype(np.int64),
        parent=arr("parent", (n,), np.int64), axis=arr("axis", (n, 3)),
        R_place=origin[:, :9].reshape(n, 3, 3).copy(), p_place=origin[:, 9:].copy(), mass=arr("mass", (n,)),
        com=arr("com", (n, 3)), J_C=arr("inertia", (n, 3, 3)), children=tuple(msg.children),
        child_attach=arr("child_attach", (len(msg.children),), np.int64), cuts=tuple(msg.cuts),
        cut_side_a=arr("cut_side_a", (m,), bool), cut_body=arr("cut_body", (m,), np.int64),
        cut_R=cut_origin[:, :9].reshape(m, 3, 3).copy(), cut_p=cut_origin[:, 9:].copy(),
        cut_axis=arr("cut_axis", (m, 3)), cut_motor=arr("cut_motor", (m,), bool))


def _announce(node, sub):
    """Publish the subsystem's parameters once, latched; returns the message."""
    msg = parameters_message(sub)
    node.pub_params = publisher(node, SubsystemParameters, T.PARAMS, LATCHED_QOS)
    node.pub_params.publish(msg)
    return msg


class SensorReader:
    """A subsystem's SubsystemSensors message (the object, or its serialized bytes from a raw
    subscription) as its core's arrays: (step, (q, v) in the subsystem's reading layout
    (sprbm_sim.subsystem: its encoders inside), and the F/T readings of its cuts); the reading is
    None when the message does not fit the subsystem (names, sizes, non-finite)."""

    def __init__(self, sub):
        self.n_rev, self.n_sph, self.m = len(sub.revolute), len(sub.spherical), len(sub.cuts)
        self.names = [sub.joint_names[k] for k in sub.revolute] + list(sub.cuts)
        self.spherical = [sub.joint_names[k] for k in sub.spherical]
        self.cuts = list(sub.cuts)

    def read(self, msg):
        nj, n3, n4, n6 = self.n_rev + self.m, 3 * self.n_sph, 4 * self.n_sph, 6 * self.m
        if isinstance(msg, (bytes, bytearray, memoryview)):
            try:
                step, _, names, pos, vel, sph, ori, av, fts, ft = cdr.subsystem_sensors(msg)
            except cdr.CDRError:
                return -1, None
            if not self._fits(names, sph, fts, pos, vel, ori, av, ft):
                return int(step), None
            # the subsystem's reading layout is the message's: joints, then the spherical ones
            q, v, f = np.concatenate((pos, ori)), np.concatenate((vel, av)), ft.copy()
            total = sum(q.tolist()) + sum(v.tolist()) + sum(f.tolist())
        else:                                   # a message object (the composed graph's delivery)
            js = msg.joints
            step, names, sph, fts = msg.step, js.name, msg.spherical, msg.ft_sensors
            pos, vel, ori, av, ft = js.position, js.velocity, msg.orientation, msg.angular_velocity, msg.ft
            if not self._fits(names, sph, fts, pos, vel, ori, av, ft):
                return int(step), None
            total = sum(pos) + sum(vel) + sum(ori) + sum(av) + sum(ft)
            q, v, f = np.frombuffer(pos + ori), np.frombuffer(vel + av), np.frombuffer(ft[:])
        if not math.isfinite(total):
            return int(step), None
        return int(step), (q, v, f.reshape(self.m, 6))

    def _fits(self, names, sph, fts, pos, vel, ori, av, ft):
        nj = self.n_rev + self.m
        return (names == self.names and sph == self.spherical and fts == self.cuts and len(pos) == nj
                and len(vel) == nj and len(ori) == 4 * self.n_sph and len(av) == 3 * self.n_sph
                and len(ft) == 6 * self.m)


def bus_state_of(od, dt):
    """(step, bus_q (7), bus_v (6)) of a nav_msgs/Odometry (the object or its serialized bytes):
    position, quaternion [w, x, y, z], and the twist [v_b; omega_b] in the bus frame
    (child_frame_id: the bus body); the state is None if non-finite or unreadable."""
    if isinstance(od, (bytes, bytearray, memoryview)):
        try:
            (sec, nsec), bq, bv = cdr.odometry(od)
        except cdr.CDRError:
            return -1, None
        total = sum(bq.tolist()) + sum(bv.tolist())
    else:
        p, o = od.pose.pose.position, od.pose.pose.orientation
        lin, ang = od.twist.twist.linear, od.twist.twist.angular
        st = od.header.stamp
        sec, nsec = st.sec, st.nanosec
        bq = (p.x, p.y, p.z, o.w, o.x, o.y, o.z)
        bv = (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
        total = sum(bq) + sum(bv)
    k = int(round((sec + nsec * 1e-9) / dt))
    if not math.isfinite(total):
        return k, None
    return k, (np.array(bq), np.array(bv))


# A node's inputs may run ahead of it by a few steps in lockstep, by up to one step per command
# timeout while it is frozen; a message further ahead than this is dropped as bad (a hostile or
# broken publisher would otherwise move the node to a step the graph never reaches). A node
# that has seen no step yet (started, or started again) takes whichever comes.
AHEAD = 1000


class _StepBuffer:
    """Inputs of the current step, keyed by kind; older steps are stale, newer ones wait."""

    def __init__(self):
        self.k = -1
        self.data = {}
        self.future = {}

    def too_far(self, k):
        return self.k >= 0 and k > self.k + AHEAD

    def put(self, k, kind, value):
        """Returns 'stale', 'now' or 'later' (callers drop steps too far ahead first: _too_far)."""
        if k < self.k:
            return "stale"
        if k > self.k:
            self.future.setdefault(k, {})[kind] = value
            return "later"
        self.data[kind] = value
        return "now"

    def start(self, k):
        self.k = k
        self.data = self.future.pop(k, {})
        self.future = {s: d for s, d in self.future.items() if s > k}


def _too_far(node, what, k):
    """Whether step k is too far ahead of the node's step buffer (AHEAD); if so, it is reported
    on the node's diagnostics as a bad message and the caller drops it."""
    if not node.buf.too_far(k):
        return False
    node.diag.report("bad message", f"{what} for step {k} at step {node.buf.k}: too far ahead, dropped")
    return True


class JointControllerNode(Node):
    """One independent joint's controller. It holds its own subsystem's parameters (announced on
    /subsystem_parameters; its core is built from that message alone) and its own joint's
    desired motion, and reads its own sensors and its neighbours' messages, nothing else."""

    def __init__(self, name=None, **overrides):
        from sprbm_control.graph import JOINT_NODE, joint_of_node
        joint = str(overrides.get("joint", "")) if overrides else ""
        super().__init__(name or (JOINT_NODE + joint if joint else "joint_controller"),
                         parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        self.joint = declare(self, "joint", "", None, as_str=True,
                             description="the independent joint this process controls (the model's name, e.g. 11; "
                             "empty: from the node's name, joint_controller_<joint>)") or joint_of_node(self.get_name())
        c = _common(self, gains=True)
        joints = topology(c["nominal"]).joints
        if self.joint not in joints:
            raise ParameterError(f"parameter 'joint' = {self.joint!r} is invalid: one of {', '.join(joints)}")
        if c["graph"] not in ("recursive", "distributed"):
            raise ParameterError(f"law {c['law']!r} is a {c['graph']} controller: it does not run in joint "
                                 "controllers" + (" (the centralized_controller node runs it)" if c["graph"] == "centralized"
                                                  else ""))
        self.dt, self.law = c["dt"], c["law"]
        index = joints.index(self.joint)
        plan = _plan(c["nominal"], c["sc"])
        # the slice of the model file this process holds, announced; the core is built from the
        # announced message alone (no other subsystem's parameters in this process)
        self.params = _announce(self, SubsystemModel.from_model(c["nominal"], self.joint))
        self.sub = subsystem_from_message(self.params)
        self.desired = np.ascontiguousarray(plan.independent_table()[:, index, :])    # (n, 3): its own joint
        self.reader = SensorReader(self.sub)
        self.diag = Diagnostics(self)
        self.buf = _StepBuffer()
        self.passes = 0                         # of this step's recursion passes (1-3), done
        self.stamp = None                       # this step's one Time, shared by its messages
        self.recursive = c["graph"] == "recursive"
        pubs, subs = [], []
        subs.append(data_subscription(self, SubsystemSensors, T.sensors(self.joint), self._on_sensors, raw=True))
        self.pub_tau = data_publisher(self, JointTorque, T.JOINT_TORQUE)
        self.loan_tau = Loan(self.pub_tau, JointTorque, joint=self.joint)
        pubs.append(self.pub_tau)
        if self.recursive:
            law = controller_class(self.law).law
            self.core = JointCore(self.sub, law, gains_row(law, index, **_gain_kwargs(self.law, c["gains"])), c["failed"])
            warm_up_core(self.core)
            p2 = [f"out{ch}" for ch in self.core.children]
            self._p1_keys = frozenset(["sens", BUS if self.core.parent is None else "in"])
            self._p2_keys = frozenset(p2 + ["sens"])
            if self.core.parent is None:
                subs.append(data_subscription(self, Odometry, T.BUS_STATE, self._on_bus, raw=True))
            else:
                subs.append(data_subscription(self, InboundRecursion, T.inbound(self.joint), self._on_in))
            subs.append(data_subscription(self, ForwardRecursion, T.forward(self.joint), self._on_fwd))
            if self.core.children:
                subs.append(data_subscription(self, OutboundRecursion, T.outbound(self.joint), self._on_out))
            self.pub_in = {ch: data_publisher(self, InboundRecursion, T.inbound(ch)) for ch in self.core.children}
            self.pub_fwd = {ch: data_publisher(self, ForwardRecursion, T.forward(ch)) for ch in self.core.children}
            self.pub_out = data_publisher(self, OutboundRecursion, T.outbound(self.core.parent))
            self.loan_in = {ch: Loan(p, InboundRecursion, from_joint=self.joint, to_joint=ch) for ch, p in self.pub_in.items()}
            self.loan_fwd = {ch: Loan(p, ForwardRecursion, from_joint=self.joint, to_joint=ch)
                             for ch, p in self.pub_fwd.items()}
            self.loan_out = Loan(self.pub_out, OutboundRecursion, from_joint=self.joint, to_joint=self.core.parent or BUS)
            pubs += list(self.pub_in.values()) + list(self.pub_fwd.values()) + [self.pub_out]
            if self.sub.cut_motor.any():        # only a subsystem with C motors on its cuts needs them
                self.sub_failed = subscription(self, String, T.FAILED_MOTORS, self._on_failed, LATCHED_QOS)
        else:
            # a distributed controller's part: its own joint's law, with what it tabulates before the
            # run from the nominal model along the desired motion (the DFT: its columns of M_ii, F*)
            self.part = controller_class(self.law).joint_part(c["nominal"], self.joint, _closed_plan(c["nominal"], c["sc"]),
                                                              **_gain_kwargs(self.law, c["gains"]))
        self.ready = Readiness(self, pubs, subs)

    # -- inputs -----------------------------------------------------------------------------
    def _accept(self, k, kind, value):
        if _too_far(self, kind, k):
            return
        r = self.buf.put(k, kind, value)
        if r == "stale":
            self.diag.report("stale message", f"{kind} for step {k} at step {self.buf.k}: dropped")
        elif r == "now":
            self.update()

    def _on_sensors(self, msg):
        k, reading = self.reader.read(msg)
        if reading is None:
            self.diag.report("bad message", f"sensors for step {k}: names, sizes or values do not fit "
                             f"subsystem {self.joint}, dropped")
            return
        if k < self.buf.k or (k == self.buf.k and "sens" in self.buf.data):
            self.diag.report("stale message", f"sensors for step {k} at step {self.buf.k}: dropped")
            return
        if _too_far(self, "sensors", k):
            return
        if k > self.buf.k:
            self.buf.start(k)
            self.passes, self.stamp = 0, stamp_of(k, self.dt)
        self.buf.data["sens"] = reading
        self.update()

    def _on_bus(self, msg):
        k, st = bus_state_of(msg, self.dt)
        if st is None:
            self.diag.report("bad message", f"bus navigation state for step {k}: non-finite or unreadable, dropped")
            return
        self._accept(k, BUS, st[1])

    def _on_in(self, msg):
        if not finite(msg.twist, msg.accel_nonlinear, sizes=(6, 6)):
            self.diag.report("bad message", f"inbound for step {msg.step}: wrong size or non-finite, dropped")
            return
        # a fixed-size field is an array of its own in every message (the setter and DDS build a
        # new one; no reader writes into it): no copy
        self._accept(int(msg.step), "in", (msg.twist, msg.accel_nonlinear))

    def _on_out(self, msg):
        if msg.from_joint not in self.core.children or not finite(msg.i_1, msg.f_tx, msg.f_tx_per_uc, sizes=(36, 6, 6)):
            self.diag.report("bad message", f"outbound for step {msg.step} from {msg.from_joint!r}: rejected")
            return
        self._accept(int(msg.step), f"out{msg.from_joint}",
                     HybridOutbound(msg.i_1.reshape(6, 6), msg.f_tx, msg.f_tx_per_uc))

    def _on_fwd(self, msg):
        if not finite(msg.accel, msg.accel_per_uc, sizes=(6, 6)):
            self.diag.report("bad message", f"forward for step {msg.step}: wrong size or non-finite, dropped")
            return
        self._accept(int(msg.step), "fwd", (msg.accel, msg.accel_per_uc))

    def _on_failed(self, msg):
        failed = [f for f in msg.data.split(",") if f]
        self.core.set_failed(failed)
        self.get_logger().info(f"failed motors now: {failed or 'none'}")

    # -- one control step, as far as the inputs allow -----------------------------------------
    def update(self):
        d, k = self.buf.data, self.buf.k
        if self.passes == 3 or "sens" not in d:
            return
        st = self.stamp
        q, v, ft = d["sens"]
        des = self.desired[min(k, len(self.desired) - 1)]
        if not self.recursive:                  # a distributed law: its own sensors and tables only
            publish_torque(self.loan_tau, st, k, float(self.part.update(k, q, v, ft, des)), 0.0)
            self.passes = 3
            return
        core = self.core
        if self.passes == 0:
            if not d.keys() >= self._p1_keys:
                return
            core.measure(q, v, des)
            V, V_t = BusRootCore.twist(d[BUS]) if core.parent is None else d["in"]
            for ch, (Vc, Vtc) in core.inbound(V, V_t).items():
                m = self.loan_in[ch].take()
                m.header.stamp, m.step, m.twist, m.accel_nonlinear = st, k, Vc, Vtc
                self.pub_in[ch].publish(m)
            self.passes = 1
        if self.passes == 1:
            if not d.keys() >= self._p2_keys:
                return
            core.sense(ft)
            o = core.backward({ch: d["out" + ch] for ch in core.children})
            m = self.loan_out.take()
            m.header.stamp, m.step, m.i_1, m.f_tx, m.f_tx_per_uc = st, k, o.I_1.ravel(), o.F0, o.F1
            self.pub_out.publish(m)
            self.passes = 2
        if "fwd" in d:
            msgs, (u0, u1) = core.forward(*d["fwd"])
            for ch, (a0, a1) in msgs.items():
                m = self.loan_fwd[ch].take()
                m.header.stamp, m.step, m.accel, m.accel_per_uc = st, k, a0, a1
                self.pub_fwd[ch].publish(m)
            publish_torque(self.loan_tau, st, k, float(u0), float(u1))
            self.passes = 3


def _closed_plan(nominal, sc):
    """The mission plan with every joint's desired configuration (closure solved), for the
    schedules tabulated before the run (DFT)."""
    from sprbm_control.trajectory import DesiredTrajectory
    return DesiredTrajectory(nominal, sc)


def publish_torque(loan, stamp, k, torque, torque_per_uc):
    """One JointTorque of step k, filled into `loan` (a Loan of JointTorque for one joint) and
    published by the loan's publisher."""
    m = loan.take()
    m.header.stamp, m.step, m.torque, m.torque_per_uc = stamp, k, torque, torque_per_uc
    loan.pub.publish(m)


class BusControllerNode(Node):
    """Eqs. (44)-(45) on the bus's navigation state; for rft / rpd also the root of the
    recursion (pass 2 -> pass 3): the bus's articulated equation with this step's u_b. It holds
    the bus's own parameters only (nominal mass and inertia)."""

    def __init__(self, name="bus_controller", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_control.bus import BusController
        c = _common(self)
        self.dt, self.law = c["dt"], c["law"]
        self.bus_table = _plan(c["nominal"], c["sc"]).bus_table()
        self.params = _announce(self, SubsystemModel.from_model(c["nominal"], BUS))
        bus = subsystem_from_message(self.params)
        self.bus = BusController(float(bus.mass[0]), bus.J_C[0].copy())
        self.root = BusRootCore(bus)
        self.recursive = c["graph"] == "recursive"
        # JIT warm-up (compile or cache load) before the readiness handshake
        eye, z = np.eye(3), np.zeros(3)
        u_b = self.bus.update(z, eye, z, z, self._bus_desired(0))
        self.root.accelerations(np.zeros(6), u_b, HybridOutbound(np.eye(6), np.zeros(6), np.zeros(6)))
        self.diag = Diagnostics(self)
        self.buf = _StepBuffer()
        self.u_b = self.stamp = None
        subs = [data_subscription(self, Odometry, T.BUS_STATE, self._on_bus, raw=True)]
        self.pub_wb = data_publisher(self, WrenchStamped, T.BUS_WRENCH)
        self.loan_wb = Loan(self.pub_wb, WrenchStamped, frame_id=bus.bodies[0])
        pubs = [self.pub_wb]
        if self.recursive:
            self.children = list(bus.children)
            subs.append(data_subscription(self, OutboundRecursion, T.outbound(BUS), self._on_out))
            self.pub_fwd = {ch: data_publisher(self, ForwardRecursion, T.forward(ch)) for ch in self.children}
            self.loan_fwd = {ch: Loan(p, ForwardRecursion, from_joint=BUS, to_joint=ch) for ch, p in self.pub_fwd.items()}
            pubs += list(self.pub_fwd.values())
        self.ready = Readiness(self, pubs, subs)
        self.sent_fwd = -1

    def _bus_desired(self, k):
        k = min(k, len(self.bus_table[0]) - 1)
        return tuple(x[k] for x in self.bus_table)

    def _on_bus(self, msg):
        k, state = bus_state_of(msg, self.dt)
        if state is None:
            self.diag.report("bad message", f"bus navigation state for step {k}: non-finite, rejected")
            return
        if k <= self.buf.k:
            self.diag.report("stale message", f"bus navigation state for step {k} at step {self.buf.k}: dropped")
            return
        if _too_far(self, "bus navigation state", k):
            return
        self.buf.start(k)
        bq, bv = state
        self.bus_v = bv
        self.u_b = self.bus.update(bq[:3], quat_to_rot(bq[3:7]), bv[:3], bv[3:6], self._bus_desired(k))
        w = self.loan_wb.take()
        w.header.stamp = self.stamp = stamp_of(k, self.dt)
        f, mo = w.wrench.force, w.wrench.torque
        (f.x, f.y, f.z, mo.x, mo.y, mo.z) = self.u_b.tolist()
        self.pub_wb.publish(w)
        self.update()

    def _on_out(self, msg):
        if msg.from_joint not in self.children or not finite(msg.i_1, msg.f_tx, msg.f_tx_per_uc, sizes=(36, 6, 6)):
            self.diag.report("bad message", f"outbound for step {msg.step} from {msg.from_joint!r}: rejected")
            return
        if _too_far(self, "outbound", int(msg.step)):
            return
        r = self.buf.put(int(msg.step), f"out{msg.from_joint}",
                         HybridOutbound(msg.i_1.reshape(6, 6), msg.f_tx, msg.f_tx_per_uc))
        if r == "stale":
            self.diag.report("stale message", f"outbound for step {msg.step} at step {self.buf.k}: dropped")
        elif r == "now":
            self.update()

    def update(self):
        k, d = self.buf.k, self.buf.data
        if not self.recursive or self.sent_fwd == k or self.u_b is None:
            return
        if not all(f"out{ch}" in d for ch in self.children):
            return
        a0, a1 = self.root.root.accelerations(BusRootCore.twist(self.bus_v)[0], self.u_b,
                                              [d[f"out{ch}"] for ch in self.children])
        for ch in self.children:
            m = self.loan_fwd[ch].take()
            m.header.stamp, m.step, m.accel, m.accel_per_uc = self.stamp, k, a0, a1
            self.pub_fwd[ch].publish(m)
        self.sent_fwd = k


class AllocatorNode(Node):
    """u_I (or the recursion's torque parts) to the motors u_M, by the controller's declared
    allocation (allocation.allocate_into, as the offline loop). It reads the joints' torques
    only (and, for a centralized controller, its node's G_IM of the step)."""

    def __init__(self, name="allocator", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_control.allocation import allocation_table
        c = _common(self, failed_on_set=self._set_failed)
        nominal = c["nominal"]
        self.dt, self.law, self.kind = c["dt"], c["law"], c["graph"]
        self.mode = controller_class(self.law).allocation
        self.joints = topology(nominal).joints
        self.motors, self.cut_names = nominal.motors, nominal.cut_names
        self.failed = list(c["failed"])
        self._model = nominal                   # the motors and cut joints, for failed_motors checks
        self.table = None
        if self.mode == "desired":              # Eq. (5) along the desired motion, tabulated before the run
            self.table = allocation_table(nominal, _closed_plan(nominal, c["sc"]).q)
        self.al = self._allocation(self.failed)
        self.diag = Diagnostics(self)
        self.buf = _StepBuffer()
        self.sent = -1
        subs = [data_subscription(self, JointTorque, T.JOINT_TORQUE, self._on_tau)]
        if self.mode == "measured":
            subs.append(data_subscription(self, MotorMap, T.MOTOR_MAP, self._on_map))
        self._A = np.zeros((len(self.joints), len(self.motors)))
        self._warm_up()
        self.pub = data_publisher(self, MotorTorques, T.MOTOR_TORQUES)
        self.loan = Loan(self.pub, MotorTorques, names=list(self.motors))
        self.pub_failed = publisher(self, String, T.FAILED_MOTORS, LATCHED_QOS)
        self.pub_failed.publish(String(data=",".join(self.failed)))
        # the graph's nodes, for a simulator started by hand (sprbm_control/graph.py)
        from sprbm_control.graph import controller_nodes
        self.pub_graph = publisher(self, String, T.GRAPH, LATCHED_QOS)
        self.pub_graph.publish(String(data=",".join(n.name for n in controller_nodes(self.law, nominal))))
        self.ready = Readiness(self, [self.pub], subs)

    def _allocation(self, failed):
        """The AllocationData of this controller's mode for the failed motors (ValueError when they
        leave a joint unactuated)."""
        from sprbm_control.allocation import allocation_data
        return allocation_data(self.mode, self._model, failed, table=self.table)

    def _warm_up(self):
        """Run the allocation kernel once (JIT compile or cache load)."""
        from sprbm_control.allocation import allocate_into
        nj, nm = len(self.joints), len(self.motors)
        allocate_into(self.al, np.eye(nj, nm), 0, np.zeros(nj), np.ones((nj, 2)), np.zeros(nm))

    def _set_failed(self, value):
        """failed_motors set while running: the allocation without them from the next step, and
        the news on failed_motors; ValueError (the set refused) if they leave a joint unactuated."""
        failed = [f for f in value if f]
        self.al = self._allocation(failed)
        self.failed = failed
        self.pub_failed.publish(String(data=",".join(failed)))
        self.get_logger().info(f"failed motors now: {failed or 'none'}")

    def _put(self, k, kind, value):
        if _too_far(self, kind, k):
            return
        if k > self.buf.k:
            self.buf.start(k)
        if self.buf.put(k, kind, value) == "stale":
            self.diag.report("stale message", f"{kind} for step {k} at step {self.buf.k}: dropped")
        else:
            self.update()

    def _on_map(self, msg):
        nj, nm = len(self.joints), len(self.motors)
        if (msg.rows, msg.cols) != (nj, nm) or not finite(msg.matrix, sizes=(nj * nm,)):
            self.diag.report("bad message", f"motor map for step {msg.step}: wrong size or non-finite, rejected")
            return
        self._put(int(msg.step), "map", np.array(msg.matrix).reshape(nj, nm))

    def _on_tau(self, msg):
        if msg.joint not in self.joints or not finite([msg.torque, msg.torque_per_uc]):
            self.diag.report("bad message", f"joint torque for step {msg.step} from {msg.joint!r}: rejected")
            return
        self._put(int(msg.step), msg.joint, (float(msg.torque), float(msg.torque_per_uc)))

    def update(self):
        from sprbm_control.allocation import allocate_into
        d, k = self.buf.data, self.buf.k
        if self.sent == k or not all(j in d for j in self.joints):
            return
        if self.mode == "measured" and "map" not in d:
            return
        parts = np.array([d[j] for j in self.joints])
        u_M = np.zeros(len(self.motors))
        if not allocate_into(self.al, d.get("map", self._A), k, np.ascontiguousarray(parts[:, 0]), parts, u_M):
            self.diag.report("allocation failure", f"step {k}: the working motors do not span the joints", level=2)
            return
        m = self.loan.take()
        m.header.stamp, m.step, m.torque, m.failed = stamp_of(k, self.dt), k, as_sequence(u_M), list(self.failed)
        self.pub.publish(m)
        self.sent = k


class CentralizedControllerNode(Node):
    """A centralized controller (parameter law, default cft: Eqs. (46)-(47)) in one node, in
    place of the five joint controllers. Centralized: it reads the whole state (the ground truth
    /mechanism_state) and holds the whole nominal model, and sends the allocator the step's
    G_IM of Eq. (5) with the five torques. A controller that needs this step's bus wrench
    (it reads "bus_wrench": the fair `cft`) steps once both the state and /bus_wrench of the
    step have arrived."""

    def __init__(self, name="centralized_controller", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_sim.data import motor_map
        c = _common(self, need_law=False, gains=True)
        self.controller = declare(self, "law", "cft", lambda x: x in controller_names(),
                                  f"one of {', '.join(controller_names())}", description="the centralized controller")
        if _graph(self.controller) != "centralized":
            raise ParameterError(f"parameter 'law' = {self.controller!r}: a {_graph(self.controller)} "
                                 "controller does not run in the centralized node")
        self.dt, self.model = c["dt"], c["nominal"]
        self.joints = topology(self.model).joints
        self.plan = _closed_plan(self.model, c["sc"])
        self.ctrl = controller_class(self.controller)(self.model, failed_motors=c["failed"],
                                                      **_gain_kwargs(self.controller, c["gains"])).configure(self.plan)
        self.motor_map = motor_map(self.model)
        self._A = np.zeros((len(self.joints), len(self.model.motors)))
        self.needs_u_b = "bus_wrench" in self.ctrl.reads
        self._data = Data(self.model)           # G_IM's workspace
        self._inp, self._out = step_input(self.model), step_output(self.model)
        self._step(0, self.plan.q0, np.zeros(self.model.nv))     # JIT warm-up before the handshake
        self.diag = Diagnostics(self)
        self.last = -1
        self.pending_state = self.pending_u_b = None        # (k, q, v), (k, u_b) of a step not yet run
        self.get_logger().info(f"centralized {self.controller}: reads the whole state (/mechanism_state, "
                               "the ground truth)" + (" and this step's bus wrench" if self.needs_u_b else ""))
        sub = data_subscription(self, MechanismState, T.MECHANISM, self._on_mech)
        subs = [sub]
        if self.needs_u_b:
            subs.append(data_subscription(self, WrenchStamped, T.BUS_WRENCH, self._on_wrench))
        self.pub = data_publisher(self, JointTorque, T.JOINT_TORQUE)
        self.pub_map = data_publisher(self, MotorMap, T.MOTOR_MAP)
        # one loan per joint: each is refilled a step later, once its last message is delivered
        self.loans = [Loan(self.pub, JointTorque, joint=j) for j in self.joints]
        self.loan_map = Loan(self.pub_map, MotorMap, rows=len(self.joints), cols=len(self.model.motors))
        self.ready = Readiness(self, [self.pub, self.pub_map], subs)

    def _step(self, k, q, v, u_b=None):
        """u_I of step k (the controller's own step, as offline) and, in self._A, the G_IM of
        Eq. (5) at q."""
        from sprbm_control.allocation import G_IM_kernel, closure_terms
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        des_q, des_v, des_a = self.plan.sparse_at(k)
        inp = self._inp._replace(k=int(k), q=f(q), v=f(v), des_q=des_q, des_v=des_v, des_a=des_a,
                                 joints=f(self.plan.independent_at(k)), u_b=np.zeros(6) if u_b is None else f(u_b))
        self.ctrl.step(inp, self._out)
        G, J_axis = closure_terms(self.model, q, self._data)
        G_IM_kernel(G, J_axis, *self.motor_map, self._A)
        return self._out.u_I

    def _on_mech(self, msg):
        k = int(msg.step)
        if k <= self.last or not finite(msg.q, msg.v, sizes=(self.model.nq, self.model.nv)):
            self.diag.report("bad message", f"mechanism state for step {k}: stale or malformed, dropped")
            return
        if self.needs_u_b:
            if self.pending_state is not None and self.pending_state[0] >= k:
                self.diag.report("bad message", f"mechanism state for step {k}: a second one, dropped")
                return                              # the first state of a step counts, as without u_b
            self.pending_state = (k, np.array(msg.q), np.array(msg.v))
            self._try_step()
            return
        self.last = k
        self._publish(k, self._step(k, np.array(msg.q), np.array(msg.v)))

    def _on_wrench(self, msg):
        k = step_of(msg.header.stamp, self.dt)
        f, mo = msg.wrench.force, msg.wrench.torque
        u_b = np.array([f.x, f.y, f.z, mo.x, mo.y, mo.z])
        if k <= self.last or not finite(u_b):
            self.diag.report("bad message", f"bus wrench for step {k}: stale or malformed, dropped")
            return
        self.pending_u_b = (k, u_b)
        self._try_step()

    def _try_step(self):
        """Step k once its state and its bus wrench are both in (an older half is dropped)."""
        s, w = self.pending_state, self.pending_u_b
        if s is None or w is None:
            return
        if s[0] != w[0]:
            if s[0] < w[0]:
                self.pending_state = None
            else:
                self.pending_u_b = None
            return
        k = s[0]
        self.pending_state = self.pending_u_b = None
        self.last = k
        self._publish(k, self._step(k, s[1], s[2], w[1]))

    def _publish(self, k, u):
        st = stamp_of(k, self.dt)
        m = self.loan_map.take()
        m.header.stamp, m.step, m.matrix = st, k, as_sequence(self._A)
        self.pub_map.publish(m)
        for i, loan in enumerate(self.loans):
            publish_torque(loan, st, k, float(u[i]), 0.0)


def joint_controller_main(args=None):
    return spin_node(lambda: JointControllerNode(), args)


def bus_controller_main(args=None):
    return spin_node(lambda: BusControllerNode(), args)


def allocator_main(args=None):
    return spin_node(lambda: AllocatorNode(), args)


def centralized_controller_main(args=None):
    return spin_node(lambda: CentralizedControllerNode(), args)


if __name__ == "__main__":
    sys.exit(joint_controller_main())
