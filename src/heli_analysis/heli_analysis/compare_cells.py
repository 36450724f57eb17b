"""The cells of a comparison (:mod:`heli_analysis.compare`): per (case, condition, estimator) the velocity and
friction-torque errors (from the shadow run) and the closed-loop numbers (from the loop run), computed from the
run entries of :mod:`heli_analysis.compare_runs`, and a :class:`Failure` for every planned cell without a number.
A run whose bag has no plant truth gives velocity cells against the offline reference of its measurement
(:func:`heli_sim.velocity_reference.velocity_reference`), each saying so (``against``;
docs/decisions.md#bags-without-truth)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from heli_analysis import metrics as mt
from heli_analysis.compare_runs import CONDITIONS, ESTIMATOR_ORDER, IR_SCHEME, ORACLE, RunEntry
from heli_analysis.run_metrics import AXES, MetricOptions, VelocityResult, estimate_result
from heli_common.record import RunRecord
from heli_common.schemes import SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_sim.batched_metrics import DEFAULT_TRACKING_WINDOW_START_S, DEFAULT_VELOCITY_WARMUP_S
from heli_sim.velocity_reference import TRUTH, velocity_reference


@dataclass(frozen=True)
class CompareOptions:
    """Warm-up of the velocity / friction errors and start of the closed-loop window."""

    warmup_s: float = DEFAULT_VELOCITY_WARMUP_S
    window_start_s: float = DEFAULT_TRACKING_WINDOW_START_S

    def metric_options(self) -> MetricOptions:
        return MetricOptions(window_start_s=self.window_start_s, velocity_warmup_s=self.warmup_s)


@dataclass(frozen=True)
class VelocityCell:
    """One estimator's velocity and friction errors in one (case, condition), and the run they come from
    (``own_loop``: its own loop run, because no shadow run held it)."""

    run: str
    own_loop: bool
    per_axis: Mapping[str, VelocityResult]
    against: str = TRUTH  # what the errors are against: "truth" or the offline reference's label

    @property
    def against_truth(self) -> bool:
        return self.against == TRUTH

    def rmse(self, axis: str) -> float:
        return self.per_axis[axis].stats.rmse_rad_s

    def max_abs(self, axis: str) -> float:
        return self.per_axis[axis].stats.max_abs_rad_s

    def friction_rmse(self, axis: str) -> float:
        friction = self.per_axis[axis].friction
        return friction.rmse if friction is not None else math.nan


@dataclass(frozen=True)
class LoopCell:
    """Closed-loop numbers of one run for t ≥ the window start: IE/IAE/MSE and max |e| per axis."""

    run: str
    window: Mapping[str, mt.TrackingMetrics]
    max_abs_error_rad: Mapping[str, float]
    n_window_samples: int = 0

    def iae(self, axis: str) -> float:
        return self.window[axis].iae_rad_s

    def mse(self, axis: str) -> float:
        return self.window[axis].mse_rad2


Key = tuple[int, str, str]  # (case, condition, estimator name or IR_SCHEME)


@dataclass(frozen=True)
class Failure:
    """Why a cell has no number: the message, the run that should have given it ('' for an estimator left out
    of a run or a cell not run) and whether that run's loop ran (recorded steps) before it failed."""

    message: str
    run: str = ""
    ran: bool = False


NOT_RUN = Failure("not run")
FailureKey = tuple[str, int, str, str]  # (kind "velocity" | "loop", case, condition, name)


@dataclass
class CompareResults:
    """Every cell of the comparison; ``failures`` holds a :class:`Failure` for each planned cell without a
    number."""

    options: CompareOptions
    cases: list[int]
    conditions: list[str]
    estimators: list[str]
    velocity: dict[Key, VelocityCell] = field(default_factory=dict)
    loop: dict[Key, LoopCell] = field(default_factory=dict)
    failures: dict[FailureKey, Failure] = field(default_factory=dict)
    entries: list[RunEntry] = field(default_factory=list)
    duration_s: float | None = None

    def failure(self, kind: str, case: int, condition: str, name: str) -> str | None:
        """The message of a cell without a number ("not run" when nothing tried to measure it), else None."""
        f = self.failures.get((kind, case, condition, name))
        return f.message if f is not None else None

    def failed(self, kind: str, case: int, condition: str, name: str) -> bool:
        """A run (or an estimator's start) failed for this cell (not merely "not run")."""
        f = self.failures.get((kind, case, condition, name))
        return f is not None and f != NOT_RUN

    @property
    def candidates(self) -> list[str]:
        """The estimators ranked in the statements: every one but the oracle."""
        return [e for e in self.estimators if e != ORACLE]

    @property
    def references(self) -> list[str]:
        """What velocity cells are against other than plant truth (the offline reference's label), [] when
        every one is against truth."""
        return sorted({v.against for v in self.velocity.values() if not v.against_truth})


def loop_cell(record: RunRecord, name: str, window_start_s: float) -> LoopCell:
    """IE/IAE/MSE and max |e| from ``window_start_s`` of one aligned closed-loop record (NaN for an empty
    window: a run shorter than the window start measures nothing there)."""
    assert record.tracking is not None
    t = record.t_s
    mask = mt.window_mask(t, window_start_s)
    window, max_abs = {}, {}
    for axis in AXES:
        e = np.asarray(record.tracking[f"e_{axis}_rad"], dtype=float)
        if not mask.any():
            window[axis] = mt.TrackingMetrics(math.nan, math.nan, math.nan)
            max_abs[axis] = math.nan
            continue
        window[axis] = mt.tracking_metrics(t, e, start_s=window_start_s)
        max_abs[axis] = float(np.max(np.abs(e[mask])))
    return LoopCell(name, window, max_abs, int(mask.sum()))


def _shadow_names(scenario: Mapping[str, Any]) -> list[str]:
    out = []
    for item in scenario.get("shadow_estimators") or []:
        name = item.get("name") if isinstance(item, Mapping) else item
        if isinstance(name, str):
            out.append(name)
    return out


def _loop_name(scenario: Mapping[str, Any]) -> str | None:
    """Estimator in the loop (IR_SCHEME for the comparison scheme) named by a scenario mapping."""
    controller = scenario.get("controller")  # {name: ...} or a name; {scheme: ...} in bags of the legacy form
    if isinstance(controller, Mapping):
        scheme = controller.get("name", controller.get("scheme"))
    else:
        scheme = controller if isinstance(controller, str) else scenario.get("scheme")
    if scheme == SCHEME_INTEGRAL_RECONSTRUCTOR:
        return IR_SCHEME
    estimator = scenario.get("estimator")
    if isinstance(estimator, Mapping):
        estimator = estimator.get("name")
    return str(estimator) if estimator else None


def entry_cells(entry: RunEntry) -> tuple[list[str], str | None]:
    """(estimators whose velocity the run measures, closed-loop cell it gives): from its status file when it has
    one (``cells``), else from its scenario."""
    cells = entry.status.get("cells")
    if isinstance(cells, Mapping):
        loop = cells.get("loop")
        return [str(v) for v in cells.get("velocity") or []], str(loop) if loop else None
    loop = _loop_name(entry.scenario)
    velocity = ([loop] if loop and loop != IR_SCHEME else []) + _shadow_names(entry.scenario)
    return velocity, loop


def _ordered(names: Iterable[str]) -> list[str]:
    names = list(dict.fromkeys(names))
    known = [n for n in ESTIMATOR_ORDER if n in names]
    return known + sorted(n for n in names if n not in ESTIMATOR_ORDER)


def compute_compare(
    entries: Sequence[RunEntry], options: CompareOptions = CompareOptions(), plan: Mapping[str, Any] | None = None
) -> CompareResults:
    """Every cell of the comparison from the run entries; the grid (cases, conditions, estimators) is the plan's
    when given, else the one the runs cover."""
    plan = dict(plan or {})
    entries = list(entries)
    metric_options = options.metric_options()
    velocity: dict[Key, tuple[tuple[int, int, str], VelocityCell]] = {}
    loop: dict[Key, tuple[tuple[int, str], LoopCell]] = {}
    for entry in entries:
        case, condition, record = entry.case, entry.condition, entry.record
        if not entry.usable or record is None or case is None:
            continue
        n_shadows = len(record.shadows)
        name = _loop_name(record.scenario) or (IR_SCHEME if record.scheme == IR_SCHEME else record.estimator)
        if name is not None:
            key = (case, condition, name)
            rank = (n_shadows, entry.name)  # the dedicated loop run (fewest shadows) wins; same numbers anyway
            if key not in loop or rank < loop[key][0]:
                loop[key] = (rank, loop_cell(record, entry.name, options.window_start_s))
        sources: list[tuple[str, Any, bool]] = [(s, table, False) for s, table in record.shadows.items()]
        if record.estimate is not None and name is not None and name != IR_SCHEME:
            sources.append((name, record.estimate, n_shadows == 0))
        if not sources:
            continue
        against = velocity_reference(record)  # the plant truth, else the offline reference of the measurement
        if against.table is None:
            continue
        for est, table, own_loop in sources:
            key = (case, condition, est)
            vrank = (int(own_loop), -n_shadows, entry.name)  # a shadow run first, the one with most shadows
            if key not in velocity or vrank < velocity[key][0]:
                per_axis = {
                    axis: estimate_result(record.t_s, table, against.table, axis, metric_options) for axis in AXES
                }
                velocity[key] = (vrank, VelocityCell(entry.name, own_loop, per_axis, against.label))
    cases = [int(c) for c in plan.get("cases") or sorted({e.case for e in entries if e.case is not None})]
    seen_conditions = list(dict.fromkeys(e.condition for e in entries))
    conditions = list(
        plan.get("conditions")
        or ([c for c in CONDITIONS if c in seen_conditions] + [c for c in seen_conditions if c not in CONDITIONS])
    )
    estimators = list(
        plan.get("estimators") or _ordered([k[2] for k in list(velocity) + list(loop) if k[2] != IR_SCHEME])
    )
    results = CompareResults(
        options,
        cases,
        conditions,
        estimators,
        {k: v for k, (_, v) in velocity.items()},
        {k: v for k, (_, v) in loop.items()},
        entries=entries,
        duration_s=plan.get("duration_s"),
    )
    _collect_failures(results)
    return results


def _collect_failures(results: CompareResults) -> None:
    """A message for every planned cell without a number: the failed run that should have given it, an
    estimator left out of a run (``excluded`` of its status), or "not run"."""
    for entry in results.entries:
        case, condition = entry.case, entry.condition
        if case is None:
            continue
        for est, message in (entry.status.get("excluded") or {}).items():
            results.failures.setdefault(("velocity", case, condition, str(est)), Failure(str(message)))
        if entry.usable:
            continue
        velocity, loop = entry_cells(entry)
        failure = Failure(entry.problem or "run failed", entry.name, entry.steps_recorded > 0)
        for est in velocity:
            results.failures.setdefault(("velocity", case, condition, est), failure)
        if loop:
            results.failures.setdefault(("loop", case, condition, loop), failure)
    for case in results.cases:
        for condition in results.conditions:
            for est in results.estimators:
                if (case, condition, est) not in results.velocity:
                    results.failures.setdefault(("velocity", case, condition, est), NOT_RUN)
            for name in [*results.estimators, IR_SCHEME]:
                if (case, condition, name) not in results.loop:
                    results.failures.setdefault(("loop", case, condition, name), NOT_RUN)
    for key in [
        k for k in results.failures if (k[1], k[2], k[3]) in (results.velocity if k[0] == "velocity" else results.loop)
    ]:
        del results.failures[key]  # another run gave the number
