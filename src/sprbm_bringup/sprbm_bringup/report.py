"""Tables III-IV, figures (Figs. 7-15 and the motor torques), results.json and time series."""
from __future__ import annotations

import json
import os

import numpy as np

PAPER_TABLE_III = {   # rad, rad/s: tracking angle, tracking rate, stable angle, stable rate
    "cft": (9.06e-4, 1.02e-3, 8.68e-9, 1.99e-6),
    "dft": (1.47e-1, 1.30e-1, 1.14e-3, 2.04e-3),
    "rpd": (9.46e-2, 9.25e-2, 2.90e-5, 5.00e-5),
    "rft": (7.23e-2, 6.37e-2, 6.38e-8, 1.85e-6),
}
PAPER_TABLE_IV = {"cft": 6.44, "dft": 0.54, "rpd": 2.89, "rft": 3.20}   # s, whole run
JOINT_LABELS = ("θ1", "θ11", "θ21", "θ31", "θ12B")


def paper_key(name):
    return name.split("-")[0]


def metrics(res):
    """Table III's columns for one run (max |error| over the five independent joints)."""
    t = res.t
    sc = res.scenario
    track = t <= sc.t_track
    stable = t > sc.t_track
    def mx(a, sel):
        return float(np.nanmax(np.abs(a[sel]))) if np.any(sel) else float("nan")
    return dict(tracking_angle_err=mx(res.x1, track), tracking_rate_err=mx(res.x2, track),
                stable_angle_err=mx(res.x1, stable), stable_rate_err=mx(res.x2, stable),
                controller_time_s=float(np.sum(res.ctrl_time)), controller_step_us=float(np.mean(res.ctrl_time) * 1e6),
                wall_time_s=float(res.wall_time), diverged_at=res.diverged_at, failure=res.failure,
                peak_motor_torque=float(np.nanmax(np.abs(res.u_M))), dt=sc.dt, duration=sc.duration,
                mass_ratio=sc.mass_ratio)


def save_timeseries(res, out_dir):
    path = os.path.join(out_dir, f"timeseries_{res.controller}.npz")
    np.savez_compressed(path, **res.arrays())
    return path


def errors_summary(m):
    """'tracking E rad, stable E rad' of metrics() for a log line; a run that ends within the
    tracking stage has no stable-stage error."""
    st = m["stable_angle_err"]
    stable = f"{st:.2e} rad" if np.isfinite(st) else "none (the run ends within the tracking stage)"
    return f"tracking {m['tracking_angle_err']:.2e} rad, stable {stable}"


def _fmt(x):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return f"{x:.2e}"


def orderings(results):
    """Which of the paper's orderings hold, in plain words."""
    lines = []
    names = [n for n in ("cft", "rft", "rpd", "dft") if n in results]
    def ok(n):
        return results[n]["diverged_at"] is None
    if len(names) == 4:
        err = {n: results[n]["tracking_angle_err"] if ok(n) else np.inf for n in names}
        holds = err["cft"] < err["rft"] < err["rpd"] < err["dft"]
        order = " < ".join(sorted(names, key=lambda n: err[n]))
        lines.append(f"- Table III, paper's order CFT < RFT < RPD < DFT (tracking angle error): "
                     f"{'holds' if holds else 'does not hold'}; ours: {order.upper()} "
                     "(a diverged run counts as infinite error).")
        tm = {n: results[n]["controller_step_us"] for n in names}
        holds = tm["cft"] > tm["rft"] > tm["rpd"] > tm["dft"]
        order = " > ".join(sorted(names, key=lambda n: -tm[n]))
        lines.append(f"- Table IV, paper's order CFT > RFT > RPD > DFT (computation time per step): "
                     f"{'holds' if holds else 'does not hold'}; ours: {order.upper()}.")
    return lines


def write_report(results, out_dir, extra_notes=()):
    rows3 = ["| controller | tracking angle (rad) | paper | tracking rate (rad/s) | paper | stable angle (rad) | paper | stable rate (rad/s) | paper | status |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    rows4 = ["| controller | controller time, whole run (s) | per step (µs) | paper (s) | wall time (s) | step dt (s) |",
             "|---|---|---|---|---|---|"]
    runs = {n: r for n, r in results.items() if isinstance(r, dict) and "tracking_angle_err" in r}
    for name, r in runs.items():
        p = PAPER_TABLE_III.get(paper_key(name), (None,) * 4)
        status = "ok" if r["diverged_at"] is None else f"diverged at {r['diverged_at']:.3f} s ({r['failure']})"
        rows3.append(f"| {name} | {_fmt(r['tracking_angle_err'])} | {_fmt(p[0])} | {_fmt(r['tracking_rate_err'])} | {_fmt(p[1])} | "
                     f"{_fmt(r['stable_angle_err'])} | {_fmt(p[2])} | {_fmt(r['stable_rate_err'])} | {_fmt(p[3])} | {status} |")
        rows4.append(f"| {name} | {r['controller_time_s']:.2f} | {r['controller_step_us']:.0f} | "
                     f"{PAPER_TABLE_IV.get(paper_key(name), float('nan')):.2f} | {r['wall_time_s']:.1f} | {r['dt']:g} |")
    any_r = next(iter(runs.values()))
    text = ["# SPRBM: the paper's experiment (Section V), reproduced", "",
            f"Model: the default SPRBM (docs/model.md, 'The model file'); plant with Table I masses, controllers "
            f"with masses × {any_r['mass_ratio']:.4g}; RK4 plant and zero-order-hold control at the step dt "
            f"below; {any_r['duration']:g} s (tracking stage 0-10 s, stable stage after); bus disturbance "
            "5e-3 sin(πt) N and 1e-3 sin(2πt) N·m on every axis.", "",
            "Controllers: `cft` (Eqs. 46-47, centralized: the whole state), `dft` (Eqs. 48-49, decentralized: "
            "each joint's own encoder and M_ii, F* tabulated before the run along the desired motion), "
            "`dft-coupled` (Eq. 49 with M_ii, F* of the coupled model at the measured state), `rft-paper`, "
            "`rpd-paper` (the paper's recursion, Eqs. 31-43 and 50, as printed), `rft`, `rpd` (the stable "
            "bus-rooted recursion with the C motors where they act; docs/decentralized.md).", "",
            "## Table III: maximum absolute error over the five independent joints", "", *rows3, "",
            "## Table IV: controller computation time", "",
            "Measured per step inside the run (joint controller + allocation; the bus law and the plant "
            "excluded), summed over the run. Our figures are Python/numba on this machine; the paper's "
            "environment is not given.", "", *rows4, "",
            "## Which of the paper's orderings hold", ""]
    comp = {k: v for k, v in runs.items() if k in ("cft", "dft", "rpd", "rft")}
    text += orderings(comp) or ["- Not all four controllers ran; no ordering to check."]
    text += ["", *extra_notes]
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write("\n".join(text) + "\n")
    with open(os.path.join(out_dir, "results.json"), "w") as fh:
        json.dump(results, fh, indent=2)


def figures(runs, traj, out_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    # Fig. 7: desired trajectories of the independent joints and the bus pitch
    t = traj.t
    des = np.array([traj.independent(tt)[0] for tt in t[::10]])
    pitch = np.array([traj.att[1](tt)[0] for tt in t[::10]])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, lab in enumerate(JOINT_LABELS):
        ax[0].plot(t[::10], des[:, i], label=lab)
    ax[0].set(xlabel="t (s)", ylabel="desired angle (rad)", title="Fig. 7: desired independent joints")
    ax[0].legend(fontsize=8)
    ax[1].plot(t[::10], pitch)
    ax[1].set(xlabel="t (s)", ylabel="rad", title="desired bus pitch")
    fig.tight_layout()
    paths.append(_save(fig, out_dir, "fig07_desired.png"))
    fignum = {"cft": (8, 12), "dft": (9, 13), "rpd": (10, 14), "rft": (11, 15)}
    for name, res in runs.items():
        a, b = fignum.get(name, (None, None))
        tag = f"fig{a:02d}_" if a else ""
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for i, lab in enumerate(JOINT_LABELS):
            ax.plot(res.t, res.u_I[:, i], label=lab)
        ax.set(xlabel="t (s)", ylabel="torque (N·m)", title=f"{'Fig. %d: ' % a if a else ''}control torque, independent joints ({name})")
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(_save(fig, out_dir, f"{tag}torque_{name}.png"))
        fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
        for i, lab in enumerate(JOINT_LABELS):
            ax[0].semilogy(res.t, np.abs(res.x1[:, i]) + 1e-16, label=lab)
            ax[1].semilogy(res.t, np.abs(res.x2[:, i]) + 1e-16, label=lab)
        ax[0].set(xlabel="t (s)", ylabel="|angle error| (rad)")
        ax[1].set(xlabel="t (s)", ylabel="|rate error| (rad/s)")
        ax[0].legend(fontsize=8)
        fig.suptitle(f"{'Fig. %d: ' % b if b else ''}tracking errors ({name})")
        fig.tight_layout()
        tag = f"fig{b:02d}_" if b else ""
        paths.append(_save(fig, out_dir, f"{tag}errors_{name}.png"))
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for k, lab in enumerate(("#1", "#11", "#21", "#31", "C1", "C2", "C3")):
            ax.plot(res.t, res.u_M[:, k], label=lab)
        ax.set(xlabel="t (s)", ylabel="torque (N·m)", title=f"motor torques after allocation ({name})")
        ax.legend(fontsize=8, ncol=2)
        fig.tight_layout()
        paths.append(_save(fig, out_dir, f"motors_{name}.png"))
    return paths


def _save(fig, out_dir, name):
    import matplotlib.pyplot as plt
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def animation(model, res, out_dir, fps=8, max_frames=96):
    """A GIF of the run (a few MB for 20 s), time and stage in the corner."""
    from sprbm_sim.render import animate
    if res.q is None or not len(res.q):
        return None
    return animate(model, res.t, res.q, os.path.join(out_dir, f"animation_{res.controller}.gif"),
                   stage_end=res.scenario.t_track, fps=fps, max_frames=max_frames)
