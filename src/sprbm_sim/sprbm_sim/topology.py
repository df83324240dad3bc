"""The robot's subsystems, derived from the model file (README, "The node graph"; docs/decentralized.md).

Each independent joint of Eq. (3) below the bus is the top of one subsystem: its own link and
every link after it up to the next independent joint. For the SPRBM that is the split of the
paper's decentralized controllers (docs/decentralized.md):
  #1: link 1;  #11: 11, 12, 12A;  #21: 21, 22, 22A, 22B;  #31: 31, 32, 32A, 32B;  #12B: 12B.
The bus is the root. A subsystem's joint is actuated when a motor of the model file sits on it
(#12B has none: the C motors of its loop move it). A cut joint belongs to the subsystems whose
links it joins, one side each.
"""
from __future__ import annotations

from dataclasses import dataclass

BUS = "bus"


@dataclass(frozen=True)
class Topology:
    joints: tuple          # the controlled joints, in the model's independent order ("1", "11", ...)
    bodies: dict           # joint -> its links (body names, parents first)
    parent: dict           # joint -> the subsystem it hangs from, or BUS
    parent_body: dict      # joint -> the body (of the parent subsystem) it hangs from
    children: dict         # joint or BUS -> the subsystems hanging from its links
    cuts: dict             # joint -> indices of the cut joints at its links
    actuated: dict         # joint -> a motor sits on the joint
    order: tuple           # root -> end: every subsystem after its parent
    passive: tuple         # the joints no motor sits on (the Bricard's #12B: its loop's C motors move it)
    cut_motors: tuple      # the motors on cut joints (the C motors), in the order of u_M

    def index(self, joint):
        return self.joints.index(joint)


def topology(model) -> Topology:
    """The subsystems of `model`, derived once and held by the model (Model.derived)."""
    return model.derived("topology", build_topology)


def build_topology(model) -> Topology:
    """The subsystems of `model`, derived from its tree, its independent joints and its motors."""
    names = model.body_names
    root = names[0]
    joints = tuple(j for j in model.independent if j != root)
    owner = {}
    for i, name in enumerate(names):
        if i == 0:
            owner[name] = BUS
        elif name in joints:
            owner[name] = name
        else:
            owner[name] = owner[names[int(model.parent[i])]]
    bodies = {j: tuple(n for n in names if owner[n] == j) for j in joints}
    parent_body = {j: names[int(model.parent[model.body(j)])] for j in joints}
    parent = {j: owner[parent_body[j]] for j in joints}
    children = {p: tuple(j for j in joints if parent[j] == p) for p in (BUS,) + joints}
    cuts = {j: tuple(c for c in range(model.nc)
                     if names[int(model.cut_a[c])] in bodies[j] or names[int(model.cut_b[c])] in bodies[j])
            for j in joints}
    actuated = {j: j in model.motors for j in joints}
    order, frontier = [], list(children[BUS])
    while frontier:
        order += frontier
        frontier = [c for j in frontier for c in children[j]]
    passive = tuple(j for j in joints if not actuated[j])
    cut_motors = tuple(m for m in model.motors if m in model.cut_names)
    return Topology(joints, bodies, parent, parent_body, children, cuts, actuated, tuple(order), passive, cut_motors)


def main(argv=None):
    """python -m sprbm_sim.topology [MODEL_FILE]: the controlled joints, one a line (a joint
    process each: sprbm_control/graph.py)."""
    import sys
    from .model import ModelError, load_model
    argv = sys.argv[1:] if argv is None else argv
    try:
        model = load_model(argv[0] if argv else None)
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(topology(model).joints))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
