"""sprbm-sim: command line of the model and plant.

  sprbm-sim table2 [--config FILE]          Table II: our dependent joints beside the paper's
  sprbm-sim check [--config FILE]           validate a model file (exit 1 with a one-line error)
  sprbm-sim simulate [--duration S] [--dt S] [--state NAME] --out FILE.npz
                                            a free motion of the plant (open loop), time series
  sprbm-sim show --state NAME | --all [--config FILE] --out F.png
                                            3D picture of a Table II state (--all: Fig. 6 layout)
  sprbm-sim export (--mjcf F.xml [--timestep S] [--soft] | --urdf F.urdf) [--config FILE]
                                            the model as MuJoCo MJCF, or its spanning tree as URDF
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np


class OneLineParser(argparse.ArgumentParser):
    """argparse with a bad option reported in one line (no usage block), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (--help lists the options)\n")


def read_mapping(path, error, what):
    """The top-level mapping of the YAML file `path`, or `error` (an exception class) with one
    line that names the file: unreadable, not YAML, or not a mapping (of `what`)."""
    import yaml
    try:
        with open(path) as fh:
            doc = yaml.safe_load(fh)
    except OSError as exc:
        raise error(f"{path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise error(f"{path}: expected a mapping of {what}")
    return doc


def _fail(msg):
    print(f"sprbm-sim: error: {msg}", file=sys.stderr)
    return 1


def table2_rows(model):
    """Our dependent joints at each Table II state beside the paper's (list of dicts)."""
    from . import api
    from .data import Data
    from .reference import legs
    from .topology import topology
    leg, passive = legs(model), topology(model).passive
    data = Data(model)
    rows = []
    for name in model.states:
        q = api.table2_state(model, name, data=data)
        th2 = [api.joint_angle(model, q, lg.middle) for lg in leg]
        C = [api.joint_angle(model, q, c, data) for c in model.cut_names]
        Q = [q[model.q_idx[model.body(lg.spherical)]:model.q_idx[model.body(lg.spherical)] + 4].tolist() for lg in leg]
        rank, s = api.closure_rank(model, q, data=data)
        paper = model.paper_dependent.get(name, {})
        st = model.states[name]
        rows.append(dict(state=name, independent=st, theta_i1=st[leg[0].top], theta_B=st[passive[0]], theta_i2=th2,
                         paper_theta_i2=paper.get("theta_i2"), C=C, Q_iA=Q, paper_Q_iA=paper.get("Q_iA"),
                         rank=rank, sigma_14=float(s[13]), residual=float(np.abs(api.closure_residual(model, q)).max())))
    return rows


def format_table2(rows):
    out = ["Table II: dependent joints solved from the independent ones (ours) beside the paper's",
           "",
           "| state | theta_11,21,31 | theta_12B | theta_i2 ours | theta_i2 paper | diff | C1-C3 (ours) | rank J | residual |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        th = r["theta_i2"]
        p = r["paper_theta_i2"]
        diff = max(abs(t - p) for t in th) if p is not None else float("nan")
        out.append(f"| {r['state']} | {r['theta_i1']:.4f} | {r['theta_B']:.4f} | "
                   f"{th[0]:.4f} {th[1]:.4f} {th[2]:.4f} | {p if p is not None else '-'} | {diff:.1e} | "
                   f"{r['C'][0]:.4f} {r['C'][1]:.4f} {r['C'][2]:.4f} | {r['rank']} | {r['residual']:.1e} |")
    out += ["", "Spherical-joint quaternions Q_iA (w, x, y, z; iA relative to i2; equal on the three legs):", ""]
    for r in rows:
        q = r["Q_iA"][0]
        pq = r["paper_Q_iA"]
        norm = float(np.linalg.norm(pq)) if pq else float("nan")
        out.append(f"- {r['state']}: ours [{', '.join(f'{x:.4f}' for x in q)}]; paper {pq} (|Q| = {norm:.3f})")
    out += ["", "The quaternions are not expected to match: the paper's frames for Q_iA are not given and",
            "its third quaternion is not of unit norm (docs/model.md, 'Table II')."]
    return "\n".join(out)


def main(argv=None):
    ap = OneLineParser(prog="sprbm-sim", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("table2", "check", "simulate", "show", "export"):
        p = sub.add_parser(name)
        p.add_argument("--config", default=None, help="model file (default: the packaged SPRBM)")
        p.add_argument("--scale", type=float, default=1.0, help="mass/inertia scale")
        if name == "simulate":
            p.add_argument("--duration", type=float, default=1.0)
            p.add_argument("--dt", type=float, default=1e-3)
            p.add_argument("--state", default="max_extension_1")
            p.add_argument("--out", required=True)
        if name == "show":
            p.add_argument("--state", default=None)
            p.add_argument("--all", action="store_true")
            p.add_argument("--out", required=True)
        if name == "export":
            form = p.add_mutually_exclusive_group(required=True)
            form.add_argument("--mjcf", help="write the model as MuJoCo MJCF to this file")
            form.add_argument("--urdf", help="write the model's spanning tree as URDF to this file (docs/model.md)")
            p.add_argument("--timestep", type=float, default=1e-3,
                           help="MuJoCo timestep, s (the stiff constraints' solref is twice it)")
            p.add_argument("--soft", action="store_true",
                           help="keep MuJoCo's default soft equality constraints (solref 0.02)")
    args = ap.parse_args(argv)
    from .model import ModelError, load_model
    from .plant import SimulationError
    try:
        model = load_model(args.config, scale=args.scale)
        if args.cmd == "check":
            print(f"{model.path}: ok ({model.nb} bodies, {model.nv} speeds, {model.nc} cut joints)")
            return 0
        if args.cmd == "table2":
            print(format_table2(table2_rows(model)))
            return 0
        if args.cmd == "simulate":
            return _simulate(model, args)
        if args.cmd == "show":
            return _show(model, args)
        if args.cmd == "export":
            return _export(model, args)
    except ModelError as exc:
        return _fail(str(exc))
    except (SimulationError, KeyError, ValueError, OSError) as exc:
        return _fail(str(exc).strip("'\""))
    return 0


def _writable(path):
    out_dir = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(out_dir) or not os.access(out_dir, os.W_OK):
        raise OSError(f"cannot write {path}: folder {out_dir} does not exist or is not writable")


def _show(model, args):
    from . import api, render
    if not args.all and not args.state:
        return _fail("show: give --state NAME or --all")
    names = list(model.states) if args.all else [args.state]
    for n in names:
        if n not in model.states:
            return _fail(f"unknown state {n!r}; known: {', '.join(model.states)}")
    _writable(args.out)
    qs = [api.table2_state(model, n) for n in names]
    render.picture(model, qs, args.out, titles=[n.replace("_", " ") for n in names])
    print(f"wrote {args.out}")
    return 0


def _export(model, args):
    if args.urdf:
        from .urdf import to_urdf
        text, path = to_urdf(model), args.urdf
    else:
        from .mjcf import to_mjcf
        text, path = to_mjcf(model, timestep=args.timestep, stiff=not args.soft), args.mjcf   # bad input first
    _writable(path)
    with open(path, "w") as fh:
        fh.write(text)
    print(f"wrote {path}")
    return 0


def _simulate(model, args):
    from . import api
    if not (args.dt > 0 and np.isfinite(args.dt)):
        return _fail(f"--dt must be positive, got {args.dt}")
    if not (args.duration >= 0):
        return _fail(f"--duration must be non-negative, got {args.duration}")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir) or not os.access(out_dir, os.W_OK):
        return _fail(f"cannot write {args.out}: folder {out_dir} does not exist or is not writable")
    q = api.table2_state(model, args.state)
    v = np.zeros(model.nv)
    # a gentle open-loop torque on #1 and the C motors, to show the recoil of the free bus
    u = lambda t, q, v: np.array([0.02 * np.sin(2 * np.pi * t), 0, 0, 0, 0.01, 0.01, 0.01])
    run = api.simulate(model, q, v, args.duration, dt=args.dt, motor_torques=u)
    np.savez(args.out, t=run.t, q=run.q, v=run.v, ft_wrenches=run.ft_wrenches, residual=run.residual)
    print(f"wrote {args.out}: {len(run.t)} samples, max closure residual {run.residual.max():.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
