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

from sprbm_control.registry import controller_class, names as controller_names
from sprbm_control.bus_rooted import HybridOutbound
from sprbm_sim.subsystem import SubsystemError, SubsystemModel
from sprbm_sim.topology import BUS, topology

from sprbm_sim.ros import cdr, topics as T
from sprbm_sim.ros.common import (LATCHED_QOS, ComputeClock, Diagnostics, Loan, ManagedNode, ParameterError, Ports,
                                   as_sequence, declare, declare_scenario, finite, spin_node, stamp_of, wrench_of)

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
        from sprbm_control.components import JointComponent, Plans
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
        # the slice of the model file this process holds, announced; the core is built from the
        # announced message alone (no other subsystem's parameters in this process)
        self.params = _announce(self, SubsystemModel.from_model(c["nominal"], self.joint))
        self.sub = subsystem_from_message(self.params)
        self.comp = comp = JointComponent(self.sub, c["nominal"], Plans(c["nominal"], c["sc"]), self.law,
                                          _gain_kwargs(self.law, c["gains"]), c["failed"])
        self.reader = SensorReader(self.sub)
        self.diag = comp.diag = Diagnostics(self)
        self.compute = ComputeClock()     # its own computation per step (the heartbeat, Table IV)
        self.ports = io = Ports(self, opens=("sens",))      # its own sensors start each step
        io.input(SubsystemSensors, T.sensors(self.joint), self.reader.read, "sens", "sensors", raw=True)
        self.pub_tau = io.output(JointTorque, T.JOINT_TORQUE)
        self.loan_tau = Loan(self.pub_tau, JointTorque, joint=self.joint)
        if comp.recursive:
            core = comp.core
            if core.parent is None:
                io.input(Odometry, T.BUS_STATE, self._read_bus, BUS, "bus navigation state", raw=True)
            else:
                io.input(InboundRecursion, T.inbound(self.joint), _read_in, "in", "inbound")
            io.input(ForwardRecursion, T.forward(self.joint), _read_fwd, "fwd", "forward")
            if core.children:
                io.input(OutboundRecursion, T.outbound(self.joint), _outbound_reader(core.children),
                         _outbound_kind, "outbound")
            self.pub_in = {ch: io.output(InboundRecursion, T.inbound(ch)) for ch in core.children}
            pub_fwd = {ch: io.output(ForwardRecursion, T.forward(ch)) for ch in core.children}
            self.pub_out = io.output(OutboundRecursion, T.outbound(core.parent))
            self.loan_in = {ch: Loan(p, InboundRecursion, from_joint=self.joint, to_joint=ch) for ch, p in self.pub_in.items()}
            self.loan_fwd = {ch: Loan(p, ForwardRecursion, from_joint=self.joint, to_joint=ch)
                             for ch, p in pub_fwd.items()}
            self.loan_out = Loan(self.pub_out, OutboundRecursion, from_joint=self.joint, to_joint=core.parent or BUS)
            if self.sub.cut_motor.any():        # only a subsystem with C motors on its cuts needs them
                self.sub_failed = self.create_subscription(String, T.FAILED_MOTORS, self._on_failed, LATCHED_QOS)

    def _read_bus(self, msg):
        return bus_state_of(msg, self.dt)

    def _on_failed(self, msg):
        failed = [f for f in msg.data.split(",") if f]
        self.comp.core.set_failed(failed)
        self.get_logger().info(f"failed motors now: {failed or 'none'}")

    def update(self):
        """lockstep: the component's passes as far as the step's inputs allow."""
        self.compute.run(self.comp.update, self.ports.step, self._emit, self.ports.step.k)

    def tick(self):
        """realtime: the component's three passes on the newest messages (components.JointComponent)."""
        return self.compute.run(self.comp.tick, self.ports.step, self._emit)

    def _emit(self, kind, to, k, value):        # the component's outputs as messages
        st = stamp_of(k, self.dt)
        if kind == "tau":
            publish_torque(self.loan_tau, st, k, *value)
            return
        if kind == "in":
            m = self.loan_in[to].take()
            m.header.stamp, m.step, (m.twist, m.accel_nonlinear) = st, k, value
            self.pub_in[to].publish(m)
        elif kind == "out":
            m = self.loan_out.take()
            m.header.stamp, m.step, m.i_1, m.f_tx, m.f_tx_per_uc = st, k, value.I_1.ravel(), value.F0, value.F1
            self.pub_out.publish(m)
        else:                                   # fwd
            publish_forward(self.loan_fwd[to], st, k, value)


def publish_forward(loan, stamp, k, accel):
    """One ForwardRecursion of step k (pass 3, to one child: its (a0, a1)), filled into `loan` and
    published by the loan's publisher (a joint's and the bus's pass 3)."""
    m = loan.take()
    m.header.stamp, m.step, (m.accel, m.accel_per_uc) = stamp, k, accel
    loan.pub.publish(m)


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
        from sprbm_control.components import BusComponent, Plans
        c = _common(self)
        self.dt, self.law = c["dt"], c["law"]
        self.params = _announce(self, SubsystemModel.from_model(c["nominal"], BUS))
        bus = subsystem_from_message(self.params)
        self.comp = comp = BusComponent(bus, Plans(c["nominal"], c["sc"]), c["graph"] == "recursive")
        self.diag = comp.diag = Diagnostics(self)
        self.compute = ComputeClock()     # its own computation per step (the heartbeat, Table IV)
        self.ports = io = Ports(self, opens=(BUS,))          # the navigation state starts each step
        io.input(Odometry, T.BUS_STATE, self._read_bus, BUS, "bus navigation state", raw=True)
        self.pub_wb = io.output(WrenchStamped, T.BUS_WRENCH)
        self.loan_wb = Loan(self.pub_wb, WrenchStamped, frame_id=bus.bodies[0])
        if comp.recursive:
            io.input(OutboundRecursion, T.outbound(BUS), _outbound_reader(comp.children), _outbound_kind, "outbound")
            self.loan_fwd = {ch: Loan(io.output(ForwardRecursion, T.forward(ch)), ForwardRecursion, from_joint=BUS,
                                      to_joint=ch) for ch in comp.children}

    def _read_bus(self, msg):
        return bus_state_of(msg, self.dt)

    def update(self):
        self.compute.run(self.comp.update, self.ports.step, self._emit, self.ports.step.k)

    def tick(self):
        """realtime: the component's bus wrench and root pass on the newest messages."""
        return self.compute.run(self.comp.tick, self.ports.step, self._emit)

    def _emit(self, kind, to, k, value):
        st = stamp_of(k, self.dt)
        if kind == "u_b":
            w = self.loan_wb.take()
            w.header.stamp = st
            f, mo = w.wrench.force, w.wrench.torque
            (f.x, f.y, f.z, mo.x, mo.y, mo.z) = value.tolist()
            self.pub_wb.publish(w)
        else:                                   # fwd
            publish_forward(self.loan_fwd[to], st, k, value)


class AllocatorNode(ManagedNode):
    """u_I (or the recursion's torque parts) to the motors u_M, by the controller's declared
    allocation (allocation.allocate_into, as the offline loop). It reads the joints' torques
    only (and, for a centralized controller, its node's G_IM of the step)."""

    def __init__(self, name="allocator", **overrides):
        super().__init__(name, overrides)

    def configure(self):
        from sprbm_control.components import AllocatorComponent, Plans
        c = _common(self, failed_on_set=self._set_failed)
        nominal = c["nominal"]
        self.dt, self.law, self.kind = c["dt"], c["law"], c["graph"]
        self.joints, self.motors = topology(nominal).joints, nominal.motors
        self.comp = comp = AllocatorComponent(nominal, Plans(nominal, c["sc"]), self.law, c["failed"])
        self.diag = comp.diag = Diagnostics(self)
        self.compute = ComputeClock()     # its own computation per step (the heartbeat, Table IV)
        self.ports = io = Ports(self)           # whichever input of a step comes first starts it
        io.input(JointTorque, T.JOINT_TORQUE, self._read_tau, _joint_of, "joint torque")
        if comp.mode == "measured":
            io.input(MotorMap, T.MOTOR_MAP, self._read_map, "map", "motor map")
        self.pub = io.output(MotorTorques, T.MOTOR_TORQUES)
        self.loan = Loan(self.pub, MotorTorques, names=list(self.motors))
        self.pub_failed = self.create_publisher(String, T.FAILED_MOTORS, LATCHED_QOS)
        self.pub_failed.publish(String(data=",".join(comp.failed)))
        # the graph's nodes, for a simulator started by hand (sprbm_control/graph.py)
        from sprbm_control.graph import controller_nodes
        self.pub_graph = self.create_publisher(String, T.GRAPH, LATCHED_QOS)
        self.pub_graph.publish(String(data=",".join(n.name for n in controller_nodes(self.law, nominal))))

    def _set_failed(self, value):
        """failed_motors set while running: the allocation without them from the next step, and
        the news on failed_motors; ValueError (the set refused) if they leave a joint unactuated."""
        self.comp.set_failed(value)
        self.pub_failed.publish(String(data=",".join(self.comp.failed)))
        self.get_logger().info(f"failed motors now: {self.comp.failed or 'none'}")

    def _read_map(self, msg):
        nj, nm = len(self.joints), len(self.motors)
        ok = (msg.rows, msg.cols) == (nj, nm) and finite(msg.matrix, sizes=(nj * nm,))
        return int(msg.step), (np.array(msg.matrix).reshape(nj, nm) if ok else None)

    def _read_tau(self, msg):
        ok = msg.joint in self.joints and finite([msg.torque, msg.torque_per_uc])
        return int(msg.step), ((float(msg.torque), float(msg.torque_per_uc)) if ok else None)

    def update(self):
        self.compute.run(self.comp.update, self.ports.step, self._emit, self.ports.step.k)

    def tick(self):
        """realtime: the component's allocation of the newest torques."""
        return self.compute.run(self.comp.tick, self.ports.step, self._emit)

    def _emit(self, kind, to, k, u_M):          # u_M
        m = self.loan.take()
        m.header.stamp, m.step, m.torque, m.failed = stamp_of(k, self.dt), k, as_sequence(u_M), list(self.comp.failed)
        self.pub.publish(m)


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
        from sprbm_control.components import CentralizedComponent, Plans
        c = _common(self, need_law=False, gains=True)
        self.controller = declare(self, "law", "cft", lambda x: x in controller_names(),
                                  f"one of {', '.join(controller_names())}", description="the centralized controller")
        if _graph(self.controller) != "centralized":
            raise ParameterError(f"parameter 'law' = {self.controller!r}: a {_graph(self.controller)} "
                                 "controller does not run in the centralized node")
        self.dt, self.model = c["dt"], c["nominal"]
        self.joints = topology(self.model).joints
        self.comp = comp = CentralizedComponent(self.model, Plans(self.model, c["sc"]), self.controller,
                                                _gain_kwargs(self.controller, c["gains"]), c["failed"])
        self.diag = comp.diag = Diagnostics(self)
        self.compute = ComputeClock()     # its own computation per step (the heartbeat, Table IV)
        self.ports = io = Ports(self)           # the state or the bus wrench starts a step
        needs_u_b = "u_b" in comp.reads
        self.get_logger().info(f"centralized {self.controller}: reads the whole state (/mechanism_state, "
                               "the ground truth)" + (" and this step's bus wrench" if needs_u_b else ""))
        io.input(MechanismState, T.MECHANISM, self._read_state, "state", "mechanism state")
        if needs_u_b:
            io.input(WrenchStamped, T.BUS_WRENCH, self._read_wrench, "u_b", "bus wrench")
        self.pub = io.output(JointTorque, T.JOINT_TORQUE)
        self.pub_map = io.output(MotorMap, T.MOTOR_MAP)
        # one loan per joint: each is refilled a step later, once its last message is delivered
        self.loans = {j: Loan(self.pub, JointTorque, joint=j) for j in self.joints}
        self.loan_map = Loan(self.pub_map, MotorMap, rows=len(self.joints), cols=len(self.model.motors))

    def _read_state(self, msg):
        ok = finite(msg.q, msg.v, sizes=(self.model.nq, self.model.nv))
        return int(msg.step), ((np.array(msg.q), np.array(msg.v)) if ok else None)

    def _read_wrench(self, msg):
        return wrench_of(msg, self.dt)

    def update(self):
        """Step k once its state (and, for a controller that reads it, its bus wrench) is in."""
        self.compute.run(self.comp.update, self.ports.step, self._emit, self.ports.step.k)

    def tick(self):
        """realtime: the component's step on the newest state (and bus wrench)."""
        return self.compute.run(self.comp.tick, self.ports.step, self._emit)

    def _emit(self, kind, to, k, value):
        st = stamp_of(k, self.dt)
        if kind == "tau":
            publish_torque(self.loans[to], st, k, *value)
            return
        m = self.loan_map.take()                # map
        m.header.stamp, m.step, m.matrix = st, k, as_sequence(value)
        self.pub_map.publish(m)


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
