"""Statistics of a study and the paper's claims, as numbers and as ``report.md``.

Input is a :class:`Table`: per environment, stabilizer and metric, the values over the
delay × B_e grid (``(n_delay, n_be)``; NaN where a trial diverged or the metric is
undefined). The same table comes from ``teleop grid`` (offline) and ``teleop study``
(live processes).

Statistics, per environment and metric:

* median and interquartile range ``[Q1, Q3]`` over the finite values;
* Lilliefors normality (:func:`lilliefors`): the Kolmogorov–Smirnov statistic of the
  values against the normal fitted to them, its p-value from the statistic's own null
  distribution (a plain KS test against the fitted normal overstates p several-fold);
* Wilcoxon signed-rank, two-sided, of TBPS² against each other stabilizer, paired by
  grid point (pairs with a non-finite value dropped; ``zero_method="wilcox"``).

Multiple comparisons: each family of tests in a report (the normality tests, the
Wilcoxon table, the Wilcoxon tests behind the claims) is adjusted with Holm's step-down
method (:func:`holm`, family-wise error ≤ :data:`ALPHA`); the report shows the raw and
the adjusted p, and decisions ("normal", significance marks, claims) use the adjusted.

Claims are the paper's five (``docs/algorithms.md``, "The paper's five claims"); each is evaluated
with the thresholds stated in :func:`claims` and reported as holds / does not hold /
not evaluated (and why).
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import special  # scipy.stats (~0.4 s to import) is imported where it is used, after a grid

#: Metrics the report tabulates and tests: name → (label, unit, higher is better).
REPORT_METRICS = {
    "drift_mean_m": ("drift mean ∣x2 − x3∣", "m", False),
    "tracking_error_mean_m": ("true error mean ∣x0,rx − x3∣", "m", False),
    "spearman_v": ("Spearman(v2, v3)", "", True),
    "spearman_f": ("Spearman(f1, f0)", "", True),
}
#: A trial whose follower left ±100 m (or overflowed) counts as diverged.
DIVERGED_M = 100.0
#: Significance level of every test.
ALPHA = 0.05
#: Drift below this is "≈ 0", m.
DRIFT_ZERO_M = 0.05
#: Spearman above this is "≈ 1".
SPEARMAN_ONE = 0.95


@dataclass
class Table:
    """Metric values of a study.

    Attributes:
        delays: Base one-way delays of the grid rows, s.
        bes: Per environment, B_e of the grid columns, Ns/m.
        values: ``values[env][stabilizer][metric]``, shape ``(n_delay, n_be)``.
        showcases: ``showcases[name][stabilizer]`` with at least ``"metrics"``.
        title: First line of the report.
        notes: Lines added under the title (what was run, how).
        axes: Per environment, a description of the rows/columns replacing the grid's.
        evaluate_claims: Whether the paper's claims are evaluated (Sec. IV grids only).
    """

    delays: np.ndarray
    bes: dict[str, np.ndarray]
    values: dict[str, dict[str, dict[str, np.ndarray]]]
    showcases: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    title: str = "Study report"
    notes: list[str] = field(default_factory=list)
    axes: dict[str, str] = field(default_factory=dict)
    evaluate_claims: bool = True

    def get(self, env: str, stabilizer: str, metric: str) -> np.ndarray | None:
        """The grid of one metric, or ``None`` if that part was not run."""
        return self.values.get(env, {}).get(stabilizer, {}).get(metric)

    def diverged(self, env: str, stabilizer: str) -> np.ndarray:
        """Per grid point, whether the trial diverged (see :data:`DIVERGED_M`)."""
        x = self.get(env, stabilizer, "max_abs_x3_m")
        if x is None:
            return np.zeros((len(self.delays), len(self.bes[env])), bool)
        return ~np.isfinite(x) | (x > DIVERGED_M)


@dataclass(frozen=True)
class Summary:
    """Median and IQR of the finite values; ``n`` of ``total`` were finite."""

    median: float
    q1: float
    q3: float
    n: int
    total: int


def summary(values: np.ndarray) -> Summary:
    """Median and interquartile range over the finite entries of ``values``."""
    v = np.asarray(values, float).ravel()
    ok = v[np.isfinite(v)]
    if ok.size == 0:
        return Summary(math.nan, math.nan, math.nan, 0, v.size)
    q1, q2, q3 = np.percentile(ok, [25, 50, 75])
    return Summary(float(q2), float(q1), float(q3), int(ok.size), int(v.size))


#: Monte-Carlo samples of the Lilliefors null distribution (p resolution 1e-4).
LILLIEFORS_SAMPLES = 9999


def _ks_fitted(x: np.ndarray) -> np.ndarray:
    """KS distance of each row of ``x`` to the normal fitted to that row (its mean and
    sample standard deviation, ddof = 1, as Lilliefors and ``scipy.stats.goodness_of_fit``)."""
    n = x.shape[-1]
    z = np.sort((x - x.mean(axis=-1, keepdims=True)) / x.std(axis=-1, ddof=1, keepdims=True), axis=-1)
    cdf = special.ndtr(z)  # the standard normal CDF (what scipy.stats.norm.cdf evaluates)
    i = np.arange(1, n + 1)
    return np.maximum((i / n - cdf).max(axis=-1), (cdf - (i - 1) / n).max(axis=-1))


@functools.lru_cache(maxsize=64)
def _lilliefors_null(n: int) -> np.ndarray:
    """Sorted null distribution of :func:`_ks_fitted` for samples of size ``n``: the
    normal is a location–scale family, so it depends on ``n`` only (seed 0, drawn once)."""
    rng = np.random.default_rng(0)
    chunks = [min(1000, LILLIEFORS_SAMPLES - i) for i in range(0, LILLIEFORS_SAMPLES, 1000)]
    return np.sort(np.concatenate([_ks_fitted(rng.standard_normal((m, n))) for m in chunks]))


def lilliefors(values: np.ndarray) -> tuple[float, float] | None:
    """Lilliefors test of normality: KS statistic D of the finite values against the
    normal fitted to them, and its p-value by Monte Carlo under the fitted null
    (``(1 + #{D_null ≥ D}) / (1 + N)``, N = :data:`LILLIEFORS_SAMPLES`). The same test
    as ``scipy.stats.goodness_of_fit(scipy.stats.norm, v, statistic="ks")``, with the
    null drawn once per sample size.

    ``None`` with fewer than 4 finite values or zero spread (normality undefined).
    """
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if v.size < 4 or not np.std(v) > 0:
        return None
    d = float(_ks_fitted(v[None, :])[0])
    null = _lilliefors_null(int(v.size))
    greater = null.size - np.searchsorted(null, d * (1 - 1e-12), side="left")
    return d, float((1 + greater) / (1 + null.size))


def holm(pvalues: Mapping[Hashable, float | None]) -> dict[Hashable, float | None]:
    """Holm's step-down adjustment of a family of p-values (``None``: no test, left out
    of the family): the k-th smallest of m becomes max over j ≤ k of min(1, (m − j + 1) p_j).
    Rejecting where the adjusted p < α keeps the family-wise error rate ≤ α."""
    done = sorted(((p, k) for k, p in pvalues.items() if p is not None and math.isfinite(p)), key=lambda x: x[0])
    m = len(done)
    out: dict[Hashable, float | None] = {k: None for k in pvalues}
    running = 0.0
    for j, (p, k) in enumerate(done):
        running = max(running, min(1.0, (m - j) * p))
        out[k] = running
    return out


#: A report's test: (environment, stabilizer, metric).
TestKey = tuple[str, str, str]


def wilcoxon_p(a: np.ndarray, b: np.ndarray, alternative: str = "two-sided") -> tuple[float, int] | None:
    """Wilcoxon signed-rank p-value of paired ``a`` vs ``b`` and the pairs used.

    Pairs with a non-finite value are dropped; ``None`` if no pair differs.
    """
    x, y = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size == 0 or not np.any(x != y):
        return None
    from scipy import stats

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = stats.wilcoxon(x, y, alternative=alternative)
    return float(r.pvalue), int(x.size)


def stars(p: float | None) -> str:
    """Significance mark: ``***`` p < 0.001, ``**`` < 0.01, ``*`` < 0.05, ``ns``."""
    if p is None or not math.isfinite(p):
        return "n/a"
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < ALPHA else "ns"


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims on this run.

    Attributes:
        number: 1..5 as in ``docs/algorithms.md``.
        text: The claim.
        status: ``holds`` (every part), ``partly holds``, ``does not hold`` (no part)
            or ``not evaluated``.
        evidence: The numbers behind each part, each marked ✓ or ✗.
    """

    number: int
    text: str
    status: str
    evidence: str


def _med(t: Table, env: str, s: str, m: str) -> float:
    v = t.get(env, s, m)
    return summary(v).median if v is not None else math.nan


def _need(t: Table, env: str, names: Sequence[str]) -> str | None:
    if env not in t.values:
        return f"needs the {env} grid"
    missing = [n for n in names if n not in t.values[env]]
    return f"needs {', '.join(missing)} in the {env} grid" if missing else None


def _claim(number: int, text: str, parts: list[tuple[bool, str]]) -> Claim:
    """A claim from its parts: (holds, evidence) each."""
    n_ok = sum(ok for ok, _ in parts)
    status = "holds" if n_ok == len(parts) else "does not hold" if n_ok == 0 else "partly holds"
    return Claim(number, text, status, "; ".join(f"{'✓' if ok else '✗'} {ev}" for ok, ev in parts))


#: The one-sided Wilcoxon tests behind claims 1–3: (metric, other stabilizer, alternative for TBPS²).
CLAIM_TESTS = (
    ("drift_mean_m", "tdpa-cf", "less"),
    ("drift_mean_m", "tdpa-ps", "less"),
    ("spearman_v", "tdpa-cf", "greater"),
    ("spearman_v", "tdpa-ps", "greater"),
    ("spearman_f", "tdpa-ps", "greater"),
    ("spearman_f", "tdpa-eng", "greater"),
    ("spearman_f", "tdpa-rad", "greater"),
)


#: The claims' Wilcoxon tests: ``(metric, other) → (raw p, Holm-adjusted p)``.
Tests = dict[tuple[str, str], tuple[float | None, float | None]]


def claim_tests(t: Table) -> Tests:
    """The Wilcoxon tests of :data:`CLAIM_TESTS` on the resistive grid, as one family:
    ``(metric, other) → (raw p, Holm-adjusted p)`` (``None`` where not run)."""
    raw: dict[Hashable, float | None] = {}
    for metric, other, alt in CLAIM_TESTS:
        a, b = t.get("resistive", "tbps2", metric), t.get("resistive", other, metric)
        w = wilcoxon_p(a, b, alt) if a is not None and b is not None else None
        raw[(metric, other)] = w[0] if w else None
    adj = holm(raw)
    return {k: (raw[k], adj[k]) for k in raw}  # type: ignore[misc]


def _p(test: tuple[float | None, float | None]) -> str:
    raw, adj = test
    if raw is None:
        return "p n/a"
    return f"p = {raw:.2g} (Holm {adj:.2g})"


def claims(t: Table) -> list[Claim]:
    """Evaluate the paper's five claims on ``t`` (thresholds in the evidence text); the
    Wilcoxon tests are one family, judged on their Holm-adjusted p (:func:`claim_tests`)."""
    tests = claim_tests(t)
    return [
        check(t, tests) for check in (_drift_claim, _velocity_claim, _force_claim, _impulse_claim, _assistive_claim)
    ]


def _significant(tests: Tests, metric: str, other: str) -> bool:
    """TBPS² better than ``other`` on ``metric``: the Holm-adjusted p below :data:`ALPHA`."""
    adj = tests[(metric, other)][1]
    return adj is not None and adj < ALPHA


def _drift_claim(t: Table, tests: Tests) -> Claim:
    """Claim 1. Resistive drift: TBPS² ≈ 0, CF and PS growing with delay, TBPS² lower."""
    from scipy import stats

    res = "resistive"
    text = (
        "Resistive grid: TBPS² drift ≈ 0 everywhere; CF and PS drift grows roughly linearly with delay; "
        "TBPS² drift significantly lower than CF and PS (Wilcoxon, 5 %)."
    )
    miss = _need(t, res, ("tbps2", "tdpa-cf", "tdpa-ps"))
    if miss:
        return Claim(1, text, "not evaluated", miss)
    tb = t.get(res, "tbps2", "drift_mean_m")
    assert tb is not None
    p95 = float(np.nanpercentile(tb, 95))
    parts = [
        (
            p95 < DRIFT_ZERO_M,
            f"TBPS² drift ≈ 0 everywhere: 95th percentile {p95:.3g} m, max {np.nanmax(tb):.3g} m, "
            f"median {np.nanmedian(tb):.3g} m (≈ 0: 95th percentile < {DRIFT_ZERO_M} m)",
        )
    ]
    for o in ("tdpa-cf", "tdpa-ps"):
        d = t.get(res, o, "drift_mean_m")
        assert d is not None
        by_delay = np.nanmean(d, axis=1)
        lin = stats.linregress(t.delays, by_delay)
        rho = stats.spearmanr(t.delays, by_delay).statistic
        parts.append(
            (
                bool(lin.slope > 0 and lin.rvalue**2 > 0.8),
                f"{o} drift grows roughly linearly with delay: slope {lin.slope:.3g} m/s, R² "
                f"{lin.rvalue**2:.3f}, Spearman {rho:.3f} (needs slope > 0 and R² > 0.8)",
            )
        )
        parts.append(
            (
                _significant(tests, "drift_mean_m", o),
                f"TBPS² drift lower than {o}: one-sided Wilcoxon {_p(tests[('drift_mean_m', o)])}",
            )
        )
    return _claim(1, text, parts)


def _velocity_claim(t: Table, tests: Tests) -> Claim:
    """Claim 2. Velocity tracking: Spearman(v2, v3) of TBPS² ≈ 1, above CF and PS."""
    res = "resistive"
    text = "Spearman(v2, v3) of TBPS² ≈ 1 and above CF and PS."
    miss = _need(t, res, ("tbps2", "tdpa-cf", "tdpa-ps"))
    if miss:
        return Claim(2, text, "not evaluated", miss)
    sv = _med(t, res, "tbps2", "spearman_v")
    parts = [(sv > SPEARMAN_ONE, f"TBPS² median {sv:.3f} (≈ 1: > {SPEARMAN_ONE})")]
    for o in ("tdpa-cf", "tdpa-ps"):
        so = _med(t, res, o, "spearman_v")
        ok = sv > so and _significant(tests, "spearman_v", o)
        parts.append((ok, f"above {o} (median {so:.3f}): one-sided Wilcoxon {_p(tests[('spearman_v', o)])}"))
    return _claim(2, text, parts)


def _force_claim(t: Table, tests: Tests) -> Claim:
    """Claim 3. Force tracking: Spearman(f1, f0) of TBPS² above PS, Eng and Rad; Eng lowest of group 1."""
    res = "resistive"
    text = "Spearman(f1, f0) of TBPS² above PS, Eng and Rad; Eng lowest of group 1 (TBPS², CF, PS, Eng)."
    miss = _need(t, res, ("tbps2", "tdpa-cf", "tdpa-ps", "tdpa-eng", "tdpa-rad"))
    if miss:
        return Claim(3, text, "not evaluated", miss)
    sf = _med(t, res, "tbps2", "spearman_f")
    parts = []
    for o in ("tdpa-ps", "tdpa-eng", "tdpa-rad"):
        so = _med(t, res, o, "spearman_f")
        ok = sf > so and _significant(tests, "spearman_f", o)
        parts.append((ok, f"TBPS² ({sf:.3f}) above {o} ({so:.3f}): one-sided Wilcoxon {_p(tests[('spearman_f', o)])}"))
    group = {n: _med(t, res, n, "spearman_f") for n in ("tbps2", "tdpa-cf", "tdpa-ps", "tdpa-eng")}
    lowest = min(group, key=group.__getitem__)
    parts.append((lowest == "tdpa-eng", f"lowest median of group 1: {lowest} ({group[lowest]:.3f})"))
    return _claim(3, text, parts)


def _impulse_claim(t: Table, tests: Tests) -> Claim:
    """Claim 4. Assistive impulse showcase: CF, PS and Eng diverge, TBPS² converges."""
    text = "Assistive, B_e = −100, impulse, 100 ms: CF, PS, Eng diverge; TBPS² converges."
    imp = t.showcases.get("impulse", {})
    miss_imp = [n for n in ("tbps2", "tdpa-cf", "tdpa-ps", "tdpa-eng") if "metrics" not in imp.get(n, {})]
    if miss_imp:
        return Claim(4, text, "not evaluated", f"needs the impulse showcase of {', '.join(miss_imp)}")
    parts = []
    for o in ("tdpa-cf", "tdpa-ps", "tdpa-eng"):
        x = imp[o]["metrics"]["max_abs_x3_m"]
        shown = "overflow" if x is None else f"{x:.3g} m"
        parts.append((x is None or x > DIVERGED_M, f"{o} diverges: max|x3| {shown} (> {DIVERGED_M:g} m)"))
    m = imp["tbps2"]["metrics"]
    x, v = m["max_abs_x3_m"], m["final_abs_v3_mps"]
    conv = x is not None and v is not None and x < 1.0 and v < 0.01
    parts.append(
        (
            conv,
            f"TBPS² converges: max|x3| {x if x is None else f'{x:.3g}'} m (< 1 m), final |v3| "
            f"{v if v is None else f'{v:.2g}'} m/s (< 0.01 m/s)",
        )
    )
    return _claim(4, text, parts)


def _assistive_claim(t: Table, tests: Tests) -> Claim:
    """Claim 5. Assistive grid: TBPS² velocity tracking ≈ 1, drift small and largest at the largest delay."""
    text = "Assistive grid: TBPS² Spearman(v2, v3) ≈ 1; drift small, largest at max delay."
    miss = _need(t, "assistive", ("tbps2",))
    if miss:
        return Claim(5, text, "not evaluated", miss)
    sv = t.get("assistive", "tbps2", "spearman_v")
    d = t.get("assistive", "tbps2", "drift_mean_m")
    assert sv is not None and d is not None
    sv_min = float(np.nanmin(sv))
    d_max = float(np.nanmax(d))
    by_delay = np.nanmax(d, axis=1)
    at_max = bool(by_delay[-1] >= by_delay[:-1].max())
    trivial = " (trivially: drift is 0 throughout)" if d_max == 0.0 else ""
    parts = [
        (sv_min > SPEARMAN_ONE, f"TBPS² Spearman(v2, v3) ≈ 1: min {sv_min:.4f} (> {SPEARMAN_ONE})"),
        (d_max < DRIFT_ZERO_M, f"drift small: max {d_max:.3g} m (< {DRIFT_ZERO_M} m)"),
        (at_max, f"largest at max delay{trivial}"),
    ]
    return _claim(5, text, parts)


def _fmt(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.3g}"


def report_tests(t: Table) -> tuple[dict[TestKey, tuple[float, float] | None], dict[TestKey, tuple[float, int] | None]]:
    """Every normality test ``(env, stabilizer, metric) → (D, p)`` and every two-sided
    Wilcoxon test of TBPS² ``(env, other, metric) → (p, pairs)`` of a report."""
    normal: dict[TestKey, tuple[float, float] | None] = {}
    paired: dict[TestKey, tuple[float, int] | None] = {}
    for env, by_stab in t.values.items():
        for s in by_stab:
            for m in REPORT_METRICS:
                v = t.get(env, s, m)
                normal[(env, s, m)] = lilliefors(v) if v is not None else None
                if s != "tbps2" and "tbps2" in by_stab:
                    a, b = t.get(env, "tbps2", m), t.get(env, s, m)
                    paired[(env, s, m)] = wilcoxon_p(a, b) if a is not None and b is not None else None
    return normal, paired


def markdown(t: Table) -> str:
    """The whole report as Markdown."""
    normal, paired = report_tests(t)
    normal_adj = holm({k: r[1] if r else None for k, r in normal.items()})
    paired_adj = holm({k: w[0] if w else None for k, w in paired.items()})
    lines = [f"# {t.title}", ""]
    lines += t.notes + ([""] if t.notes else [])
    if t.evaluate_claims:
        lines += ["## The paper's claims on this run", ""]
        lines += ["| # | claim | on this run | evidence |", "|---:|---|---|---|"]
        for c in claims(t):
            ev = c.evidence.replace("|", "\\|")
            lines.append(f"| {c.number} | {c.text} | **{c.status}** | {ev} |")
        lines.append("")
    for env, by_stab in t.values.items():
        bes = t.bes[env]
        axes = t.axes.get(env) or (
            f"{len(t.delays)} × {len(bes)} trials: D ∈ [{t.delays[0]:g}, {t.delays[-1]:g}] s, "
            f"B_e ∈ [{bes[0]:g}, {bes[-1]:g}] Ns/m"
        )
        lines += [
            f"## {env[:1].upper() + env[1:]}" + ("" if env in t.axes else " grid"),
            "",
            f"{axes}. Median [Q1, Q3] over the finite values; "
            f"'diverged' counts trials whose follower left ±{DIVERGED_M:g} m.",
            "",
        ]
        head = "| stabilizer | " + " | ".join(REPORT_METRICS[m][0] for m in REPORT_METRICS) + " | diverged |"
        lines += [head, "|---|" + "---|" * len(REPORT_METRICS) + "---:|"]
        for s in by_stab:
            cells = []
            for m in REPORT_METRICS:
                v = t.get(env, s, m)
                sm = summary(v) if v is not None else Summary(math.nan, math.nan, math.nan, 0, 0)
                cells.append(f"{_fmt(sm.median)} [{_fmt(sm.q1)}, {_fmt(sm.q3)}]")
            lines.append(f"| `{s}` | " + " | ".join(cells) + f" | {int(t.diverged(env, s).sum())} |")
        lines += ["", "### Lilliefors normality (KS against the fitted normal; Holm-adjusted over the report)", ""]
        lines += ["| stabilizer | " + " | ".join(REPORT_METRICS[m][0] for m in REPORT_METRICS) + " |"]
        lines += ["|---|" + "---|" * len(REPORT_METRICS)]
        for s in by_stab:
            cells = []
            for m in REPORT_METRICS:
                r = normal[(env, s, m)]
                if r is None:
                    cells.append("undefined")
                    continue
                adj = normal_adj[(env, s, m)]
                verdict = "normal" if adj is not None and adj >= ALPHA else "not normal"
                floor = r[1] <= 1.0 / (1 + LILLIEFORS_SAMPLES)  # no null sample reached D
                shown = f"p ≤ {r[1]:.2g}" if floor else f"p = {r[1]:.2g}"
                cells.append(f"D = {r[0]:.3f}, {shown}, Holm {adj:.2g} ({verdict})")
            lines.append(f"| `{s}` | " + " | ".join(cells) + " |")
        if "tbps2" in by_stab and len(by_stab) > 1:
            lines += [
                "",
                "### Wilcoxon signed-rank, TBPS² vs each (two-sided, paired by grid point; Holm-adjusted "
                "over the report)",
                "",
            ]
            lines += ["| vs | " + " | ".join(REPORT_METRICS[m][0] for m in REPORT_METRICS) + " |"]
            lines += ["|---|" + "---|" * len(REPORT_METRICS)]
            for s in by_stab:
                if s == "tbps2":
                    continue
                cells = []
                for m in REPORT_METRICS:
                    w = paired[(env, s, m)]
                    adj = paired_adj[(env, s, m)]
                    cells.append(
                        "no differing pairs"
                        if w is None or adj is None
                        else f"p = {w[0]:.2g}, Holm {adj:.2g} {stars(adj)} (n = {w[1]})"
                    )
                lines.append(f"| `{s}` | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
