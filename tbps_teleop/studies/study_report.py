"""The report of a live study (``teleop study``): per sweep axis, per event, and TBPS²
against each stabilizer paired by condition and seed.

* Per axis value and stabilizer: median [Q1, Q3] (n) of each run metric over the runs at
  that value (the other axes pooled); without a sweep, one row per stabilizer.
* Per timeline event and stabilizer: medians of the per-event metrics
  (:mod:`tbps_teleop.studies.events`): time to safe state and to resume per side, peak |f0| and |v3|,
  the true error before and after.
* TBPS² against each other stabilizer: runs paired by (condition, seed); the median
  paired difference (TBPS² − other) with a bootstrap 95 % confidence interval
  (:data:`BOOTSTRAP` resamples of the pairs, seed 0) from :data:`MIN_CI` pairs, and a
  two-sided Wilcoxon signed-rank test from :data:`MIN_TEST` pairs (below that its
  exact p cannot reach 0.05: 2 / 2⁵ = 0.0625), Holm-adjusted over the report's tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.studies.report import ALPHA, REPORT_METRICS, holm, stars, wilcoxon_p

#: Fewest pairs for a Wilcoxon test (with 5 the smallest two-sided exact p is 0.0625).
MIN_TEST = 6
#: Fewest pairs for a bootstrap interval.
MIN_CI = 3
#: Bootstrap resamples.
BOOTSTRAP = 2000
#: Per-event metrics in the report: (side, key, label, unit).
EVENT_METRICS = (
    ("leader", "safe_s", "leader to safe", "s"),
    ("leader", "resume_s", "leader resume", "s"),
    ("follower", "safe_s", "follower to safe", "s"),
    ("follower", "resume_s", "follower resume", "s"),
    ("leader", "peak_abs_f0_n", "peak ∣f0∣", "N"),
    ("follower", "peak_abs_v3_mps", "peak ∣v3∣", "m/s"),
    ("follower", "error_before_m", "true error before", "m"),
    ("follower", "error_after_m", "true error after", "m"),
)


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)


def _cell(values: Sequence[float]) -> str:
    v = np.asarray(values, float)
    ok = v[np.isfinite(v)]
    if ok.size == 0:
        return "–"
    q1, q2, q3 = np.percentile(ok, [25, 50, 75])
    return f"{q2:.3g} [{q1:.3g}, {q3:.3g}] ({ok.size})"


def bootstrap_median_ci(d: np.ndarray, n: int = BOOTSTRAP, seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the median of ``d`` (resampling its entries)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, d.size, size=(n, d.size))
    meds = np.median(d[idx], axis=1)
    lo, hi = np.percentile(meds, [2.5, 97.5])
    return float(lo), float(hi)


def pairs(runs: Sequence[dict[str, Any]], metric: str, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """Values of ``metric`` for stabilizers ``a`` and ``b`` paired by (condition, seed),
    pairs with a missing value dropped."""
    by = {(r["stabilizer"], r["condition"], r["seed"]): _num(r["metrics"].get(metric)) for r in runs}
    keys = sorted({(c, sd) for (s, c, sd) in by if s == a} & {(c, sd) for (s, c, sd) in by if s == b})
    x = np.array([by[(a, *k)] for k in keys])
    y = np.array([by[(b, *k)] for k in keys])
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok]


def markdown(result: Any) -> str:
    """The report of a :class:`tbps_teleop.studies.study.StudyResult` as Markdown."""
    study, runs, stabs = result.study, result.runs, list(result.stabilizers)
    scn = study.base
    n_cond = len(study.conditions)
    lines = [f"# Live study: {scn.name}", ""]
    lines += [
        f"`teleop study` of scenario `{scn.name}`: the real leader, follower and netem proxy over Zenoh, "
        f"{scn.duration:g} s per run, {n_cond} condition(s) × {len(stabs)} stabilizer(s) × {result.repeat} "
        f"repeat(s) = {len(runs)} runs (proxy seed {scn.seed} + repeat in every condition), "
        f"{len(scn.events)} timeline event(s); ran {result.workers} at a time"
        f"{'' if result.workers == 'dask' else ' on this machine'} in {result.wall_s:.0f} s. "
        "Metrics from the recordings (`runs/<run>/`), as `teleop sim --json`; per-event metrics as "
        "`tbps_teleop/studies/events.py`.",
        "",
    ]
    metrics = [*REPORT_METRICS, "min_leader_margin_j", "min_follower_margin_j", "max_abs_f0_n"]
    labels = {
        **{m: REPORT_METRICS[m][0] for m in REPORT_METRICS},
        "min_leader_margin_j": "min leader margin [J]",
        "min_follower_margin_j": "min follower margin [J]",
        "max_abs_f0_n": "max ∣f0∣ [N]",
    }
    head = "| " + " | ".join(labels[m] for m in metrics) + " |"
    axes = study.axes or {"(no sweep)": [None]}
    for axis, values in axes.items():
        if study.axes:
            lines += [f"## By `{axis}`", "", "Median [Q1, Q3] (runs) at each value, the other axes pooled.", ""]
        else:
            lines += ["## Per stabilizer", "", "Median [Q1, Q3] (runs) over its runs (no sweep).", ""]
        lines += ["| value | stabilizer " + head, "|---|---|" + "---|" * len(metrics)]
        for v in values:
            for s in stabs:
                sel = [r for r in runs if r["stabilizer"] == s and (v is None or r["values"].get(axis) == v)]
                cells = [_cell([_num(r["metrics"].get(m)) for r in sel]) for m in metrics]
                shown = "all" if v is None else f"{v}"
                lines.append(f"| {shown} | `{s}` | " + " | ".join(cells) + " |")
        lines.append("")
    if any("contact" in r for r in runs):
        lines += _contact_section(runs, stabs)
    if scn.events:
        lines += [
            "## Per event",
            "",
            "Median [Q1, Q3] (runs) over every run; times from the event's window "
            "(`tbps_teleop/studies/events.py`); – where no run had a value (e.g. none went to its safe state).",
            "",
        ]
        head_e = " | ".join(f"{lab} [{u}]" for _, _, lab, u in EVENT_METRICS)
        for i, ev in enumerate(scn.events):
            kind = next(k for k in ("blackout", "set", "ramp") if k in ev)
            lines += [f"### Event {i}: {kind} at {ev['at']:g} s", ""]
            lines += [f"| stabilizer | {head_e} |", "|---|" + "---|" * len(EVENT_METRICS)]
            for s in stabs:
                sel = [r for r in runs if r["stabilizer"] == s]
                cells = [_cell([_num(r["events"][i][side].get(key)) for r in sel]) for side, key, _, _ in EVENT_METRICS]
                lines.append(f"| `{s}` | " + " | ".join(cells) + " |")
            lines.append("")
    if "tbps2" in stabs and len(stabs) > 1:
        rows = []
        raw: dict[Any, float | None] = {}
        for o in stabs:
            if o == "tbps2":
                continue
            for m in metrics:
                x, y = pairs(runs, m, "tbps2", o)
                d = x - y
                ci = bootstrap_median_ci(d) if d.size >= MIN_CI else None
                w = wilcoxon_p(x, y) if d.size >= MIN_TEST else None
                raw[(o, m)] = w[0] if w else None
                rows.append((o, m, d, ci, w))
        adj = holm(raw)
        lines += [
            "## TBPS² against each, paired by condition and seed",
            "",
            f"Difference TBPS² − other per pair: median with a bootstrap 95 % interval ({BOOTSTRAP} resamples, "
            f"from {MIN_CI} pairs); two-sided Wilcoxon signed-rank from {MIN_TEST} pairs (with fewer its exact p "
            f"cannot reach {ALPHA}), Holm-adjusted over this table.",
            "",
            "| vs | metric | pairs | median difference [95 % CI] | Wilcoxon p (Holm) |",
            "|---|---|---:|---|---|",
        ]
        for o, m, d, ci, w in rows:
            med = f"{np.median(d):.3g}" if d.size else "–"
            ci_s = f" [{ci[0]:.3g}, {ci[1]:.3g}]" if ci else f" (CI from {MIN_CI} pairs)"
            a = adj[(o, m)]
            if w and a is not None:
                test = f"{w[0]:.2g} ({a:.2g}) {stars(a)}"
            else:
                test = "no differing pairs" if d.size >= MIN_TEST else f"not tested ({d.size} < {MIN_TEST} pairs)"
            lines.append(f"| `{o}` | {labels[m]} | {d.size} | {med}{ci_s} | {test} |")
        lines.append("")
    return "\n".join(lines)


#: Contact metrics of a run in the report (:func:`tbps_teleop.core.metrics.contact_metrics`): key, label.
CONTACT_METRICS = (
    ("touched", "presses touching"),
    ("peak_contact_force_n", "peak f3 [N]"),
    ("mean_contact_force_n", "mean f3 in a press [N]"),
    ("contact_losses", "bounces (≥ 10 ms off)"),
    ("in_contact", "time in contact"),
    ("contact_oscillation_n", "f3 oscillation RMS [N]"),
)


def _contact_section(runs: Sequence[dict[str, Any]], stabs: Sequence[str]) -> list[str]:
    """The contact table: per stabilizer, median [Q1, Q3] (runs) of each contact metric."""
    lines = [
        "## Contact",
        "",
        "Per press of the operator (scripted push f* above half its peak), from its first contact "
        "(f3 > 0.5 N, lost below 0.1 N) to its end, on the wall's axis; median [Q1, Q3] (runs) "
        "(`tbps_teleop/core/metrics.py`, `contact_metrics`).",
        "",
        "| stabilizer | " + " | ".join(lab for _, lab in CONTACT_METRICS) + " |",
        "|---|" + "---|" * len(CONTACT_METRICS),
    ]
    for s in stabs:
        sel = [r["contact"] for r in runs if r["stabilizer"] == s and "contact" in r]
        cells = [_cell([_num(c.get(k)) for c in sel]) for k, _ in CONTACT_METRICS]
        lines.append(f"| `{s}` | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def figures(result: Any, out: Path) -> list[Path]:
    """Per sweep axis, each report metric against the axis per stabilizer (median and
    IQR over the runs at each value); none without a sweep."""
    import matplotlib.pyplot as plt

    from tbps_teleop.studies.figures import color, save

    paths: list[Path] = []
    for k, (axis, values) in enumerate(result.study.axes.items()):
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        xs = np.array(values, float) if numeric else np.arange(len(values), dtype=float)
        fig, axs = plt.subplots(1, len(REPORT_METRICS), figsize=(4.6 * len(REPORT_METRICS), 3.6))
        for ax, m in zip(np.atleast_1d(axs), REPORT_METRICS, strict=True):
            for s in result.stabilizers:
                q = []
                for v in values:
                    vals = np.array(
                        [
                            _num(r["metrics"].get(m))
                            for r in result.runs
                            if r["stabilizer"] == s and r["values"].get(axis) == v
                        ]
                    )
                    vals = vals[np.isfinite(vals)]
                    q.append(np.percentile(vals, [25, 50, 75]) if vals.size else [np.nan] * 3)
                qa = np.array(q)
                ax.plot(xs, qa[:, 1], "o-", color=color(s), label=s, lw=1.5)
                ax.fill_between(xs, qa[:, 0], qa[:, 2], color=color(s), alpha=0.15, lw=0)
            if not numeric:
                ax.set_xticks(xs, [str(v) for v in values], rotation=20, fontsize=8)
            ax.set_xlabel(axis if len(axis) < 40 else axis[:37] + "…", fontsize=8)
            ax.set_ylabel(
                f"{REPORT_METRICS[m][0]} [{REPORT_METRICS[m][1]}]" if REPORT_METRICS[m][1] else REPORT_METRICS[m][0]
            )
            ax.grid(alpha=0.3)
        np.atleast_1d(axs)[0].legend(fontsize=8)
        fig.suptitle(f"live study {result.study.base.name}: metrics against {axis} (median, IQR)")
        paths += save(fig, out, f"sweep_{k}")
    return paths
