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


def joint_labels(model):
    """The independent joints' labels (θ and the model's joint names), in the subsystems' order."""
    from sprbm_sim.topology import topology
    return tuple(f"θ{j}" for j in topology(model).joints)


def motor_labels(model):
    """The motors' labels: a tree joint's by its joint name (#1), a cut joint's by its own."""
    return tuple(n if n in model.cut_names else model.joint_names[model.body(n)] for n in model.motors)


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
                controller_step_median_us=float(np.median(res.ctrl_time) * 1e6),
                wall_time_s=float(res.wall_time), diverged_at=res.diverged_at, failure=res.failure,
                peak_motor_torque=float(np.nanmax(np.abs(res.u_M))), dt=sc.dt, duration=sc.duration,
                mass_ratio=sc.mass_ratio, hypotheses=hypotheses_of(sc), capture=capture_metrics(res))


# the capture's success (docs/studies.md, "The capture envelope"; capture_success): caged (at least
# CAGED_CONTACTS capsules touching at the end), the target's rate relative to the bus down by
# SPIN_REDUCTION DETUMBLE_WINDOW after the first contact, no capsule's contact force over the link
# bearing limit (contact.LINK_FORCE_LIMIT), no motor over CAPTURE_TORQUE
CAGED_CONTACTS, SPIN_REDUCTION, DETUMBLE_WINDOW, CAPTURE_TORQUE = 3, 0.9, 10.0, 1.0     # -, -, s, N m


def relative_rate(res):
    """(N,) |the target's angular velocity - the bus's|, inertial, rad/s (a capture run)."""
    from sprbm_sim.spatial import quat_to_rot
    y = res.extra["target"]
    w = np.array([quat_to_rot(y[k, 3:7]) @ y[k, 10:13] - quat_to_rot(res.q[k, 3:7]) @ res.v[k, 3:6]
                  for k in range(len(y))])
    return np.linalg.norm(w, axis=1)


def capture_success(touching_at_end, spin_reduction, peak_contact_force_N, peak_motor_torque, diverged):
    """The capture's success from a run's figures (capture_metrics', or a study row's): caged, its
    rate relative to the bus down by SPIN_REDUCTION at the end of the detumbling window, no link
    over the bearing limit, no motor over CAPTURE_TORQUE."""
    from sprbm_sim.contact import LINK_FORCE_LIMIT
    return bool(not diverged and touching_at_end >= CAGED_CONTACTS and spin_reduction >= SPIN_REDUCTION
                and peak_contact_force_N <= LINK_FORCE_LIMIT and peak_motor_torque <= CAPTURE_TORQUE)


def capture_metrics(res):
    """A capture run's figures (None without a target): the first contact's time, the capsules in
    contact at the end, the peak contact force on one capsule (ground truth), the target's drift
    and its speed at the end; its rate relative to the bus at the first contact and its reduction
    at the end of the detumbling window (or of the run, if sooner), the time it first fell by
    SPIN_REDUCTION (detumble_s, from the first contact; None if it did not), and whether the
    capture succeeded (captured, capture_success)."""
    if "contact_force" not in res.extra:
        return None
    F = np.linalg.norm(res.extra["contact_force"], axis=2)          # (N, capsules), N
    y = res.extra["target"]
    on = np.flatnonzero(F.max(axis=1) > 0.0)
    w = relative_rate(res)
    k0 = int(on[0]) if on.size else 0
    w0 = float(w[k0])
    window = res.t <= res.t[k0] + DETUMBLE_WINDOW
    w_end = float(w[window][-1])
    down = np.flatnonzero(w[k0:] <= (1.0 - SPIN_REDUCTION) * w0) if w0 > 0 else np.array([0])
    detumble = float(res.t[k0 + down[0]] - res.t[k0]) if down.size and on.size else None
    reduction = 1.0 - w_end / w0 if w0 > 0 else 1.0
    touching = int((F[-1] > 0.0).sum())
    captured = bool(on.size) and capture_success(touching, reduction, float(F.max()), float(np.nanmax(np.abs(res.u_M))),
                                                 res.diverged_at is not None)
    return dict(first_contact_s=float(res.t[on[0]]) if on.size else None, touching_at_end=touching,
                peak_contact_force_N=float(F.max()), target_drift_m=float(np.linalg.norm(y[-1, :3] - y[0, :3])),
                target_speed_end=float(np.linalg.norm(y[-1, 7:10])), relative_rate_start=w0,
                spin_reduction=float(reduction), detumble_s=detumble, captured=captured)


def hypotheses_of(sc):
    """The scenario's simulation hypotheses (sprbm_sim.scenario.HYPOTHESES), {name: setting}."""
    from sprbm_sim.scenario import HYPOTHESES
    return {h: (v.item() if isinstance(v, np.generic) else v) for h in HYPOTHESES for v in [getattr(sc, h)]}


def hypotheses_text(hyp):
    """The settings that are not this project's simulation, as "bus held, ft_reading consistent"
    ("the default simulation" when none)."""
    from sprbm_sim.scenario import Scenario
    base = Scenario()
    diff = [f"{h} {v}" for h, v in hyp.items() if v != getattr(base, h)]
    return ", ".join(diff) if diff else "the default simulation"


def save_timeseries(res, out_dir):
    path = os.path.join(out_dir, f"timeseries_{res.controller}.npz")
    np.savez_compressed(path, **res.arrays())
    return path


def errors_summary(m):
    """'tracking E rad, stable E rad' of metrics() for a log line; a run that ends within the
    tracking stage has no stable-stage error."""
    st = m["stable_angle_err"]
    stable = f"{st:.2e} rad" if np.isfinite(st) else "none (the run ends within the tracking stage)"
    cap = m.get("capture")
    held = "" if not cap else (f", capture: {cap['touching_at_end']} contacts at the end, peak "
                               f"{cap['peak_contact_force_N']:.3g} N, target drift {cap['target_drift_m'] * 1e3:.2g} mm")
    return f"tracking {m['tracking_angle_err']:.2e} rad, stable {stable}{held}"


def _num(x, fmt, missing="not measured"):
    """x formatted, or `missing` (a figure the source has not: a bag's controller time without the
    nodes' heartbeats, its median; "—": no figure to give)."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return missing
    return format(x, fmt)


def _fmt(x):
    return _num(x, ".2e", "—")


FAMILIES = ("CFT", "DFT", "RPD", "RFT")
SETS = (("printed", "as printed (`*-paper`)"), ("improved", "improved, equal information"))


def _info(name):
    """(family, variant, reading, changes) of a registered controller; Nones for other keys."""
    from sprbm_control.registry import controller_class
    try:
        c = controller_class(name)
    except ValueError:
        return None, None, "", ()
    return c.family, c.variant, c.reading, tuple(c.changes)


def set_members(results):
    """{variant: {family: name}} for the runs in results (the first of each, in order)."""
    out = {}
    for n in results:
        fam, var, _, _ = _info(n)
        if fam and var in ("printed", "improved"):
            out.setdefault(var, {}).setdefault(fam, n)
    return out


def _ok(r):
    return r["diverged_at"] is None


def orderings(results, members=None):
    """Which of the paper's orderings hold on each set, in plain words."""
    members = set_members(results) if members is None else members
    lines = []
    for var, label in SETS:
        fam = members.get(var, {})
        if len(fam) != 4:
            lines.append(f"- {label}: not all four ran; no ordering to check.")
            continue
        r = {f: results[fam[f]] for f in FAMILIES}
        err = {f: r[f]["tracking_angle_err"] if _ok(r[f]) else np.inf for f in FAMILIES}
        holds = err["CFT"] < err["RFT"] < err["RPD"] < err["DFT"]
        order = " < ".join(sorted(FAMILIES, key=lambda f: err[f]))
        lines.append(f"- {label}, Table III, the paper's CFT < RFT < RPD < DFT (tracking angle error; a diverged "
                     f"run counts as infinite): {'holds' if holds else 'does not hold'}; here {order}.")
        tm = {f: r[f]["controller_step_median_us"] for f in FAMILIES}
        holds = tm["CFT"] > tm["RFT"] > tm["RPD"] > tm["DFT"]
        order = " > ".join(sorted(FAMILIES, key=lambda f: -tm[f]))
        lines.append(f"- {label}, Table IV, the paper's CFT > RFT > RPD > DFT (controller time per step): "
                     f"{'holds' if holds else 'does not hold'}; here {order} "
                     f"(CFT / RFT = {tm['CFT'] / tm['RFT']:.2f}; the paper: {PAPER_TABLE_IV['cft'] / PAPER_TABLE_IV['rft']:.2f}).")
    return lines


def _status(r):
    return "ok" if _ok(r) else f"diverged at {r['diverged_at']:.3f} s"


def _side_by_side(results, members):
    cols = ["tracking angle (rad)", "tracking rate (rad/s)", "stable angle (rad)", "stable rate (rad/s)"]
    keys = ["tracking_angle_err", "tracking_rate_err", "stable_angle_err", "stable_rate_err"]
    rows = ["| | " + " | ".join(f"{c}: paper / printed / improved" for c in cols) + " | printed: status | improved: status |",
            "|---|" + "---|" * (len(cols) + 2)]
    for f in FAMILIES:
        p = PAPER_TABLE_III[f.lower()]
        a = results.get(members.get("printed", {}).get(f, ""), None)
        b = results.get(members.get("improved", {}).get(f, ""), None)
        cells = [f"{_fmt(p[i])} / {_fmt(a[k]) if a else '—'} / {_fmt(b[k]) if b else '—'}" for i, k in enumerate(keys)]
        rows.append(f"| {f} | " + " | ".join(cells) + f" | {_status(a) if a else '—'} | {_status(b) if b else '—'} |")
    rows4 = ["| | paper (s, whole run) | printed (µs/step, median) | improved (µs/step, median) |", "|---|---|---|---|"]
    for f in FAMILIES:
        a = results.get(members.get("printed", {}).get(f, ""), None)
        b = results.get(members.get("improved", {}).get(f, ""), None)
        rows4.append(f"| {f} | {PAPER_TABLE_IV[f.lower()]:.2f} | "
                     f"{_num(a['controller_step_median_us'], '.1f') if a else '—'} | "
                     f"{_num(b['controller_step_median_us'], '.1f') if b else '—'} |")
    return rows, rows4


def _readings_and_changes(names):
    rd = ["| controller | set | reading of the printed equation |", "|---|---|---|"]
    ch = ["| controller | what changes from the printed form | why | equation |", "|---|---|---|---|"]
    for n in names:
        fam, var, reading, changes = _info(n)
        if reading:
            rd.append(f"| `{n}` | {var} | {reading} |")
        for what, why, eq in changes:
            ch.append(f"| `{n}` | {what} | {why} | {eq} |")
    return rd, ch


def _paragraphs(results, names):
    """One paragraph per controller: what it needed to work here (from the runs)."""
    out = []
    for n in names:
        fam, var, _, changes = _info(n)
        if fam is None or n not in results:
            continue
        r = results[n]
        held = results.get(f"{n} (bus held)")
        rates = results.get("dft_rates", {}).get(n, {})
        s = [f"**`{n}`** ({var} {fam}): "]
        if _ok(r):
            s.append(f"runs the whole scenario at dt = {r['dt']:g} s, tracking {r['tracking_angle_err']:.2e} rad, "
                     f"stable {r['stable_angle_err']:.2e} rad, peak motor torque {r['peak_motor_torque']:.3g} N·m")
        else:
            s.append(f"diverges at {r['diverged_at']:.3f} s at dt = {r['dt']:g} s ({r['failure']})")
        if held:
            s.append(f"; with the bus held on its desired motion (the printed scheme's assumption) "
                     + (f"it runs, tracking {held['tracking_angle_err']:.2e} rad" if _ok(held)
                        else f"it still diverges at {held['diverged_at']:.3f} s"))
        if rates:
            good = [k for k, v in rates.items() if v["tracks"]]
            if good:
                k = max(good, key=float)
                s.append(f"; over the whole scenario it tracks from dt = {float(k) * 1e3:g} ms down (at {float(k) * 1e3:g} ms: "
                         f"tracking {rates[k]['tracking_angle_err']:.2e} rad, stable {rates[k]['stable_angle_err']:.2e} rad, "
                         f"peak {rates[k]['peak_torque']:.3g} N·m; the DFT control-rate section)")
            else:
                s.append("; it tracks at none of the control rates tried")
        if changes:
            s.append(f". What it needed: {len(changes)} change(s) from the printed form (table above)")
        elif var == "printed":
            s.append(". Nothing changed from the printed form beyond the readings above")
        out += ["".join(s) + ".", ""]
    return out


def write_report(results, out_dir, extra_notes=()):
    rows3 = ["| controller | set | tracking angle (rad) | paper | tracking rate (rad/s) | paper | stable angle (rad) | paper | stable rate (rad/s) | paper | status |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    rows4 = ["| controller | controller time, whole run (s) | per step (µs) | paper (s) | wall time (s) | step dt (s) |",
             "|---|---|---|---|---|---|"]
    runs = {n: r for n, r in results.items() if isinstance(r, dict) and "tracking_angle_err" in r}
    for name, r in runs.items():
        fam, var, _, _ = _info(name)
        p = PAPER_TABLE_III.get((fam or "").lower(), (None,) * 4)
        status = "ok" if r["diverged_at"] is None else f"diverged at {r['diverged_at']:.3f} s ({r['failure']})"
        rows3.append(f"| {name} | {var or '—'} | {_fmt(r['tracking_angle_err'])} | {_fmt(p[0])} | {_fmt(r['tracking_rate_err'])} | {_fmt(p[1])} | "
                     f"{_fmt(r['stable_angle_err'])} | {_fmt(p[2])} | {_fmt(r['stable_rate_err'])} | {_fmt(p[3])} | {status} |")
        rows4.append(f"| {name} | {_num(r['controller_time_s'], '.2f')} | {_num(r['controller_step_us'], '.1f')} | "
                     f"{_num(PAPER_TABLE_IV.get((fam or '').lower()), '.2f', '—')} | {_num(r['wall_time_s'], '.1f')} | {r['dt']:g} |")
    names = [n for n in runs if "(" not in n]
    members = set_members({n: runs[n] for n in names})
    side3, side4 = _side_by_side(runs, members)
    readings, changes = _readings_and_changes(names)
    any_r = next(iter(runs.values()))
    text = ["# SPRBM: the paper's experiment (Section V), as printed and improved", "",
            f"Model: the default SPRBM (docs/model.md, 'The model file'); plant with Table I masses, controllers "
            f"with masses × {any_r['mass_ratio']:.4g}; RK4 plant and zero-order-hold control at the step dt "
            f"below; {any_r['duration']:g} s (tracking stage 0-10 s, stable stage after); bus disturbance "
            "5e-3 sin(πt) N and 1e-3 sin(2πt) N·m on every axis. Simulation hypotheses "
            "(docs/control-design.md, 'Which simulation gives Table III'): "
            f"{hypotheses_text(any_r['hypotheses'])}.", "",
            "Two sets (docs/control-design.md): the paper's four controllers **as printed** (`*-paper`, Eqs. (40)-(50) "
            "with only the readings the equations force, listed below; `alternative`: another reading of an "
            "ambiguous equation, run beside it) and the **improved** four (`cft`, `dft`, `rpd`, `rft`), every change "
            "listed below. Within the improved set the centralized `cft` and the recursive `rft`/`rpd` have the same "
            "information (the nominal model, the state, this step's bus wrench u_b); `dft` has each joint's own "
            "encoder and what is tabulated before the run.", "",
            "## Table III, side by side: maximum absolute error over the five independent joints", "",
            "Each cell: the paper's figure / ours as printed / ours improved.", "", *side3, "",
            "## Table IV, side by side: controller computation time", "",
            "Measured per step inside the run (joint controller + allocation; the bus law and the plant "
            "excluded), the median over the run's steps. Ours are numba-compiled except the `*-paper` "
            "recursions (`rft-paper`, `rpd-paper`: Python over the whole model's kinematics, the reference "
            "implementation), so the printed set's Table IV order compares Python with compiled code; the "
            "paper's environment is not given, so only ratios compare.", "", *side4, "",
            "## Which of the paper's orderings hold, on each set", ""]
    text += orderings(runs, members)
    text += ["", "## Readings of the printed equations", "", *readings, "",
             "## What the improved set changes from the printed form", "", *changes, "",
             "## What each controller needed to work here", "", *_paragraphs(results, names),
             "## Every run", "", *rows3, "", *rows4, "", *extra_notes]
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write("\n".join(text) + "\n")
    with open(os.path.join(out_dir, "results.json"), "w") as fh:
        json.dump(results, fh, indent=2)


def figures(runs, traj, out_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    labels, motors = joint_labels(traj.model), motor_labels(traj.model)
    # Fig. 7: desired trajectories of the independent joints and the bus pitch
    t = traj.t
    des = np.array([traj.independent(tt)[0] for tt in t[::10]])
    pitch = np.array([traj.att[1](tt)[0] for tt in t[::10]])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, lab in enumerate(labels):
        ax[0].plot(t[::10], des[:, i], label=lab)
    ax[0].set(xlabel="t (s)", ylabel="desired angle (rad)", title="Fig. 7: desired independent joints")
    ax[0].legend(fontsize=8)
    ax[1].plot(t[::10], pitch)
    ax[1].set(xlabel="t (s)", ylabel="rad", title="desired bus pitch")
    fig.tight_layout()
    paths.append(_save(fig, out_dir, "fig07_desired.png"))
    fignum = {"CFT": (8, 12), "DFT": (9, 13), "RPD": (10, 14), "RFT": (11, 15)}
    for name, res in runs.items():
        fam, var, _, _ = _info(name)
        a, b = fignum.get(fam, (None, None)) if var in ("printed", "improved") else (None, None)
        tag = f"fig{a:02d}_" if a else ""
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for i, lab in enumerate(labels):
            ax.plot(res.t, res.u_I[:, i], label=lab)
        ax.set(xlabel="t (s)", ylabel="torque (N·m)", title=f"{'Fig. %d: ' % a if a else ''}control torque, independent joints ({name})")
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(_save(fig, out_dir, f"{tag}torque_{name}.png"))
        fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
        for i, lab in enumerate(labels):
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
        for k, lab in enumerate(motors):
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


# Every run's GIF plays at one speed: a frame every 1/4.8 s of the run (the 20 s paper run's 96
# frames), 8 frames a second, so 1.67 times the run's speed; at least 8 frames, at most 96.
FRAMES_PER_RUN_SECOND = 96 / 20


def animation(model, res, out_dir, fps=8, max_frames=96):
    """A GIF of the run (a few MB for 20 s), time and stage in the corner; a capture's target beside.
    Its frames FRAMES_PER_RUN_SECOND of the run's length, drawn by two processes from 48 frames on
    (a second process costs about as much as a few frames)."""
    from sprbm_sim.render import animate
    if res.q is None or not len(res.q):
        return None
    target = None
    if "target" in res.extra:                   # a capture: the target beside the robot
        from sprbm_sim.contact import scenario_capture
        tg = scenario_capture(model, res.scenario)[0]
        target = (res.extra["target"], tg.radius, 0.5 * tg.length)
    frames = int(min(max_frames, max(8, np.ceil((res.t[-1] - res.t[0]) * FRAMES_PER_RUN_SECOND))))
    return animate(model, res.t, res.q, os.path.join(out_dir, f"animation_{res.controller}.gif"),
                   stage_end=res.scenario.t_track, fps=fps, max_frames=frames,
                   workers=min(2 if frames >= 48 else 1, os.cpu_count() or 1), target=target)
