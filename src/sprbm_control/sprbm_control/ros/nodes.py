"""The controllers' nodes (the package's only ROS node code): thin adapters between messages and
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

from sprbm_sim.ros import cdr, topics as T
from sprbm_sim.ros.common import (LATCHED_QOS, Diagnostics, Loan, ManagedNode, ParameterError, Ports, as_sequence,
                                   declare, declare_scenario, finite, spin_node, stamp_of, wrench_of)

def _graph(name):
    """The graph kind of a registered controller (ParameterError for an unknown one)."""
    try:
        return controller_class(name).graph
    except ValueError as exc:
        raise ParameterError(f"parameter 'law' = {name!r} is invalid: {exc}") from None


def _common(node, need_law=True, gains=False, failed_on_set=None):
    """Parameters shared by the controllers' nodes, validated at start; the nominal model (the
    node keeps only the part it needs) and the scenario. failed_on_set: failed_motors is dynamic
    (the allocator's; common.declare's on_set)."""
    import os
    import sprbm_sim as ss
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
    sc = declare_scenario(node, dt, duration, ratio)
    out = dict(dt=dt, nominal=nominal, law=law, failed=failed, sc=sc, graph=_graph(law) if law else None)
    if gains:                   # the controllers' nodes: their gains (a gains file, sprbm_control.gains)
        out["gains"] = _gains(declare(node, "gains_file", "", lambda p: p == "" or os.path.isfile(p), "no such file",
                                      description="the controllers' gains (sprbm-experiment tune; empty: the defaults)"))
    return out


def _gains(path):
    """(values, controller named) of the gains file (sprbm_control.gains), ({}, None) for none."""
    from sprbm_control.gains import GainsError, load_gains
    if not path:
        return {}, None
    try:
        return load_gains(path)
    except GainsError as exc:
        raise ParameterError(f"parameter 'gains_file': {exc}") from None


def _gain_kwargs(name, gains):
    """The constructor arguments that give controller `name` the node's gains file."""
    from sprbm_control.gains import GainsError, controller_kwargs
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
    node.pub_params = node.create_publisher(SubsystemParameters, T.PARAMS, LATCHED_QOS)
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


# -- the inputs' readers: message -> (step, value), value None for a malformed one -------------

def _read_in(msg):
    ok = finite(msg.twist, msg.accel_nonlinear, sizes=(6, 6))
    # a fixed-size field is an array of its own in every message (the setter and DDS build a
    # new one; no reader writes into it): no copy
    return int(msg.step), ((msg.twist, msg.accel_nonlinear) if ok else None)


def _read_fwd(msg):
    ok = finite(msg.accel, msg.accel_per_uc, sizes=(6, 6))
    return int(msg.step), ((msg.accel, msg.accel_per_uc) if ok else None)


def _outbound_reader(children):
    """The reader of the outbound passes from `children` (a pass from another joint is malformed)."""
    def read(msg):
        ok = msg.from_joint in children and finite(msg.i_1, msg.f_tx, msg.f_tx_per_uc, sizes=(36, 6, 6))
        return int(msg.step), (HybridOutbound(msg.i_1.reshape(6, 6), msg.f_tx, msg.f_tx_per_uc) if ok else None)
    return read


def _outbound_kind(msg):
    return "out" + msg.from_joint


class JointControllerNode(ManagedNode):
    """One independent joint's controller. It holds its own subsystem's parameters (announced on
    /subsystem_parameters; its core is built from that message alone) and its own joint's
    desired motion, and reads its own sensors and its neighbours' messages, nothing else."""

    def __init__(self, name=None, **overrides):
        from sprbm_control.graph import JOINT_NODE
        joint = str(overrides.get("joint", "")) if overrides else ""
        super().__init__(name or (JOINT_NODE + joint if joint else "joint_controller"), overrides)

    def configure(self):
        from sprbm_control.graph import joint_of_node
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
        self.ports = io = Ports(self, opens=("sens",))      # its own sensors start each step
        self.k = -1                             # the step update() works on
        self.passes = 0                         # of this step's recursion passes (1-3), done
        self.stamp = None                       # this step's one Time, shared by its messages
        self.recursive = c["graph"] == "recursive"
        io.input(SubsystemSensors, T.sensors(self.joint), self.reader.read, "sens", "sensors", raw=True)
        self.pub_tau = io.output(JointTorque, T.JOINT_TORQUE)
        self.loan_tau = Loan(self.pub_tau, JointTorque, joint=self.joint)
        if self.recursive:
            law = controller_class(self.law).law
            self.core = JointCore(self.sub, law, gains_row(law, index, **_gain_kwargs(self.law, c["gains"])), c["failed"])
            warm_up_core(self.core)
            p2 = [f"out{ch}" for ch in self.core.children]
            self._p1_keys = frozenset(["sens", BUS if self.core.parent is None else "in"])
            self._p2_keys = frozenset(p2 + ["sens"])
            self._p3_keys = frozenset(["fwd"])
            if self.core.parent is None:
                io.input(Odometry, T.BUS_STATE, self._read_bus, BUS, "bus navigation state", raw=True)
            else:
                io.input(InboundRecursion, T.inbound(self.joint), _read_in, "in", "inbound")
            io.input(ForwardRecursion, T.forward(self.joint), _read_fwd, "fwd", "forward")
            if self.core.children:
                io.input(OutboundRecursion, T.outbound(self.joint), _outbound_reader(self.core.children),
                         _outbound_kind, "outbound")
            self.pub_in = {ch: io.output(InboundRecursion, T.inbound(ch)) for ch in self.core.children}
            self.pub_fwd = {ch: io.output(ForwardRecursion, T.forward(ch)) for ch in self.core.children}
            self.pub_out = io.output(OutboundRecursion, T.outbound(self.core.parent))
            self.loan_in = {ch: Loan(p, InboundRecursion, from_joint=self.joint, to_joint=ch) for ch, p in self.pub_in.items()}
            self.loan_fwd = {ch: Loan(p, ForwardRecursion, from_joint=self.joint, to_joint=ch)
                             for ch, p in self.pub_fwd.items()}
            self.loan_out = Loan(self.pub_out, OutboundRecursion, from_joint=self.joint, to_joint=self.core.parent or BUS)
            if self.sub.cut_motor.any():        # only a subsystem with C motors on its cuts needs them
                self.sub_failed = self.create_subscription(String, T.FAILED_MOTORS, self._on_failed, LATCHED_QOS)
        else:
            # a distributed controller's part: its own joint's law, with what it tabulates before the
            # run from the nominal model along the desired motion (the DFT: its columns of M_ii, F*)
            self.part = controller_class(self.law).joint_part(c["nominal"], self.joint, _closed_plan(c["nominal"], c["sc"]),
                                                              **_gain_kwargs(self.law, c["gains"]))

    def _read_bus(self, msg):
        k, st = bus_state_of(msg, self.dt)
        return k, (None if st is None else st[1])

    def _on_failed(self, msg):
        failed = [f for f in msg.data.split(",") if f]
        self.core.set_failed(failed)
        self.get_logger().info(f"failed motors now: {failed or 'none'}")

    # -- one control step, as far as the inputs allow -----------------------------------------
    def update(self):
        d, k = self.ports.step.data, self.ports.step.k
        if k != self.k:                         # a new step (its sensors opened it)
            self.k, self.passes, self.stamp = k, 0, stamp_of(k, self.dt)
        if self.passes == 3 or "sens" not in d:
            return
        if not self.recursive:                  # a distributed law: its own sensors and tables only
            self._distributed(k, d)
            self.passes = 3
            return
        for n, (keys, run) in enumerate(self._passes):
            if self.passes > n:
                continue
            if not self.ports.step.has(keys):
                return
            run(k, d)
            self.passes = n + 1

    def tick(self):
        """realtime: the three passes at once on the newest messages (each from whatever step it
        came), once new sensors are in; a pass whose input has not come yet waits for the next
        tick (counted), and the last torque holds."""
        inp = self.ports.step
        if "sens" not in inp.data or inp.steps["sens"] == self.k:
            return
        self.k = k = inp.steps["sens"]
        self.stamp = stamp_of(k, self.dt)
        if not self.recursive:
            self._distributed(k, inp.data)
            return 0
        for keys, run in self._passes:
            if not inp.has(keys):
                self.diag.count("input missing")
                return None
            run(k, inp.data)
        return inp.age(k, self._p1_keys | self._p2_keys | self._p3_keys)

    @property
    def _passes(self):
        return ((self._p1_keys, self._inbound), (self._p2_keys, self._outbound), (self._p3_keys, self._forward))

    def _distributed(self, k, d):
        q, v, ft = d["sens"]
        des = self.desired[min(k, len(self.desired) - 1)]
        publish_torque(self.loan_tau, self.stamp, k, float(self.part.update(k, q, v, ft, des)), 0.0)

    def _inbound(self, k, d):                   # pass 1, root -> end: the twists
        core = self.core
        q, v, _ = d["sens"]
        core.measure(q, v, self.desired[min(k, len(self.desired) - 1)])
        V, V_t = BusRootCore.twist(d[BUS]) if core.parent is None else d["in"]
        for ch, (Vc, Vtc) in core.inbound(V, V_t).items():
            m = self.loan_in[ch].take()
            m.header.stamp, m.step, m.twist, m.accel_nonlinear = self.stamp, k, Vc, Vtc
            self.pub_in[ch].publish(m)

    def _outbound(self, k, d):                  # pass 2, end -> root (Eq. (25))
        core = self.core
        core.sense(d["sens"][2])
        o = core.backward({ch: d["out" + ch] for ch in core.children})
        m = self.loan_out.take()
        m.header.stamp, m.step, m.i_1, m.f_tx, m.f_tx_per_uc = self.stamp, k, o.I_1.ravel(), o.F0, o.F1
        self.pub_out.publish(m)

    def _forward(self, k, d):                   # pass 3, root -> end: the accelerations, the torque
        msgs, (u0, u1) = self.core.forward(*d["fwd"])
        for ch, (a0, a1) in msgs.items():
            m = self.loan_fwd[ch].take()
            m.header.stamp, m.step, m.accel, m.accel_per_uc = self.stamp, k, a0, a1
            self.pub_fwd[ch].publish(m)
        publish_torque(self.loan_tau, self.stamp, k, float(u0), float(u1))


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


class BusControllerNode(ManagedNode):
    """Eqs. (44)-(45) on the bus's navigation state; for rft / rpd also the root of the
    recursion (pass 2 -> pass 3): the bus's articulated equation with this step's u_b. It holds
    the bus's own parameters only (nominal mass and inertia)."""

    def __init__(self, name="bus_controller", **overrides):
        super().__init__(name, overrides)

    def configure(self):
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
        self.ports = io = Ports(self, opens=(BUS,))          # the navigation state starts each step
        self.k = -1
        self.u_b = self.stamp = None
        io.input(Odometry, T.BUS_STATE, self._read_bus, BUS, "bus navigation state", raw=True)
        self.pub_wb = io.output(WrenchStamped, T.BUS_WRENCH)
        self.loan_wb = Loan(self.pub_wb, WrenchStamped, frame_id=bus.bodies[0])
        if self.recursive:
            self.children = list(bus.children)
            self._outs = frozenset("out" + ch for ch in self.children)
            io.input(OutboundRecursion, T.outbound(BUS), _outbound_reader(self.children), _outbound_kind, "outbound")
            self.pub_fwd = {ch: io.output(ForwardRecursion, T.forward(ch)) for ch in self.children}
            self.loan_fwd = {ch: Loan(p, ForwardRecursion, from_joint=BUS, to_joint=ch) for ch, p in self.pub_fwd.items()}
        self.sent_fwd = -1

    def _bus_desired(self, k):
        k = min(k, len(self.bus_table[0]) - 1)
        return tuple(x[k] for x in self.bus_table)

    def _read_bus(self, msg):
        return bus_state_of(msg, self.dt)

    def update(self):
        k, d = self.ports.step.k, self.ports.step.data
        if k != self.k:                         # the step's bus wrench as soon as its state is in
            self._wrench(k, d[BUS])
        if not self.recursive or self.sent_fwd == k or not self.ports.step.has(self._outs):
            return
        self._forward(k, d)

    def tick(self):
        """realtime: the bus wrench on the newest navigation state, once a new one is in, and the
        root's forward pass on the newest outbound passes."""
        inp = self.ports.step
        if BUS not in inp.data or inp.steps[BUS] == self.k:
            return
        self._wrench(inp.steps[BUS], inp.data[BUS])
        if not self.recursive:
            return 0
        if not inp.has(self._outs):
            self.diag.count("input missing")
            return None
        self._forward(self.k, inp.data)
        return inp.age(self.k, self._outs)

    def _wrench(self, k, state):                # Eqs. (44)-(45)
        self.k = k
        bq, bv = state
        self.u_b = self.bus.update(bq[:3], quat_to_rot(bq[3:7]), bv[:3], bv[3:6], self._bus_desired(k))
        w = self.loan_wb.take()
        w.header.stamp = self.stamp = stamp_of(k, self.dt)
        f, mo = w.wrench.force, w.wrench.torque
        (f.x, f.y, f.z, mo.x, mo.y, mo.z) = self.u_b.tolist()
        self.pub_wb.publish(w)

    def _forward(self, k, d):
        a0, a1 = self.root.root.accelerations(BusRootCore.twist(d[BUS][1])[0], self.u_b,
                                              [d[f"out{ch}"] for ch in self.children])
        for ch in self.children:
            m = self.loan_fwd[ch].take()
            m.header.stamp, m.step, m.accel, m.accel_per_uc = self.stamp, k, a0, a1
            self.pub_fwd[ch].publish(m)
        self.sent_fwd = k


class AllocatorNode(ManagedNode):
    """u_I (or the recursion's torque parts) to the motors u_M, by the controller's declared
    allocation (allocation.allocate_into, as the offline loop). It reads the joints' torques
    only (and, for a centralized controller, its node's G_IM of the step)."""

    def __init__(self, name="allocator", **overrides):
        super().__init__(name, overrides)

    def configure(self):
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
        self.ports = io = Ports(self)           # whichever input of a step comes first starts it
        self.sent = -1
        io.input(JointTorque, T.JOINT_TORQUE, self._read_tau, _joint_of, "joint torque")
        self._needs = frozenset(self.joints)
        if self.mode == "measured":
            io.input(MotorMap, T.MOTOR_MAP, self._read_map, "map", "motor map")
            self._needs |= {"map"}
        self._A = np.zeros((len(self.joints), len(self.motors)))
        self._warm_up()
        self.pub = io.output(MotorTorques, T.MOTOR_TORQUES)
        self.loan = Loan(self.pub, MotorTorques, names=list(self.motors))
        self.pub_failed = self.create_publisher(String, T.FAILED_MOTORS, LATCHED_QOS)
        self.pub_failed.publish(String(data=",".join(self.failed)))
        # the graph's nodes, for a simulator started by hand (sprbm_control/graph.py)
        from sprbm_control.graph import controller_nodes
        self.pub_graph = self.create_publisher(String, T.GRAPH, LATCHED_QOS)
        self.pub_graph.publish(String(data=",".join(n.name for n in controller_nodes(self.law, nominal))))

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

    def _read_map(self, msg):
        nj, nm = len(self.joints), len(self.motors)
        ok = (msg.rows, msg.cols) == (nj, nm) and finite(msg.matrix, sizes=(nj * nm,))
        return int(msg.step), (np.array(msg.matrix).reshape(nj, nm) if ok else None)

    def _read_tau(self, msg):
        ok = msg.joint in self.joints and finite([msg.torque, msg.torque_per_uc])
        return int(msg.step), ((float(msg.torque), float(msg.torque_per_uc)) if ok else None)

    def update(self):
        d, k = self.ports.step.data, self.ports.step.k
        if self.sent == k or not self.ports.step.has(self._needs):
            return
        self._allocate(k, d)

    def tick(self):
        """realtime: the newest torque of every joint (and map), from whichever steps they came,
        as step k = the newest of them, once one is new."""
        inp = self.ports.step
        if not inp.has(self._needs):
            return
        k = max(inp.steps[j] for j in self.joints)
        if k == self.sent:
            return None
        self._allocate(k, inp.data)
        return inp.age(k, self._needs)

    def _allocate(self, k, d):
        from sprbm_control.allocation import allocate_into
        parts = np.array([d[j] for j in self.joints])
        u_M = np.zeros(len(self.motors))
        if not allocate_into(self.al, d.get("map", self._A), k, np.ascontiguousarray(parts[:, 0]), parts, u_M):
            self.diag.report("allocation failure", f"step {k}: the working motors do not span the joints", level=2)
            return
        m = self.loan.take()
        m.header.stamp, m.step, m.torque, m.failed = stamp_of(k, self.dt), k, as_sequence(u_M), list(self.failed)
        self.pub.publish(m)
        self.sent = k


def _joint_of(msg):
    return msg.joint


class CentralizedControllerNode(ManagedNode):
    """A centralized controller (parameter law, default cft: Eqs. (46)-(47)) in one node, in
    place of the five joint controllers. Centralized: it reads the whole state (the ground truth
    /mechanism_state) and holds the whole nominal model, and sends the allocator the step's
    G_IM of Eq. (5) with the five torques. A controller that needs this step's bus wrench
    (it reads "bus_wrench": the fair `cft`) steps once both the state and /bus_wrench of the
    step have arrived."""

    def __init__(self, name="centralized_controller", **overrides):
        super().__init__(name, overrides)

    def configure(self):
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
        self.ports = io = Ports(self)           # the state or the bus wrench starts a step
        self.last = -1
        self.get_logger().info(f"centralized {self.controller}: reads the whole state (/mechanism_state, "
                               "the ground truth)" + (" and this step's bus wrench" if self.needs_u_b else ""))
        io.input(MechanismState, T.MECHANISM, self._read_state, "state", "mechanism state")
        self._needs = frozenset(["state"])
        if self.needs_u_b:
            io.input(WrenchStamped, T.BUS_WRENCH, self._read_wrench, "u_b", "bus wrench")
            self._needs |= {"u_b"}
        self.pub = io.output(JointTorque, T.JOINT_TORQUE)
        self.pub_map = io.output(MotorMap, T.MOTOR_MAP)
        # one loan per joint: each is refilled a step later, once its last message is delivered
        self.loans = [Loan(self.pub, JointTorque, joint=j) for j in self.joints]
        self.loan_map = Loan(self.pub_map, MotorMap, rows=len(self.joints), cols=len(self.model.motors))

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

    def _read_state(self, msg):
        ok = finite(msg.q, msg.v, sizes=(self.model.nq, self.model.nv))
        return int(msg.step), ((np.array(msg.q), np.array(msg.v)) if ok else None)

    def _read_wrench(self, msg):
        return wrench_of(msg, self.dt)

    def update(self):
        """Step k once its state (and, for a controller that reads it, its bus wrench) is in."""
        k, d = self.ports.step.k, self.ports.step.data
        if self.last != k and self.ports.step.has(self._needs):
            self._run(k, d)

    def tick(self):
        """realtime: a step on the newest state (and bus wrench), once a new state is in."""
        inp = self.ports.step
        if not inp.has(self._needs) or inp.steps["state"] == self.last:
            return None
        self._run(inp.steps["state"], inp.data)
        return inp.age(self.last, self._needs)

    def _run(self, k, d):
        self.last = k
        q, v = d["state"]
        self._publish(k, self._step(k, q, v, d.get("u_b")))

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
