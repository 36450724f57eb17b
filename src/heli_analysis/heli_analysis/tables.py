"""The report's Markdown tables, from the numbers of :mod:`heli_analysis.run_metrics`: runs, IE / IAE / MSE
beside the paper's Tables 5–7, convergence times (Fig. 7), velocity- and friction-estimate errors, replay
bags, PWM statistics, and the Table 2 section (training summary)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from heli_analysis import paper
from heli_analysis.run_metrics import (
    AXES,
    AXIS_LABELS,
    AXIS_SYMBOLS,
    MetricOptions,
    ReplayMetrics,
    RunMetrics,
    case_key,
    cells,
    groups,
    is_cnn,
    is_cnn_scheme,
    sorted_by_case,
    versus_suffix,
)
from heli_analysis.runs import run_group
from heli_common.paper_tables import PAPER_CONVERGENCE_S, PAPER_TABLES

MISSING = paper.MISSING


def _fmt(value: float | None, metric: str) -> str:
    if value is None or not math.isfinite(value):
        return MISSING
    return f"{value:.3e}" if metric == "MSE" else f"{value:.4f}"


def _conv(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "not converged"


def _g(value: float | None, digits: int = 4) -> str:
    return f"{value:.{digits}g}" if value is not None and math.isfinite(value) else MISSING


def _case(case: int | None) -> str:
    return str(case) if case is not None else "?"


def _paper_value(group: str, case: int | None, metric: str, axis: str) -> float | None:
    paper_scheme = paper.PAPER_SCHEME_OF.get(group.split("/")[0])
    row = PAPER_TABLES[metric].get(case, {}) if case is not None else {}
    if paper_scheme is None or paper_scheme not in row:
        return None
    return row[paper_scheme][AXES.index(axis)]


def metric_table(results: list[RunMetrics], metric: str, windowed: bool) -> str:
    """Rows = cases, columns = pitch/yaw per group, the paper's value beside ours (several runs in one cell
    are averaged, noted in the cell)."""
    header = ["Case"]
    present = groups(results)
    for g in present:
        for axis in AXES:
            header += [f"{g} {AXIS_LABELS[axis]}", f"paper {AXIS_LABELS[axis]}"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    by_cell = cells(results)
    for case in sorted({r.run.case for r in results}, key=case_key):
        row = [_case(case)]
        for g in present:
            runs = by_cell.get((case, g), [])
            for axis in AXES:
                values = [(r.window if windowed else r.whole)[axis].value(metric) for r in runs]
                ours = _fmt(float(np.mean(values)), metric) if values else MISSING
                if len(values) > 1:
                    ours += f" (mean of {len(values)})"
                value = _paper_value(g, case, metric, axis)
                row += [ours, _fmt(value, metric) if value is not None else MISSING]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def runs_table(results: list[RunMetrics]) -> str:
    """One row per run: name, case, group, Ts, samples, duration, bag."""
    lines = ["| Run | Case | Group | Ts [s] | Samples | Duration [s] | Bag |", "|---|---|---|---|---|---|---|"]
    for r in results:
        run = r.run
        duration = run.t_s[-1] - run.t_s[0] + run.ts_s if run.t_s.size else float("nan")
        lines.append(
            f"| {run.name} | {_case(run.case)} | {run_group(run)} | {run.ts_s:g} | "
            f"{run.steps.size} | {duration:.2f} | `{run.path}` |"
        )
    return "\n".join(lines)


def _against(item: RunMetrics | ReplayMetrics) -> str:
    return item.against.label if item.against is not None else "truth"


def velocity_table(results: list[RunMetrics], options: MetricOptions) -> str:
    """Per run, estimate source and axis: velocity error statistics, convergence time, β̂ RMSE; with a run
    without plant truth among them, a column "against" (truth or the offline reference)."""
    labelled = not all(r.against_truth for r in results)
    lines = [
        "| Run | Source | "
        + ("Against | " if labelled else "")
        + "Axis | RMSE [rad/s] | max abs [rad/s] | mean [rad/s] | "
        f"convergence time [s] (tol {options.convergence_tolerance_rad_s:g} rad/s) | β̂ RMSE [N·m] |",
        "|---|---|---|---|---|---|---|---|" + ("---|" if labelled else ""),
    ]
    for r in results:
        against = f"{_against(r)} | " if labelled else ""
        for source, per_axis in r.velocity.items():
            for axis, v in per_axis.items():
                fric = _g(v.friction.rmse) if v.friction is not None else MISSING
                lines.append(
                    f"| {r.run.name} | {source} | {against}{AXIS_SYMBOLS[axis]}̇ | {v.stats.rmse_rad_s:.4g} | "
                    f"{v.stats.max_abs_rad_s:.4g} | {v.stats.mean_rad_s:.3g} | {_conv(v.convergence_s)} | "
                    f"{fric} |"
                )
    return "\n".join(lines)


def convergence_table(results: list[RunMetrics]) -> str:
    """Fig. 7 companion: convergence time after the start per case / run / estimator / axis (CNN-scheme runs
    first; shadow estimators as extra rows)."""
    lines = ["| Case | Run | Group | Estimator | θ̇ t_c [s] | ψ̇ t_c [s] | paper [s] |", "|---|---|---|---|---|---|---|"]
    ordered = [r for r in sorted_by_case(results) if is_cnn_scheme(r.run)] + [
        r for r in sorted_by_case(results) if not is_cnn_scheme(r.run)
    ]
    for r in ordered:
        for source, per_axis in r.velocity.items():
            name = r.velocity_estimators.get(source, source)
            paper_text = "≈ " + format(PAPER_CONVERGENCE_S, "g") if is_cnn(name) else MISSING
            lines.append(
                f"| {_case(r.run.case)} | {r.run.name} | {run_group(r.run)} | {source}{versus_suffix(r.against)} | "
                f"{_conv(per_axis['theta'].convergence_s)} | {_conv(per_axis['psi'].convergence_s)} | "
                f"{paper_text} |"
            )
    return "\n".join(lines)


def replay_table(replays: list[ReplayMetrics], options: MetricOptions) -> str:
    """Per replay bag, estimator and axis: velocity RMSE and max |error| after the warm-up, friction-torque
    RMSE and max |error| (β̂ vs plant truth), convergence time; with a bag without plant truth among them, a
    column "against" (truth or the offline reference)."""
    labelled = not all(rp.against_truth for rp in replays)
    lines = [
        "| Replay | Replayed run (case) | Estimator | "
        + ("Against | " if labelled else "")
        + "Axis | velocity RMSE [rad/s] | velocity max abs [rad/s] | "
        "β̂ RMSE [N·m] | β̂ max abs [N·m] | "
        f"convergence time [s] (tol {options.convergence_tolerance_rad_s:g} rad/s) | samples |",
        "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if labelled else ""),
    ]
    for rp in replays:
        source = f"{rp.run.replay_of or '?'} ({_case(rp.run.case)})"
        against = f"{_against(rp)} | " if labelled else ""
        for name, per_axis in rp.estimators.items():
            for axis, v in per_axis.items():
                fr = v.friction
                lines.append(
                    f"| {rp.label} | `{source}` | {name} | {against}{AXIS_SYMBOLS[axis]}̇ | {_g(v.stats.rmse_rad_s)} | "
                    f"{_g(v.stats.max_abs_rad_s)} | {_g(fr.rmse) if fr else MISSING} | "
                    f"{_g(fr.max_abs) if fr else MISSING} | {_conv(v.convergence_s)} | {v.stats.n_samples} |"
                )
    return "\n".join(lines)


def reference_notes(results: list[RunMetrics], replays: list[ReplayMetrics]) -> list[str]:
    """One line per run or replay bag without plant truth: what its estimates are measured against (the
    offline reference, how it was made) or why they are not (docs/decisions.md#bags-without-truth)."""
    lines = []
    items: list[tuple[str, RunMetrics | ReplayMetrics]] = [(f"run {r.run.name}", r) for r in results]
    items += [(f"replay {rp.label}", rp) for rp in replays]
    for name, item in items:
        ref = item.against
        if ref is None or ref.is_truth:
            continue
        if ref.table is not None:
            lines.append(
                f"- {name}: no /heli/plant_truth; velocity and friction errors are against the {ref.label} "
                f"({ref.note})."
            )
        else:
            lines.append(f"- {name}: no /heli/plant_truth and no {ref.label}: {ref.note}; no velocity errors.")
    return lines


def pwm_table(results: list[RunMetrics]) -> str:
    """Per run and input: mean, std, min, max and the fraction of saturated samples."""
    lines = [
        "| Run | Input | mean [%PWM] | std [%PWM] | min [%PWM] | max [%PWM] | fraction saturated |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        for axis, s in r.pwm.items():
            lines.append(
                f"| {r.run.name} | U_{AXIS_SYMBOLS[axis]} | {s.mean_pwm:.4g} | {s.std_pwm:.4g} | "
                f"{s.min_pwm:.4g} | {s.max_pwm:.4g} | {s.fraction_saturated:.4f} |"
            )
    return "\n".join(lines)


def table2_section(summary_path: Path | None, summary: Mapping[str, Any] | None, fig5: Path | None) -> list[str]:
    """Markdown lines of the "Table 2" section ([] without a summary path); ``fig5``: the Fig.-5 PNG copied
    beside the report, None when the summary has none beside it."""
    if summary_path is None:
        return []
    parts = ["", "## Table 2: test MSE of the friction estimators (CNN, DNN, MLP)", ""]
    if summary is None:
        return parts + [f"Training summary `{summary_path}` could not be read."]
    parts += [
        f"Our test MSE of β̂θ and β̂ψ (from `{summary_path}`, written by `python -m heli_estimator.train`) "
        'beside the paper\'s Table 2. MSE in (N·m)²; "trained on" / "tested on" name the data sets '
        "(content hashes in brackets)."
    ]
    sets = paper.table2_sets(summary)
    if len(sets) == 1 and not sets[0][0]:
        parts += ["", paper.table2_markdown(summary)]
    else:
        parts += [
            "",
            "One table per data set (the sensor preset of the measured angles and Ts; every model with the "
            "same tuning budget, chosen on a validation split of DTR). The paper's values are for its own "
            'exact-angle data and repeat in each; "epochs" are the passes over DTR up to the kept weights.',
        ]
        for label, sub in sets:
            parts += ["", f"### {label}", "", paper.table2_markdown(sub), "", paper.table2_ranking_markdown(sub)]
    notes = paper.table2_paper_mismatches(summary)
    if notes:
        parts += ["", "Note: the summary's copy of the paper's Table 2 differs from ours: " + "; ".join(notes) + "."]
    if fig5 is not None:
        parts += [
            "",
            "Friction estimates on the test set (cf. Fig. 5; exact sensors, Ts = 10 ms):",
            "",
            f"![Fig. 5]({fig5.name})",
        ]
    else:
        parts += ["", f"No `{paper.FIG5_FILE}` beside the summary."]
    return parts
