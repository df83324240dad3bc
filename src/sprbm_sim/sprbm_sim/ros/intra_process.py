"""In-process delivery of the data topics for the composed graph: what rclcpp calls intra-process
communication, which rclpy does not have.

In the composed mode (sprbm_bringup.composed) every node lives in one process and one executor.
Over DDS, each of a step's ~28 data messages would be serialized, written, taken back and
deserialized inside that same process: about 1.3 ms of a 2.1 ms step (docs/performance.md).
With an IntraProcess hub, a data publisher instead appends its message object to one FIFO queue,
once per in-process subscription, and the executor drains that queue from a timer. DDS carries a
copy only while an out-of-process reader is matched (ros2 topic echo, an external ros2 bag record),
or always when the graph has a recorder node (its raw subscriptions stay on DDS: the bag holds
DDS payloads, and the writers' history covers its late match, as in the multi-process graph).

Kept: per-publisher FIFO order, no loss (the queue is unbounded, like reliable keep-all), delivery
by the executor and never inside publish() (no callback runs in another's middle). Different:
a subscriber gets the publisher's object itself (it must not modify it, nor keep it or its
sub-messages beyond its callback: a publisher may fill it again once `busy` is False), and an out-of-process
*publisher* on a data topic does not reach the in-process subscribers (in the composed mode the
graph's data topics only have in-process publishers). Late in-process subscribers get no history.

ROS-free at import: the hub only calls the node's create_timer (common.steady_timer, imported
when it has a node) and the DDS publisher's methods
(sprbm_sim.ros.common.data_publisher / data_subscription build them).
"""
from __future__ import annotations

import contextlib
from collections import deque

_current = None



def current():
    """The hub of the graph being composed, or None (every data topic then goes over DDS)."""
    return _current


@contextlib.contextmanager
def composing(hub):
    """Nodes constructed inside this block deliver their data topics through `hub`."""
    global _current
    previous, _current = _current, hub
    try:
        yield hub
    finally:
        _current = previous


class IntraProcess:
    # callbacks run per executor turn before the timer hands control back (timers, services and
    # DDS traffic such as the recorder's then get their turn): about 4 lockstep steps
    BUDGET = 128

    def __init__(self):
        self.callbacks = {}             # topic -> [in-process subscription callbacks]
        self.queue = deque()
        self.timer = None
        self.draining = False
        self.enqueued = 0               # queue entries so far, and of them handed to their callback:
        self.delivered = 0              # with FIFO order, a message is out of the queue once delivered
                                        # reaches the enqueued count just after its publish()
        # set by a recorder in the graph: every data message also goes to DDS, whether its reader
        # has matched yet or not, so that the writer's history (DATA_PUB_QOS, record:=true) holds what a
        # late-matching recorder must still get, and the bag holds DDS payloads
        self.dds_always = False

    def _attach(self, node):
        if self.timer is None:
            from .common import steady_timer
            self.timer = steady_timer(node, 0.0, self._drain)      # armed only while the queue is not empty
            self.timer.cancel()

    def publisher(self, node):
        """A LocalPublisher; bind() it to its DDS publisher, whose matched events call on_matched."""
        self._attach(node)
        return LocalPublisher(self)

    def subscription(self, node, topic, callback):
        self._attach(node)
        topic = node.resolve_topic_name(topic)       # the node's namespace and remapping, as DDS would
        self.callbacks.setdefault(topic, []).append(callback)
        return LocalSubscription(topic)

    def local_subscribers(self, topic):
        return len(self.callbacks.get(topic, ()))

    def _deliver(self, topic, msg):
        cbs = self.callbacks.get(topic)
        if not cbs:
            return
        q = self.queue
        for cb in cbs:
            q.append((cb, msg))
        self.enqueued += len(cbs)
        if not self.draining:
            self.timer.reset()

    def _drain(self):
        self.timer.cancel()
        self.draining = True
        q = self.queue
        try:
            for _ in range(self.BUDGET):
                if not q:
                    break
                cb, msg = q.popleft()
                self.delivered += 1
                cb(msg)
        finally:
            self.draining = False
            if q:
                self.timer.reset()


class LocalPublisher:
    """A DDS publisher whose in-process subscribers are served by the hub; the DDS write happens
    only while an out-of-process reader is matched (its count polled every POLL_S by a timer of
    the node, since a get_subscription_count() per message costs more than the rest of
    publish(), and a matched-event callback is what sprbm_sim.ros.common avoids)."""

    POLL_S = 0.2

    def __init__(self, hub):
        self.hub = hub
        self.pub = None
        self.topic_name = None
        self.external = 0
        self.last = 0                   # the hub's enqueued count after this publisher's last message

    def bind(self, pub, node=None):
        self.pub, self.topic_name = pub, pub.topic_name
        self.poll()
        if node is not None:
            from .common import steady_timer
            steady_timer(node, self.POLL_S, self.poll)
        return self

    def poll(self):
        self.external = self.pub.get_subscription_count()    # the in-process subscribers have no DDS reader

    def publish(self, msg):
        hub = self.hub
        hub._deliver(self.topic_name, msg)
        self.last = hub.enqueued
        if self.external > 0 or self.hub.dds_always:
            self.pub.publish(msg)

    @property
    def busy(self):
        """Whether a subscriber has yet to get the last message (which must then not be changed:
        sprbm_sim.ros.intra_process.Loan). The callback that is running has got it."""
        return self.hub.delivered < self.last

    def get_subscription_count(self):
        return self.hub.local_subscribers(self.topic_name) + self.pub.get_subscription_count()

    @property
    def observed(self):
        """Whether anyone reads this topic now (otherwise the message need not even be built)."""
        return self.external > 0 or self.hub.dds_always or self.hub.local_subscribers(self.topic_name) > 0


class LocalSubscription:
    """Stands for a subscription served by the hub (Readiness reads its topic_name)."""

    def __init__(self, topic):
        self.topic_name = topic


class Loan:
    """A publisher's own message, filled and published again every step, in the way of rclcpp's
    loaned messages: building a rosidl message costs 2.5-4.5 us (its __init__ imports and builds a
    default Header and Time, and zero arrays), filling the fields of a kept one 0.3-1 us.

    take() hands the kept message out again only once nothing can still read it: always for a DDS
    publisher, which serializes inside publish(); for a composed graph's in-process publisher, once
    the hub has given it to every subscriber (LocalPublisher.busy). Otherwise it
    builds a new one and keeps that. `constant` fields (and the header's frame_id) are set once,
    and `init(msg)` sets any constant inside a sub-message (a sub-message given as a constant
    would be shared by the messages built); take() callers set every other field, each time. A subscriber keeps copies or the arrays the
    setters put in (a setter replaces an array, it never writes into the old one), never the
    message or its sub-messages."""

    __slots__ = ("pub", "msg_type", "frame_id", "init", "constant", "msg")

    def __init__(self, pub, msg_type, frame_id=None, init=None, **constant):
        self.pub, self.msg_type, self.frame_id, self.init, self.constant = pub, msg_type, frame_id, init, constant
        self.msg = self._build()

    def _build(self):
        msg = self.msg_type(**self.constant)
        if self.frame_id is not None:
            msg.header.frame_id = self.frame_id
        if self.init is not None:
            self.init(msg)
        return msg

    def take(self):
        if getattr(self.pub, "busy", False):
            self.msg = self._build()
        return self.msg
