"""The report section of a sweep file and what it resolves to: ``report: {group_by, curve, compare, metrics,
kind, pairwise, method, tails, ratio}`` validated with the sweep file (:func:`parse_report`, called by
:func:`heli_sweep.spec.parse_sweep`, every mistake one line naming the field), and the settings a report
uses on a directory's rows (:func:`analysis_settings`: the section of its stored ``sweep.yaml`` or the
defaults); the metrics reported and their labels.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from heli_sim.scenario import mapping_field
from heli_sweep.table import column

REPORT_KINDS = ("study", "compare")  # heli_sweep.report | heli_sweep.compare_study (heli_analysis.compare)


@dataclass(frozen=True)
class RatioSpec:
    """``report.ratio``: every method's metrics as a ratio to a reference method's on the same seed."""

    reference: str
    metrics: tuple[str, ...]
    baseline: str | None = None  # a second method every ratio is also taken against
    against: tuple[str, ...] = ()  # axes of the ratio figure (choice labels that read as numbers)
    target_reference: float | None = None  # the median ratio a method should stay within
    target_baseline: float | None = None


@dataclass(frozen=True)
class TailsSpec:
    """``report.tails``: per group, the median, P95, CVaR of the worst ``cvar_fraction`` and the failure rate
    of ``metrics``, each with a 95 % interval (:func:`heli_sweep.stats.tail_statistics`). A run fails when it
    did not finish, or it diverged (max |e| from the window start above ``diverged_rad`` on either axis), or it
    saturated (the PWM at a limit in more than ``saturated_fraction`` of its samples on either axis)
    (docs/decisions.md#tails-and-failures)."""

    metrics: tuple[str, ...] = ("iae_theta_window", "iae_psi_window")
    cvar_fraction: float = 0.1
    diverged_rad: float = 1.0
    saturated_fraction: float = 0.5


@dataclass(frozen=True)
class ReportSpec:
    """The ``report`` section of a sweep file, validated."""

    group_by: tuple[str, ...] | None = None
    curve: str | None = None
    compare_a: str | None = None
    compare_b: str | None = None
    metrics: tuple[str, ...] | None = None
    kind: str = "study"
    pairwise: tuple[str, ...] | None = None  # methods compared pair by pair on the same seed (report)
    ratio: RatioSpec | None = None
    method: str | None = None  # the column that names a method (default 'method'; e.g. a choice axis' label)
    tails: TailsSpec | None = None


def parse_report(value: Any, where: str, fail: Callable[[str, str], Exception]) -> ReportSpec:
    """The ``report`` section of a sweep file (``where``); a mistake raises ``fail(where, message)``."""
    known = ("group_by", "curve", "compare", "metrics", "kind", "pairwise", "ratio", "method", "tails")
    data = mapping_field(value, where, "report", fail, known)
    kind = data.get("kind", REPORT_KINDS[0])
    if kind not in REPORT_KINDS:
        raise fail(where, f"field 'report.kind' must be one of {list(REPORT_KINDS)}, got {kind!r}")

    def names(key: str) -> tuple[str, ...] | None:
        if key not in data:
            return None
        v = data[key]
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise fail(where, f"field 'report.{key}' must be a list of names, got {v!r}")
        return tuple(v)

    curve = data.get("curve")
    if curve is not None and not isinstance(curve, str):
        raise fail(where, f"field 'report.curve' must be a column name, got {curve!r}")
    compare = mapping_field(data.get("compare"), where, "report.compare", fail)
    bad = sorted(set(compare) - {"a", "b"})
    if bad or (compare and not all(isinstance(compare.get(k), str) for k in ("a", "b"))):
        raise fail(
            where,
            "field 'report.compare' must be {a: METHOD, b: METHOD} (methods: estimator names, or "
            "'integral_reconstructor' for the comparison scheme)",
        )
    ratio = _ratio(data.get("ratio"), where, fail) if data.get("ratio") is not None else None
    method = data.get("method")
    if method is not None and not isinstance(method, str):
        raise fail(where, f"field 'report.method' must be a column name (e.g. a choice axis), got {method!r}")
    tails = _tails(data["tails"], where, fail) if data.get("tails") is not None else None
    return ReportSpec(
        names("group_by"),
        curve,
        compare.get("a"),
        compare.get("b"),
        names("metrics"),
        kind,
        names("pairwise"),
        ratio,
        method,
        tails,
    )


def _tails(value: Any, where: str, fail: Callable[[str, str], Exception]) -> TailsSpec:
    """``report.tails: {metrics: [...], cvar_fraction: F, diverged_rad: E, saturated_fraction: S}`` (or
    ``true``: the defaults)."""
    if value is True:
        return TailsSpec()
    known = ("metrics", "cvar_fraction", "diverged_rad", "saturated_fraction")
    data = mapping_field(value, where, "report.tails", fail, known)
    default = TailsSpec()
    metrics = data.get("metrics", list(default.metrics))
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise fail(where, f"field 'report.tails.metrics' must be a non-empty list of metric names, got {metrics!r}")
    values = {}
    for key, low, high in (
        ("cvar_fraction", 0.0, 1.0),
        ("diverged_rad", 0.0, math.inf),
        ("saturated_fraction", 0.0, 1.0),
    ):
        v = data.get(key, getattr(default, key))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (low < v <= high):
            raise fail(where, f"field 'report.tails.{key}' must be a number in ({low:g}, {high:g}], got {v!r}")
        values[key] = float(v)
    return TailsSpec(tuple(metrics), **values)


def _ratio(value: Any, where: str, fail: Callable[[str, str], Exception]) -> RatioSpec:
    """``report.ratio: {reference: METHOD, metrics: [...], baseline: METHOD, against: [AXIS...],
    target: {reference: R, baseline: R}}``."""
    known = ("reference", "metrics", "baseline", "against", "target")
    data = mapping_field(value, where, "report.ratio", fail, known)
    for key in ("reference", "baseline"):
        if key in data and not isinstance(data[key], str):
            raise fail(where, f"field 'report.ratio.{key}' must be a method label, got {data[key]!r}")
    if not isinstance(data.get("reference"), str):
        raise fail(where, "field 'report.ratio.reference' is required (a method label, e.g. truth)")
    lists = {}
    for key in ("metrics", "against"):
        v = data.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise fail(where, f"field 'report.ratio.{key}' must be a list of names, got {v!r}")
        lists[key] = tuple(v)
    if not lists["metrics"]:
        raise fail(where, "field 'report.ratio.metrics' must name at least one metric")
    target = mapping_field(data.get("target"), where, "report.ratio.target", fail)
    bad = sorted(set(target) - {"reference", "baseline"})
    if bad or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in target.values()
    ):
        raise fail(where, "field 'report.ratio.target' must be {reference: RATIO, baseline: RATIO}, ratios > 0")
    return RatioSpec(
        data["reference"],
        lists["metrics"],
        data.get("baseline"),
        lists["against"],
        None if target.get("reference") is None else float(target["reference"]),
        None if target.get("baseline") is None else float(target["baseline"]),
    )


DEFAULT_METRICS = (
    "iae_theta_window",
    "iae_psi_window",
    "mse_theta_window",
    "mse_psi_window",
    "vel_rmse_theta",
    "vel_rmse_psi",
)

COMPARE_METRICS = ("iae_theta_window", "iae_psi_window", "mse_theta_window", "mse_psi_window")

ALL_METRICS = "all four"

METRIC_LABELS = {
    "iae_theta_window": "IAE θ from 45 s [rad·s]",
    "iae_psi_window": "IAE ψ from 45 s [rad·s]",
    "mse_theta_window": "MSE θ from 45 s [rad²]",
    "mse_psi_window": "MSE ψ from 45 s [rad²]",
    "vel_rmse_theta": "velocity RMSE θ̇ [rad/s]",
    "vel_rmse_psi": "velocity RMSE ψ̇ [rad/s]",
    "iae_theta_whole": "IAE θ whole run [rad·s]",
    "iae_psi_whole": "IAE ψ whole run [rad·s]",
    "mse_theta_whole": "MSE θ whole run [rad²]",
    "mse_psi_whole": "MSE ψ whole run [rad²]",
}

VELOCITY_METRICS = ("vel_rmse_theta", "vel_rmse_psi")
VELOCITY_AGAINST = "velocity_against"  # a row's (and the numbers') key: what its velocity errors are against


def velocity_against(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """What the successful runs' velocity errors are against when some had no plant truth (a graph run's bag
    without /heli/plant_truth: ``vs offline reference (RTS)``), with ``vs truth`` for the others; [] when every
    run had truth (docs/decisions.md#bags-without-truth)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    labels = [str(r.get(VELOCITY_AGAINST) or "vs truth") for r in ok]
    return sorted(set(labels)) if any(r.get(VELOCITY_AGAINST) for r in ok) else []


def metric_labels(numbers: Mapping[str, Any]) -> dict[str, str]:
    """:data:`METRIC_LABELS`, the velocity RMSEs' naming what they are against when the report's numbers say
    (``numbers["velocity_against"]``)."""
    against = numbers.get(VELOCITY_AGAINST) or []
    if not against:
        return dict(METRIC_LABELS)
    return METRIC_LABELS | {m: f"{METRIC_LABELS[m]} {' / '.join(against)}" for m in VELOCITY_METRICS}


DEFAULT_A, DEFAULT_B = "cnn", "integral_reconstructor"

CONDITION_COLUMNS = ("case", "sensors", "actuators")


def _varying(rows: Sequence[Mapping[str, Any]], column: str) -> bool:
    return len({str(r.get(column)) for r in rows}) > 1


def analysis_settings(rows: Sequence[Mapping[str, Any]], doc: Mapping[str, Any]) -> dict[str, Any]:
    """What to group by, which curve, which comparison, which metrics (the sweep's ``report`` or defaults)."""
    rep = dict(doc.get("report") or {})
    curve = rep.get("curve")
    if curve is None and rows and "axis.friction_scale" in rows[0]:
        curve = "friction_scale"
    curve_col = column(curve, rows) if curve else None
    if rep.get("group_by"):
        group_by = [column(g, rows) for g in rep["group_by"]]
    else:
        group_by = ["method"] + [c for c in CONDITION_COLUMNS if _varying(rows, c)]
    compare = dict(rep.get("compare") or {})
    methods = {r.get("method") for r in rows}
    a, b = compare.get("a", DEFAULT_A), compare.get("b", DEFAULT_B)
    metrics = list(rep.get("metrics") or DEFAULT_METRICS)
    method_col = column(rep["method"], rows) if rep.get("method") else "method"
    named = {r.get(method_col) for r in rows}
    tails = rep.get("tails")
    return {
        "group_by": group_by,
        "curve": curve_col,
        "compare": (a, b) if a in methods and b in methods else None,
        "metrics": metrics,
        "pairwise": [m for m in rep.get("pairwise") or () if m in named],
        "method_column": method_col,
        "ratio": dict(rep["ratio"]) if rep.get("ratio") else None,
        "tails": vars(TailsSpec()) if tails is True else (vars(TailsSpec()) | dict(tails) if tails else None),
    }


def group_name(group: Mapping[str, Any]) -> str:
    """A group as the report names it (``cnn, case=2``)."""
    return ", ".join(f"{k}={v}" if k != "method" else str(v) for k, v in group.items())
