"""Every number of a sweep's report, from the rows of its directory (:func:`analyse`): per group the
statistics of each metric, the paired comparison of two methods, the pairwise comparison of a list of methods
(:func:`pairwise_comparisons`), the tails and failures of each group (:func:`analyse_tails`), the robustness
curves, and the ratios to a reference method (:func:`analyse_ratios`). What ``summary.json`` holds; the
Markdown and the figures only show it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from heli_common.execution import STATUS_OK
from heli_sweep import stats
from heli_sweep.report_settings import ALL_METRICS, COMPARE_METRICS
from heli_sweep.table import column, label


def _pair_constant(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[str]:
    """The columns that are equal within every pair (usable to split a paired comparison)."""
    by_pair: dict[str, set[str]] = {}
    keep = []
    for c in columns:
        by_pair.clear()
        for r in rows:
            by_pair.setdefault(str(r.get("pair_id")), set()).add(str(r.get(c)))
        if all(len(v) == 1 for v in by_pair.values()):
            keep.append(c)
    return keep


def analyse(rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any]) -> dict[str, Any]:
    """Every number of the report."""
    group_by, metrics = settings["group_by"], settings["metrics"]
    out: dict[str, Any] = {"group_by": [label(g) for g in group_by], "metrics": metrics, "groups": []}
    for g in stats.summarize(rows, group_by, metrics):
        out["groups"].append(
            {
                "group": dict(zip([label(c) for c in group_by], g.key, strict=True)),
                "n": g.n,
                "failed": g.failed,
                "metrics": g.metrics,
            }
        )
    if settings["compare"]:
        a, b = settings["compare"]
        split = _pair_constant(
            [r for r in rows if r.get("method") in (a, b)],
            [c for c in group_by if c not in ("method", "scheme", "estimator")],
        )
        out["comparison"] = _pair_entries(rows, a, b, split)
    if len(settings.get("pairwise") or ()) >= 2:
        out["pairwise"] = pairwise_comparisons(
            rows, settings["pairwise"], group_by, settings.get("method_column", "method")
        )
    if settings.get("tails"):
        out["tails"] = analyse_tails(rows, group_by, settings["tails"])
    if settings["curve"]:
        curve_by = [c for c in group_by if c != settings["curve"]]
        curves = {}
        for m in metrics:
            data = stats.curve(rows, settings["curve"], m, by=curve_by)
            curves[m] = [
                {"group": dict(zip([label(c) for c in curve_by], key, strict=True)), "points": [vars(p) for p in pts]}
                for key, pts in data.items()
            ]
        out["curve"] = {"x": label(settings["curve"]), "by": [label(c) for c in curve_by], "metrics": curves}
    if settings.get("ratio"):
        out["ratio"] = analyse_ratios(rows, settings, out["groups"])
    return out


def pairwise_comparisons(
    rows: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    group_by: Sequence[str],
    method_column: str = "method",
) -> list[dict[str, Any]]:
    """Every pair (A, B) of ``methods`` (A listed first; the values of ``method_column``): P(A beats B on the
    same seed) per metric and on all four at once, per condition (the group-by columns constant within a pair)
    and pooled."""
    chosen = [r for r in rows if r.get(method_column) in methods]
    split = _pair_constant(chosen, [c for c in group_by if c not in ("method", "scheme", "estimator", method_column)])
    return [
        entry
        for i, a in enumerate(methods)
        for b in methods[i + 1 :]
        for entry in _pair_entries(chosen, a, b, split, method_column)
    ]


def _pair_entries(
    rows: Sequence[Mapping[str, Any]], a: str, b: str, split: list[str], method_column: str = "method"
) -> list[dict[str, Any]]:
    """P(A beats B on the same seed) per metric and on all four at once, per condition (``split``: the columns
    constant within a pair; none: pooled only) and pooled, as the report's JSON entries."""
    entries = []
    for by in ([split] if split else []) + [[]]:
        for res in stats.paired_comparison(
            rows, a, b, COMPARE_METRICS, by=by, method_column=method_column, all_metrics=ALL_METRICS
        ):
            entries.append(
                {
                    "a": a,
                    "b": b,
                    "metric": res.metric,
                    "group": dict(zip([label(c) for c in by], res.key, strict=True)) or "pooled",
                    "wins": res.wins,
                    "pairs": res.pairs,
                    "incomplete": res.incomplete,
                    "probability": res.probability,
                    "ci95": list(res.interval),
                }
            )
    return entries


def failure_kind(row: Mapping[str, Any], tails: Mapping[str, Any]) -> str:
    """Why a run failed (docs/decisions.md#tails-and-failures): ``stopped`` (it did not finish), ``diverged``
    (max |e| from the window start above ``diverged_rad`` on either axis), ``saturated`` (the PWM at a limit in
    more than ``saturated_fraction`` of its samples on either axis); ``""`` when it did not."""
    if row.get("status") != STATUS_OK:
        return "stopped"

    def above(name: str, limit: float) -> bool:
        value = row.get(name)
        return value is None or not math.isfinite(value) or value > limit

    if any(above(f"maxabs_e_{axis}_window", tails["diverged_rad"]) for axis in ("theta", "psi")):
        return "diverged"
    if any(above(f"u_{axis}_sat_fraction", tails["saturated_fraction"]) for axis in ("theta", "psi")):
        return "saturated"
    return ""


def analyse_tails(
    rows: Sequence[Mapping[str, Any]], group_by: Sequence[str], tails: Mapping[str, Any]
) -> dict[str, Any]:
    """``report.tails``: per group and metric, median, P95 and CVaR of the worst ``cvar_fraction`` over every
    run of the group (a run that did not finish counts as +∞) with percentile-bootstrap 95 % intervals, and the
    failure rate (:func:`failure_kind`) with its Clopper–Pearson interval."""
    groups = []
    for key, members in stats.group_rows(rows, group_by).items():
        kinds = [failure_kind(r, tails) for r in members]
        entry: dict[str, Any] = {
            "group": dict(zip([label(c) for c in group_by], key, strict=True)),
            "n": len(members),
            "failures": {k: kinds.count(k) for k in ("stopped", "diverged", "saturated")},
            "metrics": {},
        }
        for m in tails["metrics"]:
            values = [
                float(r[m]) if r.get("status") == STATUS_OK and r.get(m) is not None else math.inf for r in members
            ]
            entry["metrics"][m] = stats.tail_statistics(
                values, sum(1 for k in kinds if k), cvar_fraction=float(tails["cvar_fraction"])
            )
        groups.append(entry)
    return {
        "metrics": list(tails["metrics"]),
        "cvar_fraction": float(tails["cvar_fraction"]),
        "diverged_rad": float(tails["diverged_rad"]),
        "saturated_fraction": float(tails["saturated_fraction"]),
        "resamples": stats.BOOTSTRAP_RESAMPLES,
        "seed": stats.BOOTSTRAP_SEED,
        "groups": groups,
    }


def analyse_ratios(
    rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any], groups: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """``report.ratio``: per condition (``group_by`` without the method) and method, every ratio metric over
    the reference's and the baseline's on the same pair, the velocity RMSE medians, and the targets."""
    spec = settings["ratio"]
    method_col = column("method", rows)
    by = [c for c in settings["group_by"] if c != method_col]
    reference, baseline = spec["reference"], spec.get("baseline")
    metrics = list(spec["metrics"])
    target = dict(spec.get("target") or {})
    vel = {
        (
            tuple(str(v) for k, v in g["group"].items() if k != label(method_col)),
            str(g["group"][label(method_col)]),
        ): {m: g["metrics"][m]["median"] for m in ("vel_rmse_theta", "vel_rmse_psi") if m in g["metrics"]}
        for g in groups
        if label(method_col) in g["group"]
    }
    to_ref = stats.paired_ratios(rows, reference, metrics, by=by, method_column=method_col)
    to_base = (
        {
            (r.key, r.method, r.metric): r
            for r in stats.paired_ratios(rows, baseline, metrics, by=by, method_column=method_col)
        }
        if baseline
        else {}
    )
    cells: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in to_ref:
        cell = cells.setdefault(
            (r.key, r.method),
            {
                "condition": dict(zip([label(c) for c in by], [str(k) for k in r.key], strict=True)),
                "method": r.method,
                "to_reference": {},
                "to_baseline": {},
                "velocity_rmse": vel.get((tuple(str(k) for k in r.key), r.method), {}),
            },
        )
        cell["to_reference"][r.metric] = {
            "pairs": r.pairs,
            "median": r.median,
            "ci95": list(r.interval),
            "worst": r.worst,
        }
        b = to_base.get((r.key, r.method, r.metric))
        if b is not None:
            cell["to_baseline"][r.metric] = {"pairs": b.pairs, "median": b.median, "ci95": list(b.interval)}
    for cell in cells.values():
        ok_ref = (
            all(v["median"] <= target["reference"] for v in cell["to_reference"].values())
            if "reference" in target
            else None
        )
        ok_base = (
            all(v["median"] <= target["baseline"] for v in cell["to_baseline"].values())
            if "baseline" in target and cell["to_baseline"]
            else None
        )
        cell["target_met"] = {"reference": ok_ref, "baseline": ok_base}
    return {
        "reference": reference,
        "baseline": baseline,
        "metrics": metrics,
        "by": [label(c) for c in by],
        "against": list(spec.get("against") or []),
        "target": target,
        "cells": list(cells.values()),
    }
