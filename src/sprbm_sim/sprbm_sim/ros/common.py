"""What every node of the graph shares (the ROS plumbing; the physics never imports it): the
QoS profiles, data publishers and subscriptions (DDS, or a composed graph's in-process hub),
parameters declared and validated at start, the readiness handshake, diagnostics, exact step
stamps, finiteness checks, and spin_node, which runs one node to its end or to SIGINT/SIGTERM.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
from array import array

import numpy as np

if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
    # DDS must never leave loopback on these machines (README, "Network rule")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from rclpy.lifecycle import LifecycleNode  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from builtin_interfaces.msg import Time  # noqa: E402

from . import intra_process, topics as T  # noqa: E402
from .intra_process import Loan  # noqa: E402,F401  (the nodes' loaned messages, one import away)

# Data flows in lockstep, one message per topic per step; reliable so that a lost sample is
# retransmitted by DDS rather than costing a timeout; depth 20 absorbs a slow subscriber.
DATA_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=20,
                      durability=DurabilityPolicy.VOLATILE)
# The data as published when the graph has a recorder (parameter record:=true, which
# start_graph.sh --bag sets): each writer also keeps its last RECORD_DEPTH samples for a reader
# that matches late. A node is ready once it has discovered its peers, but the recorder depends on
# every publisher having matched it too, and under a slow start that lagged by ~100 steps (README,
# "The node graph"). The controllers subscribe VOLATILE (DATA_QOS) and never see the history; the
# recorder subscribes TRANSIENT_LOCAL (RECORD_QOS) and gets the samples it would have missed.
# Without a recorder the writers publish DATA_QOS: the history costs ~20 % of the multi-process
# graph's speed (docs/performance.md).
RECORD_DEPTH = 1000
DATA_PUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
RECORD_QOS = DATA_PUB_QOS
# Announcements that late joiners (a restarted controller, the recorder) must still get.
LATCHED_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


# No QoS-status event callback is registered on any publisher or subscription of the graph: the
# nodes' classes see to it (QuietEvents, below), for rclpy's own entities too.


def compatible(offered, requested):
    """Whether a writer offering `offered` (a QoSProfile) matches a reader requesting `requested`:
    reliable readers need reliable writers, transient-local readers transient-local writers."""
    if requested.reliability == ReliabilityPolicy.RELIABLE and offered.reliability != ReliabilityPolicy.RELIABLE:
        return False
    return not (requested.durability == DurabilityPolicy.TRANSIENT_LOCAL and
                offered.durability != DurabilityPolicy.TRANSIENT_LOCAL)


def recording(node):
    """The node's `record` parameter (declared on first use): whether a recorder is part of the
    graph, so that its data publishers keep a history for it (DATA_PUB_QOS)."""
    if node.has_parameter("record"):
        return node.get_parameter("record").value
    return declare(node, "record", False, description="a recorder is part of the graph: the data publishers keep "
                   "a history for it")


def data_publisher(node, msg_type, topic):
    """A publisher of a data topic (DATA_PUB_QOS with a recorder in the graph, else DATA_QOS); in
    a composed graph its in-process subscribers are served without DDS (intra_process.py)."""
    record = recording(node)
    qos = DATA_PUB_QOS if record else DATA_QOS
    hub = intra_process.current()
    pub = node.create_publisher(msg_type, topic, qos)
    if hub is None:
        pub.keeps_history = record
        return pub
    return hub.publisher(node).bind(pub, node)


def data_subscription(node, msg_type, topic, callback, raw=False):
    """A subscription to a data topic (DATA_QOS), or to the composed graph's hub. raw: a DDS
    subscription hands the callback the serialized bytes (read with sprbm_sim.ros.cdr), the hub
    still the message object; the callback takes both."""
    hub = intra_process.current()
    if hub is None:
        return node.create_subscription(msg_type, topic, callback, DATA_QOS, raw=raw)
    return hub.subscription(node, topic, callback)


def wanted(pub):
    """Whether to build this step's message for `pub`: False for a topic that nobody reads now
    and whose writer keeps no history. A DDS publisher with a history (record:=true) always
    publishes: that history is what a reader that matches late (the recorder under a slow
    start) receives; a volatile one with no reader would deliver nothing."""
    observed = getattr(pub, "observed", None)
    if observed is not None:
        return observed
    return getattr(pub, "keeps_history", True) or pub.get_subscription_count() > 0


def as_sequence(a):
    """A float64 array as the array.array that a rosidl float64[] field holds, copied as bytes
    (a list would be converted number by number)."""
    return array("d", np.ascontiguousarray(a, dtype=np.float64).tobytes())


class ParameterError(ValueError):
    pass


def declare_scenario(node, dt, duration, mass_ratio=5.0 / 6.0):
    """The run's Scenario from the shared parameters stages, t_track, capture and the capture's
    target settings (sprbm_sim.scenario.TARGET_SETTINGS: target_spin, target_tumble,
    target_offset, clamp_squeeze, as a study's draw sets them) beside dt, duration and the mass
    ratio (as sprbm-experiment's --stages, --capture): every node of the graph declares them, so
    that all plan the same desired motion (stage 3's clamp comes from the capture file's target).
    ParameterError (one line, naming the parameter) for a bad value."""
    from dataclasses import replace
    import numpy as np
    from sprbm_sim.scenario import TARGET_SETTINGS, Scenario, setting_range
    stages = declare(node, "stages", ",".join(map(str, Scenario.stages)), None, as_str=True,
                     description="Fig. 6's stages in a row",
                     what="1, 1,2, 1,2,3, or 3: the capture alone")
    t_track = declare(node, "t_track", 0.0, lambda x: x >= 0, "seconds; 0: 10 s per stage",
                      description="the tracking stage's end, s")
    capture = declare(node, "capture", "", lambda p: p == "" or os.path.isfile(p), "no such file",
                      description="a capture file: the target and the contact (empty: none, or stage 3's default)")
    target = {}
    for name, (lo, hi, what) in TARGET_SETTINGS.items():
        if name == "target_spin":       # negative: the capture file's angular velocity (Scenario's None)
            value = declare(node, name, -1.0, lambda x: np.isfinite(x), "a finite number; negative: the file's",
                            description=what)
            target[name] = None if value < 0 else value
        elif np.isfinite(hi):
            target[name] = declare(node, name, 0.0, description=what, bounds=(lo, hi))
        else:
            target[name] = declare(node, name, 0.0, lambda x, lo=lo: x >= lo, setting_range(lo, hi), description=what)
    try:
        st = tuple(int(x) for x in str(stages).split(",") if x.strip())
        sc = Scenario.of_stages(st, dt=dt, duration=duration, t_track=t_track or None, mass_ratio=mass_ratio)
    except ValueError as exc:
        raise ParameterError(f"parameter 'stages' = {stages!r} is invalid: {exc}") from None
    try:
        if capture:
            from sprbm_sim.contact import load_capture
            load_capture(capture)                   # its errors now, naming the key
        sc = replace(sc, capture=capture).check()
    except ValueError as exc:
        raise ParameterError(f"parameter 'capture' = {capture!r} is invalid: {exc}") from None
    try:
        return replace(sc, **target).check()
    except ValueError as exc:               # Scenario.check names the setting first
        name = str(exc).split(":")[0]
        raise ParameterError(f"parameter {name!r} = {target.get(name)!r} is invalid: {exc}") from None


def declare(node, name, default, check=None, what="", as_str=False, *, description="", bounds=None, on_set=None):
    """Declare a typed parameter and validate it; a bad value raises ParameterError (one line).
    as_str: accept any scalar and read it as text (joint:=1 arrives as an integer).
    description: what `ros2 param describe` shows (with `what`, the valid values). bounds (lo, hi):
    the inclusive range, in the descriptor and checked. on_set: the parameter is dynamic: a set
    while running is validated (check, bounds) and then handed to on_set(value), which makes it
    take effect or raises ValueError to refuse it with its reason; without on_set the parameter is
    read-only, and rclpy refuses a set with that reason (as it refuses an undeclared name)."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
    desc = ParameterDescriptor(description=description + (f" ({what})" if what else ""), read_only=on_set is None,
                               dynamic_typing=as_str or isinstance(default, float))
    if bounds is not None:
        lo, hi = bounds
        desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        inner = check
        check = (lambda x: lo <= x <= hi and (inner is None or inner(x)))
        what = f"from {lo:g} to {hi:g}" + (f", {what}" if what else "")
    try:
        # declared by an earlier configure (a managed node cleaned up and configured again): its value now
        p = node.get_parameter(name) if node.has_parameter(name) else node.declare_parameter(name, default, desc)
        val = _typed(name, p.value, default, as_str)
    except InvalidParameterTypeException as exc:
        raise ParameterError(f"parameter {name!r}: wrong type ({str(exc).split(':')[0]})") from None
    except InvalidParameterValueException:          # outside the descriptor's range (rclpy's check)
        given = getattr(node, "_parameter_overrides", {}).get(name)
        raise ParameterError(f"parameter {name!r} = {getattr(given, 'value', None)!r} is invalid: {what}") from None
    if check is not None and not check(val):
        raise ParameterError(f"parameter {name!r} = {val!r} is invalid{': ' + what if what else ''}")
    if on_set is not None:
        _dynamic(node)[name] = (default, as_str, check, what, on_set)
    return val


def _typed(name, val, default, as_str):
    """A parameter's value as its declaration reads it (numbers as float, text as str)."""
    if as_str:
        return "" if val is None else str(val)
    if isinstance(default, float):
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ParameterError(f"parameter {name!r} = {val!r}: expected a number")
        return float(val)      # duration:=2 arrives as an integer
    return val


def _dynamic(node):
    """The node's dynamic parameters (declare's on_set), and the one set-parameters callback that
    serves them all, installed with the first."""
    table = node.__dict__.get("_sprbm_dynamic")
    if table is None:
        from rcl_interfaces.msg import SetParametersResult
        table = node.__dict__["_sprbm_dynamic"] = {}

        def on_parameters(params):
            todo = []
            for p in params:
                if p.name not in table:
                    continue                    # rclpy's own (use_sim_time) or read-only: refused before this
                default, as_str, check, what, on_set = table[p.name]
                try:
                    val = _typed(p.name, p.value, default, as_str)
                except ParameterError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                if check is not None and not check(val):
                    return SetParametersResult(successful=False, reason=f"{p.name} = {val!r} is invalid: {what}")
                todo.append((p.name, on_set, val))
            done = []
            for name, on_set, val in todo:
                try:
                    on_set(val)
                except ValueError as exc:
                    # all or nothing, as rclpy keeps none of the values: the ones applied go back
                    for prev, undo in reversed(done):
                        try:
                            undo(_typed(prev, node.get_parameter(prev).value, table[prev][0], table[prev][1]))
                        except ValueError as again:     # the old value refused now: said, not raised
                            node.get_logger().error(f"{prev}: its old value could not be restored: {again}")
                    return SetParametersResult(successful=False, reason=str(exc))
                done.append((name, on_set))
            return SetParametersResult(successful=True)
        node.add_on_set_parameters_callback(on_parameters)
    return table


_last_stamp = (None, None, None)


def stamp_of(k, dt):
    """Exact stamp of step k (standard messages carry the step index as stamp / dt). The last
    one is kept: the nodes of a composed graph stamp a step's messages with one Time (it is
    never changed once built, so messages may share it)."""
    global _last_stamp
    if _last_stamp[0] == k and _last_stamp[1] == dt:
        return _last_stamp[2]
    ns = int(round(k * dt * 1e9))
    t = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    _last_stamp = (k, dt, t)
    return t


def step_of(stamp, dt):
    return int(round((stamp.sec + stamp.nanosec * 1e-9) / dt))


def figures(d):
    """A node's figures as one log line ("name value, ..."; floats to 4 digits)."""
    return ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in d.items())


def wrench_of(msg, dt):
    """(step, [f; m] (6)) of a geometry_msgs/WrenchStamped, the wrench None when non-finite (a
    Ports reader)."""
    f, mo = msg.wrench.force, msg.wrench.torque
    w = np.array([f.x, f.y, f.z, mo.x, mo.y, mo.z])
    return step_of(msg.header.stamp, dt), (w if finite(w) else None)


def finite(*arrays, sizes=None):
    """Every number finite (and each array of the given size). A sum is NaN or inf as soon as
    one entry is (or when finite entries near 1e308 overflow it, which no reading of ours
    reaches): Python's sum, over the floats of an ndarray's tolist() (for a message's few numbers
    4x faster than numpy's reduce; Python's sum over an ndarray itself would build a numpy scalar
    per entry)."""
    for k, a in enumerate(arrays):
        if sizes is not None and len(a) != sizes[k]:
            return False
        if not math.isfinite(sum(a.tolist()) if isinstance(a, np.ndarray) else sum(a)):
            return False
    return True


def steady_timer(node, period, callback):
    """A timer on the steady clock: start-up, readiness, polling and flushing are wall-time work,
    which a node with use_sim_time (whose own clock follows /clock, first published once the run
    has started) must still do before any /clock exists."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Diagnostics:
    """Counts and publishes faults on /diagnostics (diagnostic_msgs/DiagnosticArray), and the
    node's status there once every HEARTBEAT_S wall seconds: OK ("running", the fault counts so
    far as values), so that a monitor tells a quiet node from a dead one. Each status is named by
    the node's fully qualified name (/r1/simulator: /diagnostics is global, and two robots in
    their namespaces share it)."""

    HEARTBEAT_S = 1.0

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        self.node, self.name = node, node.get_fully_qualified_name()
        self.pub = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, DATA_PUB_QOS)
        self.counts = {}
        self.heartbeat = steady_timer(node, self.HEARTBEAT_S, self.beat)

    def beat(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        state = "running" if getattr(self.node, "active", True) else "inactive"     # a managed node's state
        values = dict(sorted(self.counts.items()))
        ticks = getattr(self.node, "ticks", None)
        if ticks is not None:                   # free-running: its timing (ms; ages in steps), cheaply
            values.update(ticks.recent())
        compute = getattr(self.node, "compute", None)
        if compute is not None:                 # a controller node's own computation (µs)
            values.update(compute.recent())
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.name, message=state, hardware_id=self.name,
                              values=[KeyValue(key=k, value=f"{v:.4g}" if isinstance(v, float) else str(v))
                                      for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)

    def count(self, kind, n=1):
        """Counted without a message of its own (a free-running node's misses, up to one a
        period): the heartbeat carries the counts."""
        self.counts[kind] = self.counts.get(kind, 0) + n

    def report(self, kind, message, level=1, stamp=None):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        self.count(kind)
        st = DiagnosticStatus(level=bytes([level]), name=f"{self.name}: {kind}", message=message,
                              hardware_id=self.name,
                              values=[KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())])
        arr = DiagnosticArray(status=[st])
        if stamp is not None:
            arr.header.stamp = stamp
        self.pub.publish(arr)
        self.node.get_logger().warn(f"{kind}: {message}", throttle_duration_sec=1.0)


class Readiness:
    """A node is ready once each of its publishers has a subscriber and each subscription a
    publisher (discovery can take 2-3 s here), and, with a recorder in the graph, each of its
    history-keeping writers has matched the recorder (_recorder_matched); it then says so on
    /ready (latched).

    `matched` subscriptions (the recorder's, with their QoS: (subscription, QoSProfile) pairs)
    must also have matched, reader side, every publisher the graph shows on their topic whose
    offered QoS they can match (compatible): a writer then delivers the first steps live. Without
    it the recorder depended on the writers' TRANSIENT_LOCAL history, which Fast DDS does not
    always deliver to a late-joining reader (eProsima/Fast-DDS#3822): a clean-clone CI run
    recorded 20 of 21 motor-torque messages. on_incompatible(topic) is called for each topic with
    a publisher it can never match."""

    def __init__(self, node, pubs, subs, name=None, matched=(), on_incompatible=None):
        from std_msgs.msg import String
        self.node, self.pubs, self.subs, self.matched = node, pubs, subs, matched
        self.on_incompatible = on_incompatible
        self.name = name or node.get_name()
        self.pub = node.create_publisher(String, T.READY, LATCHED_QOS)
        self.done = False
        self.timer = steady_timer(node, 0.05, self._check)

    def _all_matched(self):
        """Whether every `matched` reader has matched every compatible publisher (each one looked
        at, so that on_incompatible hears of every topic)."""
        done = True
        for sub, qos in self.matched:
            offered = [i.qos_profile for i in self.node.get_publishers_info_by_topic(sub.topic_name)]
            ok = sum(compatible(o, qos) for o in offered)
            if ok < len(offered) and self.on_incompatible is not None:
                self.on_incompatible(sub.topic_name)
            done = done and sub.get_publisher_count() >= ok
        return done

    def _recorder_matched(self):
        """With a recorder in the graph (record:=true), whether each data writer that keeps a
        history has matched, writer side, every reader the graph shows on its topic, a
        TRANSIENT_LOCAL one (the recorder's) among them: it then delivers its first steps to the
        recorder live. Reader-side matching alone (the recorder's `matched`) was not enough: a
        writer that had not yet matched the recorder's reader published step 0 to the others only
        and left it to its history, which Fast DDS did not replay (a graph started by hand
        recorded 200 of 201 motor-torque messages, step 0 missing)."""
        for p in self.pubs:
            if not getattr(p, "keeps_history", False):
                continue
            readers = self.node.get_subscriptions_info_by_topic(p.topic_name)
            if not any(r.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for r in readers) or \
                    p.get_subscription_count() < len(readers):
                return False
        return True

    def _check(self):
        if self.done:
            return
        matched = self._all_matched() and self._recorder_matched()
        if matched and all(p.get_subscription_count() > 0 for p in self.pubs) and \
                all(self.node.count_publishers(s.topic_name) > 0 for s in self.subs):
            from std_msgs.msg import String
            self.pub.publish(String(data=self.name))
            self.done = True
            self.timer.cancel()

    def close(self):
        """The handshake stopped (a managed node deactivated)."""
        self.node.destroy_timer(self.timer)
        self.node.destroy_publisher(self.pub)


# A node's inputs may run ahead of it by a few steps in lockstep, by up to one step per command
# timeout while it is frozen; a message further ahead than this is dropped as bad (a hostile or
# broken publisher would otherwise move the node to a step the graph never reaches). A node
# that has seen no step yet (started, or started again) takes whichever comes.
AHEAD = 1000


class StepInputs:
    """The one step synchronisation of every node of the graph: the inputs of the node's current
    step k, by kind (data). A message of an older step, or a second one of a kind within a step,
    is stale: dropped and counted. One of a later step waits for that step (future) or, from an
    input that `opens` steps (None: any input), starts it, with what already waits for it. One
    more than `ahead` steps ahead is dropped as bad. The simulator, which sets the step itself
    (start), takes its current step's commands only (ahead=0)."""

    def __init__(self, diag, opens=None, ahead=AHEAD, stale="stale message"):
        self.diag, self.opens, self.ahead, self.stale = diag, opens, ahead, stale
        self.k = -1
        self.data = {}
        self.future = {}

    def start(self, k):
        self.k = k
        self.data = self.future.pop(k, {})
        self.future = {s: d for s, d in self.future.items() if s > k}

    def receive(self, k, kind, value, what=None):
        """Files one input of step k; True when the current step's inputs changed (the node's
        update() runs)."""
        what = what or kind
        if k < self.k or (k == self.k and kind in self.data) or (self.ahead == 0 and k != self.k):
            self.diag.report(self.stale, f"{what} for step {k} at step {self.k}: dropped")
            return False
        if k > self.k:
            if self.k >= 0 and k > self.k + self.ahead:
                self.diag.report("bad message", f"{what} for step {k} at step {self.k}: too far ahead, dropped")
                return False
            if self.opens is not None and kind not in self.opens:
                waiting = self.future.setdefault(k, {})
                if kind in waiting:
                    self.diag.report(self.stale, f"{what} for step {k}: a second one, dropped")
                else:
                    waiting[kind] = value
                return False
            self.start(k)
        self.data[kind] = value
        return True

    def has(self, kinds):
        """Whether every one of `kinds` is in for the current step."""
        return self.data.keys() >= kinds


class LatestInputs:
    """The free-running mode's inputs (realtime:=true): the newest message of each kind, with its
    step (steps) and its arrival on the steady clock (t); one not newer than the newest of its
    kind is stale. Nothing runs on arrival: the node's own timer runs its tick() every control
    period on what has come, as a robot's computers do."""

    def __init__(self, diag, stale="stale message"):
        self.diag, self.stale = diag, stale
        self.data, self.steps, self.t = {}, {}, {}
        self.k = -1                             # the newest step of any kind

    def receive(self, k, kind, value, what=None):
        if k <= self.steps.get(kind, -1):
            self.diag.count(self.stale)
            return False
        if self.k >= 0 and k > self.k + AHEAD:  # as StepInputs: a forged far step would silence the input
            self.diag.report("bad message", f"{what or kind} for step {k} at step {self.k}: too far ahead, dropped")
            return False
        self.data[kind], self.steps[kind], self.t[kind] = value, k, time.monotonic()
        self.k = max(self.k, k)
        return False

    def has(self, kinds):
        return self.data.keys() >= kinds

    def age(self, k, kinds):
        """How many steps the oldest of `kinds` is behind step k (what a free-running step at k
        really knows: a pass message may come from a step before its sender's sensors)."""
        return max(k - self.steps[kind] for kind in kinds)


class Ports:
    """What a node reads and writes, declared (Drake's input and output ports, ros2_control's
    state and command interfaces): each input a data subscription whose reader turns a message
    into (step, value), value None for a malformed one, filed under its kind (a name, or a
    function of the message) in the node's one StepInputs; each output a data publisher. The
    node's update() runs whenever an input of its current step arrives and does what its inputs
    allow; readiness() waits for every declared port. The node needs its `diag` first."""

    def __init__(self, node, opens=None, ahead=AHEAD, stale="stale message"):
        self.node = node
        self.step = (LatestInputs(node.diag, stale) if getattr(node, "realtime", False)
                     else StepInputs(node.diag, opens, ahead, stale))
        self.inputs, self.outputs = [], []

    def input(self, msg_type, topic, read, kind, what, raw=False):
        node, step = self.node, self.step

        def on_message(msg):
            if not (node.active or node.takes_inputs_inactive):
                return                          # a managed node, inactive: its inputs are not let through
            k, value = read(msg)
            if value is None:
                node.diag.report("bad message", f"{what} for step {k}: malformed or not for this node, dropped")
            elif step.receive(k, kind if isinstance(kind, str) else kind(msg), value, what):
                node.update()
        sub = data_subscription(node, msg_type, topic, on_message, raw=raw)
        self.inputs.append(sub)
        return sub

    def output(self, msg_type, topic):
        pub = data_publisher(self.node, msg_type, topic)
        self.outputs.append(pub)
        return pub

    def readiness(self, **kw):
        return Readiness(self.node, self.outputs, self.inputs, **kw)

    def describe(self):
        """'reads a, b; writes c' by topic, as the node resolves them (for its start-up line)."""
        return (f"reads {', '.join(s.topic_name for s in self.inputs)}; "
                f"writes {', '.join(p.topic_name for p in self.outputs)}")


class TickTimer:
    """A free-running node's clock (realtime:=true): its tick() every `period` on the steady clock,
    as ros2_control's update loop; per tick the compute time and the interval since the tick
    before, from the node's first step on (the ticks before its first inputs come are idle). A
    miss: a tick whose compute outlasts the period, or that comes two periods or more after the
    one before (a period skipped); counted on the node's diagnostics ("deadline miss").
    summary(): the figures (ms) for the node's log and stats."""

    def __init__(self, node, period, tick):
        self.node, self.period, self.tick = node, period, tick
        self.compute, self.interval, self.ages = [], [], []
        self.misses = 0
        self.t_last = None
        # tick_log: per tick that sees new inputs, its start on the steady clock and the step of
        # each input (what the delay model replays: sprbm_bringup.delayed.replay)
        self.log = [] if getattr(node, "tick_log", "") and node.logs_ticks else None
        self._seen = None
        self.timer = steady_timer(node, period, self._fire)

    def pause(self):
        self.timer.cancel()

    def resume(self):
        self.t_last = None                      # the pause is no interval
        self.timer.reset()

    def _fire(self):
        entry = None
        if self.log is not None and self.node.ports.step.steps != self._seen:     # before the tick's timing
            self._seen = dict(self.node.ports.step.steps)
            entry = [time.monotonic(), self._seen, float("nan"), -1]
            self.log.append(entry)
        t = time.perf_counter()
        gap = t - self.t_last if self.t_last is not None else self.period
        self.t_last = t
        age = self.tick()                       # the oldest input's age in steps, when it stepped
        c = time.perf_counter() - t
        if entry is not None:                   # the logged tick's compute and, when it stepped, age
            entry[2], entry[3] = c, -1 if age is None else age
        if age is not None:
            self.ages.append(age)
        elif not self.ages:
            return
        self.compute.append(c)
        self.interval.append(gap)
        if c > self.period or gap >= 2 * self.period:
            self.misses += 1
            self.node.diag.count("deadline miss")

    def summary(self):
        c, g = np.array(self.compute) * 1e3, np.array(self.interval) * 1e3
        if not len(c):
            return dict(ticks=0)
        a = np.array(self.ages)
        ages = dict(input_age_p50=float(np.percentile(a, 50)), input_age_p99=float(np.percentile(a, 99)),
                    input_age_max=int(a.max())) if len(a) else {}
        return dict(ticks=len(c), misses=self.misses, **ages,
                    compute_p50_ms=float(np.percentile(c, 50)), compute_p99_ms=float(np.percentile(c, 99)),
                    compute_max_ms=float(c.max()), interval_p50_ms=float(np.percentile(g, 50)),
                    interval_p99_ms=float(np.percentile(g, 99)), interval_max_ms=float(g.max()))

    def recent(self, window=500):
        """The heartbeat's figures: the counts so far and the last `window` ticks' p99 and max
        (cheap: in a composed graph every node's heartbeat runs in the one executor, and
        percentiles over a whole run's ticks there once cost a period now and then)."""
        if not self.compute:
            return dict(ticks=0)
        c = np.array(self.compute[-window:]) * 1e3
        out = dict(ticks=len(self.compute), misses=self.misses, recent_compute_p99_ms=float(np.percentile(c, 99)),
                   recent_compute_max_ms=float(c.max()))
        if self.ages:
            out["recent_input_age_max"] = int(max(self.ages[-window:]))
        return out

    def write_log(self, folder):
        """The tick log as <folder>/<node>.npz (sprbm_sim.ticklog)."""
        from sprbm_sim.ticklog import write_tick_log
        if self.log is not None:
            write_tick_log(folder, self.node.get_name(), self.log)

    def close(self):
        self.node.destroy_timer(self.timer)


class ComputeClock:
    """A controller node's own computation per step: its component's update() or tick()
    (sprbm_control.components) with the messages' building and publishing left out (the time of
    its emit calls subtracted), summed over a step's calls in lockstep (an update per arriving
    input), per tick that stepped when free-running. The heartbeat carries its mean over the run
    so far and its last `window` steps' p50 / p99 (µs, recent()); the node's log at its end the
    whole run's (summary()); the bag report's Table IV adds the controller nodes' means. The
    thread's CPU time (time.thread_time), so that a process waiting for a core, as eight do on
    two, does not count the wait as computation."""

    def __init__(self):
        self.totals = array("d")                # seconds a step, the steps finished
        self.k, self.acc, self.emitted = None, 0.0, 0.0
        self.total = 0.0                        # their sum (the heartbeat's mean, not a sum a beat)

    def run(self, call, inp, emit, k=None):
        """call(inp, emit) timed; k: the step it works on (lockstep), None for a tick."""
        def timed(*args):
            t = time.thread_time()
            emit(*args)
            self.emitted += time.thread_time() - t
        self.emitted = 0.0
        t0 = time.thread_time()
        out = call(inp, timed)
        c = time.thread_time() - t0 - self.emitted
        if k is None:
            if out is not None:                 # a tick that stepped
                self.totals.append(c)
                self.total += c
        else:
            if k != self.k:
                if self.k is not None:
                    self.totals.append(self.acc)
                    self.total += self.acc
                self.k, self.acc = k, 0.0
            self.acc += c
        return out

    def recent(self, window=500):
        n = len(self.totals)
        if not n:
            return {}
        last = np.frombuffer(self.totals, dtype=np.float64)[-window:] * 1e6
        return dict(compute_steps=n, compute_mean_us=self.total / n * 1e6,
                    recent_compute_p50_us=float(np.percentile(last, 50)),
                    recent_compute_p99_us=float(np.percentile(last, 99)))

    def summary(self):
        a = np.frombuffer(self.totals, dtype=np.float64) * 1e6
        if self.k is not None and self.acc:     # the step under way at the end
            a = np.append(a, self.acc * 1e6)
        if not len(a):
            return dict(compute_steps=0)
        return dict(compute_steps=len(a), compute_mean_us=float(a.mean()), compute_p50_us=float(np.percentile(a, 50)),
                    compute_p99_us=float(np.percentile(a, 99)), compute_max_us=float(a.max()))


class QuietEvents:
    """A node mixin: its publishers and subscriptions register no QoS-status event callback.
    rclpy registers two by default on each (incompatible QoS, incompatible type: a log line),
    and under the EventsExecutor every registered event is a path into a lock-order deadlock of
    the pinned rmw_fastrtps (8.4.3): its set_on_new_event_callback and take_event hold the event
    mutex while they call into the DataReader/DataWriter, whose receive thread holds the reader's
    mutex while it waits for the event mutex (fixed upstream in ros2/rmw_fastrtps#890, not in
    this wheel; docs/faults.md, the finding *A teardown that hangs*). An incompatible QoS shows
    instead as a readiness that never comes (the simulator says which node it waits for) and, for the
    recorder, as its log line from the graph's offered QoS (Readiness.on_incompatible)."""

    def create_publisher(self, *args, event_callbacks=None, **kw):
        from rclpy.event_handler import PublisherEventCallbacks
        return super().create_publisher(
            *args, event_callbacks=event_callbacks or PublisherEventCallbacks(use_default_callbacks=False), **kw)

    def create_subscription(self, *args, event_callbacks=None, **kw):
        from rclpy.event_handler import SubscriptionEventCallbacks
        return super().create_subscription(
            *args, event_callbacks=event_callbacks or SubscriptionEventCallbacks(use_default_callbacks=False), **kw)


class ManagedNode(QuietEvents, LifecycleNode):
    """A node of the graph as a managed (lifecycle) node, as ros2_control's controllers are.
    Unconfigured once constructed (its `autostart` parameter declared); configure builds it (the
    subclass's configure(): its parameters, its part of the model, its core and tables, the
    kernels' warm-up, its ports); activate lets its inputs through and starts its readiness
    handshake (it says ready on /ready once active and matched: the simulator's start waits for
    that); deactivate drops its inputs again and stops its handshake (a deactivated controller's
    commands stop: after command_timeout the simulator applies the safe policy; a deactivated
    simulator pauses between steps); cleanup destroys what configure made, back to
    unconfigured. autostart (default): the node configures and activates itself at start, as
    under a lifecycle manager with autostart, so that `ros2 run` and start_graph.sh need none;
    autostart:=false: it waits unconfigured for a manager (`ros2 lifecycle set /NODE configure`).
    A configure that fails (a bad parameter) leaves the node unconfigured with its reason logged,
    or, with autostart, ends the constructor with that error (spin_node: exit status 2)."""

    takes_inputs_inactive = False       # the simulator keeps its step's commands while paused
    logs_ticks = True                   # tick_log: its TickTimer's (the simulator writes its own record)
    handshake = True                    # says ready on /ready (the simulator waits for the others')

    def __init__(self, name, overrides):
        from rclpy.parameter import Parameter
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        self.active = False
        self.configure_error = None
        self.ports = self.ready = self.ticks = None
        self.realtime, self.tick_log = False, ""
        self._made = set()
        self.hub = intra_process.current()      # a composed graph's, for a configure that comes later
        self.autostart = declare(self, "autostart", True, description="configure and activate at start (no "
                                 "lifecycle manager); false: wait unconfigured for ros2 lifecycle set")
        if self.autostart:
            from rclpy.lifecycle import TransitionCallbackReturn
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self.configure_error
            self.trigger_activate()

    # what a subclass provides
    def configure(self):
        raise NotImplementedError

    def on_activated(self):
        """Called once active (the simulator: resumes)."""

    def on_deactivated(self):
        """Called once inactive (the simulator: pauses)."""

    def tick(self):
        """realtime:=true: one control period's work on the newest inputs (TickTimer); returns the
        age in steps of the oldest input it used, or None when it did not step."""

    def close(self):
        """At the process's end (spin_node): a free-running node's timing in its log, its tick log
        (tick_log)."""
        if self.ticks is not None:
            self.get_logger().info("timing: " + figures(self.ticks.summary()))
            if self.tick_log:
                self.ticks.write_log(self.tick_log)
        if getattr(self, "compute", None) is not None:
            self.get_logger().info("compute: " + figures(self.compute.summary()))

    # the transitions
    def _entities(self):
        return (set(self.publishers) | set(self.subscriptions) | set(self.timers) | set(self.clients)
                | set(self.services))

    def _destroy(self, entities):
        import rclpy.client
        import rclpy.publisher
        import rclpy.service
        import rclpy.subscription
        import rclpy.timer
        for e in entities:
            for kind, destroy in ((rclpy.publisher.Publisher, self.destroy_publisher),
                                  (rclpy.subscription.Subscription, self.destroy_subscription),
                                  (rclpy.timer.Timer, self.destroy_timer), (rclpy.client.Client, self.destroy_client),
                                  (rclpy.service.Service, self.destroy_service)):
                if isinstance(e, kind):
                    destroy(e)
                    break

    def on_configure(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn
        before = self._entities()
        try:
            self.realtime = declare(self, "realtime", False, description="free-running: the node runs its step on "
                                    "its own timer every control period on the newest messages (false: lockstep)")
            self.tick_log = declare(self, "tick_log", "", lambda p: p == "" or os.path.isdir(p), "no such folder",
                                    description="free-running: a folder for the node's tick log at the end (<node>.npz: "
                                    "per tick the step of each input, its compute and age; sprbm_sim.ticklog; the "
                                    "delay model replays it; empty: none)")
            with intra_process.composing(self.hub):
                self.configure()
            unknown = unknown_parameters(self)
            if unknown:
                raise ParameterError(f"unknown parameter {unknown[0]!r} for node {self.get_name()} (it takes "
                                     f"{', '.join(sorted(self._parameters))})")
        except Exception as exc:                # noqa: BLE001 - said, and the node stays unconfigured
            self.configure_error = exc
            self._destroy(self._entities() - before)
            if not self.autostart:
                self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self._made = self._entities() - before
        self.configure_error = None
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = True
        if self.ports is not None and self.handshake:
            self.ready = self.ports.readiness()
        if self.realtime:
            if self.ticks is None:
                self.ticks = TickTimer(self, self.dt, self.tick)
            else:
                self.ticks.resume()
        if not self.autostart:
            self.get_logger().info(f"active: {self.ports.describe()}" if self.ports else "active")
        self.on_activated()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = False
        if self.ready is not None:
            self.ready.close()
            self.ready = None
        if self.ticks is not None:
            self.ticks.pause()
        self.on_deactivated()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn
        if self.hub is not None:
            self.get_logger().error("cleanup: a node of a composed graph keeps its in-process subscriptions; "
                                    "stop the process instead")
            return TransitionCallbackReturn.FAILURE
        if self.ticks is not None:
            self.ticks.close()
        self._destroy(self._made)
        self._made, self.ports, self.ticks = set(), None, None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = False
        return TransitionCallbackReturn.SUCCESS


def unknown_parameters(node):
    """The parameters given to a node (-p name:=value, a parameter file) that it does not declare,
    but the graph's shared ones (topics.SHARED_PARAMETERS): rclpy would keep them silently."""
    return sorted(n for n in getattr(node, "_parameter_overrides", {})
                  if not node.has_parameter(n) and n not in T.SHARED_PARAMETERS)


def _teardown_watchdog(seconds, code):
    """rclpy's teardown once hung a joint controller after its work was done and its stats
    printed: start_graph.sh's 5 s grace after SIGINT ran out, SIGKILL, exit 137, a failed run
    (a clean-clone CI run, 2026-12-17; cause not found). If the teardown takes longer than
    `seconds`, this prints every thread's stack (to find the cause next time) and ends the
    process with the status it was going to have. That timer needs the GIL, which a hang in C
    can hold (seen: no stack printed); faulthandler's own C thread dumps the stacks 2 s later
    without it, so that such a hang says where it waits."""
    import faulthandler
    import threading
    faulthandler.dump_traceback_later(seconds + 2.0, exit=False, file=sys.stderr)

    def fire():
        print(f"teardown still running after {seconds:g} s: exiting with status {code} (stacks below)",
              file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(code)
    t = threading.Timer(seconds, fire)
    t.daemon = True
    t.start()

    class Watchdog:
        @staticmethod
        def cancel():
            t.cancel()
            faulthandler.cancel_dump_traceback_later()
    return Watchdog()


def _drain(ex, node, seconds, quiet=0.3):
    """Take the messages that have reached the node's readers but not its callbacks yet (a
    recorder stopped right after the last step): spin until `quiet` seconds pass with no new
    message (node.received()), `seconds` at most."""
    t_end = time.monotonic() + seconds
    last, t_last = node.received(), time.monotonic()
    while rclpy.ok() and time.monotonic() < t_end and time.monotonic() - t_last < quiet:
        ex.spin_once(timeout_sec=0.05)
        n = node.received()
        if n != last:
            last, t_last = n, time.monotonic()


def _recording(nodes):
    """The data publishers of `nodes` that keep a history for a recorder (record:=true)."""
    return [p for node in nodes for p in list(node.publishers) if getattr(p, "keeps_history", False)]


# How long a writer's process waits, as it ends, for the recorder to acknowledge its samples: less
# than the 8 s start_graph.sh gives the writers between their SIGINT and the recorder's. 2 s was
# once too short: in a clean clone's test run the recorder (at nice 10, beside seven processes
# tearing down on two cores) had not taken the simulator's last 11 sensor samples of three joints
# when their writer ended.
ACK_WAIT = 6.0


def _wait_acked(pubs, seconds):
    """Before a writer's process ends, its samples that the recorder has not acknowledged yet
    (reliable delivery resends them until it does): at most `seconds` in all. A writer that ends
    first takes them with it: a clean clone's determinism rerun, its machine loaded, recorded the
    simulator's sensors and /clock and two controllers' outbound passes to step 63 of 200 only,
    every other topic whole (2026-12-24; docs/faults.md, "The table"). Returns the topics still
    not acknowledged (their last samples may be missing from the bag: said, not silent)."""
    from rclpy.duration import Duration
    t_end = time.monotonic() + seconds
    late = []
    for pub in pubs:
        try:
            if not pub.wait_for_all_acked(Duration(seconds=max(0.0, t_end - time.monotonic()))):
                late.append(pub.topic_name)
        except Exception:                       # noqa: BLE001  (a context already shut down)
            return late
    return late


def spin_node(node_factory, args=None):
    """Run one node (or the nodes of a process, a list) until the simulator among them finishes,
    SIGINT or SIGTERM; exit status 0 (the simulator's own), or 2 on a bad parameter."""
    rclpy.init(args=args if args is not None else sys.argv)
    nodes, ex, recorded = [], None, []
    code = 0
    try:
        try:
            made = node_factory()
            nodes = list(made) if isinstance(made, (list, tuple)) else [made]
            for node in nodes:
                if isinstance(node, ManagedNode):
                    continue                    # checked at its configure
                unknown = unknown_parameters(node)
                if unknown:
                    raise ParameterError(f"unknown parameter {unknown[0]!r} for node {node.get_name()} (it takes "
                                         f"{', '.join(sorted(node._parameters))})")
        except ParameterError as exc:
            for node in nodes:
                node.destroy_node()
            nodes = []
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except Exception:
            if not rclpy.ok():                  # interrupted while starting
                return 130
            raise
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
        for node in nodes:
            ex.add_node(node)
        stop = {"flag": False}

        def on_term(*_):
            stop["flag"] = True
        signal.signal(signal.SIGTERM, on_term)
        drain = max(getattr(node, "drain_seconds", 0.0) for node in nodes)
        recorded = _recording(nodes)
        if drain or recorded:                   # SIGINT too leaves the context up: to take what has arrived
            signal.signal(signal.SIGINT, on_term)       # (the recorder), to have it acknowledged (a writer)
        from rclpy.executors import ExternalShutdownException
        from rclpy.task import Future
        sim = next((node for node in nodes if getattr(node, "done", None) is not None), None)
        done = sim.done if sim is not None else Future()     # only the simulator finishes by itself
        finished = lambda: any(getattr(node, "finished", False) for node in nodes)     # noqa: E731  (or a failed recorder)
        try:
            while rclpy.ok() and not stop["flag"] and not finished():
                ex.spin_until_future_complete(done, timeout_sec=0.1)
            if drain and stop["flag"]:
                for node in nodes:
                    if getattr(node, "drain_seconds", 0.0):
                        _drain(ex, node, drain)
        except ExternalShutdownException:       # SIGINT: rclpy shut the context down
            return 0
        except Exception:                       # noqa: BLE001
            if not rclpy.ok():                  # ... while a callback published (a heartbeat: RCLError,
                return 0                        # "publisher's context is invalid"; a --netns run, 2026-12-22)
            raise
        code = max(int(getattr(node, "exit_code", 0)) for node in nodes)
        return code
    except KeyboardInterrupt:
        return 0
    finally:
        watchdog = None
        if nodes:
            import resource
            ru = resource.getrusage(resource.RUSAGE_SELF)
            print(f"{','.join(node.get_name() for node in nodes)}: peak RSS {ru.ru_maxrss / 1024:.0f} MB, "
                  f"CPU {ru.ru_utime + ru.ru_stime:.2f} s", file=sys.stderr, flush=True)
            for node in nodes:
                close = getattr(node, "close", None)
                if close:
                    close()                     # the node's own files (a bag, stats) first
            if ex is not None and rclpy.ok():
                late = _wait_acked(recorded, ACK_WAIT)
                if late:
                    print(f"{nodes[0].get_name()}: warning: the recorder had not acknowledged every sample of "
                          f"{', '.join(late)} after {ACK_WAIT:g} s: the bag may lack their last steps",
                          file=sys.stderr, flush=True)
            watchdog = _teardown_watchdog(3.0, code)
            if ex is not None:                  # the executor lets go of the nodes before they are destroyed
                for node in nodes:
                    try:
                        ex.remove_node(node)
                    except Exception:           # noqa: BLE001  (a context SIGINT shut down already)
                        pass
                try:
                    ex.shutdown(timeout_sec=1.0)
                except Exception:               # noqa: BLE001
                    pass
            for node in nodes:
                node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        if watchdog is not None:
            watchdog.cancel()
