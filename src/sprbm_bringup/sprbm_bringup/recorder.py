"""recorder: writes every topic of the graph to a rosbag2 bag (MCAP, with metadata.yaml) through
the rosbags library, from raw (serialized) subscriptions, so the bytes are the DDS payloads.

The writer is closed on SIGINT/SIGTERM and at the end, so an interrupted run still leaves a
readable bag with every message received until then; a crash of another node does not stop it.
"""
from __future__ import annotations

import collections
import glob
import importlib
import os
import struct
import sys

from rclpy.node import Node
from rclpy.parameter import Parameter

from sprbm_sim.ros import intra_process, topics as T
from sprbm_sim.ros.common import (LATCHED_QOS, RECORD_DEPTH, RECORD_QOS, Diagnostics, ParameterError, QuietEvents,
                                   Readiness, declare, spin_node, steady_timer)


def msg_class(type_name):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def stamp_offset(ts, tname):
    """The CDR byte offset of a message's stamp: its first field a Header or a Time (4, after the
    encapsulation), or a sequence whose elements start with one (8: after its length); None else."""
    first = lambda t: ts.fielddefs[t][1][0][1] if ts.fielddefs[t][1] else (None, None)
    stamped = lambda t: t in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")
    kind, arg = first(tname)
    if kind is not None and kind.name == "NAME" and stamped(arg):
        return 4
    if kind is not None and kind.name == "SEQUENCE" and arg[0][0].name == "NAME":
        inner = first(arg[0][1])
        if inner[0] is not None and inner[0].name == "NAME" and stamped(inner[1]):
            return 8
    return None


def bag_qos(profile):
    """rosbags' Qos of an rclpy QoSProfile (the enums share rmw's values; times: rmw's infinite)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    inf = QosTime(sec=9223372036, nsec=854775807)
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)), durability=QosDurability(int(profile.durability)),
               deadline=inf, lifespan=inf, liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=inf, avoid_ros_namespace_conventions=False)


def typestore():
    """The Jazzy typestore plus our interfaces, registered from the installed .msg files."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    found = {}
    roots = [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for root in roots:
        for path in sorted(glob.glob(os.path.join(root, "share", "sprbm_interfaces", "msg", "*.msg"))):
            name = os.path.splitext(os.path.basename(path))[0]
            with open(path) as fh:
                found.update(get_types_from_msg(fh.read(), f"sprbm_interfaces/msg/{name}"))
        if found:
            break
    if not found:
        here = os.path.join(os.path.dirname(__file__), "..", "..", "sprbm_interfaces", "msg")
        for path in sorted(glob.glob(os.path.join(here, "*.msg"))):
            name = os.path.splitext(os.path.basename(path))[0]
            with open(path) as fh:
                found.update(get_types_from_msg(fh.read(), f"sprbm_interfaces/msg/{name}"))
    ts.register(found)
    return ts


class RecorderNode(QuietEvents, Node):
    def __init__(self, name="recorder", **overrides):
        super().__init__(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        from rosbags.rosbag2 import StoragePlugin, Writer
        import sprbm_sim as ss
        self.path = declare(self, "bag_path", "", lambda p: bool(p), "a folder that does not exist yet",
                            description="the rosbag2 folder to write (MCAP)")
        model_file = declare(self, "model_file", "", lambda p: p == "" or os.path.isfile(p), "no such file",
                             description="the robot's model file (its topics; empty: the package's sprbm.yaml)")
        self.flush_period = declare(self, "flush_period", 0.5, lambda x: x > 0, "positive wall seconds",
                                    description="wall seconds between flushes: what a killed recorder can lose")
        if os.path.exists(self.path):
            raise ParameterError(f"parameter 'bag_path': {self.path} exists already (rosbag2 writes a new folder)")
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent) or not os.access(parent, os.W_OK):
            raise ParameterError(f"parameter 'bag_path': folder {parent} does not exist or is not writable")
        self.ts = typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns = {}
        self.counts = {}
        self.warned = set()
        subs, self.all_subs, matched = [], [], []
        hub = intra_process.current()
        if hub is not None:             # composed graph: its data topics reach DDS for this node
            hub.dds_always = True
        topics = T.all_topics(ss.load_model(model_file or None))
        self.stamp_at = {}                      # per topic, the CDR offset of its stamp (None: none)
        # per stamped topic, the recent payloads (their hashes): a DDS writer that matches the
        # recorder's reader again sends its whole history again (TRANSIENT_LOCAL, up to
        # RECORD_DEPTH samples), which the reader takes as new. A stamped payload names its step
        # (and its sender), so the same bytes twice are one message delivered twice: dropped and
        # counted (seen in a CI run: 184 of j1/sensors' 201 messages recorded twice)
        self.recent = {}
        self.t_log = 0                          # the latest stamp seen: the log time of a message without one
        for topic, tname in topics + [(T.FAILED_MOTORS, "std_msgs/msg/String"), (T.READY, "std_msgs/msg/String")]:
            qos = LATCHED_QOS if topic in T.LATCHED else RECORD_QOS
            sub = self.create_subscription(msg_class(tname), topic, lambda data, topic=topic: self._on(topic, data),
                                           qos, raw=True)
            # recorded under its full name (the namespace and any remapping applied); the QoS the
            # graph's publishers offer (latched, or the data topics' with record:=true): a replay
            # (ros2 bag play) offers it again, so late joiners still get the latched topics
            self.conns[topic] = self.writer.add_connection(sub.topic_name, tname, typestore=self.ts,
                                                           offered_qos_profiles=[bag_qos(qos)])
            # (the heartbeats on /diagnostics carry their node's clock, wall time without sim time)
            self.stamp_at[topic] = None if topic == T.DIAGNOSTICS else stamp_offset(self.ts, tname)
            self.all_subs.append(sub)
            matched.append((sub, qos))
            if topic in (T.MECHANISM, T.MOTOR_TORQUES):
                subs.append(sub)
        self.closed = False
        self.ready = Readiness(self, [], subs, matched=matched, on_incompatible=self._incompatible)
        self.flushed = 0                        # messages on disk as complete chunks
        steady_timer(self, self.flush_period, self.flush)
        self.diag = Diagnostics(self)          # its heartbeat (a recorder that stops says so in the log)

    def flush(self):
        """Flush policy: every flush_period wall seconds the pending chunk is closed and written
        through to the file, so a killed recorder loses at most that long of messages
        (sprbm-bag-recover reads the complete chunks back; docs/faults.md). rosbags by itself
        closes a chunk once it holds 1 MiB, which at this graph's ~10 kB a step is ~100 steps.
        This reaches into rosbags' MCAP writer (pinned in requirements.txt)."""
        storage = getattr(self.writer, "storage", None)
        if self.closed or storage is None or not hasattr(storage, "close_chunk"):
            return
        if storage.chunk.msgs:
            try:
                storage.close_chunk()
                storage.bio.flush()
            except OSError as exc:
                self._failed(exc)
                return
            self.flushed = sum(self.counts.values())

    # stopped by SIGINT or SIGTERM, the recorder first takes what has reached its readers
    # (ros.spin_node): start_graph.sh stops it after the other nodes, so that is everything sent
    drain_seconds = 2.0

    def received(self):
        """Messages taken so far (what a drain watches)."""
        return sum(self.counts.values())

    def _incompatible(self, topic):
        """A publisher on `topic` offers a QoS this recorder cannot match (Readiness counts it out)."""
        if topic not in self.warned:
            self.warned.add(topic)
            self.get_logger().error(f"{topic}: a publisher keeps no history for a recorder (volatile), so nothing of "
                                    "it is recorded; start the graph's nodes with record:=true (start_graph.sh --bag does)")

    def _on(self, topic, data):
        if self.closed:
            return
        # logged at its stamp (simulated time): the bag's timeline is the run's, as with ros2 bag
        # record --use-sim-time; a message without a stamp at the latest one seen
        at, t = self.stamp_at[topic], self.t_log
        if at is not None and len(data) >= at + 8:
            if self._seen(topic, data):
                return
            sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, at)
            t = sec * 1_000_000_000 + nsec
            self.t_log = max(self.t_log, t)
        try:
            self.writer.write(self.conns[topic], t, data)
        except OSError as exc:
            self._failed(exc)
            return
        self.counts[topic] = self.counts.get(topic, 0) + 1

    @property
    def duplicates(self):
        """Stamped messages delivered twice and recorded once (its diagnostics' count)."""
        return self.diag.counts.get("duplicate dropped", 0)

    def _seen(self, topic, data):
        """Whether this stamped payload was recorded on `topic` among its last 2 RECORD_DEPTH
        messages (a history delivered again); if so it is counted as a duplicate."""
        seen, order = self.recent.setdefault(topic, (set(), collections.deque()))
        key = hash(bytes(data))
        if key in seen:
            self.diag.count("duplicate dropped")
            return True
        seen.add(key)
        order.append(key)
        if len(order) > 2 * RECORD_DEPTH:
            seen.discard(order.popleft())
        return False

    def _failed(self, exc):
        """A write that fails (a full disk): say so once, stop recording, end the process with
        status 1 (start_graph.sh then ends the run); what was flushed before stays recoverable."""
        self.closed = True
        self.exit_code = 1
        self.finished = True
        self.get_logger().error(f"cannot write the bag {self.path}: {exc.strerror or exc}; recording stopped after "
                                f"{self.flushed} messages on disk (sprbm-bag-recover reads them back)")

    def close(self):
        if self.duplicates:
            self.get_logger().warn(f"{self.duplicates} messages delivered twice (a publisher's history sent again "
                                   "on a new match) were recorded once")
        if not self.closed:
            self.closed = True
            self.writer.close()
        elif getattr(self, "exit_code", 0):             # a failed disk: the file is left as it is
            try:
                self.writer.storage.bio.close()
            except OSError:
                pass


def main(args=None):
    return spin_node(lambda: RecorderNode(), args)


if __name__ == "__main__":
    sys.exit(main())
