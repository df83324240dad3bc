"""The messaging-only twin of the node graph (docs/performance.md, "Messaging-only twins").

The twin runs the graph's own node classes, so it has the same nodes, topics, message types and
sizes, QoS, readiness handshake, lockstep and hop order; what it leaves out is the computation:
each node's physics and control calls (the plant's step and sensor read, the joints' recursion
passes or distributed law, the bus law and root, the allocation kernels, the centralized law) run
for real once, on the first step, and then return that first result. Message handling stays:
building, publishing, receiving, parsing and checking every message. The real graph's real-time
factor over the twin's is then the share of a step that messaging alone would take.

  python tools/graph_twin.py run [start_graph.sh options]     the twin graph, e.g. --composed
  python tools/graph_twin.py node KIND [--ros-args ...]        one twin process (run starts these)

KIND: simulator, joint_controller, bus_controller, allocator, centralized_controller, composed.
The recorder has no computation of its own and is the real one.
"""
from __future__ import annotations

import os
import stat
import subprocess
import sys
import tempfile

TOP = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
SCRIPT = os.path.join(TOP, "src", "sprbm_bringup", "scripts", "start_graph.sh")
KINDS = ("simulator", "joint_controller", "bus_controller", "allocator", "centralized_controller", "composed")


def first_result(obj, *names):
    """Replace each method `name` of obj by one that calls it once and then returns that first
    result without calling it again (a call that fills an output argument fills it once)."""
    for name in names:
        real, box = getattr(obj, name), []

        def cached(*args, _real=real, _box=box, **kwargs):
            if not _box:
                _box.append(_real(*args, **kwargs))
            return _box[0]
        setattr(obj, name, cached)


def _after_init(cls, patch):
    init = cls.__init__

    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        patch(self)
    cls.__init__ = __init__


def install():
    """Turn the node classes of this process into their twins (before any node is built)."""
    from sprbm_control import allocation
    from sprbm_control.ros import nodes
    from sprbm_sim.ros import simulator as sim_node

    def simulator(n):
        first_result(n.plant, "step")
        first_result(n.layout, "read")

    def joint(n):
        if n.comp.recursive:
            first_result(n.comp.core, "measure", "inbound", "sense", "backward", "forward")
        else:
            first_result(n.comp.part, "update")

    def bus(n):
        first_result(n.comp.law, "update")
        first_result(n.comp.root.root, "accelerations")

    def centralized(n):
        first_result(n.comp, "step")

    _after_init(sim_node.SimulatorNode, simulator)
    _after_init(nodes.JointControllerNode, joint)
    _after_init(nodes.BusControllerNode, bus)
    _after_init(nodes.CentralizedControllerNode, centralized)
    # the allocator's kernel is a module function, looked up by its update()
    first_result(allocation, "allocate_into")


def node_main(kind, argv):
    if kind not in KINDS:
        print(f"graph_twin: error: unknown node kind {kind!r}; one of {', '.join(KINDS)}", file=sys.stderr)
        return 2
    install()
    if kind == "simulator":
        from sprbm_sim.ros.simulator import main
        return main([f"twin_{kind}"] + argv)
    if kind == "composed":
        from sprbm_bringup.composed import main
        return main(argv)
    from sprbm_control.ros import nodes
    return getattr(nodes, f"{kind}_main")([f"twin_{kind}"] + argv)


def wrapper_bin(folder, wrapped):
    """A bin folder for start_graph.sh (SPRBM_BIN): python and every node as they are, except the
    kinds in `wrapped` ({kind: command words before the node's own arguments})."""
    real = os.path.dirname(sys.executable)
    scripts = {"python": f'exec "{sys.executable}" "$@"'}
    for kind in KINDS[:-1] + ("recorder", "sprbm-graph-composed"):
        head = wrapped.get("composed" if kind == "sprbm-graph-composed" else kind)
        words = " ".join(f'"{w}"' for w in head) if head else f'"{real}/{kind}"'
        scripts[kind] = f'exec {words} "$@"'
    for name, body in scripts.items():
        path = os.path.join(folder, name)
        with open(path, "w") as fh:
            fh.write(f"#!/bin/sh\n{body}\n")
        os.chmod(path, os.stat(path).st_mode | stat.S_IXUSR)
    return folder


def twin_bin(folder):
    """The twin's bin folder: the recorder as it is, every other node as its twin."""
    return wrapper_bin(folder, {k: [sys.executable, os.path.abspath(__file__), "node", k] for k in KINDS})


def run(argv):
    """start_graph.sh with the twin's processes; its exit status."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryDirectory(prefix="sprbm-twin-bin-") as folder:
        env["SPRBM_BIN"] = twin_bin(folder)
        return subprocess.run(["bash", SCRIPT] + list(argv), env=env).returncode


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["run"]:
        return run(argv[1:])
    if argv[:1] == ["node"] and len(argv) >= 2:
        return node_main(argv[1], argv[2:])
    print(__doc__.strip().split("\n\n")[2], file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
