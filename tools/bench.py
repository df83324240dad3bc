"""make bench: speed figures measured side by side in one run (README, "Benchmarks").

Prints a table and writes bench.json. Cold JIT compilation happens before any timing.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
import warnings

import numpy as np

warnings.filterwarnings("ignore")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

import sprbm_sim as ss  # noqa: E402


def _time(fn, n, repeat=5):
    """Best of `repeat` batches of n calls, in microseconds per call."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def bench_plant(model):
    # from maximum extension 1: a free drift from flexion reaches the singular asymmetric tilt
    # of the Bricard within a second (README, "Singularities")
    q = ss.table2_state(model, "max_extension_1")
    rng = np.random.default_rng(0)
    plant = ss.Plant(model, q, 0.01 * rng.standard_normal(11))
    fd_us = _time(plant.evaluate, 300)
    q0, v0 = plant.q.copy(), plant.qI_dot.copy()

    def step():
        plant.step(1e-3)
    step_us = _time(step, 200)
    plant.q, plant.qI_dot = q0, v0
    return fd_us, step_us


def bench_pinocchio(model):
    try:
        import pinocchio as pin
        import pinocchio_ref as pr
    except ImportError:
        return None, None
    T = pr.PinTree(model)
    q = ss.table2_state(model, "flexion")
    rng = np.random.default_rng(1)
    pq, pv, ptau = T.q(q), rng.standard_normal(model.nv) * 0.01, np.zeros(model.nv)
    data = T.pm.createData()
    aba_us = _time(lambda: pin.aba(T.pm, data, pq, pv, ptau), 2000)
    # the three cut revolute joints as two point contacts each (along the joint axis), as MuJoCo's
    # two `connect`s; Pinocchio's proximal solver handles the redundant rows
    R, p, _ = ss.kinematics(model, q)
    jid = {i: T.order.index(i) + 1 for i in range(model.nb)}
    cms = pin.StdVec_RigidConstraintModel()
    for c in range(model.nc):
        a, b = model.cut_a[c], model.cut_b[c]
        for off in (0.0, 0.05):
            pa = model.cut_p_a[c] + off * (model.cut_R_a[c] @ model.cut_axis[c])
            world = p[a] + R[a] @ pa
            pb = R[b].T @ (world - p[b])
            cms.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, T.pm, jid[a], pin.SE3(np.eye(3), pa),
                                                jid[b], pin.SE3(np.eye(3), pb), pin.ReferenceFrame.LOCAL))
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(T.pm, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 1e-10, 3)
    cd_us = _time(lambda: pin.constraintDynamics(T.pm, data, pq, pv, ptau, cms, cds, prox), 2000)
    return aba_us, cd_us


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="bench.json")
    args = ap.parse_args(argv)
    model = ss.load_model()
    t0 = time.perf_counter()
    bench_plant(model)                      # warm-up: JIT compile (or load the cache)
    warm = time.perf_counter() - t0
    fd_us, step_us = bench_plant(model)
    aba_us, cd_us = bench_pinocchio(model)
    res = dict(plant_fd_us=fd_us, plant_rk4_step_us=step_us, projected_20s_run_s=step_us * 20000 * 1e-6,
               pinocchio_aba_us=aba_us, pinocchio_constraint_fd_us=cd_us,
               plant_fd_over_constraint_fd=(fd_us / cd_us) if cd_us else None,
               jit_warmup_s=warm, peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    rows = [("plant forward dynamics (closed loop, one call)", f"{fd_us:.1f} us"),
            ("plant RK4 step (4 calls + projection)", f"{step_us:.1f} us"),
            ("projected 20 s run at 1 kHz (plant only)", f"{res['projected_20s_run_s']:.2f} s"),
            ("Pinocchio aba, open tree", f"{aba_us:.1f} us" if aba_us else "n/a"),
            ("Pinocchio constraintDynamics, 6 point contacts", f"{cd_us:.1f} us" if cd_us else "n/a"),
            ("ratio plant / constraintDynamics", f"{res['plant_fd_over_constraint_fd']:.1f}x" if cd_us else "n/a"),
            ("JIT warm-up (cold compile or cache load)", f"{warm:.1f} s"),
            ("peak RSS", f"{res['peak_rss_mb']:.0f} MB")]
    w = max(len(r[0]) for r in rows)
    print("| figure | value |\n|---|---|")
    for name, val in rows:
        print(f"| {name.ljust(w)} | {val} |")
    with open(args.out, "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
