"""In-process delivery of the data topics for the composed graph: what rclcpp calls intra-process
communication, which rclpy does not have.

In the composed mode (sprbm_bringup.composed) every node lives in one process and one executor.
Over DDS, each of a step's ~28 data messages would be serialized, written, taken back and
deserialized inside that same process: about 1.3 ms of a 2.1 ms step (README, "Performance").
With an IntraProcess hub, a data publisher instead appends its message object to one FIFO queue,
once per in-process subscription, and the executor drains that queue from a timer. DDS carries a
copy only while an out-of-process reader is matched (ros2 topic echo, an external ros2 bag record),
or always when the graph has a recorder node (its raw subscriptions stay on DDS: the bag holds
DDS payloads, and the writers' history covers its late match, as in the multi-process graph).

Kept: per-publisher FIFO order, no loss (the queue is unbounded, like reliable keep-all), delivery
by the executor and never inside publish() (no callback runs in another's middle). Different:
a subscriber gets the publisher's object itself (it must not modify it), and an out-of-process
*publisher* on a data topic does not reach the in-process subscribers (in the composed mode the
graph's data topics only have in-process publishers). Late in-process subscribers get no history.

ROS-free: the hub only calls the node's create_timer and the DDS publisher's methods
(sprbm_sim.node.data_publisher / data_subscription build them).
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
        self.delivered = 0
        # set by a recorder in the graph: every data message also goes to DDS, whether its reader
        # has matched yet or not, so that the writer's history (DATA_PUB_QOS, record:=true) holds what a
        # late-matching recorder must still get, and the bag holds DDS payloads
        self.dds_always = False

    def _attach(self, node):
        if self.timer is None:
            self.timer = node.create_timer(0.0, self._drain)      # armed only while the queue is not empty
            self.timer.cancel()

    def publisher(self, node):
        """A LocalPublisher; bind() it to its DDS publisher, whose matched events call on_matched."""
        self._attach(node)
        return LocalPublisher(self)

    def subscription(self, node, topic, callback):
        self._attach(node)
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
                cb(msg)
                self.delivered += 1
        finally:
            self.draining = False
            if q:
                self.timer.reset()


class LocalPublisher:
    """A DDS publisher whose in-process subscribers are served by the hub; the DDS write happens
    only while an out-of-process reader is matched (counted from the publisher's matched events,
    since a get_subscription_count() per message costs more than the rest of publish())."""

    def __init__(self, hub):
        self.hub = hub
        self.pub = None
        self.topic_name = None
        self.external = 0

    def bind(self, pub):
        self.pub, self.topic_name = pub, pub.topic_name
        self.external = pub.get_subscription_count()
        return self

    def on_matched(self, info):
        self.external = int(info.current_count)    # the in-process subscribers have no DDS reader

    def publish(self, msg):
        self.hub._deliver(self.topic_name, msg)
        if self.external > 0 or self.hub.dds_always:
            self.pub.publish(msg)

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
