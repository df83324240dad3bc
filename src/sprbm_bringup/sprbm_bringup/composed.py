"""The graph composed in one process (the ROS 2 idea of composition): the same node classes in
one executor. Used by `start_graph.sh --composed` and by the in-process tests.

  sprbm-graph-composed --controller rft --duration 0.5 [--bag DIR] [--failed-motors C2] [--dds]
  sprbm-graph-composed --controller rft --group simulator,allocator --ros-args ...

The data topics go from node to node inside the process (sprbm_sim/ros/intra_process.py); --dds
sends them through DDS instead, as between processes. --group: a few nodes of the multi-process
graph in one process (start_graph.sh --placement / --group), each built as its own executable
builds it (its parameters from --ros-args), over DDS like the rest of the graph.
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _node_classes():
    """The controller nodes' classes by executable (sprbm_control/graph.py's GraphNode.executable)."""
    from sprbm_control.ros import nodes as control_nodes
    return {"joint_controller": control_nodes.JointControllerNode, "bus_controller": control_nodes.BusControllerNode,
            "allocator": control_nodes.AllocatorNode, "centralized_controller": control_nodes.CentralizedControllerNode}


def build_nodes(controller="rft", duration=20.0, dt=1e-3, failed=(), bag=None, timeout=2.0, marker_rate=0.0,
                intra_process=True, model_file="", gains_file="", simulator=True, controllers=True, use_sim_time=False,
                frame_prefix="", autostart=True, realtime=False, history_file="", stages=None, t_track=None, capture=None,
                target=None, tick_log=""):
    """The graph's nodes, built for one executor. intra_process: the data topics go from node to
    node inside the process (sprbm_sim/ros/intra_process.py), DDS only to out-of-process readers;
    False sends everything through DDS, as the multi-process graph does. gains_file: the
    controllers' gains (sprbm_control.gains). simulator=False: (None, the other nodes);
    controllers=False: without the joint or centralized controllers (compile_once's halves).
    use_sim_time: every node's clock follows /clock (ROS 2's parameter of that name). frame_prefix:
    the simulator's (its TF frames'). autostart=False: the managed nodes wait unconfigured for a
    lifecycle manager (sprbm_sim.ros.common.ManagedNode). realtime: free-running on the wall
    clock (docs/node-graph.md, "Free-running"). history_file: the simulator's (an .npz of the run).
    tick_log: free-running, a folder for every node's tick log (sprbm_sim.ticklog; the delay
    model replays it, sprbm_bringup.delayed.replay).
    stages (e.g. "1,2,3"), t_track, capture, target ({name: value} of
    sprbm_sim.scenario.TARGET_SETTINGS): the scenario's (every node's;
    sprbm_sim.ros.common.declare_scenario); None leaves them to the nodes' parameters (--ros-args).
    The nodes take their namespace and remappings from rclpy's context (rclpy.init's --ros-args)."""
    import sprbm_sim as ss
    from sprbm_control.graph import controller_nodes
    from sprbm_sim.ros.intra_process import IntraProcess, composing
    from sprbm_sim.ros.simulator import SimulatorNode
    node_class = _node_classes()
    with composing(IntraProcess() if intra_process else None):
        common = dict(duration=float(duration), dt=float(dt), record=bool(bag), model_file=str(model_file or ""))
        for key, value in (("stages", stages), ("t_track", t_track), ("capture", capture)):
            if value is not None:           # given: every node's (else its --ros-args' or its default)
                common[key] = float(value) if key == "t_track" else str(value)
        common.update({key: float(value) for key, value in (target or {}).items() if value is not None})
        if use_sim_time:
            common["use_sim_time"] = True
        if not autostart:
            common["autostart"] = False
        if realtime:
            common["realtime"] = True
        if tick_log:
            common["tick_log"] = str(tick_log)
        # the graph's shared parameters to every controller node (sprbm_sim.ros.topics.SHARED_PARAMETERS)
        shared = dict(common, law=controller, failed_motors=list(failed) or [""], gains_file=str(gains_file or ""))
        nodes = []
        for n in controller_nodes(controller, ss.load_model(model_file or None)):   # sprbm_control/graph.py
            is_controller = n.executable in ("joint_controller", "centralized_controller")
            if (controllers and is_controller) or (simulator and not is_controller):
                nodes.append(node_class[n.executable](name=n.name, **shared, **n.parameters))
        if bag:
            from .recorder import RecorderNode
            nodes.append(RecorderNode(bag_path=bag, model_file=str(model_file or ""),
                                      **({"use_sim_time": True} if use_sim_time else {})))
        expected = [n.get_name() for n in nodes]
        if not simulator:
            return None, nodes
        sim = SimulatorNode(expected_nodes=expected, command_timeout=float(timeout), marker_rate=float(marker_rate),
                            frame_prefix=str(frame_prefix), history_file=str(history_file or ""), **common)
        return sim, nodes


def build_group(names, controller, model_file=""):
    """Some of the graph's nodes, built as their own executables build them (a name, the rest from
    rclpy's context: --params-file, -p), to run in one process over DDS like the others
    (start_graph.sh --group: a deployment's placement). names: "simulator" or nodes of the graph's
    description (ParameterError: another name)."""
    import sprbm_sim as ss
    from sprbm_control.graph import controller_nodes
    from sprbm_sim.ros.simulator import SimulatorNode
    from sprbm_sim.ros.common import ParameterError
    node_class = _node_classes()
    if not names:
        raise ParameterError("--group: no node named")
    graph = {n.name: n for n in controller_nodes(controller, ss.load_model(model_file or None))}
    unknown = [n for n in names if n != "simulator" and n not in graph]
    if unknown:
        raise ParameterError(f"node {unknown[0]!r} is not in {controller}'s graph (simulator, {', '.join(graph)})")
    return [SimulatorNode() if n == "simulator" else node_class[graph[n].executable](name=n) for n in names]


def run_composed(sim, nodes, wall_limit=None):
    import rclpy
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    for n in [sim] + nodes:
        ex.add_node(n)
    t0 = time.monotonic()
    try:
        # spin_until_future_complete runs many callbacks per call (spin_once costs ~30 us of
        # Python per event); a positive timeout, or it never returns
        while rclpy.ok() and not sim.finished:
            ex.spin_until_future_complete(sim.done, timeout_sec=0.1)
            if wall_limit is not None and time.monotonic() - t0 > wall_limit:
                raise TimeoutError(f"composed graph did not finish within {wall_limit} s (at step {sim.k})")
        _let_recorders_catch_up(ex, nodes)
    finally:
        for n in nodes:
            close = getattr(n, "close", None)
            if close:
                close()
        ex.shutdown(timeout_sec=1.0)
    return sim.exit_code


def _let_recorders_catch_up(ex, nodes, quiet=0.2, limit=5.0):
    """A recorder reads over DDS while the other nodes talk in-process, so the last steps'
    copies can still be in flight when the simulator finishes: spin until no recorder has
    received anything for `quiet` seconds (at most `limit`)."""
    from rclpy.task import Future
    recorders = [n for n in nodes if hasattr(n, "counts") and hasattr(n, "close")]
    if not recorders:
        return
    total = lambda: sum(sum(r.counts.values()) for r in recorders)
    seen, t_seen, t_end = total(), time.monotonic(), time.monotonic() + limit
    while time.monotonic() - t_seen < quiet and time.monotonic() < t_end:
        ex.spin_until_future_complete(Future(), timeout_sec=0.05)
        if total() != seen:
            seen, t_seen = total(), time.monotonic()


def main(argv=None):
    from sprbm_sim.cli import OneLineParser
    ap = OneLineParser(prog="sprbm-graph-composed")
    ap.add_argument("--controller", default="rft", help="a registered controller (python -m sprbm_control.registry)")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--bag", default=None)
    ap.add_argument("--failed-motors", default="")
    ap.add_argument("--timeout", type=float, default=None,
                    help="the simulator's command_timeout, wall s (default 2; 0.1 with --realtime)")
    ap.add_argument("--model", default="", help="a model file (default: the package's sprbm.yaml)")
    ap.add_argument("--stats-file", default="")
    ap.add_argument("--gains", default="", help="a gains file (sprbm-experiment tune writes one)")
    ap.add_argument("--dds", action="store_true",
                    help="send the data topics through DDS as the multi-process graph does (no in-process delivery)")
    ap.add_argument("--realtime", action="store_true", help="free-running on the wall clock (default: lockstep)")
    ap.add_argument("--tick-log", default="", help="with --realtime: a folder for every node's tick log (the delay "
                    "model replays it, sprbm_bringup.delayed)")
    ap.add_argument("--history", default="", help="an .npz file for the run's history (per step q, the commands, their age)")
    ap.add_argument("--frame-prefix", default="", help="the prefix of the simulator's TF frames (two robots in one TF tree)")
    ap.add_argument("--group", default=None, help="only these nodes (comma-separated: simulator and the graph's), their "
                    "parameters from --ros-args as their own executables take them, over DDS (start_graph.sh --group); "
                    "of this command's options only --controller and --model are read then")
    import rclpy
    from rclpy.utilities import remove_ros_args
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(remove_ros_args(["sprbm-graph-composed"] + argv)[1:])
    from sprbm_sim.ros.common import ParameterError, spin_node
    if args.group is not None:      # some nodes of the multi-process graph in one process, run as each node's own executable runs
        return spin_node(lambda: build_group([n for n in args.group.split(",") if n], args.controller, args.model),
                         ["sprbm-graph-composed"] + argv)
    if args.tick_log and not args.realtime:
        print("error: --tick-log goes with --realtime (lockstep ticks are the steps)", file=sys.stderr)
        return 2
    if args.tick_log:
        os.makedirs(args.tick_log, exist_ok=True)
    rclpy.init(args=["sprbm-graph-composed"] + argv)     # --ros-args (a namespace, remappings) for every node
    try:
        timeout = args.timeout if args.timeout is not None else (0.1 if args.realtime else 2.0)
        sim, nodes = build_nodes(args.controller, args.duration, args.dt,
                                 [f for f in args.failed_motors.split(",") if f], args.bag, timeout,
                                 intra_process=not args.dds, model_file=args.model, gains_file=args.gains,
                                 frame_prefix=args.frame_prefix, realtime=args.realtime, history_file=args.history,
                                 tick_log=args.tick_log)
        t0 = time.monotonic()
        rc = run_composed(sim, nodes)
        wall = time.monotonic() - t0
        st = sim.stats()
        print(f"composed graph: {sim.k} steps in {wall:.1f} s, real-time factor {st['rtf']:.3f}, " +
              (f"command age p50 {st['command_age_p50']:g}, p99 {st['command_age_p99']:g}, max "
               f"{st['command_age_max']} steps; {st['late_steps']} late steps" if sim.realtime else
               f"step p50 {st['step_p50_ms']:.2f} ms, p99 {st['step_p99_ms']:.2f} ms"))
        if args.stats_file:
            import json
            with open(args.stats_file, "w") as fh:
                json.dump(st, fh)
        return rc
    except (ParameterError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
