"""The statements of a comparison (:mod:`heli_analysis.compare`), computed from its cells: does the CNN scheme
beat the integral-reconstructor scheme (:func:`cnn_vs_reconstructor`), which estimator has the lowest velocity
RMSE (:func:`best_velocity`) and the lowest closed-loop IAE (:func:`best_loop`), and whether each closed loop
survives, degrades or breaks under the actuator lag (:func:`lag_rows`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from heli_analysis.compare_cells import NOT_RUN, CompareResults, LoopCell
from heli_analysis.compare_format import _finite, _num, brief
from heli_analysis.compare_runs import CNN, IR_LABEL, IR_SCHEME
from heli_analysis.run_metrics import AXES, AXIS_SYMBOLS

VERDICT_BEATS = "beats"
VERDICT_NOT_BEATS = "does not beat"
NOT_MEASURED = "not measured"

# The actuator lag (sweeps/compare.yaml's ``realistic_sensors_actuators`` against ``realistic_sensors``):
# the closed loop "survives" it when the run completes and the IAE from the window start grows by at most
# LAG_SURVIVES_MAX_RATIO on both axes; it "breaks" when the run fails, the error is not finite or the IAE
# grows by LAG_BREAKS_MIN_RATIO or more on an axis; in between it "degrades".
LAG_SURVIVES_MAX_RATIO = 1.25
LAG_BREAKS_MIN_RATIO = 10.0
LAG_SURVIVES = "survives"
LAG_DEGRADES = "degrades"
LAG_BREAKS = "breaks"


@dataclass(frozen=True)
class Statement:
    case: int
    condition: str
    verdict: str
    text: str


def cnn_vs_reconstructor(results: CompareResults, case: int, condition: str) -> Statement:
    """Does the CNN scheme (feedforward-GPI fed by the CNN) have strictly lower IAE and MSE from the window start
    than the integral-reconstructor scheme, on both axes?"""
    cnn, ir = results.loop.get((case, condition, CNN)), results.loop.get((case, condition, IR_SCHEME))
    window = f"t ≥ {results.options.window_start_s:g} s"
    if cnn is None or ir is None:
        missing = [label for label, cell, name in (("CNN scheme", cnn, CNN), (IR_LABEL, ir, IR_SCHEME)) if cell is None]
        why = "; ".join(
            f"{label}: {brief(results.failure('loop', case, condition, name) or NOT_RUN.message)}"
            for label, name in (("CNN scheme", CNN), (IR_LABEL, IR_SCHEME))
            if label in missing
        )
        return Statement(case, condition, NOT_MEASURED, why)
    parts, lower, measured = [], [], True
    for metric, value in (("IAE", LoopCell.iae), ("MSE", LoopCell.mse)):
        for axis in AXES:
            a, b = value(cnn, axis), value(ir, axis)
            if not (_finite(a) and _finite(b)):
                measured = False
                parts.append(f"{metric} {AXIS_SYMBOLS[axis]} {_num(a)} vs {_num(b)}")
                continue
            lower.append(a < b)
            parts.append(f"{metric} {AXIS_SYMBOLS[axis]} {_num(a)} {'<' if a < b else '≥'} {_num(b)}")
    detail = ", ".join(parts)
    if not measured:
        return Statement(case, condition, NOT_MEASURED, f"empty window {window} ({detail})")
    if all(lower):
        return Statement(
            case,
            condition,
            VERDICT_BEATS,
            f"the CNN scheme beats the {IR_LABEL} on IAE and MSE, both axes, {window} ({detail})",
        )
    return Statement(
        case,
        condition,
        VERDICT_NOT_BEATS,
        f"the CNN scheme does not beat the {IR_LABEL} on {sum(not x for x in lower)} of 4 ({window}: {detail})",
    )


def best_velocity(results: CompareResults, case: int, condition: str, axis: str) -> tuple[str, float] | None:
    """The estimator (oracle excluded) with the lowest velocity RMSE after the warm-up; ties: the first listed."""
    values = [
        (est, cell.rmse(axis))
        for est in results.candidates
        if (cell := results.velocity.get((case, condition, est))) is not None
    ]
    return _lowest(values)


def best_loop(results: CompareResults, case: int, condition: str, axis: str) -> tuple[str, float] | None:
    """The estimator (oracle excluded) whose loop run has the lowest IAE from the window start."""
    values = [
        (est, cell.iae(axis))
        for est in results.candidates
        if (cell := results.loop.get((case, condition, est))) is not None
    ]
    return _lowest(values)


def _lowest(values: Iterable[tuple[str, float]]) -> tuple[str, float] | None:
    finite = [(name, v) for name, v in values if _finite(v)]
    if not finite:
        return None
    low = min(v for _, v in finite)
    return next((name, v) for name, v in finite if v == low)


@dataclass(frozen=True)
class LagRow:
    """One estimator (or the IR scheme) of one case: closed loop without and with the actuator lag."""

    case: int
    name: str
    without: LoopCell | None
    with_lag: LoopCell | None
    ratio: Mapping[str, float]
    verdict: str
    note: str = ""


def lag_rows(results: CompareResults, without: str, with_lag: str) -> list[LagRow]:
    """Per case and row (every estimator, then the IR scheme): IAE from the window start without and with the lag
    and the verdict (:data:`LAG_SURVIVES_MAX_RATIO`, :data:`LAG_BREAKS_MIN_RATIO`)."""
    rows = []
    for case in results.cases:
        for name in [*results.estimators, IR_SCHEME]:
            a, b = results.loop.get((case, without, name)), results.loop.get((case, with_lag, name))
            ratio = {
                axis: (b.iae(axis) / a.iae(axis) if a is not None and b is not None and a.iae(axis) > 0 else math.nan)
                for axis in AXES
            }
            if b is None:  # breaks only if its loop ran with the lag and failed, while it completed without
                f = results.failures.get(("loop", case, with_lag, name), NOT_RUN)
                if f.ran and a is not None:
                    rows.append(
                        LagRow(case, name, a, None, ratio, LAG_BREAKS, f"failed during the run: {brief(f.message)}")
                    )
                elif f == NOT_RUN:
                    rows.append(LagRow(case, name, a, None, ratio, NOT_MEASURED, "not run"))
                else:
                    rows.append(LagRow(case, name, a, None, ratio, NOT_MEASURED, f"did not run: {brief(f.message)}"))
                continue
            if b.n_window_samples == 0:
                rows.append(
                    LagRow(
                        case, name, a, b, ratio, NOT_MEASURED, f"empty window t ≥ {results.options.window_start_s:g} s"
                    )
                )
                continue
            if not all(_finite(b.iae(axis)) and _finite(b.max_abs_error_rad[axis]) for axis in AXES):
                rows.append(LagRow(case, name, a, b, ratio, LAG_BREAKS, "non-finite tracking error"))
                continue
            if a is None or not all(_finite(r) for r in ratio.values()):
                rows.append(LagRow(case, name, a, b, ratio, NOT_MEASURED, "no run without the lag to compare with"))
                continue
            worst = max(ratio.values())
            verdict = (
                LAG_SURVIVES
                if worst <= LAG_SURVIVES_MAX_RATIO
                else (LAG_BREAKS if worst >= LAG_BREAKS_MIN_RATIO else LAG_DEGRADES)
            )
            rows.append(LagRow(case, name, a, b, ratio, verdict))
    return rows
