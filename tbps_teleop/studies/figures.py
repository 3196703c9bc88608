"""Figures of a study, as PNG and SVG (matplotlib, Agg backend, no screen needed).

* ``surface_<env>_<metric>``: the metric over delay × B_e, one 3-D surface per stabilizer.
* ``side_<env>``: side views over delay: per stabilizer, the median over B_e with the
  interquartile band, one panel per metric.
* ``box_<env>``: box plots per stabilizer, one panel per metric, with the Wilcoxon
  significance of TBPS² against each (``*`` p < 0.05, ``**`` < 0.01, ``***`` < 0.001).
* ``case``: the case simulation (D = 200 ms, B_e = 12 Ns/m, square-wave force): leader
  ``x0`` and follower ``x3`` positions per stabilizer.
* ``impulse``: the assistive impulse check (B_e = −100 Ns/m, D = 100 ms): follower
  velocity and position, power ``f3·v3`` and energy delivered to the environment.

Every function returns the paths it wrote.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from tbps_teleop.core.stabilizers import COLORS
from tbps_teleop.studies.report import REPORT_METRICS, Table, holm, report_tests, stars

#: Metrics in metres, clipped for drawing when a trial diverged.
POSITION_METRICS = ("drift_mean_m", "tracking_error_mean_m")
#: Output formats of every figure.
FORMATS = ("png", "svg")
#: Pixel density of the PNGs.
DPI = 110


def color(name: str) -> str:
    """The plot colour of a stabilizer (:data:`tbps_teleop.core.stabilizers.COLORS`)."""
    return COLORS.get(name, "#17becf")


def save(fig: Any, out: Path, stem: str) -> list[Path]:
    """Write ``fig`` as ``out/stem.{png,svg}`` (each atomically: written, then renamed); the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FORMATS:
        p = out / f"{stem}.{fmt}"
        tmp = out / f".{stem}.part.{fmt}"
        fig.savefig(tmp, dpi=DPI, format=fmt, bbox_inches="tight")
        tmp.replace(p)
        paths.append(p)
    plt.close(fig)
    return paths


def _label(metric: str) -> str:
    label, unit, _ = REPORT_METRICS[metric]
    return f"{label} [{unit}]" if unit else label


def _clip(v: np.ndarray, metric: str) -> np.ndarray:
    """Diverged drift or error (huge or non-finite) drawn at the top of a readable scale."""
    if metric not in POSITION_METRICS:
        return v
    return np.where(np.isfinite(v), np.minimum(v, 5.0), 5.0)


def surfaces(t: Table, out: Path) -> list[Path]:
    """One figure per environment and metric: a 3-D surface per stabilizer."""
    paths: list[Path] = []
    for env, by_stab in t.values.items():
        names = list(by_stab)
        cols = min(4, len(names))
        rows = -(-len(names) // cols)
        dd, bb = np.meshgrid(t.delays * 1e3, t.bes[env], indexing="ij")
        for metric in REPORT_METRICS:
            fig = plt.figure(figsize=(3.6 * cols, 3.2 * rows))
            vals = [_clip(by_stab[s][metric], metric) for s in names]
            finite = np.concatenate([v[np.isfinite(v)] for v in vals])
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            hi = hi if hi > lo else lo + 1.0
            for i, s in enumerate(names):
                ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
                ax.plot_surface(dd, bb, vals[i], cmap="viridis", vmin=lo, vmax=hi, linewidth=0, antialiased=True)
                ax.set_zlim(lo, hi)  # one scale for all stabilizers
                ax.set_title(s, fontsize=10)
                ax.set_xlabel("D [ms]", fontsize=8)
                ax.set_ylabel("B_e [Ns/m]", fontsize=8)
                ax.tick_params(labelsize=7)
            fig.suptitle(f"{env}: {_label(metric)} over delay × B_e")
            paths += save(fig, out, f"surface_{env}_{metric}")
    return paths


def side_views(t: Table, out: Path) -> list[Path]:
    """Per environment: each metric against delay, median over B_e with IQR band."""
    paths: list[Path] = []
    for env, by_stab in t.values.items():
        fig, axes = plt.subplots(1, len(REPORT_METRICS), figsize=(5 * len(REPORT_METRICS), 3.8))
        for ax, metric in zip(np.atleast_1d(axes), REPORT_METRICS, strict=True):
            for s, m in by_stab.items():
                v = _clip(m[metric], metric)
                ok = np.isfinite(v).any(axis=1)
                if not ok.any():
                    continue
                q1, q2, q3 = np.nanpercentile(v[ok], [25, 50, 75], axis=1)
                d = t.delays[ok] * 1e3
                ax.plot(d, q2, color=color(s), label=s, lw=2 if s == "tbps2" else 1.2)
                ax.fill_between(d, q1, q3, color=color(s), alpha=0.15, lw=0)
            ax.set_xlabel("base one-way delay D [ms]")
            ax.set_ylabel(_label(metric))
            ax.grid(alpha=0.3)
        np.atleast_1d(axes)[0].legend(fontsize=8)
        fig.suptitle(f"{env}: side view over delay (median over B_e, IQR band)")
        paths += save(fig, out, f"side_{env}")
    return paths


def box_plots(t: Table, out: Path) -> list[Path]:
    """Per environment: box plots per stabilizer with TBPS²-vs-each significance marks
    (two-sided Wilcoxon, Holm-adjusted over the report as in ``report.md``)."""
    paths: list[Path] = []
    _, paired = report_tests(t)
    adjusted = holm({k: w[0] if w else None for k, w in paired.items()})
    for env, by_stab in t.values.items():
        names = list(by_stab)
        fig, axes = plt.subplots(1, len(REPORT_METRICS), figsize=(5 * len(REPORT_METRICS), 4.2))
        for ax, metric in zip(np.atleast_1d(axes), REPORT_METRICS, strict=True):
            data = []
            for s in names:
                v = by_stab[s][metric].ravel()
                data.append(v[np.isfinite(v)] if metric not in POSITION_METRICS else _clip(v, metric))
            bp = ax.boxplot(data, patch_artist=True, showfliers=True, flierprops={"markersize": 2})
            ax.set_xticks(range(1, len(names) + 1), names, rotation=35, fontsize=8)
            for patch, s in zip(bp["boxes"], names, strict=True):
                patch.set_facecolor(color(s))
                patch.set_alpha(0.5)
            finite = [x for x in data if x.size]
            top = max((float(np.max(x)) for x in finite), default=1.0)
            bottom = min((float(np.min(x)) for x in finite), default=0.0)
            span = (top - bottom) or 1.0
            if "tbps2" in by_stab:
                for i, s in enumerate(names):
                    if s == "tbps2":
                        continue
                    mark = stars(adjusted.get((env, s, metric)))
                    ax.text(i + 1, top + 0.04 * span, mark, ha="center", fontsize=9)
            ax.set_ylim(bottom - 0.05 * span, top + 0.15 * span)
            ax.set_ylabel(_label(metric))
            ax.grid(alpha=0.3, axis="y")
        fig.suptitle(f"{env}: per stabilizer over the grid; marks: Wilcoxon TBPS² vs each (Holm-adjusted)")
        paths += save(fig, out, f"box_{env}")
    return paths


def panels(n: int, ncols: int = 4) -> tuple[Any, np.ndarray]:
    """A figure with ``n`` axes on rows of ``ncols``; the figure and the flat axes."""
    rows = -(-n // ncols)
    fig, axes = plt.subplots(
        rows, min(ncols, n), figsize=(4.2 * min(ncols, n), 2.8 * rows), squeeze=False, layout="constrained"
    )
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def case(showcase: dict[str, dict[str, Any]], out: Path, names: Sequence[str] | None = None) -> list[Path]:
    """Leader and follower positions per stabilizer in the case simulation."""
    names = [s for s in (names or showcase) if s in showcase]
    if not names:
        return []
    fig, axes = panels(len(names))
    for ax, s in zip(axes, names, strict=False):
        d = showcase[s]
        step = max(1, len(d["leader.t"]) // 4000)  # a readable (and small) SVG
        ax.plot(d["leader.t"][::step], d["leader.x0"][::step, 0], color="k", lw=1, label="leader x0")
        ax.plot(d["follower.t"][::step], d["follower.x3"][::step, 0], color=color(s), lw=1, label="follower x3")
        ax.set_title(s, fontsize=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position [m]")
        ax.grid(alpha=0.3)
        lim = np.nanmax(np.abs(d["leader.x0"])) * 3 + 1e-3
        ax.set_ylim(-lim, lim)
    axes[0].legend(fontsize=8)
    fig.suptitle("case simulation: D = 200 ms, B_e = 12 Ns/m, square-wave force")
    return save(fig, out, "case")


def impulse(showcase: dict[str, dict[str, Any]], out: Path, names: Sequence[str] | None = None) -> list[Path]:
    """Velocity, position, power and energy of the assistive impulse check, per stabilizer."""
    names = [s for s in (names or showcase) if s in showcase]
    if not names:
        return []
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), layout="constrained")
    floor = 1e-12
    for s in names:
        d = showcase[s]
        t = d["follower.t"]
        v3, x3, f3 = d["follower.v3"][:, 0], d["follower.x3"][:, 0], d["follower.f3"][:, 0]
        with np.errstate(all="ignore"):
            p = f3 * v3
            injected = -np.cumsum(p) * (t[1] - t[0] if len(t) > 1 else 1.0)  # by the environment, J
        kw = {"color": color(s), "label": s, "lw": 1.8 if s == "tbps2" else 1.0}
        step = max(1, len(t) // 1500)  # a readable (and small) SVG
        for ax, y in zip(axes.ravel(), (v3, x3, p, injected), strict=True):
            with np.errstate(all="ignore"):
                ax.plot(t[::step], np.maximum(np.abs(y[::step]), floor), **kw)
    for ax, title in zip(
        axes.ravel(),
        (
            "|v3|, follower velocity [m/s]",
            "|x3|, follower position [m]",
            "|f3·v3|, power [W]",
            "|−∫f3·v3 dt|, energy injected by the environment [J]",
        ),
        strict=True,
    ):
        ax.set_yscale("log")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("assistive impulse check: B_e = −100 Ns/m, D = 100 ms (magnitudes, log scale)")
    return save(fig, out, "impulse")


def all_figures(t: Table, out: Path) -> list[Path]:
    """Every figure of a grid study into ``out``."""
    paths = surfaces(t, out) + side_views(t, out) + box_plots(t, out)
    if "case" in t.showcases:
        paths += case(t.showcases["case"], out, list(t.values.get("resistive", t.showcases["case"])))
    if "impulse" in t.showcases:
        paths += impulse(t.showcases["impulse"], out, list(t.values.get("assistive", t.showcases["impulse"])))
    return paths
