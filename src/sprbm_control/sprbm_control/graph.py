"""The node graph's description (ROS-free): which nodes a controller's graph runs, with their
executables and own parameters. One description, read by start_graph.sh (`python -m
sprbm_control.graph CONTROLLER [MODEL]`), by the composed graph (sprbm_bringup.composed), and by
the allocator, which announces the list on `graph_nodes` (latched) so that a simulator started by
hand knows which nodes to wait for (docs/node-graph.md, "By hand, and the parameters").

The controller's graph kind (its registry entry) and the model's topology decide: a
centralized controller runs in one node, `centralized_controller`; a distributed or recursive one
runs a `joint_controller_<joint>` process per independent joint of the topology; every graph has
the `bus_controller` and the `allocator`. The simulator (sprbm_sim) and, with a bag, the recorder
(sprbm_bringup) are the graph's two other nodes; the parameters every node takes are
sprbm_sim.ros.topics.SHARED_PARAMETERS (the parameter file's `/**` section).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

from sprbm_sim.topology import BUS, topology

from .registry import graph_of


JOINT_NODE = "joint_controller_"    # + the joint's name: a joint controller's node name


def joint_of_node(name):
    """The joint a joint controller named `name` controls ("" for another name)."""
    return name[len(JOINT_NODE):] if name.startswith(JOINT_NODE) else ""


@dataclass(frozen=True)
class GraphNode:
    name: str                       # the node's name (-r __node:= for the joint processes)
    package: str
    executable: str                 # ros2 run <package> <executable>
    parameters: dict = field(default_factory=dict)    # its own, beyond the shared ones


def controller_nodes(controller, model):
    """The nodes of `controller`'s graph on `model` but the simulator and the recorder, in the
    order start_graph.sh starts them (ValueError: an unknown controller, or one that runs offline
    only)."""
    kind = graph_of(controller)
    if kind == "offline":
        raise ValueError(f"controller {controller!r} runs offline only (sprbm-experiment), not in the graph")
    nodes = [GraphNode("allocator", "sprbm_control", "allocator"),
             GraphNode("bus_controller", "sprbm_control", "bus_controller")]
    if kind == "centralized":
        return nodes + [GraphNode("centralized_controller", "sprbm_control", "centralized_controller")]
    return nodes + [GraphNode(JOINT_NODE + j, "sprbm_control", "joint_controller", {"joint": j})
                    for j in topology(model).joints]


# Placements: which nodes share a process (a deployment's choice; the torques do not depend on it).
# split: every node in its own process. paired: the allocator in the simulator's process and the
# bus controller beside the controller next to the bus (the joint hanging from it, or the
# centralized controller), every other joint controller in its own: two fewer processes, and the
# messages between the paired nodes stay inside their process (docs/performance.md, "Placement").
PLACEMENTS = ("split", "paired")


def placement(controller, model, kind="split"):
    """The groups of node names (the simulator's "simulator" among them) that share a process
    under placement `kind`; a node in no group runs alone (ValueError: an unknown placement)."""
    if kind not in PLACEMENTS:
        raise ValueError(f"unknown placement {kind!r}: one of {', '.join(PLACEMENTS)}")
    if kind == "split":
        return []
    names = [n.name for n in controller_nodes(controller, model)]
    on_bus = topology(model).children.get(BUS, ())
    if "centralized_controller" in names:
        beside_bus = "centralized_controller"
    elif on_bus:
        beside_bus = JOINT_NODE + on_bus[0]
    else:
        raise ValueError("placement paired: no subsystem of the model hangs from the bus")
    return [("simulator", "allocator"), ("bus_controller", beside_bus)]


def main(argv=None):
    """python -m sprbm_control.graph CONTROLLER [MODEL] [--placement KIND]: a line per node, `name
    package executable key:=value...`; with --placement, a line per group of nodes sharing a
    process, comma-separated (exit status 2 and a one-line error for bad arguments)."""
    import sprbm_sim as ss
    argv = list(sys.argv[1:] if argv is None else argv)
    kind = None
    if "--placement" in argv:
        i = argv.index("--placement")
        kind = argv[i + 1] if i + 1 < len(argv) else ""
        del argv[i:i + 2]
    if not argv or len(argv) > 2:
        print("usage: python -m sprbm_control.graph CONTROLLER [MODEL] [--placement split|paired]", file=sys.stderr)
        return 2
    try:
        model = ss.load_model(argv[1] if len(argv) > 1 else None)
        nodes = controller_nodes(argv[0], model)
        groups = placement(argv[0], model, kind) if kind is not None else None
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if groups is not None:
        for g in groups:
            print(",".join(g))
        return 0
    for n in nodes:
        print(" ".join([n.name, n.package, n.executable] + [f"{k}:={v}" for k, v in n.parameters.items()]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
