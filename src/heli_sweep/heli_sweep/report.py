"""``python -m heli_sweep report DIR`` (also ``sweep-report``): the study report of a sweep directory.

Writes ``DIR/report/report.md`` with PNG figures beside it and ``DIR/report/summary.json`` (every number):

* the runs: planned, finished, failed (with their errors), backends, compute time;
* per group (method × condition; ``report.group_by`` of the sweep file): median, P5–P95 and worst case of
  the IAE and MSE from the window start (45 s) of both axes and of the velocity-estimate RMSE;
* the paired comparison (``report.compare``, default CNN vs the integral-reconstructor scheme): the
  probability that A has the smaller metric than B on the same scenario and seed, with its Clopper–Pearson
  95 % interval, per condition and pooled;
* the pairwise comparison (``report.pairwise``: a list of methods, e.g. controllers): for every pair (A, B)
  of the list, P(A beats B on the same scenario and seed) on each metric and on all four at once, with its
  Clopper–Pearson 95 % interval, per condition and pooled (:func:`pairwise_comparisons`);
* box plots per group, and the robustness-degradation curve (median and P5–P95 of each metric against
  ``report.curve``, default the friction scale);
* with ``report.ratio``: per condition and method, each metric as a ratio to the reference method's (e.g. the
  truth oracle) on the same seed — median with a distribution-free 95 % interval, worst — and to a baseline
  method's, whether the targets hold, a headline table (:func:`ratio_headline`) and a figure of the median
  ratio against the ``against`` axes.

Only the runs of the directory's current plan (``plan.jsonl``) are reported.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from heli_common.command_line import parse_args, prog
from heli_sweep import stats
from heli_sweep.table import ResultsTable

REPORT_DIR = "report"
REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.json"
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
DEFAULT_A, DEFAULT_B = "cnn", "integral_reconstructor"
CONDITION_COLUMNS = ("case", "sensors", "actuators")
MAX_ERRORS_LISTED = 20


def _column(name: str, rows: Sequence[Mapping[str, Any]]) -> str:
    """A report name as a table column: an axis (``axis.<name>``) or a derived column."""
    if rows and f"axis.{name}" in rows[0]:
        return f"axis.{name}"
    return name


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "—"
        return f"{value:.3g}" if abs(value) >= 1e-3 or value == 0.0 else f"{value:.2e}"
    return str(value)


def _label(column: str) -> str:
    return column.removeprefix("axis.")


def _varying(rows: Sequence[Mapping[str, Any]], column: str) -> bool:
    return len({str(r.get(column)) for r in rows}) > 1


def load_rows(directory: Path) -> tuple[list[dict[str, Any]], dict[str, Any], int]:
    """The rows of the directory's current plan, the resolved sweep document, the number of planned runs."""
    from heli_sweep.runner import PLAN_FILE, SWEEP_FILE, read_plan

    plan = read_plan(directory)
    if not plan:
        raise FileNotFoundError(f"{directory}: no {PLAN_FILE} (not a sweep directory)")
    ids = {p["run_id"] for p in plan}
    rows = [r for r in ResultsTable(directory).rows() if r["run_id"] in ids]
    doc = (
        yaml.safe_load((directory / SWEEP_FILE).read_text(encoding="utf-8"))
        if (directory / SWEEP_FILE).is_file()
        else {}
    )
    return rows, doc or {}, len(plan)


def analysis_settings(rows: Sequence[Mapping[str, Any]], doc: Mapping[str, Any]) -> dict[str, Any]:
    """What to group by, which curve, which comparison, which metrics (the sweep's ``report`` or defaults)."""
    rep = dict(doc.get("report") or {})
    curve = rep.get("curve")
    if curve is None and rows and "axis.friction_scale" in rows[0]:
        curve = "friction_scale"
    curve_col = _column(curve, rows) if curve else None
    if rep.get("group_by"):
        group_by = [_column(g, rows) for g in rep["group_by"]]
    else:
        group_by = ["method"] + [c for c in CONDITION_COLUMNS if _varying(rows, c)]
    compare = dict(rep.get("compare") or {})
    methods = {r.get("method") for r in rows}
    a, b = compare.get("a", DEFAULT_A), compare.get("b", DEFAULT_B)
    metrics = list(rep.get("metrics") or DEFAULT_METRICS)
    return {
        "group_by": group_by,
        "curve": curve_col,
        "compare": (a, b) if a in methods and b in methods else None,
        "metrics": metrics,
        "pairwise": [m for m in rep.get("pairwise") or () if m in methods],
        "ratio": dict(rep["ratio"]) if rep.get("ratio") else None,
    }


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
    out: dict[str, Any] = {"group_by": [_label(g) for g in group_by], "metrics": metrics, "groups": []}
    for g in stats.summarize(rows, group_by, metrics):
        out["groups"].append(
            {
                "group": dict(zip([_label(c) for c in group_by], g.key, strict=True)),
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
        out["pairwise"] = pairwise_comparisons(rows, settings["pairwise"], group_by)
    if settings["curve"]:
        curve_by = [c for c in group_by if c != settings["curve"]]
        curves = {}
        for m in metrics:
            data = stats.curve(rows, settings["curve"], m, by=curve_by)
            curves[m] = [
                {"group": dict(zip([_label(c) for c in curve_by], key, strict=True)), "points": [vars(p) for p in pts]}
                for key, pts in data.items()
            ]
        out["curve"] = {"x": _label(settings["curve"]), "by": [_label(c) for c in curve_by], "metrics": curves}
    if settings.get("ratio"):
        out["ratio"] = analyse_ratios(rows, settings, out["groups"])
    return out


def pairwise_comparisons(
    rows: Sequence[Mapping[str, Any]], methods: Sequence[str], group_by: Sequence[str]
) -> list[dict[str, Any]]:
    """Every pair (A, B) of ``methods`` (A listed first): P(A beats B on the same seed) per metric and on all
    four at once, per condition (the group-by columns constant within a pair) and pooled."""
    chosen = [r for r in rows if r.get("method") in methods]
    split = _pair_constant(chosen, [c for c in group_by if c not in ("method", "scheme", "estimator")])
    return [
        entry for i, a in enumerate(methods) for b in methods[i + 1 :] for entry in _pair_entries(chosen, a, b, split)
    ]


def _pair_entries(rows: Sequence[Mapping[str, Any]], a: str, b: str, split: list[str]) -> list[dict[str, Any]]:
    """P(A beats B on the same seed) per metric and on all four at once, per condition (``split``: the columns
    constant within a pair; none: pooled only) and pooled, as the report's JSON entries."""
    entries = []
    for by in ([split] if split else []) + [[]]:
        for res in stats.paired_comparison(rows, a, b, COMPARE_METRICS, by=by, all_metrics=ALL_METRICS):
            entries.append(
                {
                    "a": a,
                    "b": b,
                    "metric": res.metric,
                    "group": dict(zip([_label(c) for c in by], res.key, strict=True)) or "pooled",
                    "wins": res.wins,
                    "pairs": res.pairs,
                    "incomplete": res.incomplete,
                    "probability": res.probability,
                    "ci95": list(res.interval),
                }
            )
    return entries


def _pairwise_markdown(entries: Sequence[Mapping[str, Any]]) -> list[str]:
    metrics = list(dict.fromkeys(e["metric"] for e in entries))
    lines = [
        "## Pairwise comparison: P(A beats B on the same seed)",
        "",
        "Per pair of methods and condition: wins / pairs and P with its Clopper–Pearson 95 % interval; 'beats':",
        f"strictly smaller metric from the window start ('{ALL_METRICS}': on all four at once).",
        "",
        "| condition | A | B | " + " | ".join(METRIC_LABELS.get(m, m) for m in metrics) + " |",
        "|" + "---|" * (3 + len(metrics)),
    ]
    cells: dict[tuple[str, str, str], dict[str, str]] = {}
    for e in entries:
        group = e["group"] if isinstance(e["group"], str) else _group_name(e["group"])
        lo, hi = e["ci95"]
        cells.setdefault((group, e["a"], e["b"]), {})[e["metric"]] = (
            f"{e['wins']}/{e['pairs']} P={_fmt(e['probability'])} [{_fmt(lo)}, {_fmt(hi)}]"
        )
    for (group, a, b), by_metric in cells.items():
        lines.append(f"| {group} | {a} | {b} | " + " | ".join(by_metric.get(m, "—") for m in metrics) + " |")
    return [*lines, ""]


def analyse_ratios(
    rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any], groups: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """``report.ratio``: per condition (``group_by`` without the method) and method, every ratio metric over
    the reference's and the baseline's on the same pair, the velocity RMSE medians, and the targets."""
    spec = settings["ratio"]
    method_col = _column("method", rows)
    by = [c for c in settings["group_by"] if c != method_col]
    reference, baseline = spec["reference"], spec.get("baseline")
    metrics = list(spec["metrics"])
    target = dict(spec.get("target") or {})
    vel = {
        (
            tuple(str(v) for k, v in g["group"].items() if k != _label(method_col)),
            str(g["group"][_label(method_col)]),
        ): {m: g["metrics"][m]["median"] for m in ("vel_rmse_theta", "vel_rmse_psi") if m in g["metrics"]}
        for g in groups
        if _label(method_col) in g["group"]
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
                "condition": dict(zip([_label(c) for c in by], [str(k) for k in r.key], strict=True)),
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
        "by": [_label(c) for c in by],
        "against": list(spec.get("against") or []),
        "target": target,
        "cells": list(cells.values()),
    }


RATIO_SYMBOLS = {"iae_theta_window": "θ", "iae_psi_window": "ψ", "mse_theta_window": "θ MSE", "mse_psi_window": "ψ MSE"}


def ratio_headline(ratio: Mapping[str, Any]) -> str:
    """The headline table of a ratio analysis, one row per method (the reference's row left out): over all
    conditions, the worst (largest) median ratio to the reference and to the baseline per metric, the number
    of conditions meeting both targets, and the range of the median velocity RMSE. Deterministic in its
    input (the README block is this text, regenerated by ``python -m heli_sweep.readme``)."""
    metrics = ratio["metrics"]
    target = ratio.get("target") or {}
    by_method: dict[str, list[Mapping[str, Any]]] = {}
    for cell in ratio["cells"]:
        by_method.setdefault(cell["method"], []).append(cell)
    sym = [RATIO_SYMBOLS.get(m, m) for m in metrics]
    ref, base = ratio["reference"], ratio.get("baseline")
    head = [f"worst median ÷ {ref} ({' / '.join(sym)})"]
    if base:
        head.append(f"worst median ÷ {base} ({' / '.join(sym)})")
    head.append("median ÷ " + ref + " 95 % interval, worst cell")
    if target:
        head.append(
            "conditions meeting "
            + " and ".join(f"≤ {v:g} × {ref if k == 'reference' else base}" for k, v in _ordered(target))
        )
    head.append("velocity RMSE θ̇ / ψ̇ [rad/s] (range of medians)")
    lines = ["| method | " + " | ".join(head) + " |", "|" + "---|" * (len(head) + 1)]

    def worst(cells: Sequence[Mapping[str, Any]], kind: str, metric: str) -> Mapping[str, Any] | None:
        have = [c[kind][metric] for c in cells if metric in c[kind] and math.isfinite(c[kind][metric]["median"])]
        return max(have, key=lambda v: v["median"]) if have else None

    for method in sorted(by_method):
        cells = by_method[method]
        row = [method]
        w_ref = [worst(cells, "to_reference", m) for m in metrics]
        row.append(" / ".join(_fmt3(w["median"] if w else None) for w in w_ref))
        if base:
            row.append(
                " / ".join(_fmt3(w["median"] if w else None) for w in (worst(cells, "to_baseline", m) for m in metrics))
            )
        row.append(" ; ".join(f"[{_fmt3(w['ci95'][0])}, {_fmt3(w['ci95'][1])}]" if w else "—" for w in w_ref))
        if target:
            met = sum(1 for c in cells if all(v is not False for v in c["target_met"].values()))
            row.append(f"{met} / {len(cells)}")
        vel = []
        for m in ("vel_rmse_theta", "vel_rmse_psi"):
            vals = [
                c["velocity_rmse"][m] for c in cells if m in c["velocity_rmse"] and math.isfinite(c["velocity_rmse"][m])
            ]
            vel.append(f"{_fmt3(min(vals))}–{_fmt3(max(vals))}" if vals else "—")
        row.append(" / ".join(vel))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _ordered(target: Mapping[str, float]) -> list[tuple[str, float]]:
    """The targets in a fixed order (reference, then baseline), whatever the order of the mapping (a JSON
    file written with sorted keys)."""
    return [(k, float(target[k])) for k in ("reference", "baseline") if k in target]


def _natural(label: Any) -> tuple[float, str]:
    """A sort key that puts numeric labels in numeric order ('3000' before '12000')."""
    try:
        return (float(label), "")
    except (TypeError, ValueError):
        return (math.inf, str(label))


def _fmt3(value: float | None) -> str:
    """Three significant digits, fixed notation for the ratios and RMSEs of the headline table."""
    if value is None or not math.isfinite(value):
        return "—"
    return f"{value:.3g}"


def _ratio_markdown(ratio: Mapping[str, Any]) -> list[str]:
    metrics = ratio["metrics"]
    ref, base = ratio["reference"], ratio.get("baseline")
    target = ratio.get("target") or {}
    lines = [
        f"## Ratio to `{ref}` on the same seed",
        "",
        f"Per condition ({', '.join(ratio['by'])}) and method: each metric divided by `{ref}`'s on the same scenario "
        "and seed (a pair), median over the pairs with a distribution-free 95 % interval of the median (order "
        "statistics of Binomial(n, ½)), and the median ratio to "
        + (f"`{base}`" if base else "—")
        + "; velocity RMSE: the median over the runs."
        + (
            " Target: median ratio ≤ "
            + " and ≤ ".join(f"{v:g} × {ref if k == 'reference' else base}" for k, v in _ordered(target))
            + " on every metric."
            if target
            else ""
        ),
        "",
        "Headline (over all conditions):",
        "",
        ratio_headline(ratio),
        "",
    ]
    head = ["condition", "method"]
    head += [f"{RATIO_SYMBOLS.get(m, m)} ÷ {ref} median [95 %]" for m in metrics]
    if base:
        head += [f"{RATIO_SYMBOLS.get(m, m)} ÷ {base}" for m in metrics]
    head += ["vel. RMSE θ̇ / ψ̇", "target"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cell in sorted(ratio["cells"], key=lambda c: (tuple(map(_natural, c["condition"].values())), c["method"])):
        row = [", ".join(f"{k}={v}" for k, v in cell["condition"].items()), cell["method"]]
        for m in metrics:
            v = cell["to_reference"].get(m)
            row.append(f"{_fmt3(v['median'])} [{_fmt3(v['ci95'][0])}, {_fmt3(v['ci95'][1])}]" if v else "—")
        if base:
            row += [_fmt3(cell["to_baseline"][m]["median"]) if m in cell["to_baseline"] else "—" for m in metrics]
        vr = cell["velocity_rmse"]
        row.append(f"{_fmt3(vr.get('vel_rmse_theta'))} / {_fmt3(vr.get('vel_rmse_psi'))}")
        met = [v for v in cell["target_met"].values() if v is not None]
        row.append("—" if not met else ("yes" if all(met) else "no"))
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    return lines


def _ratio_figure(ratio: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], out_dir: Path) -> Path | None:
    """Median ratio to the reference (all pairs at each value, other axes and conditions pooled) against each
    ``against`` axis, one line per method; bars: the 95 % interval of the median."""
    against = [a for a in ratio["against"] if rows and f"axis.{a}" in rows[0]]
    if not against:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    method_col = _column("method", rows)
    metrics = ratio["metrics"]
    fig, axes = plt.subplots(
        len(metrics), len(against), figsize=(6.0 * len(against), 3.8 * len(metrics)), squeeze=False
    )
    for j, axis in enumerate(against):
        col = f"axis.{axis}"
        results = stats.paired_ratios(rows, ratio["reference"], metrics, by=[col], method_column=method_col)
        for i, m in enumerate(metrics):
            ax = axes[i][j]
            for method in sorted({r.method for r in results}):
                pts = sorted(
                    (float(r.key[0]), r.median, r.interval) for r in results if r.method == method and r.metric == m
                )
                if not pts:
                    continue
                x = [p[0] for p in pts]
                y = [p[1] for p in pts]
                lo = [p[1] - p[2][0] if math.isfinite(p[2][0]) else 0.0 for p in pts]
                hi = [p[2][1] - p[1] if math.isfinite(p[2][1]) else 0.0 for p in pts]
                ax.errorbar(x, y, yerr=[lo, hi], marker="o", markersize=3, capsize=2, label=method)
            for k, v in (ratio.get("target") or {}).items():
                if k == "reference":
                    ax.axhline(v, color="k", linestyle="--", linewidth=0.8)
            ax.axhline(1.0, color="k", linewidth=0.5)
            ax.set_xlabel(axis)
            if all(float(r.key[0]) > 0 for r in results):
                ax.set_xscale("log")
            if _positive(r.median for r in results if r.metric == m):
                ax.set_yscale("log")
            ax.set_title(f"{METRIC_LABELS.get(m, m)} ÷ {ratio['reference']}'s (same seed)", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle("Median ratio to the reference (bars: 95 % interval of the median); dashed: the target", fontsize=10)
    fig.tight_layout()
    path = out_dir / "ratio_vs_axes.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _group_name(group: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" if k != "method" else str(v) for k, v in group.items())


def _positive(values: Any) -> bool:
    """Any value and all values finite and > 0 (a log axis can show them)."""
    seen = False
    for v in values:
        if v is None or not math.isfinite(v) or v <= 0.0:
            return False
        seen = True
    return seen


BOX_ROW_IN = 0.26  # height per group in the box plots [in]
MAX_BANDS = 6  # the degradation curves' P5–P95 bands are drawn for at most this many groups (else a smear)
LINESTYLES = ("-", "--", ":", "-.")


def _log_axis(axis: Any, values: Sequence[float]) -> None:
    """A log axis whose labels never collide and always show a scale: majors only, at 1, 2, 5 × 10ⁿ when fewer
    than two powers of ten fall inside the data (there matplotlib labels the crowded minor ticks, or only
    one tick), minors unlabelled."""
    from matplotlib.ticker import LogLocator, NullFormatter

    lo, hi = min(values), max(values)
    if math.floor(math.log10(hi)) - math.ceil(math.log10(lo)) + 1 < 2:
        axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_minor_formatter(NullFormatter())


def _boxplot_panel(ax: Any, data: list[list[float]], title: str) -> None:
    """Horizontal box plots, on a log axis when there are positive values. Values ≤ 0 (an exact estimator's
    zero error) cannot sit on a log axis: such a group shows "0" (all zero) or its count of zeros."""
    positive = [[v for v in d if v > 0.0] for d in data]
    flat = [v for d in positive for v in d]
    use_log = bool(flat)
    ax.boxplot(
        [d or [math.nan] for d in (positive if use_log else data)],
        orientation="horizontal",
        whis=(5, 95),
        showfliers=True,
        flierprops={"markersize": 2},
        widths=0.6,
    )
    if use_log:
        ax.set_xscale("log")
        _log_axis(ax.xaxis, flat)
        for i, (d, pos) in enumerate(zip(data, positive, strict=True), start=1):
            zeros = len(d) - len(pos)
            if zeros:
                text = "0 (every run)" if not pos else f"+{zeros} at 0"
                ax.annotate(
                    text,
                    (0.0, i),
                    xycoords=("axes fraction", "data"),
                    xytext=(3, 0),
                    textcoords="offset points",
                    va="center",
                    fontsize=6,
                    color="dimgray",
                )
    ax.set_title(title, fontsize=9)
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(True, axis="x", which="major", alpha=0.3)


def make_figures(
    numbers: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any], out_dir: Path
) -> list[Path]:
    """``boxplots.png``: one row of panels per metric pair (θ | ψ), the groups on a shared y-axis labelled once,
    first group on top; ``degradation.png``: the curves, one colour per first grouping value (the method) and
    one line style per combination of the others, with a single legend beside the panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    group_by, metrics = settings["group_by"], settings["metrics"]
    groups = stats.group_rows([r for r in rows if r.get("status") == "ok"], group_by)
    names = [_group_name(dict(zip([_label(c) for c in group_by], key, strict=True))) for key in groups]
    ncols = 2
    nrows = -(-len(metrics) // ncols)
    fig, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(11.0, BOX_ROW_IN * max(6, len(names)) * nrows + 1.2),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for ax, m in zip(axes.flat, metrics, strict=False):
        data = [[r[m] for r in members if r.get(m) is not None and math.isfinite(r[m])] for members in groups.values()]
        _boxplot_panel(ax, data, METRIC_LABELS.get(m, m))
    for ax in axes[:, 0]:
        ax.set_yticks(range(1, len(names) + 1), names, fontsize=7)
        ax.set_ylim(len(names) + 0.5, 0.5)  # the first group on top, as in the tables
    for ax in list(axes.flat)[len(metrics) :]:
        ax.axis("off")
    fig.suptitle("Per group: box = P25–P75, whiskers = P5–P95, points beyond", fontsize=10)
    path = out_dir / "boxplots.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    curve = numbers.get("curve")
    if curve:
        fig, axes = plt.subplots(
            nrows,
            ncols,
            figsize=(11.0, 3.2 * nrows + 0.8 + 0.1 * len(numbers["curve"]["metrics"].get(metrics[0], [])) / 3),
            squeeze=False,
            layout="constrained",
        )
        entries = curve["metrics"][metrics[0]] if metrics else []
        firsts = list(dict.fromkeys(str(next(iter(e["group"].values()), "")) for e in entries))
        rests = list(dict.fromkeys(tuple(list(e["group"].values())[1:]) for e in entries))
        colours = plt.get_cmap("tab10" if len(firsts) <= 10 else "tab20")
        bands = len(entries) <= MAX_BANDS
        handles: list[Any] = []
        for ax, m in zip(axes.flat, metrics, strict=False):
            handles = []
            for entry in curve["metrics"][m]:
                pts = entry["points"]
                if not pts:
                    continue
                values = list(entry["group"].values())
                colour = colours(firsts.index(str(values[0])) % colours.N) if values else None
                style = LINESTYLES[rests.index(tuple(values[1:])) % len(LINESTYLES)] if values else "-"
                x = [p["x"] for p in pts]
                line = ax.plot(
                    x,
                    [p["median"] for p in pts],
                    marker="o",
                    markersize=3,
                    color=colour,
                    linestyle=style,
                    label=_group_name(entry["group"]) or "all",
                )[0]
                handles.append(line)
                if bands:
                    ax.fill_between(
                        x, [p["p5"] for p in pts], [p["p95"] for p in pts], color=line.get_color(), alpha=0.15
                    )
            positives = [p["p5"] for e in curve["metrics"][m] for p in e["points"]]
            if _positive(positives):
                ax.set_yscale("log")
                _log_axis(ax.yaxis, positives + [p["p95"] for e in curve["metrics"][m] for p in e["points"]])
            ax.set_xlabel(curve["x"])
            ax.set_title(METRIC_LABELS.get(m, m), fontsize=9)
            ax.tick_params(labelsize=7)
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.axis("off")
        if handles:
            fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=6, frameon=False)
        band_note = "P5–P95 (band)" if bands else f"P5–P95 in summary.json (bands drawn for ≤ {MAX_BANDS} groups)"
        fig.suptitle(f"Robustness: median (line) and {band_note} against {curve['x']}", fontsize=10)
        path = out_dir / "degradation.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    if numbers.get("ratio"):
        ratio_path = _ratio_figure(numbers["ratio"], [r for r in rows if r.get("status") == "ok"], out_dir)
        if ratio_path is not None:
            paths.append(ratio_path)
    return paths


def _markdown(
    numbers: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    doc: Mapping[str, Any],
    planned: int,
    directory: Path,
    figures: Sequence[Path],
) -> str:
    failed = [r for r in rows if r.get("status") != "ok"]
    backends = sorted({str(r.get("backend")) for r in rows})
    compute = sum(float(r.get("wall_s") or 0.0) for r in rows)
    lines = [f"# Sweep `{doc.get('name', directory.name)}`", ""]
    if doc.get("description"):
        lines += [str(doc["description"]).strip(), ""]
    lines += [
        f"- directory: `{directory}`; runs planned {planned}, finished {len(rows)}, failed {len(failed)}; "
        f"backend(s): {', '.join(backends)}; compute {compute:.0f} s (sum over runs)",
        f"- groups by {', '.join(numbers['group_by'])}; statistics over the successful runs of each group "
        "(P5/P95: linear interpolation of the order statistics; worst = maximum)",
        "",
    ]
    lines += ["## Per group", ""]
    header = ["group", "runs", "failed"] + [
        METRIC_LABELS.get(m, m) + " median [P5–P95] worst" for m in numbers["metrics"]
    ]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for g in numbers["groups"]:
        cells = [_group_name(g["group"]), str(g["n"]), str(g["failed"])]
        for m in numbers["metrics"]:
            q = g["metrics"][m]
            cells.append(f"{_fmt(q['median'])} [{_fmt(q['p5'])}–{_fmt(q['p95'])}] {_fmt(q['worst'])}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    if numbers.get("comparison"):
        a, b = numbers["comparison"][0]["a"], numbers["comparison"][0]["b"]
        lines += [
            f"## Paired comparison: P({a} beats {b} on the same seed)",
            "",
            f"A pair: the runs of `{a}` and `{b}` with identical scenarios but for the control method (same "
            "disturbance seed, friction, sensors). 'Beats': strictly smaller metric from the window start; "
            f"'{ALL_METRICS}': smaller on all four at once. Interval: Clopper–Pearson, 95 %.",
            "",
            "| condition | metric | wins / pairs | P | 95 % interval |",
            "|---|---|---|---|---|",
        ]
        for c in numbers["comparison"]:
            group = c["group"] if isinstance(c["group"], str) else _group_name(c["group"])
            lo, hi = c["ci95"]
            extra = f" ({c['incomplete']} incomplete)" if c["incomplete"] else ""
            lines.append(
                f"| {group} | {METRIC_LABELS.get(c['metric'], c['metric'])} | {c['wins']} / {c['pairs']}{extra} | "
                f"{_fmt(c['probability'])} | [{_fmt(lo)}, {_fmt(hi)}] |"
            )
        lines.append("")
    if numbers.get("pairwise"):
        lines += _pairwise_markdown(numbers["pairwise"])
    if numbers.get("curve"):
        x = numbers["curve"]["x"]
        lines += [f"## Robustness against {x}", "", f"Median of each metric per value of `{x}`:", ""]
        metrics = numbers["metrics"]
        first = numbers["curve"]["metrics"][metrics[0]]
        lines += [
            "| group | " + x + " | runs | " + " | ".join(METRIC_LABELS.get(m, m) for m in metrics) + " |",
            "|" + "---|" * (3 + len(metrics)),
        ]
        for gi, entry in enumerate(first):
            for pi, p in enumerate(entry["points"]):
                vals = []
                for m in metrics:
                    pts = numbers["curve"]["metrics"][m][gi]["points"]
                    vals.append(_fmt(pts[pi]["median"]) if pi < len(pts) else "—")
                lines.append(
                    f"| {_group_name(entry['group']) or 'all'} | {_fmt(p['x'])} | {p['n']} | " + " | ".join(vals) + " |"
                )
        lines.append("")
    if numbers.get("ratio"):
        lines += _ratio_markdown(numbers["ratio"])
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures] + [""]
    if failed:
        lines += ["## Failed runs", "", "| run | backend | error |", "|---|---|---|"]
        for r in failed[:MAX_ERRORS_LISTED]:
            err = str(r.get("error") or "").replace("\n", " ").replace("|", "/")[:300]
            lines.append(f"| `{r['run_id']}` | {r.get('backend')} | {err} |")
        if len(failed) > MAX_ERRORS_LISTED:
            lines.append(f"| … | | {len(failed) - MAX_ERRORS_LISTED} more in results.parquet |")
        lines.append("")
    return "\n".join(lines)


def write_report(directory: str | Path, out: Path | None = None) -> Path:
    """Write the report of a sweep directory; returns the Markdown file. A sweep with ``report: {kind:
    compare}`` gets the estimator comparison's report (:mod:`heli_sweep.compare_study`)."""
    directory = Path(directory)
    rows, doc, planned = load_rows(directory)
    if (doc.get("report") or {}).get("kind") == "compare":
        from heli_sweep.compare_study import write_compare_report

        return write_compare_report(directory, out).markdown_path
    out_dir = out or directory / REPORT_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    settings = analysis_settings(rows, doc)
    numbers = analyse(rows, settings)
    numbers["runs"] = {
        "planned": planned,
        "finished": len(rows),
        "failed": sum(1 for r in rows if r.get("status") != "ok"),
    }
    figures = make_figures(numbers, rows, settings, out_dir) if any(r.get("status") == "ok" for r in rows) else []
    (out_dir / SUMMARY_FILE).write_text(json.dumps(numbers, indent=1, default=str) + "\n", encoding="utf-8")
    path = out_dir / REPORT_FILE
    path.write_text(_markdown(numbers, rows, doc, planned, directory, figures), encoding="utf-8")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_sweep report"), description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", type=Path, help="a sweep directory (python -m heli_sweep run ... --out DIR)")
    ap.add_argument("--out", type=Path, help="report directory (default DIR/report)")
    args = parse_args(ap, argv)
    try:
        path = write_report(args.directory, args.out)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    print(path)
    return 0
