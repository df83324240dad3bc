"""sprbm-experiment sweep-report DIR: a study's figures and tables from its dataset alone
(docs/studies.md): the error against each axis, a heat map with the divergence boundary for two
grid axes, the Monte Carlo's Figs. 16-17 when the mass ratio is drawn."""
from __future__ import annotations

import os

import numpy as np

from .engine import Dataset
from .sweep import read_rows

LOG_AXES = ("dt", "K_a1", "K_a2", "K_z1", "K_z2", "K_P", "K_D", "ft_noise", "encoder_noise")


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _varied(doc):
    """[(axis, kind)] of the spec's axes: kind 'grid' or the distribution's name."""
    from .spec import distribution
    return [(name, "grid" if isinstance(v, list) else distribution(v)[0]) for name, v in (doc.get("axes") or {}).items()]


def _num(rows, k):
    return np.array([np.nan if r.get(k) is None else r[k] for r in rows], dtype=float)


def error_against(rows, axis, controllers, out, metric="tracking_angle_err"):
    """error_vs_AXIS.png: `metric` of every run against the axis, per controller; diverged runs
    as crosses at their error until the divergence (at the top when they have none)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    top = np.nanmax([r[metric] for r in rows if r[metric] is not None and np.isfinite(r[metric])] or [1.0])
    for i, c in enumerate(controllers):
        rc = [r for r in rows if r["controller"] == c]
        x, y = _num(rc, axis), _num(rc, metric)
        div = np.array([r["diverged"] for r in rc], dtype=bool)
        col = f"C{i}"
        ax.plot(x[~div], y[~div], "o", ms=4, color=col, label=c, alpha=0.8)
        if div.any():
            yd = np.where(np.isfinite(y[div]), y[div], top * 2)
            ax.plot(x[div], yd, "x", ms=6, color=col, label=f"{c}: diverged")
    ax.set_yscale("log")
    if axis in LOG_AXES:
        ax.set_xscale("log")
    ax.set(xlabel=axis, ylabel=f"max |{metric}|", title=f"{metric} against {axis}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    name = f"error_vs_{axis}.png"
    fig.savefig(os.path.join(out, name), dpi=90)
    plt.close(fig)
    return name


# a run "tracks" when it ends with every angle error and motor torque below these (also the
# bounds of the paper experiment's DFT rate table); one that stays below the divergence bound but
# past these is "out of bounds"
TRACKS = dict(angle=1e-2, torque=1.0)       # rad, N m


def tracks(r):
    return (not r["diverged"] and r["tracking_angle_err"] is not None and r["tracking_angle_err"] < TRACKS["angle"]
            and (r["stable_angle_err"] is None or not r["stable_angle_err"] >= TRACKS["angle"])
            and r["peak_motor_torque"] < TRACKS["torque"])


def cells(rows, x_axis, y_axis, x_vals, y_vals, metric="tracking_angle_err"):
    """Per (y, x) cell over the runs there: the median of `metric` over the runs that ended, the
    fraction that do not track (diverged or out of bounds, TRACKS) and the fraction that diverged."""
    med, bad, div = (np.full((len(y_vals), len(x_vals)), np.nan) for _ in range(3))
    xi = {v: i for i, v in enumerate(x_vals)}
    yi = {v: i for i, v in enumerate(y_vals)}
    groups = {}
    for r in rows:
        groups.setdefault((yi[r[y_axis]], xi[r[x_axis]]), []).append(r)
    for (j, i), rs in groups.items():
        ok = [r[metric] for r in rs if not r["diverged"] and r[metric] is not None]
        med[j, i] = np.median(ok) if ok else np.nan
        bad[j, i] = np.mean([not tracks(r) for r in rs])
        div[j, i] = np.mean([r["diverged"] for r in rs])
    return med, bad, div


def boundary_edges(frac):
    """The cell edges between a cell where most runs fail (frac >= 0.5) and one where most do not:
    [((x0, y0), (x1, y1))] in cell-index coordinates (cell i spans i - 0.5 .. i + 0.5)."""
    bad = frac >= 0.5
    edges = []
    ny, nx = bad.shape
    for j in range(ny):
        for i in range(nx):
            if i + 1 < nx and bad[j, i] != bad[j, i + 1]:
                edges.append(((i + 0.5, j - 0.5), (i + 0.5, j + 0.5)))
            if j + 1 < ny and bad[j, i] != bad[j + 1, i]:
                edges.append(((i - 0.5, j + 0.5), (i + 0.5, j + 0.5)))
    return edges


def heat_map(rows, x_axis, y_axis, doc, controllers, out, metric="tracking_angle_err"):
    """heatmap_X_Y.png: per controller, log10 of the median `metric` per cell; the cells where
    most runs do not track in grey ("div": most diverged, "out": out of bounds), the boundary
    drawn between them and the rest."""
    plt = _plt()
    x_vals, y_vals = list(doc["axes"][x_axis]), list(doc["axes"][y_axis])
    n = len(controllers)
    cols = min(n, 2)
    fig, axs = plt.subplots((n + cols - 1) // cols, cols, figsize=(5.2 * cols, 3.9 * ((n + cols - 1) // cols)),
                            squeeze=False)
    vals = [r[metric] for r in rows if tracks(r) and r[metric] is not None and np.isfinite(r[metric])]
    lo, hi = (np.log10(min(vals)), np.log10(max(vals))) if vals else (-6, 0)
    summary = {}
    for k, c in enumerate(controllers):
        ax = axs[k // cols][k % cols]
        med, bad, div = cells([r for r in rows if r["controller"] == c], x_axis, y_axis, x_vals, y_vals, metric)
        img = ax.imshow(np.log10(np.where(bad < 0.5, med, np.nan)), origin="lower", aspect="auto", vmin=lo, vmax=hi,
                        cmap="viridis")
        ax.imshow(np.where(bad >= 0.5, 1.0, np.nan), origin="lower", aspect="auto", cmap="Greys", vmin=0, vmax=2.5)
        for j in range(len(y_vals)):
            for i in range(len(x_vals)):
                if bad[j, i] >= 0.5:
                    ax.text(i, j, "div" if div[j, i] >= 0.5 else "out", ha="center", va="center", fontsize=7)
        for (a, b) in boundary_edges(bad):
            ax.plot([a[0], b[0]], [a[1], b[1]], color="r", lw=2.2)
        ax.set_xticks(range(len(x_vals)), [f"{v:g}" for v in x_vals], fontsize=7, rotation=45)
        ax.set_yticks(range(len(y_vals)), [f"{v:g}" for v in y_vals], fontsize=7)
        ax.set(xlabel=x_axis, ylabel=y_axis, title=c)
        fig.colorbar(img, ax=ax, label=f"log10 median {metric}")
        summary[c] = (med, bad, div)
    for k in range(n, axs.size):
        axs[k // cols][k % cols].axis("off")
    fig.suptitle(f"{metric} where most runs track; grey: they diverge (div) or end out of bounds (out: angle "
                 f">= {TRACKS['angle']:g} rad or torque >= {TRACKS['torque']:g} N m); red: the boundary", fontsize=8)
    fig.tight_layout()
    name = f"heatmap_{x_axis}_{y_axis}.png"
    fig.savefig(os.path.join(out, name), dpi=90)
    plt.close(fig)
    return name, summary


def write_montecarlo(folder, out=None, rows=None, doc=None, quiet=False):
    """Figs. 16-17 and the Monte Carlo's summary.md (montecarlo_summary) from the dataset of a
    study whose mass ratio is drawn; in `out` (default: the study's folder)."""
    doc = Dataset.read_spec(folder) if doc is None else doc
    rows = read_rows(folder) if rows is None else rows
    out = out or folder
    from .spec import distribution
    kind, args = distribution(doc["axes"]["mass_ratio"])
    low, high = (float(a) for a in args[:2]) if kind != "choice" else (min(map(float, args)), max(map(float, args)))
    sc = doc.get("scenario", {})
    recs = [dict(r, index=r["draw"] + r["point"] * doc.get("runs", 1), diss_rate=r["mass_ratio"],
                 diverged_at=r["diverged_at"] if r["diverged"] else None,
                 tracking_angle_err=None if r["steps"] == 0 else r["tracking_angle_err"],
                 body_scale=r["body_scales"], com_offset=r["com_offsets"], initial_offset=r["initial_offsets"])
            for r in rows]
    wall = _span(rows)
    meta = dict(runs=doc.get("runs", 1), controllers=doc["controllers"], seed=doc.get("seed", 0),
                duration=rows[0]["duration"], dt=rows[0]["dt"], low=low, high=high,
                **{k: sc.get(k, 0.0) for k in ("body_scatter", "com_offset", "initial_offset", "ft_noise", "encoder_noise")})
    montecarlo_summary(recs, out, wall, meta, quiet=quiet)


def _span(rows):
    t = [r["finished_unix"] for r in rows if r.get("finished_unix")]
    w = [r["wall_time_s"] for r in rows if r.get("wall_time_s") is not None and np.isfinite(r["wall_time_s"])]
    return (max(t) - min(t) + (np.median(w) if w else 0.0)) if t else 0.0


def write_report(folder, out=None):
    """The study's report (report.md and figures) in `out` (default DIR/report); its path."""
    doc = Dataset.read_spec(folder)
    rows = read_rows(folder)
    out = out or os.path.join(folder, "report")
    os.makedirs(out, exist_ok=True)
    ctrls = [c for c in doc.get("controllers", []) if any(r["controller"] == c for r in rows)]
    n_all = len(doc.get("controllers", [])) * int(np.prod([len(v) for v in (doc.get("axes") or {}).values()
                                                            if isinstance(v, list)] or [1])) * doc.get("runs", 1)
    lines = [f"# Study {doc.get('name') or os.path.basename(os.path.abspath(folder))}", "",
             f"{len(rows)} of {n_all} runs in the dataset; controllers {', '.join(doc.get('controllers', []))}; "
             f"seed {doc.get('seed', 0)}; {doc.get('runs', 1)} draw(s) per grid point.", "",
             "Axes: " + (", ".join(f"`{a}` {'grid ' if k == 'grid' else ''}{doc['axes'][a]}" for a, k in _varied(doc))
                         or "none") + ".",
             "Fixed: " + ", ".join(f"`{k}` = {v}" for k, v in (doc.get("scenario") or {}).items()) + ".", "",
             f"Time: {sum(r['wall_time_s'] for r in rows if r['wall_time_s'] == r['wall_time_s']):.0f} s of runs (each "
             f"run's own wall time, summed); the rows' finish times span {_span(rows):.0f} s (a resumed study's pause "
             f"included); {len({r['worker'] for r in rows})} worker address(es).", "",
             "| controller | runs | track | diverged | failed to run | tracking angle median (rad) | 90th pct | max | "
             "peak torque max (N m) |", "|---|---|---|---|---|---|---|---|---|"]
    for c in ctrls:
        rc = [r for r in rows if r["controller"] == c]
        ok = np.array([r["tracking_angle_err"] for r in rc if not r["diverged"]], dtype=float)
        nfail = sum(1 for r in rc if r["steps"] == 0)
        pk = np.array([r["peak_motor_torque"] for r in rc if not r["diverged"]], dtype=float)
        f = lambda a, q: f"{np.percentile(a, q):.2e}" if len(a) else "—"
        lines.append(f"| `{c}` | {len(rc)} | {sum(map(tracks, rc))} | {sum(r['diverged'] for r in rc) - nfail} | "
                     f"{nfail} | {f(ok, 50)} | "
                     f"{f(ok, 90)} | {f(ok, 100)} | {f(pk, 100)} |")
    figs = []
    varied = [a for a, k in _varied(doc) if a != "failed_motors"]
    for a in varied:
        figs.append(error_against(rows, a, ctrls, out))
    grids = [a for a, k in _varied(doc) if k == "grid" and a != "failed_motors"]
    if len(grids) >= 2 and rows:
        name, summary = heat_map(rows, grids[0], grids[1], doc, ctrls, out)
        figs.append(name)
        lines += ["", f"## {grids[0]} x {grids[1]}: where each controller tracks", "",
                  f"`{name}`: the median tracking error per cell (over its draws and any other axis); in grey the "
                  f"cells where most runs do not track: they diverge (`div`) or end out of bounds (`out`: an angle "
                  f"error of {TRACKS['angle']:g} rad or a torque of {TRACKS['torque']:g} N m or more); the boundary "
                  f"in red. Per controller, the values of `{grids[0]}` at which most runs track, at each `{grids[1]}`:",
                  "", f"| {grids[1]} | " + " | ".join(f"`{c}`" for c in ctrls) + " |", "|---|" + "---|" * len(ctrls)]
        xs, ys = list(doc["axes"][grids[0]]), list(doc["axes"][grids[1]])
        for j, y in enumerate(ys):
            cellsx = []
            for c in ctrls:
                bad = summary[c][1][j]
                good = [f"{xs[i]:g}" for i in range(len(xs)) if bad[i] < 0.5]
                cellsx.append(", ".join(good) if good else "none")
            lines.append(f"| {y:g} | " + " | ".join(cellsx) + " |")
    if 3 in (doc.get("scenario") or {}).get("stages", [1]) and rows and "captured" in rows[0] and grids:
        name, cap_lines = capture_section(rows, doc, ctrls, out)
        figs.append(name)
        lines += cap_lines
    if "mass_ratio" in (doc.get("axes") or {}) and not isinstance(doc["axes"]["mass_ratio"], list) and rows:
        write_montecarlo(folder, out, rows, doc, quiet=True)
        lines += ["", "Monte Carlo over the mass ratio (diss-rate): Figs. 16-17 and `summary.md` in this folder."]
    failed = [r for r in rows if r["steps"] == 0]
    if failed:
        lines += ["", f"## Runs that could not be made ({len(failed)})", ""]
        lines += [f"- `{r['key']}`: {r['failure']}" for r in failed[:10]]
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in figs) + "."]
    path = os.path.join(out, "report.md")
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


CAPTURED = 0.9                  # a cell is captured when this fraction of its runs is


def capture_section(rows, doc, controllers, out):
    """A capture study's part of the report (docs/studies.md, "The capture envelope"): per
    controller, the fraction of runs captured (report.capture_metrics) per cell of the first two
    grid axes, the median peak contact force written in each, the boundary of CAPTURED drawn;
    and per value of the first axis, the fraction captured over its draws and the other axes,
    the highest value captured in CAPTURED of them, and the median peak force. Returns
    (figure name, report lines)."""
    from ..report import CAGED_CONTACTS, CAPTURE_TORQUE, DETUMBLE_WINDOW, SPIN_REDUCTION, capture_success
    from sprbm_sim.contact import LINK_FORCE_LIMIT
    plt = _plt()

    def captured(r):                # from the row's figures: the criterion as it is now, whatever the row's run had
        return r["steps"] > 0 and capture_success(r["touching_at_end"], r["spin_reduction"], r["peak_contact_force_N"],
                                                  r["peak_motor_torque"], r["diverged"])
    grids = [a for a, k in _varied(doc) if k == "grid" and a != "failed_motors"]
    x_axis = grids[0]
    y_axis = grids[1] if len(grids) > 1 else None
    xs = list(doc["axes"][x_axis])
    ys = list(doc["axes"][y_axis]) if y_axis else [None]
    n = len(controllers)
    fig, axs = plt.subplots(1, n, figsize=(4.6 * n, 3.8), squeeze=False)
    per_x = {}
    for k, c in enumerate(controllers):
        rc = [r for r in rows if r["controller"] == c]
        frac, force = (np.full((len(ys), len(xs)), np.nan) for _ in range(2))
        for j, y in enumerate(ys):
            for i, x in enumerate(xs):
                cell = [r for r in rc if r[x_axis] == x and (y_axis is None or r[y_axis] == y)]
                if cell:
                    frac[j, i] = np.mean([captured(r) for r in cell])
                    f = [r["peak_contact_force_N"] for r in cell if np.isfinite(r["peak_contact_force_N"])]
                    force[j, i] = np.median(f) if f else np.nan
        per_x[c] = []
        for i, x in enumerate(xs):
            cell = [r for r in rc if r[x_axis] == x]
            f = [r["peak_contact_force_N"] for r in cell if np.isfinite(r["peak_contact_force_N"])]
            per_x[c].append((np.mean([captured(r) for r in cell]) if cell else np.nan,
                             np.median(f) if f else np.nan))
        ax = axs[0][k]
        img = ax.imshow(frac, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="RdYlGn")
        for j in range(len(ys)):
            for i in range(len(xs)):
                if np.isfinite(force[j, i]):
                    ax.text(i, j, f"{force[j, i]:.2g}", ha="center", va="center", fontsize=7)
        for (a, b) in boundary_edges(np.where(frac >= CAPTURED, 0.0, 1.0)):
            ax.plot([a[0], b[0]], [a[1], b[1]], color="k", lw=2.2)
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
        ax.set_yticks(range(len(ys)), [f"{v:g}" if v is not None else "" for v in ys], fontsize=7)
        ax.set(xlabel=x_axis, ylabel=y_axis or "", title=c)
        fig.colorbar(img, ax=ax, label="fraction captured")
    fig.suptitle(f"captured (colour) and the median peak contact force on one link, N (numbers); black: the "
                 f"boundary of {CAPTURED:.0%} captured", fontsize=8)
    fig.tight_layout()
    name = f"capture_{x_axis}" + (f"_{y_axis}" if y_axis else "") + ".png"
    fig.savefig(os.path.join(out, name), dpi=90)
    plt.close(fig)
    lines = ["", "## The capture envelope", "",
             f"A run is captured when it ends with at least {CAGED_CONTACTS} links touching the target, the "
             f"target's rate relative to the bus is down by {SPIN_REDUCTION:.0%} {DETUMBLE_WINDOW:g} s after the "
             f"first contact (or at the run's end), no link's contact force passes {LINK_FORCE_LIMIT:g} N and no motor "
             f"{CAPTURE_TORQUE:g} N m. `{name}`: the fraction captured per cell, the median peak force in it.", "",
             f"| controller | runs | captured | highest `{x_axis}` captured in {CAPTURED:.0%} | " +
             " | ".join(f"`{x_axis}` {x:g}: captured, peak N" for x in xs) + " |",
             "|---|---|---|---|" + "---|" * len(xs)]
    for c in controllers:
        rc = [r for r in rows if r["controller"] == c]
        ok = [x for x, (f, _) in zip(xs, per_x[c]) if f >= CAPTURED]
        best = max(ok) if ok else None
        lines.append(f"| `{c}` | {len(rc)} | {sum(captured(r) for r in rc)} | "
                     f"{'none' if best is None else f'{best:g}'} | " +
                     " | ".join(f"{f:.0%}, {p:.3g}" for f, p in per_x[c]) + " |")
    return name, lines


def _mc_ranges(meta):
    """The sweep's perturbations in words, for the summary."""
    out = [f"diss-rate (controller masses / Table I) ~ U({meta['low']}, {meta['high']}), one per run (Fig. 16)"]
    if meta["body_scatter"] > 0:
        out.append(f"each body's mass and inertia in the controllers' model × U({1 - meta['body_scatter']:g}, "
                   f"{1 + meta['body_scatter']:g}), a factor of its own on top of the diss-rate")
    if meta["com_offset"] > 0:
        out.append(f"each body's centre of mass in the controllers' model moved by U(-{meta['com_offset']:g}, "
                   f"{meta['com_offset']:g}) m per axis")
    if meta["initial_offset"] > 0:
        out.append(f"each independent joint's initial angle U(-{meta['initial_offset']:g}, {meta['initial_offset']:g}) rad "
                   "off the desired start (the plant's loops closed again)")
    if meta["ft_noise"] > 0:
        out.append(f"F/T readings + N(0, {meta['ft_noise']:g}) N·m / N, each sensor and step")
    if meta["encoder_noise"] > 0:
        out.append(f"every encoder (revolute joints, C motors) + N(0, {meta['encoder_noise']:g}) rad and rad/s, "
                   "each sensor and step (also on the state a centralized controller reads)")
    return out


def montecarlo_summary(recs, out, wall, meta, quiet=False):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = ("tracking_angle_err", "tracking_rate_err", "stable_angle_err", "stable_rate_err")
    lines = [f"# Monte Carlo: {meta['runs']} draws of the paper's scenario, {', '.join(meta['controllers'])}", "",
             f"Seed {meta['seed']}, {meta['duration']:g} s at dt = {meta['dt']:g} s; {wall:.0f} s wall for the runs done "
             "in this call. Perturbations (the same draws for every controller):", "",
             *[f"- {x}" for x in _mc_ranges(meta)], ""]
    for ctrl in meta["controllers"]:
        rc = [x for x in recs if x["controller"] == ctrl]
        if not rc:
            continue
        r = np.array([x["diss_rate"] for x in rc])
        vals = {k: np.array([x[k] if x[k] is not None else np.nan for x in rc], dtype=float) for k in keys}
        div = [x for x in rc if x["diverged_at"] is not None]
        tag = "" if len(meta["controllers"]) == 1 else f"_{ctrl}"
        fig, ax = plt.subplots(figsize=(5, 3.4))
        ax.hist(r, bins=20)
        ax.set(xlabel="diss-rate (controller masses / Table I)", ylabel="runs", title="Fig. 16: distribution of diss-rate")
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"fig16_diss_rate{tag}.png"), dpi=90)
        plt.close(fig)
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
        ok = np.array([x["diverged_at"] is None for x in rc])
        for j, (a_key, b_key, lab) in enumerate((("tracking_angle_err", "stable_angle_err", "angle (rad)"),
                                                 ("tracking_rate_err", "stable_rate_err", "rate (rad/s)"))):
            ax[j].semilogy(r[ok], vals[a_key][ok], ".", label="tracking")
            ax[j].semilogy(r[ok], vals[b_key][ok], ".", label="stable")
            if np.any(~ok):
                ax[j].semilogy(r[~ok], vals[a_key][~ok], "x", color="r", label="diverged (error until then)")
            ax[j].set(xlabel="diss-rate", ylabel=f"max |{lab.split()[0]} error| {lab.split()[1]}")
        ax[0].legend(fontsize=8)
        fig.suptitle(f"Fig. 17: {ctrl} over {len(rc)} Monte Carlo runs")
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"fig17_montecarlo{tag}.png"), dpi=90)
        plt.close(fig)
        lines += [f"## {ctrl}: {len(rc)} runs, {len(div)} diverged (figures fig16_diss_rate{tag}.png, "
                  f"fig17_montecarlo{tag}.png)", "", "| error | min | median | 90th percentile | max |", "|---|---|---|---|---|"]
        for k in keys:
            v = vals[k][ok & np.isfinite(vals[k])]
            if len(v):
                lines.append(f"| {k} (runs that ended) | {v.min():.2e} | {np.median(v):.2e} | {np.percentile(v, 90):.2e} | {v.max():.2e} |")
        if div:
            t_div = np.array([x["diverged_at"] for x in div])
            lines += ["", f"The {len(div)} diverged runs stop at {t_div.min():.3f} / {np.median(t_div):.3f} / "
                      f"{t_div.max():.3f} s (min / median / max)."]
        worst = sorted(rc, key=lambda x: (x["diverged_at"] is None, -(x["tracking_angle_err"] or np.inf)))[:5]
        lines += ["", "Worst runs (diverged first, then the largest tracking error):", "",
                  "| run | diss-rate | result | tracking angle (rad) | body factors (min-max) | CoM offset (max, m) | initial offset (max, rad) |",
                  "|---|---|---|---|---|---|---|"]
        for x in worst:
            res = "ok" if x["diverged_at"] is None else f"diverged at {x['diverged_at']:.3f} s" + \
                (f" ({x['failure']})" if x.get("tracking_angle_err") is None else "")
            bs = x.get("body_scale")
            co = x.get("com_offset")
            io = x.get("initial_offset")
            err = x.get("tracking_angle_err")
            lines.append(f"| {x['index']} | {x['diss_rate']:.3f} | {res} | {'—' if err is None else '%.2e' % err} | "
                         f"{'%.3f-%.3f' % (min(bs), max(bs)) if bs else '—'} | "
                         f"{'%.4f' % np.abs(co).max() if co else '—'} | {'%.4f' % np.abs(io).max() if io else '—'} |")
        lines.append("")
    with open(os.path.join(out, "summary.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    if not quiet:
        print("\n".join(lines))
