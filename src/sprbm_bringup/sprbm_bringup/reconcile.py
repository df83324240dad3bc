"""Which simulation gives Table III (docs/control-design.md, "Which simulation gives Table III"):
the paper's four printed controllers under each simulation hypothesis (sprbm_sim.scenario.
HYPOTHESES) alone and in the combinations that matter, each run's Table III figures beside the
paper's, and the set that comes closest for all four.

Closeness of a set: how many of the four diverge (a diverged run's errors are not tracking
figures: the table gives when it diverged instead), then the factor by which the worst of the
others' tracking-angle errors misses the paper's, max(ours / paper, paper / ours)."""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import NamedTuple

# each hypothesis alone, then the combinations that matter (docs/control-design.md says why)
SETS = (
    ("default", {}),
    ("bus held", dict(bus="held")),
    ("bus law x2", dict(bus_gain=2.0)),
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
    # the control period is the scenario's, not a hypothesis: the printed DFT runs only below 0.15 ms
    ("bus law x4, 10 kHz", dict(bus_gain=4.0, dt=1e-4)),
    ("bus held, 10 kHz", dict(bus="held", dt=1e-4)),
    ("bus law x4, 10 kHz, DFT M_ii: tree", dict(bus_gain=4.0, dt=1e-4, dft_inertia="tree")),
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
    """Whether a set changes anything for a controller of `family` (a setting in ONLY changes
    only its family's)."""
    return not settings or any(ONLY.get(h, family) == family for h in settings)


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


class Closeness(NamedTuple):
    diverged: tuple             # the families that diverge
    factor: float               # the worst factor of the others (1 when none runs)
    worst: str                  # ... its family ("" when none runs)

    def text(self):
        f = f"{self.factor:.2g} ({self.worst})" if self.worst else ""
        d = ", ".join(self.diverged) + (" diverges" if len(self.diverged) == 1 else " diverge") if self.diverged else ""
        return "; ".join(x for x in (f, d) if x) or "—"


def closeness(row, default_row):
    """The set's Closeness (module docstring), a family it does not apply to taking the default's
    run; None where a family has no run at all."""
    from .report import PAPER_TABLE_III
    diverged, worst, fam_w = [], 1.0, ""
    for fam in PAPER_TABLE_III_FAMILIES:
        m = row.get(fam, default_row.get(fam))
        if m is None:
            return None
        if m["diverged_at"] is not None:
            diverged.append(fam)
            continue
        f = factor(m["tracking_angle_err"], PAPER_TABLE_III[fam.lower()][0])
        if f > worst or not fam_w:
            worst, fam_w = max(worst, f), fam
    return Closeness(tuple(diverged), worst, fam_w)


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
        return f"diverges at {m['diverged_at']:.3g} s"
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
        out.append(f"| {label} | {settings} | " + " | ".join(cells) + f" | {'—' if f is None else f.text()} |")
    return out


def best(rows):
    """(label, Closeness) of the closest set: the fewest divergences, then the smallest factor;
    (None, None) when no set has a run of every family."""
    default = rows.get("default", {})
    scored = [(closeness(r, default), label) for label, r in rows.items()]
    scored = [(c, label) for c, label in scored if c is not None]
    if not scored:
        return None, None
    c, label = min(scored, key=lambda x: (len(x[0].diverged), x[0].factor))
    return label, c


def order(row, default_row):
    """Table III's order on a set (tracking angle error; the diverged runs named after it) and
    whether the paper's CFT < RFT < RPD < DFT holds (a diverged run counting as the largest)."""
    err = {}
    for fam in PAPER_TABLE_III_FAMILIES:
        m = row.get(fam, default_row.get(fam))
        err[fam] = math.inf if m is None or m["diverged_at"] is not None else m["tracking_angle_err"]
    holds = err["CFT"] < err["RFT"] < err["RPD"] < err["DFT"]
    ran = sorted((f for f in err if math.isfinite(err[f])), key=lambda f: err[f])
    gone = [f for f in PAPER_TABLE_III_FAMILIES if not math.isfinite(err[f])]
    text = " < ".join(ran) + ("; " if ran and gone else "") + (
        f"{', '.join(gone)} {'diverges' if len(gone) == 1 else 'diverge'}" if gone else "")
    return text, holds


def timing_order(row, default_row):
    """Table IV's order on a set: the controller's median time per step, µs, largest first."""
    tm = {f: row.get(f, default_row.get(f))["controller_step_median_us"] for f in PAPER_TABLE_III_FAMILIES}
    return " > ".join(f"{f} {tm[f]:.3g}" for f in sorted(tm, key=lambda f: -tm[f]))


def verdict(rows):
    """The reconciliation's conclusion (markdown lines): the closest set, how close, and the
    paper's orderings under it and under the default."""
    label, c = best(rows)
    if label is None:
        return ["No set has a run of every printed controller."]
    default = rows.get("default", {})
    runs = ("every printed controller runs the whole scenario" if not c.diverged else
            f"{', '.join(c.diverged)} {'diverges' if len(c.diverged) == 1 else 'diverge'} under it")
    out = [f"Closest: **{label}**: {runs}; the worst tracking-angle error misses the paper's by a factor "
           f"{c.factor:.3g} ({c.worst})."]
    for name in dict.fromkeys(("default", label)):
        o, holds = order(rows[name], default)
        out.append(f"- {name}: Table III's order CFT < RFT < RPD < DFT {'holds' if holds else 'does not hold'} "
                   f"(here {o}); Table IV's CFT > RFT > RPD > DFT, by the median controller time per step in "
                   f"µs: {timing_order(rows[name], default)} (the printed RFT and RPD run in Python, the others "
                   "compiled).")
    return out
