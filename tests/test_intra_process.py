"""The composed graph's in-process delivery (sprbm_sim/ros/intra_process.py), without rclpy: a fake
node's timer stands for the executor."""
import pytest

from sprbm_sim.ros.intra_process import IntraProcess, composing, current


class FakeTimer:
    def __init__(self, callback):
        self.callback, self.armed = callback, False

    def reset(self):
        self.armed = True

    def cancel(self):
        self.armed = False


class FakeNode:
    def __init__(self):
        self.timers = []

    def resolve_topic_name(self, topic):
        return topic

    def create_timer(self, period, callback, clock=None):
        self.timers.append(FakeTimer(callback))
        return self.timers[-1]


class FakeDDSPublisher:
    def __init__(self, topic, readers=0):
        self.topic_name, self.readers, self.written = topic, readers, []

    def get_subscription_count(self):
        return self.readers

    def publish(self, msg):
        self.written.append(msg)


def spin(node, max_turns=100):
    """Run the hub's timer while it is armed, as the executor would; returns the turns taken."""
    timer = node.timers[0]
    turns = 0
    while timer.armed and turns < max_turns:
        timer.callback()
        turns += 1
    return turns


def make(hub, node, topic, readers=0):
    return hub.publisher(node).bind(FakeDDSPublisher(topic, readers))


def test_delivery_is_from_the_executor_in_order_and_once_per_subscriber():
    hub, node = IntraProcess(), FakeNode()
    a, b, log = make(hub, node, "/a"), make(hub, node, "/b"), []
    hub.subscription(node, "/a", lambda m: log.append(("x", m)))
    hub.subscription(node, "/a", lambda m: log.append(("y", m)))
    hub.subscription(node, "/b", lambda m: log.append(("z", m)))
    a.publish(1)
    b.publish(2)
    a.publish(3)
    assert log == []                              # nothing runs inside publish()
    assert node.timers[0].armed
    assert spin(node) == 1
    assert log == [("x", 1), ("y", 1), ("z", 2), ("x", 3), ("y", 3)]
    assert not node.timers[0].armed and hub.delivered == 5
    assert a.get_subscription_count() == 2 and b.get_subscription_count() == 1


def test_a_chain_of_callbacks_runs_in_turns_of_the_budget():
    """A callback that publishes (the lockstep graph's chain) neither nests nor starves the
    executor: the drain hands back after BUDGET callbacks and re-arms its timer."""
    hub, node = IntraProcess(), FakeNode()
    pub, log = make(hub, node, "/chain"), []

    def on(k):
        log.append(("in", k))
        if k < 300:
            pub.publish(k + 1)
        log.append(("out", k))
    hub.subscription(node, "/chain", on)
    pub.publish(0)
    turns = spin(node)
    assert log == [(e, k) for k in range(301) for e in ("in", "out")]     # each returns before the next
    assert turns == -(-301 // IntraProcess.BUDGET)       # ceil: one executor turn per budget


def test_dds_carries_a_copy_only_while_an_outside_reader_is_matched():
    """The publisher polls its DDS subscription count on a timer of its node (no matched-event
    callback, sprbm_sim.ros.common): a reader is seen from the next poll on, and gone after it leaves."""
    hub, node = IntraProcess(), FakeNode()
    pub = hub.publisher(node).bind(FakeDDSPublisher("/t"), node)
    poll = node.timers[-1].callback
    assert not pub.observed                        # nobody reads: the sim need not build it
    pub.publish("m0")
    assert pub.pub.written == []
    pub.pub.readers = 1                            # e.g. ros2 topic echo in another process
    poll()
    assert pub.observed
    pub.publish("m1")
    pub.pub.readers = 0
    poll()
    pub.publish("m2")
    assert pub.pub.written == ["m1"]
    hub.subscription(node, "/t", lambda m: None)
    assert pub.observed


def test_with_a_recorder_every_message_also_goes_to_dds():
    """A recorder's subscriptions stay on DDS and may match late: the writers then publish
    whether matched or not, so their history holds every step for it."""
    hub, node = IntraProcess(), FakeNode()
    pub = make(hub, node, "/rec")
    hub.dds_always = True
    assert pub.observed
    pub.publish("m0")
    assert pub.pub.written == ["m0"]


def test_composing_sets_the_hub_for_the_block_only():
    hub = IntraProcess()
    assert current() is None
    with composing(hub):
        assert current() is hub
        with composing(None):
            assert current() is None
        assert current() is hub
    assert current() is None
    with pytest.raises(RuntimeError):
        with composing(hub):
            raise RuntimeError("a node failed to build")
    assert current() is None


def test_a_failing_callback_leaves_the_rest_queued():
    hub, node = IntraProcess(), FakeNode()
    pub, got = make(hub, node, "/f"), []

    def on(m):
        if m == "bad":
            raise ValueError(m)
        got.append(m)
    hub.subscription(node, "/f", on)
    for m in ("a", "bad", "b"):
        pub.publish(m)
    with pytest.raises(ValueError):
        node.timers[0].callback()
    assert got == ["a"] and node.timers[0].armed and not hub.draining
    spin(node)
    assert got == ["a", "b"]


class Msg:
    """Stands for a rosidl message: a header with a frame_id, and fields."""

    class Header:
        frame_id = ""

    def __init__(self, **fields):
        self.header = Msg.Header()
        self.__dict__.update(fields)


def test_a_loaned_message_is_filled_again_only_once_every_subscriber_has_it():
    """Loan.take() reuses the publisher's message when the hub has handed the last one to every
    subscriber, and builds a new one while a delivery is pending: what a subscriber was given
    is never changed under it."""
    from sprbm_sim.ros.intra_process import Loan
    hub, node = IntraProcess(), FakeNode()
    pub, got = make(hub, node, "/loan"), []
    hub.subscription(node, "/loan", lambda m: got.append((m, m.step)))
    hub.subscription(node, "/loan", lambda m: got.append((m, m.step)))
    loan = Loan(pub, Msg, frame_id="b", joint="1")
    first = loan.take()
    assert first.header.frame_id == "b" and first.joint == "1"
    first.step = 0
    pub.publish(first)
    assert pub.busy
    second = loan.take()                          # step 0 still queued: a new message
    assert second is not first and second.joint == "1" and second.header.frame_id == "b"
    second.step = 1
    pub.publish(second)
    spin(node)
    assert not pub.busy
    assert [(m is first, s) for m, s in got] == [(True, 0), (True, 0), (False, 1), (False, 1)]
    assert loan.take() is second                  # delivered to both: reused


def test_a_dds_publisher_lends_its_message_at_once():
    from sprbm_sim.ros.intra_process import Loan
    pub = FakeDDSPublisher("/t", readers=1)       # serializes inside publish(): no `busy`
    loan = Loan(pub, Msg)
    m = loan.take()
    pub.publish(m)
    assert loan.take() is m
