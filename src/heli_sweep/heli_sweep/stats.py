"""Statistics of a results table: group summaries, paired comparisons with exact (Clopper–Pearson)
intervals, and curves of a metric against an axis. Pure Python + numpy (no scipy).

* :func:`summarize`: per group, the number of runs (and failed ones), median, P5, P95 (linear interpolation
  between order statistics, numpy's default, the "type 7" quantile of R), mean and worst case (the maximum:
  every metric here is an error, larger is worse) of each metric over the group's successful runs.
* :func:`paired_comparison`: on runs that share a ``pair_id`` (the same scenario, seed included, but for the
  control method), the fraction of pairs in which method A has a strictly smaller metric than method B, with
  the Clopper–Pearson interval: the exact binomial interval, lower bound B(α/2; k, n − k + 1), upper
  B(1 − α/2; k + 1, n − k), computed by inverting the binomial tail (:func:`clopper_pearson`).
* :func:`curve`: per value of an axis (the robustness-degradation curve), median and P5–P95 of a metric.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from heli_common.execution import STATUS_OK

DEFAULT_ALPHA = 0.05
BISECTION_STEPS = 200


def _log_binom_pmf(k: int, n: int, p: float) -> float:
    if p <= 0.0:
        return 0.0 if k == 0 else -math.inf
    if p >= 1.0:
        return 0.0 if k == n else -math.inf
    return math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1) + k * math.log(p) + (n - k) * math.log1p(-p)


def binomial_cdf(k: int, n: int, p: float) -> float:
    """P(X ≤ k) for X ~ Binomial(n, p) (log-space sum of the pmf, stable for n in the thousands)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    logs = [_log_binom_pmf(i, n, p) for i in range(k + 1)]
    top = max(logs)
    if top == -math.inf:
        return 0.0
    return min(1.0, math.exp(top) * sum(math.exp(v - top) for v in logs))


def _solve(f: Any, target: float) -> float:
    """The p in [0, 1] with f(p) = target for a continuous f decreasing in p (bisection to machine precision)."""
    lo, hi = 0.0, 1.0
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if f(mid) > target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


def clopper_pearson(k: int, n: int, alpha: float = DEFAULT_ALPHA) -> tuple[float, float]:
    """The exact two-sided (1 − α) interval of a binomial proportion k/n: the lower bound p_L solves
    P(X ≥ k | p_L) = α/2 (0 for k = 0), the upper p_U solves P(X ≤ k | p_U) = α/2 (1 for k = n)."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    half = alpha / 2.0
    # P(X ≥ k | p) = 1 − P(X ≤ k − 1 | p) = α/2, solved on the CDF, which decreases with p.
    lower = 0.0 if k == 0 else _solve(lambda p: binomial_cdf(k - 1, n, p), 1.0 - half)
    upper = 1.0 if k == n else _solve(lambda p: binomial_cdf(k, n, p), half)
    return lower, upper


def quantiles(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        nan = math.nan
        return {"median": nan, "p5": nan, "p95": nan, "mean": nan, "worst": nan}
    p5, med, p95 = np.percentile(a, [5.0, 50.0, 95.0])
    return {"median": float(med), "p5": float(p5), "p95": float(p95), "mean": float(a.mean()), "worst": float(a.max())}


@dataclass
class GroupSummary:
    key: tuple[Any, ...]
    n: int
    failed: int
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


def group_rows(rows: Iterable[Mapping[str, Any]], by: Sequence[str]) -> dict[tuple[Any, ...], list[Mapping[str, Any]]]:
    out: dict[tuple[Any, ...], list[Mapping[str, Any]]] = defaultdict(list)
    for row in rows:
        out[tuple(row.get(c) for c in by)].append(row)
    return dict(sorted(out.items(), key=lambda kv: tuple(str(x) for x in kv[0])))


def summarize(rows: Iterable[Mapping[str, Any]], by: Sequence[str], metrics: Sequence[str]) -> list[GroupSummary]:
    """Per group of ``by`` columns: counts and the quantiles of each metric over the successful runs."""
    out = []
    for key, members in group_rows(rows, by).items():
        ok = [r for r in members if r.get("status") == STATUS_OK]
        s = GroupSummary(key, len(members), len(members) - len(ok))
        for m in metrics:
            s.metrics[m] = quantiles([r.get(m) for r in ok])  # type: ignore[misc]
        out.append(s)
    return out


@dataclass
class PairedResult:
    metric: str
    a: str
    b: str
    key: tuple[Any, ...]
    wins: int
    pairs: int
    incomplete: int  # pairs where one of the two runs failed (not counted)
    interval: tuple[float, float]

    @property
    def probability(self) -> float:
        return self.wins / self.pairs if self.pairs else math.nan


def paired_comparison(
    rows: Iterable[Mapping[str, Any]],
    a: str,
    b: str,
    metrics: Sequence[str],
    by: Sequence[str] = (),
    method_column: str = "method",
    alpha: float = DEFAULT_ALPHA,
    all_metrics: str | None = None,
) -> list[PairedResult]:
    """P(metric of A < metric of B) over the pairs (``pair_id``) of each group of ``by``; with
    ``all_metrics`` (a name) also the probability that A beats B on every metric at once."""
    out = []
    for key, members in group_rows(rows, by).items():
        pairs: dict[str, dict[str, Mapping[str, Any]]] = defaultdict(dict)
        for r in members:
            if r.get(method_column) in (a, b):
                pairs[str(r.get("pair_id"))][str(r.get(method_column))] = r
        complete = [(p[a], p[b]) for p in pairs.values() if a in p and b in p]
        usable = [(ra, rb) for ra, rb in complete if ra.get("status") == STATUS_OK and rb.get("status") == STATUS_OK]
        incomplete = len(complete) - len(usable)
        names = list(metrics) + ([all_metrics] if all_metrics else [])
        for name in names:
            wins = n = 0
            for ra, rb in usable:
                ms = metrics if name == all_metrics else [name]
                va = [ra.get(m) for m in ms]
                vb = [rb.get(m) for m in ms]
                if any(v is None or not math.isfinite(v) for v in va + vb):
                    continue
                n += 1
                wins += int(all(float(x) < float(y) for x, y in zip(va, vb, strict=True)))  # type: ignore[arg-type]
            out.append(PairedResult(name, a, b, key, wins, n, incomplete, clopper_pearson(wins, n, alpha)))
    return out


@dataclass
class CurvePoint:
    x: float
    n: int
    median: float
    p5: float
    p95: float


def curve(
    rows: Iterable[Mapping[str, Any]], x: str, metric: str, by: Sequence[str] = (), digits: int = 9
) -> dict[tuple[Any, ...], list[CurvePoint]]:
    """Per group of ``by``: the median and P5–P95 of ``metric`` at each value of ``x`` (rounded to ``digits``
    to merge float spellings), over the successful runs."""
    out: dict[tuple[Any, ...], list[CurvePoint]] = {}
    for key, members in group_rows(rows, by).items():
        at: dict[float, list[float]] = defaultdict(list)
        for r in members:
            xv, yv = r.get(x), r.get(metric)
            if r.get("status") != STATUS_OK or xv is None or yv is None or not math.isfinite(yv):
                continue
            at[round(float(xv), digits)].append(float(yv))
        out[key] = [
            CurvePoint(xv, len(v), *(quantiles(v)[q] for q in ("median", "p5", "p95"))) for xv, v in sorted(at.items())
        ]
    return out


def median_interval(values: Sequence[float], alpha: float = DEFAULT_ALPHA) -> tuple[float, float]:
    """A distribution-free (1 − α) interval of the median: the order statistics x_(l), x_(u) (1-based) with
    l the largest index such that P(X ≤ l − 1) ≤ α/2 for X ~ Binomial(n, ½), and u = n + 1 − l (the
    interval covers the median with probability ≥ 1 − α whatever the distribution). NaN when n is too small
    for any such interval (n < 6 at α = 0.05)."""
    a = np.sort(np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float))
    n = int(a.size)
    lower = 0
    for j in range(1, n + 1):
        if binomial_cdf(j - 1, n, 0.5) <= alpha / 2.0:
            lower = j
        else:
            break
    if lower == 0:
        return (math.nan, math.nan)
    return float(a[lower - 1]), float(a[n - lower])


@dataclass
class RatioResult:
    """Per group and method: the metric as a ratio to the reference method's on the same pair."""

    metric: str
    method: str
    reference: str
    key: tuple[Any, ...]
    pairs: int
    median: float
    interval: tuple[float, float]
    worst: float


def paired_ratios(
    rows: Iterable[Mapping[str, Any]],
    reference: str,
    metrics: Sequence[str],
    by: Sequence[str] = (),
    method_column: str = "method",
    alpha: float = DEFAULT_ALPHA,
) -> list[RatioResult]:
    """Per group of ``by`` and per method: metric / the reference's metric on the same ``pair_id`` (same
    scenario and seed but for the method), over the pairs where both runs succeeded: median, its
    distribution-free (1 − α) interval (:func:`median_interval`) and the worst (largest) ratio."""
    out = []
    for key, members in group_rows(rows, by).items():
        pairs: dict[str, dict[str, Mapping[str, Any]]] = defaultdict(dict)
        for r in members:
            if r.get("status") == STATUS_OK:
                pairs[str(r.get("pair_id"))][str(r.get(method_column))] = r
        methods = sorted({m for p in pairs.values() for m in p if m != reference})
        for metric in metrics:
            for method in methods:
                ratios = []
                for p in pairs.values():
                    if method in p and reference in p:
                        num, den = p[method].get(metric), p[reference].get(metric)
                        if (
                            num is not None
                            and den is not None
                            and math.isfinite(num)
                            and math.isfinite(den)
                            and den > 0
                        ):
                            ratios.append(float(num) / float(den))
                q = quantiles(ratios)
                out.append(
                    RatioResult(
                        metric,
                        method,
                        reference,
                        key,
                        len(ratios),
                        q["median"],
                        median_interval(ratios, alpha),
                        q["worst"],
                    )
                )
    return out


# --- The tails of a group and its failures (controller studies, heli-sil tune) -------------------------------

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 26  # fixed: the same rows give the same intervals
DEFAULT_CVAR_FRACTION = 0.1


def _type7(sorted_rows: np.ndarray, q: float) -> np.ndarray:
    """The q-quantile of each row of an ascending (rows, n) array, linear between order statistics (type 7,
    as :func:`quantiles`), where +inf (a run that did not finish) stays +inf instead of becoming NaN."""
    n = sorted_rows.shape[1]
    h = (n - 1) * q
    lo, hi = int(math.floor(h)), int(math.ceil(h))
    frac = h - lo
    a, b = sorted_rows[:, lo], sorted_rows[:, hi]
    with np.errstate(invalid="ignore"):
        out = a + frac * (b - a)
    return np.where(np.isinf(b) & (frac > 0.0), np.inf, np.where(frac == 0.0, a, out))


def cvar_count(n: int, fraction: float) -> int:
    """How many of n values the worst ``fraction`` is: ⌈fraction · n⌉ (at least 1)."""
    return max(1, int(math.ceil(fraction * n - 1e-9)))


def _cvar_rows(sorted_rows: np.ndarray, fraction: float) -> np.ndarray:
    k = cvar_count(sorted_rows.shape[1], fraction)
    return sorted_rows[:, -k:].mean(axis=1)


def cvar(values: Sequence[float], fraction: float = DEFAULT_CVAR_FRACTION) -> float:
    """CVaR of the worst ``fraction``: the mean of the ⌈fraction · n⌉ largest values (every value here is an
    error or a cost, larger is worse); +inf when one of them is; NaN for no values."""
    a = np.sort(np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float))
    return float(_cvar_rows(a[None, :], fraction)[0]) if a.size else math.nan


def tail_statistics(
    values: Sequence[float],
    failures: int,
    *,
    cvar_fraction: float = DEFAULT_CVAR_FRACTION,
    alpha: float = DEFAULT_ALPHA,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> dict[str, Any]:
    """Median, P95 and CVaR of the worst ``cvar_fraction`` of ``values`` (one per run; +inf for a run that did
    not finish, so that the tail sees it), each with a (1 − α) percentile-bootstrap interval (``resamples``
    resamples of the runs, seeded), and the failure rate ``failures`` / n with its Clopper–Pearson interval."""
    a = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    n = int(a.size)
    nan = math.nan
    if n == 0:
        empty = {"value": nan, "ci95": [nan, nan]}
        return {"n": 0, "median": empty, "p95": empty, "cvar": empty, "failure_rate": empty, "failures": failures}
    rng = np.random.default_rng(seed)
    boot = np.sort(a[rng.integers(0, n, size=(resamples, n))], axis=1)
    whole = np.sort(a)[None, :]
    out: dict[str, Any] = {"n": n, "failures": failures, "cvar_fraction": cvar_fraction}
    for name, stat in (
        ("median", lambda rows: _type7(rows, 0.5)),
        ("p95", lambda rows: _type7(rows, 0.95)),
        ("cvar", lambda rows: _cvar_rows(rows, cvar_fraction)),
    ):
        dist = np.sort(stat(boot))[None, :]
        lo, hi = _type7(dist, alpha / 2.0)[0], _type7(dist, 1.0 - alpha / 2.0)[0]
        out[name] = {"value": float(stat(whole)[0]), "ci95": [float(lo), float(hi)]}
    out["failure_rate"] = {"value": failures / n, "ci95": list(clopper_pearson(failures, n, alpha))}
    return out
