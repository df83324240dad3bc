"""The controllers' nodes (the package's only rclpy import): thin adapters between messages and
the ROS-free cores of distributed.py / controllers.py. README, "The node graph".

joint_controller (parameter joint: 1, 11, 21, 31 or 12B; law: rft | rpd | dft)
bus_controller   (Eqs. 44-45, and the root of the bus-rooted recursion for rft / rpd)
allocator        (combine u0 + u_C u1 for rft / rpd, Eq. (5) for dft / cft; failed_motors
                  can change at run time and is announced on /sprbm/failed_motors)
centralized_controller (cft in one node, in place of the five)
"""
from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult
from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import String
from sprbm_interfaces.msg import (ForwardRecursion, InboundRecursion, JointTorque, MechanismState, MotorTorques,
                                  OutboundRecursion, SubsystemParameters)

from sprbm_control.controllers import Desired, Measurement
from sprbm_control.distributed import BusRootCore, alive_cut_mask, combine_torques_kernel, motor_sources
from sprbm_control.recursion import HybridOutbound
from sprbm_sim.spatial import quat_to_rot

from sprbm_sim import topics as T
from sprbm_sim.node import (LATCHED_QOS, Diagnostics, Loan, ParameterError, Readiness, as_sequence, data_publisher,
                            data_subscription, declare, finite, spin_node, stamp_of, step_of)

LAWS = ("rft", "rpd", "dft", "cft")


def _common(node, need_law=True):
    """Parameters shared by the controllers' nodes, validated at start."""
    import os
    import sprbm_sim as ss
    from sprbm_control.trajectory import DesiredTrajectory, Scenario
    dt = declare(node, "dt", 1e-3, lambda x: x > 0, "a positive step in seconds")
    duration = declare(node, "duration", 20.0, lambda x: x > 0, "positive seconds")
    ratio = declare(node, "mass_ratio", 5.0 / 6.0, lambda x: x > 0, "positive")
    model_file = declare(node, "model_file", "", lambda p: p == "" or os.path.isfile(p), "no such file")
    law = declare(node, "law", "rft", lambda x: x in LAWS, f"one of {', '.join(LAWS)}") if need_law else None
    failed = [f for f in declare(node, "failed_motors", [""]) if f]
    model = ss.load_model(model_file or None)
    nominal = ss.load_model(model_file or None, scale=ratio)
    unknown = [f for f in failed if f.lstrip("#") not in model.motors]
    if unknown:
        raise ParameterError(f"parameter 'failed_motors': unknown motor {unknown[0]!r}")
    sc = Scenario(dt=dt, duration=duration, mass_ratio=ratio)
    traj = DesiredTrajectory(model, sc, table=False)
    from sprbm_control.distributed import warm_up
    warm_up(nominal, "pd" if law == "rpd" else "ft")
    return dict(dt=dt, model=model, nominal=nominal, law=law, failed=failed, sc=sc, traj=traj)


class _StepBuffer:
    """Inputs of the current step, keyed by kind; older steps are stale, newer ones wait."""

    def __init__(self):
        self.k = -1
        self.data = {}
        self.future = {}

    def put(self, k, kind, value):
        """Returns 'stale', 'now' or 'later'."""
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


class JointControllerNode(Node):
    def __init__(self, name=None, **overrides):
        joint = str(overrides.get("joint", "")) if overrides else ""
        super().__init__(name or (f"joint_controller_{joint}" if joint else "joint_controller"),
                         parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_control.distributed import JointCore
        self.joint = declare(self, "joint", "", lambda j: j in T.JOINTS, f"one of {', '.join(T.JOINTS)}", as_str=True)
        c = _common(self)
        if c["law"] == "cft":
            raise ParameterError("law 'cft' runs in the centralized_controller node, not in a joint controller")
        self.dt, self.model, self.law, self.traj = c["dt"], c["model"], c["law"], c["traj"]
        m = c["nominal"]
        self.nominal = m
        self.diag = Diagnostics(self, self.get_name())
        self.buf = _StepBuffer()
        self.passes = 0                         # of this step's recursion passes (1-3), done
        self.stamp = None                       # this step's one Time, shared by its messages
        self.recursive = self.law in ("rft", "rpd")
        pubs, subs = [], []
        self.sub_mech = data_subscription(self, MechanismState, T.MECHANISM, self._on_mech)
        subs.append(self.sub_mech)
        self.pub_tau = data_publisher(self, JointTorque, T.JOINT_TORQUE)
        self.loan_tau = Loan(self.pub_tau, JointTorque, joint=self.joint)
        pubs.append(self.pub_tau)
        if self.recursive:
            self.core = JointCore(m, self.joint, "ft" if self.law == "rft" else "pd", c["failed"])
            self.ind_row = list(self.traj.ind_q).index(self.core.qi)      # this joint's row of the desired motion
            self._ft = np.zeros((self.model.nc, 6))
            self._ft_keys = {ci: f"ft{ci}" for ci in self.core.cuts}
            self._p2_keys = frozenset([f"out{ch}" for ch in self.core.children] + list(self._ft_keys.values()))  # pass 2's inputs
            for ci in self.core.cuts:
                cut = self.model.cut_names[ci]
                subs.append(data_subscription(self, WrenchStamped, T.ft(cut), lambda msg, ci=ci: self._on_ft(ci, msg)))
            if self.core.parent is not None:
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
            self.loan_out = Loan(self.pub_out, OutboundRecursion, from_joint=self.joint, to_joint=self.core.parent or "bus")
            pubs += list(self.pub_in.values()) + list(self.pub_fwd.values()) + [self.pub_out]
            self.sub_failed = self.create_subscription(String, T.FAILED_MOTORS, self._on_failed, LATCHED_QOS)
        else:
            from sprbm_control.controllers import DecentralizedController
            self.dft = DecentralizedController(m)
        self._announce_parameters(m)
        self.ready = Readiness(self, pubs, subs)

    def _announce_parameters(self, m):
        """The subsystem's geometry and mass parameters, once, latched (communicated information)."""
        from sprbm_control.recursion import DEFAULT_SPLIT
        bodies = list(DEFAULT_SPLIT[self.joint])
        idx = [m.body(b) for b in bodies]
        self.pub_params = self.create_publisher(SubsystemParameters, T.PARAMS, LATCHED_QOS)
        self.pub_params.publish(SubsystemParameters(
            joint=self.joint, bodies=bodies, mass=[float(m.mass[i]) for i in idx],
            com=[float(x) for i in idx for x in m.com[i]], inertia=[float(x) for i in idx for x in m.J_C[i].ravel()]))

    # -- inputs -----------------------------------------------------------------------------
    def _accept(self, k, kind, value):
        r = self.buf.put(k, kind, value)
        if r == "stale":
            self.diag.report("stale message", f"{kind} for step {k} at step {self.buf.k}: dropped")
        elif r == "now":
            self.update()

    def _on_mech(self, msg):
        if not finite(msg.q, msg.v, sizes=(self.model.nq, self.model.nv)):
            self.diag.report("bad message", f"mechanism state for step {msg.step}: wrong size or non-finite, dropped")
            return
        k = int(msg.step)
        if k < self.buf.k:
            self.diag.report("stale message", f"mechanism state for step {k} at step {self.buf.k}: dropped")
            return
        if k > self.buf.k:
            self.buf.start(k)
            self.passes, self.stamp = 0, stamp_of(k, self.dt)
        self.buf.data["mech"] = (np.array(msg.q), np.array(msg.v))
        self.update()

    def _on_ft(self, ci, msg):
        w = msg.wrench
        m, f = w.torque, w.force
        reading = (m.x, m.y, m.z, f.x, f.y, f.z)                 # [moment; force], as ft rows
        if not finite(reading):
            self.diag.report("bad message", "F/T wrench non-finite, dropped")
            return
        self._accept(step_of(msg.header.stamp, self.dt), self._ft_keys[ci], reading)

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
        try:
            self.core.set_failed(failed)
            self.get_logger().info(f"failed motors now: {failed or 'none'}")
        except ValueError as exc:
            self.diag.report("bad message", f"failed motors {msg.data!r}: {exc}")

    # -- one control step, as far as the inputs allow -----------------------------------------
    def update(self):
        d, k = self.buf.data, self.buf.k
        if self.passes == 3 or "mech" not in d:
            return
        st = self.stamp
        q, v = d["mech"]
        if not self.recursive:
            des = Desired(*self.traj.sparse_at(k))
            u = self.dft.update(Measurement(k, k * self.dt, q, v, np.zeros((3, 6))), des)
            publish_torque(self.loan_tau, st, k, float(u[T.JOINTS.index(self.joint)]), 0.0)
            self.passes = 3
            return
        core = self.core
        if self.passes == 0:
            if core.parent is not None and "in" not in d:
                return
            core.measure(q, v, self.traj.independent_at(k)[self.ind_row])
            V, V_t = BusRootCore.twist(v) if core.parent is None else d["in"]
            for ch, (Vc, Vtc) in core.inbound(V, V_t).items():
                m = self.loan_in[ch].take()
                m.header.stamp, m.step, m.twist, m.accel_nonlinear = st, k, Vc, Vtc
                self.pub_in[ch].publish(m)
            self.passes = 1
        if self.passes == 1:
            if not d.keys() >= self._p2_keys:
                return
            for ci in core.cuts:
                self._ft[ci] = d[self._ft_keys[ci]]
            core.sense(self._ft)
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


def publish_torque(loan, stamp, k, torque, torque_per_uc):
    """One JointTorque of step k, filled into `loan` (a Loan of JointTorque for one joint) and
    published by the loan's publisher."""
    m = loan.take()
    m.header.stamp, m.step, m.torque, m.torque_per_uc = stamp, k, torque, torque_per_uc
    loan.pub.publish(m)


class BusControllerNode(Node):
    """Eqs. (44)-(45) on the bus state; for rft / rpd also the root of the recursion (pass 2 ->
    pass 3): the bus's articulated equation with this step's u_b."""

    def __init__(self, name="bus_controller", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_control.bus import BusController
        c = _common(self)
        self.dt, self.model, self.law, self.traj = c["dt"], c["model"], c["law"], c["traj"]
        self.bus = BusController.from_model(c["nominal"])
        self.root = BusRootCore(c["nominal"])
        self.recursive = self.law in ("rft", "rpd")
        self.diag = Diagnostics(self, name)
        self.buf = _StepBuffer()
        self.u_b = self.stamp = None
        subs = [data_subscription(self, MechanismState, T.MECHANISM, self._on_mech)]
        self.pub_wb = data_publisher(self, WrenchStamped, T.BUS_WRENCH)
        self.loan_wb = Loan(self.pub_wb, WrenchStamped, frame_id="b")
        pubs = [self.pub_wb]
        if self.recursive:
            subs.append(data_subscription(self, OutboundRecursion, T.outbound("bus"), self._on_out))
            self.pub_fwd = data_publisher(self, ForwardRecursion, T.forward("1"))
            self.loan_fwd = Loan(self.pub_fwd, ForwardRecursion, from_joint="bus", to_joint="1")
            pubs.append(self.pub_fwd)
        self.ready = Readiness(self, pubs, subs)
        self.sent_fwd = -1

    def _on_mech(self, msg):
        if not finite(msg.q, msg.v, sizes=(self.model.nq, self.model.nv)):
            self.diag.report("bad message", f"mechanism state for step {msg.step}: rejected")
            return
        k = int(msg.step)
        if k <= self.buf.k:
            self.diag.report("stale message", f"mechanism state for step {k} at step {self.buf.k}: dropped")
            return
        self.buf.start(k)
        q, v = np.array(msg.q), np.array(msg.v)
        self.v = v
        self.u_b = self.bus.update(q[:3], quat_to_rot(q[3:7]), v[:3], v[3:6], self.traj.bus_at(k))
        w = self.loan_wb.take()
        w.header.stamp = self.stamp = stamp_of(k, self.dt)
        f, mo = w.wrench.force, w.wrench.torque
        (f.x, f.y, f.z, mo.x, mo.y, mo.z) = self.u_b.tolist()
        self.pub_wb.publish(w)
        self.update()

    def _on_out(self, msg):
        if not finite(msg.i_1, msg.f_tx, msg.f_tx_per_uc, sizes=(36, 6, 6)):
            self.diag.report("bad message", f"outbound for step {msg.step}: rejected")
            return
        r = self.buf.put(int(msg.step), "out", HybridOutbound(msg.i_1.reshape(6, 6), msg.f_tx, msg.f_tx_per_uc))
        if r == "stale":
            self.diag.report("stale message", f"outbound for step {msg.step} at step {self.buf.k}: dropped")
        elif r == "now":
            self.update()

    def update(self):
        k = self.buf.k
        if not self.recursive or "out" not in self.buf.data or self.sent_fwd == k or self.u_b is None:
            return
        a0, a1 = self.root.accelerations(self.v, self.u_b, self.buf.data["out"])
        m = self.loan_fwd.take()
        m.header.stamp, m.step, m.accel, m.accel_per_uc = self.stamp, k, a0, a1
        self.pub_fwd.publish(m)
        self.sent_fwd = k


class AllocatorNode(Node):
    def __init__(self, name="allocator", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_control.allocation import Allocator
        c = _common(self)
        self.dt, self.model, self.law = c["dt"], c["model"], c["law"]
        self.failed = list(c["failed"])
        self.alloc = Allocator(c["nominal"], self.failed)
        self.motor_sources = motor_sources(self.model)
        self.alive_cuts = alive_cut_mask(self.model, self.failed)[1]
        self.diag = Diagnostics(self, name)
        self.buf = _StepBuffer()
        self.sent = -1
        subs = [data_subscription(self, JointTorque, T.JOINT_TORQUE, self._on_tau)]
        if self.law in ("dft", "cft"):
            subs.append(data_subscription(self, MechanismState, T.MECHANISM, self._on_mech))
        self.pub = data_publisher(self, MotorTorques, T.MOTOR_TORQUES)
        self.loan = Loan(self.pub, MotorTorques, names=list(self.model.motors))
        self.pub_failed = self.create_publisher(String, T.FAILED_MOTORS, LATCHED_QOS)
        self.pub_failed.publish(String(data=",".join(self.failed)))
        self.add_on_set_parameters_callback(self._on_params)
        self.ready = Readiness(self, [self.pub], subs)

    def _on_params(self, params):
        for p in params:
            if p.name == "failed_motors":
                failed = [f for f in p.value if f]
                try:
                    alive = alive_cut_mask(self.model, failed)[1]
                    self.alloc.set_failed(failed)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self.failed, self.alive_cuts = failed, alive
                self.pub_failed.publish(String(data=",".join(failed)))
                self.get_logger().info(f"failed motors now: {failed or 'none'}")
        return SetParametersResult(successful=True)

    def _put(self, k, kind, value):
        if k > self.buf.k:
            self.buf.start(k)
        if self.buf.put(k, kind, value) == "stale":
            self.diag.report("stale message", f"{kind} for step {k} at step {self.buf.k}: dropped")
        else:
            self.update()

    def _on_mech(self, msg):
        if not finite(msg.q, sizes=(self.model.nq,)):
            self.diag.report("bad message", f"mechanism state for step {msg.step}: rejected")
            return
        self._put(int(msg.step), "q", np.array(msg.q))

    def _on_tau(self, msg):
        if msg.joint not in T.JOINTS or not finite([msg.torque, msg.torque_per_uc]):
            self.diag.report("bad message", f"joint torque for step {msg.step} from {msg.joint!r}: rejected")
            return
        self._put(int(msg.step), msg.joint, (float(msg.torque), float(msg.torque_per_uc)))

    def update(self):
        d, k = self.buf.data, self.buf.k
        if self.sent == k or not all(j in d for j in T.JOINTS):
            return
        if self.law in ("rft", "rpd"):
            u_M = np.zeros(len(self.model.motors))
            combine_torques_kernel(np.array([d[j] for j in T.JOINTS]), *self.motor_sources, self.alive_cuts, u_M)
        else:
            if "q" not in d:
                return
            u_M = self.alloc.allocate(d["q"], np.array([d[j][0] for j in T.JOINTS]))
        m = self.loan.take()
        m.header.stamp, m.step, m.torque, m.failed = stamp_of(k, self.dt), k, as_sequence(u_M), list(self.failed)
        self.pub.publish(m)
        self.sent = k


class CentralizedControllerNode(Node):
    """CFT (Eqs. 46-47) in one node, in place of the five joint controllers."""

    def __init__(self, name="centralized_controller", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from sprbm_control.controllers import CentralizedController
        c = _common(self, need_law=False)
        self.dt, self.model, self.traj = c["dt"], c["model"], c["traj"]
        self.ctrl = CentralizedController(c["nominal"])
        self.diag = Diagnostics(self, name)
        self.last = -1
        sub = data_subscription(self, MechanismState, T.MECHANISM, self._on_mech)
        self.pub = data_publisher(self, JointTorque, T.JOINT_TORQUE)
        # one loan per joint: each is refilled a step later, once its last message is delivered
        self.loans = [Loan(self.pub, JointTorque, joint=j) for j in T.JOINTS]
        self.ready = Readiness(self, [self.pub], [sub])

    def _on_mech(self, msg):
        k = int(msg.step)
        if k <= self.last or not finite(msg.q, msg.v, sizes=(self.model.nq, self.model.nv)):
            self.diag.report("bad message", f"mechanism state for step {k}: stale or malformed, dropped")
            return
        self.last = k
        q, v = np.array(msg.q), np.array(msg.v)
        u = self.ctrl.update(Measurement(k, k * self.dt, q, v, np.zeros((3, 6))), Desired(*self.traj.sparse_at(k)))
        st = stamp_of(k, self.dt)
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
