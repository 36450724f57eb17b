"""The estimator comparison as a sweep (``sweeps/compare.yaml``, ``make compare``; ``report: {kind: compare}``):
the comparison report of :mod:`heli_analysis.compare` built from a sweep directory — its plan (``plan.jsonl``),
its results table (one row per finished run: status, error, the shadow estimators left out) and the bags of its
graph runs (``keep: {bags: all}``).

The sweep's axes say what each run is: ``plant.disturbance_case``, ``condition`` (a name of
:data:`heli_analysis.compare_runs.CONDITIONS`) and ``run`` — ``shadows`` (the truth oracle in the loop, every
other estimator in shadow), ``integral_reconstructor`` (the comparison scheme) or ``loop_<estimator>`` (the
paper's scheme fed by it). A run is named ``case<N>_<condition>_<run>``. A planned run without a row has
"not run" cells; a failed row's cells carry its error; a shadow estimator left out of its run (it could not
start, :func:`heli_sweep.graph_tasks.preflight`) has its message in its velocity cells.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from heli_analysis.compare_cells import CompareOptions, compute_compare
from heli_analysis.compare_report import CompareReport, write_report
from heli_analysis.compare_runs import ORACLE, STATUS_OK, RunEntry, condition_of, entry_from_record
from heli_common.record import RunLoadError, RunRecord
from heli_sweep.directory import REPORT_DIR, load_rows, read_plan

CASE_AXIS = "plant.disturbance_case"
CONDITION_AXIS = "condition"
RUN_AXIS = "run"
SHADOW_RUN = "shadows"
LOOP_PREFIX = "loop_"


def run_name(case: Any, condition: str, run: str) -> str:
    return f"case{case}_{condition}_{run}"


def _names(items: Any) -> list[str]:
    return [str(i.get("name") if isinstance(i, Mapping) else i) for i in items or []]


def _estimator_name(scenario: Mapping[str, Any]) -> str | None:
    est = scenario.get("estimator")
    if isinstance(est, Mapping):
        est = est.get("name")
    return str(est) if est else None


def _status(row: Mapping[str, Any], case: int, condition: str, steps: int) -> dict[str, Any]:
    excluded = row.get("excluded")
    return {
        "status": row.get("status") or "failed",
        "message": row.get("error") or "",
        "excluded": json.loads(excluded) if excluded else {},
        "case": case,
        "condition": condition,
        "steps_recorded": steps,
    }


def _entry(name: str, scenario: Mapping[str, Any], row: Mapping[str, Any], case: int, condition: str) -> RunEntry:
    bag = Path(str(row.get("artifact") or ""))
    record = None
    problem = ""
    if row.get("artifact") and (bag / "metadata.yaml").is_file():
        try:
            record = RunRecord.from_bag(bag)
        except (RunLoadError, OSError, ValueError, KeyError) as exc:
            problem = f"bag not readable: {exc}"
    elif row.get("status") == STATUS_OK:
        problem = "no bag kept (the sweep's keep.bags must be all)"
    steps = int(record.steps.size) if record is not None and record.steps is not None else 0
    status = _status(row, case, condition, steps)
    if record is not None and row.get("status") == STATUS_OK:
        return entry_from_record(name, record, status)
    return RunEntry(name, bag if record is not None else None, None, status, problem or status["message"], scenario)


def compare_entries(directory: str | Path) -> tuple[dict[str, Any], list[RunEntry]]:
    """The comparison's plan (cases, conditions, estimators, windows) and one entry per finished run of a
    sweep directory."""
    directory = Path(directory)
    rows, doc, _ = load_rows(directory)
    by_id = {r["run_id"]: r for r in rows}
    cases: list[int] = []
    conditions: list[str] = []
    estimators: list[str] = []
    entries: list[RunEntry] = []
    for p in read_plan(directory):
        labels, scenario = p["labels"], p["scenario"]
        case = int(scenario.get("plant", {}).get("disturbance_case", labels.get(CASE_AXIS, 0)))
        condition = str(labels.get(CONDITION_AXIS) or condition_of(scenario))
        run = str(labels.get(RUN_AXIS) or p["run_id"])
        cases += [case] if case not in cases else []
        conditions += [condition] if condition not in conditions else []
        names = ([_estimator_name(scenario)] if run == SHADOW_RUN else []) + (
            _names(scenario.get("shadow_estimators")) if run == SHADOW_RUN else []
        )
        if run.startswith(LOOP_PREFIX):
            names.append(run[len(LOOP_PREFIX) :])
        estimators += [n for n in names if n and n not in estimators]
        row = by_id.get(p["run_id"])
        if row is not None:
            entries.append(_entry(run_name(case, condition, run), scenario, row, case, condition))
    if ORACLE in estimators:
        estimators = [ORACLE] + [e for e in estimators if e != ORACLE]
    metrics = doc.get("metrics") or {}
    options = CompareOptions()
    plan = {
        "cases": cases,
        "conditions": conditions,
        "estimators": estimators,
        "duration_s": (doc.get("set") or {}).get("duration_s") or (doc.get("base") or {}).get("duration_s"),
        "warmup_s": float(metrics.get("velocity_warmup_s", options.warmup_s)),
        "window_start_s": float(metrics.get("window_start_s", options.window_start_s)),
    }
    return plan, entries


def write_compare_report(
    directory: str | Path, out: Path | None = None, options: CompareOptions | None = None, figures: bool = True
) -> CompareReport:
    """``compare.md``, ``compare.json`` and the heat maps of a comparison sweep directory (default
    ``DIR/report``)."""
    plan, entries = compare_entries(directory)
    if options is None:
        options = CompareOptions(warmup_s=plan["warmup_s"], window_start_s=plan["window_start_s"])
    results = compute_compare(entries, options, plan)
    return write_report(results, out or Path(directory) / REPORT_DIR, figures)


def failed_runs(entries: Sequence[RunEntry]) -> list[str]:
    return [e.name for e in entries if not e.usable]
