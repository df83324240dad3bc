"""Which simulation gives Table III (docs/control-design.md, "Which simulation gives Table III"):
the paper's four printed controllers under each simulation hypothesis (sprbm_sim.scenario.
HYPOTHESES) alone and in the combinations that matter, each run's Table III figures beside the
paper's, and the set that comes closest for all four.

Closeness of a set: the factor by which its worst tracking-angle error misses the paper's,
max over the four controllers of max(ours / paper, paper / ours); a controller that diverges
makes the set's factor infinite (its errors are not tracking figures: the table gives when it
diverged instead)."""
from __future__ import annotations

import math
import time
from dataclasses import replace

# each hypothesis alone, then the combinations that matter (docs/control-design.md says why)
SETS = (
    ("default", {}),
    ("bus held", dict(bus="held")),
    ("bus law x4", dict(bus_gain=4.0)),
    ("bus law x16", dict(bus_gain=16.0)),
    ("F/T consistent", dict(ft_reading="consistent")),
    ("continuous control", dict(timing="continuous")),
    ("no disturbance when stable", dict(disturbance_stable=False)),
    ("disturbance on the joints", dict(disturbance_on="joints")),
    ("no disturbance", dict(disturbance_on="none")),
    ("model error on the links", dict(model_error="links")),
    ("no model error", dict(model_error="none")),
    ("DFT M_ii: tree", dict(dft_inertia="tree")),
    ("DFT M_ii: free-floating", dict(dft_inertia="free")),
    ("DFT M_ii: at flexion", dict(dft_inertia="flexion")),
    ("F/T consistent, continuous", dict(ft_reading="consistent", timing="continuous")),
    ("bus held, F/T consistent", dict(bus="held", ft_reading="consistent")),
)
# the settings that only one controller family reads (the others' runs would repeat the default)
ONLY = {"dft_inertia": "DFT"}
FIGURES = ("tracking_angle_err", "tracking_rate_err", "stable_angle_err", "stable_rate_err")


def printed_controllers():
    """{family: name} of the printed set (the registry's `printed` variant of each family)."""
    from sprbm_control.registry import names
    from .report import set_members
    return set_members({n: None for n in names()}).get("printed", {})


def applies(family, settings):
    """Whether a set changes anything for a controller of `family`."""
    return all(ONLY.get(h, family) == family for h in settings)


def run_set(model, sc, settings, controllers, progress=print):
    """{family: metrics} of each printed controller under the settings (report.metrics)."""
    from .report import metrics
    from .runner import run
    out = {}
    for fam, name in controllers.items():
        if not applies(fam, settings):
            continue
        t0 = time.perf_counter()
        res = run(name, replace(sc, **settings).check(), model)
        out[fam] = m = metrics(res)
        st = "ok" if m["diverged_at"] is None else f"diverged at {m['diverged_at']:.3f} s"
        progress(f"  {name}: {st}, tracking {m['tracking_angle_err']:.2e} rad ({time.perf_counter() - t0:.0f} s)")
    return out


def factor(ours, paper):
    """How far a figure is from the paper's: max(ours / paper, paper / ours) (inf if not finite)."""
    if not (ours is not None and math.isfinite(ours) and ours > 0):
        return math.inf
    return max(ours / paper, paper / ours)


def closeness(row, default_row):
    """The set's factor (module docstring), a family it does not apply to taking the default's
    run; None where a family has no run at all."""
    from .report import PAPER_TABLE_III
    worst = 1.0
    for fam in PAPER_TABLE_III_FAMILIES:
        m = row.get(fam, default_row.get(fam))
        if m is None:
            return None
        f = math.inf if m["diverged_at"] is not None else factor(m["tracking_angle_err"], PAPER_TABLE_III[fam.lower()][0])
        worst = max(worst, f)
    return worst


PAPER_TABLE_III_FAMILIES = ("CFT", "DFT", "RPD", "RFT")


def reconcile(model, sc, sets=SETS, progress=print):
    """{label: {family: metrics}} for every set (the default's runs first)."""
    controllers = printed_controllers()
    rows = {}
    for label, settings in sets:
        progress(f"{label}:")
        rows[label] = run_set(model, sc, settings, controllers, progress)
    return rows


def _cell(m, paper):
    if m is None:
        return "(as default)"
    if m["diverged_at"] is not None:
        return f"diverges at {m['diverged_at']:.2f} s"
    track, stable = m["tracking_angle_err"], m["stable_angle_err"]
    return (f"{track:.2e} ({track / paper[0]:.2g}×) / {stable:.2e} ({stable / paper[2]:.2g}×)"
            if math.isfinite(stable) else f"{track:.2e} ({track / paper[0]:.2g}×)")


def table(rows, sets=SETS):
    """The reconciliation table (markdown lines): per set, each printed controller's tracking /
    stable angle error with its ratio to the paper's, and the set's factor."""
    from .report import PAPER_TABLE_III
    labels = {label: settings for label, settings in sets}
    default = rows.get("default", {})
    head = "| simulation | settings | " + " | ".join(PAPER_TABLE_III_FAMILIES) + " | factor |"
    out = [head, "|" + "---|" * (len(PAPER_TABLE_III_FAMILIES) + 3),
           "| the paper | | " + " | ".join(f"{PAPER_TABLE_III[f.lower()][0]:.2e} / {PAPER_TABLE_III[f.lower()][2]:.2e}"
                                            for f in PAPER_TABLE_III_FAMILIES) + " | 1 |"]
    for label, row in rows.items():
        f = closeness(row, default)
        settings = ", ".join(f"{k} {v}" for k, v in labels.get(label, {}).items()) or "—"
        cells = [_cell(row.get(fam), PAPER_TABLE_III[fam.lower()]) for fam in PAPER_TABLE_III_FAMILIES]
        out.append(f"| {label} | {settings} | " + " | ".join(cells) + f" | {'—' if f is None else 'diverges' if math.isinf(f) else format(f, '.2g')} |")
    return out


def best(rows):
    """(label, factor) of the closest set, or (None, inf) when every set has a divergence."""
    default = rows.get("default", {})
    scored = [(closeness(r, default), label) for label, r in rows.items()]
    scored = [(f, label) for f, label in scored if f is not None]
    if not scored:
        return None, math.inf
    f, label = min(scored)
    return label, f
