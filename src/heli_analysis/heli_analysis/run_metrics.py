"""The numbers of the report: metrics of each recorded run and replay bag, and their aggregation by
(case, group).

Per run (:func:`compute_run_metrics`): IE, IAE, MSE of both axes over the whole run and from the tracking
window's start, every velocity estimate (/heli/estimate and shadows) against plant truth, PWM statistics.
Per replay bag (:func:`compute_replay_metrics`): every estimator against the copied plant truth. A record
without plant truth (a rig's bag) has its estimates measured against the offline reference of its measurement
instead (:func:`heli_sim.velocity_reference.velocity_reference`, docs/decisions.md#bags-without-truth), and its
result says so (``against``), so every table and figure can label it. The formulas are
:mod:`heli_analysis.metrics`'; the labels :mod:`heli_analysis.runs`'.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from heli_analysis import metrics as mt
from heli_analysis import paper
from heli_analysis.runs import bag_label, run_group
from heli_common.record import RunRecord, Table
from heli_common.signals import AXES
from heli_sim.batched_metrics import (
    DEFAULT_METRIC_OPTIONS,
    MetricOptions,
    kept_error_stats,
    metrics_from_arrays,
    record_period_s,
    source_prefix,
)
from heli_sim.velocity_reference import NONE, VelocityReference, reference_label, velocity_reference

AXIS_LABELS = {"theta": "Pitch", "psi": "Yaw"}
AXIS_SYMBOLS = {"theta": "θ", "psi": "ψ"}

Cell = tuple[int | None, str]  # (case, group)


@dataclass
class VelocityResult:
    """One estimate of one axis against plant truth: velocity error after the warm-up, convergence time,
    and the friction-torque error β̂ − friction (after the warm-up, N·m; None without friction fields)."""

    stats: mt.VelocityErrorStats
    convergence_s: float
    friction: mt.ErrorStats | None = None


@dataclass
class RunMetrics:
    """One closed-loop run: tracking metrics per axis (whole run, window), velocity results per estimate
    source and axis, PWM statistics per axis."""

    run: RunRecord
    whole: dict[str, mt.TrackingMetrics]
    window: dict[str, mt.TrackingMetrics]
    velocity: dict[str, dict[str, VelocityResult]] = field(default_factory=dict)  # source → axis → result
    pwm: dict[str, mt.PwmStats] = field(default_factory=dict)
    velocity_estimators: dict[str, str] = field(default_factory=dict)  # source label → estimator name
    against: VelocityReference | None = None  # what ``velocity`` is measured against (truth or the reference)

    @property
    def against_truth(self) -> bool:
        """The velocity results are against plant truth (or there are none)."""
        return self.against is None or self.against.is_truth


@dataclass
class ReplayMetrics:
    """Estimators run on the same recorded data (one replay bag): estimator name → axis → result."""

    run: RunRecord
    estimators: dict[str, dict[str, VelocityResult]]
    against: VelocityReference | None = None  # what ``estimators`` are measured against

    @property
    def against_truth(self) -> bool:
        return self.against is None or self.against.is_truth

    @property
    def label(self) -> str:
        return bag_label(self.run.path) if self.run.path is not None else self.run.name


def estimate_sources(run: RunRecord) -> dict[str, tuple[str, Table]]:
    """Source label → (estimator name, Estimate table): /heli/estimate as ``estimate (<name>)``, each shadow
    as ``shadow <name>``."""
    sources: dict[str, tuple[str, Table]] = {}
    if run.estimate is not None:
        name = run.estimator or "?"
        sources[f"estimate ({name})"] = (name, run.estimate)
    sources.update({f"shadow {name}": (name, table) for name, table in run.shadows.items()})
    return sources


def _kept(
    t_s: np.ndarray, est: np.ndarray, truth: np.ndarray, options: MetricOptions
) -> tuple[float, float, float, int]:
    err = np.asarray(est, dtype=float) - np.asarray(truth, dtype=float)
    after = t_s >= t_s[0] + options.velocity_warmup_s if len(t_s) else np.zeros(0, dtype=bool)
    return kept_error_stats(err, after & np.isfinite(err))


def _results(
    values: dict[str, float], pre: str, t_s: np.ndarray, estimate: Table, truth: Table, options: MetricOptions
) -> dict[str, VelocityResult]:
    out = {}
    for axis in AXES:
        stats = mt.VelocityErrorStats(
            values[f"{pre}vel_rmse_{axis}"],
            values[f"{pre}vel_maxabs_{axis}"],
            values[f"{pre}vel_mean_{axis}"],
            _kept(t_s, estimate[f"{axis}_dot_rad_s"], truth[f"{axis}_dot_rad_s"], options)[3],
        )
        friction = None
        beta_key, fric_key = f"beta_{axis}_nm", f"friction_{axis}_nm"
        if beta_key in estimate and fric_key in truth:
            _, maxabs, mean, n = _kept(t_s, estimate[beta_key], truth[fric_key], options)
            friction = mt.ErrorStats(values[f"{pre}beta_rmse_{axis}"], maxabs, mean, n)
        out[axis] = VelocityResult(stats, values[f"{pre}vel_conv_{axis}_s"], friction)
    return out


def _run_values(
    run: RunRecord, sources: dict[str, Table], truth: Table | None, options: MetricOptions
) -> dict[str, float]:
    """Every metric of the record through :func:`heli_sim.batched_metrics.metrics_from_arrays`, the function
    the in-process and batched engines measure with (sources keyed ``s0``, ``s1`` …)."""
    t = run.t_s
    return metrics_from_arrays(record_period_s(t), run.tracking, run.command, truth, sources, options, t_s=t)


def estimate_results(
    t_s: np.ndarray, estimate: Table, truth: Table, options: MetricOptions
) -> dict[str, VelocityResult]:
    """Velocity error, convergence time and friction error of one estimate on both axes (samples where either
    side is non-finite dropped), by :func:`heli_sim.batched_metrics.metrics_from_arrays`."""
    t = np.asarray(t_s, dtype=float)
    values = metrics_from_arrays(record_period_s(t), None, None, truth, {"s0": estimate}, options, t_s=t)
    return _results(values, source_prefix("s0"), t, estimate, truth, options)


def estimate_result(
    t_s: np.ndarray, estimate: Table, truth: Table, axis: str, options: MetricOptions
) -> VelocityResult:
    """:func:`estimate_results` of one axis."""
    return estimate_results(t_s, estimate, truth, options)[axis]


def _velocity_results(run: RunRecord, truth: Table, options: MetricOptions) -> dict[str, dict[str, VelocityResult]]:
    labelled = estimate_sources(run)
    keys = {label: f"s{i}" for i, label in enumerate(labelled)}
    values = _run_values(run, {keys[label]: table for label, (_, table) in labelled.items()}, truth, options)
    return {
        label: _results(values, source_prefix(keys[label]), run.t_s, table, truth, options)
        for label, (_, table) in labelled.items()
    }


def _tracking(values: dict[str, float], axis: str, window: str) -> mt.TrackingMetrics:
    return mt.TrackingMetrics(
        values[f"ie_{axis}_{window}"], values[f"iae_{axis}_{window}"], values[f"mse_{axis}_{window}"]
    )


def record_reference(run: RunRecord, reference: VelocityReference | None = None) -> VelocityReference:
    """What the record's estimates are measured against: ``reference`` when given, else its plant truth, else
    the offline reference of its measurement (:func:`heli_sim.velocity_reference.velocity_reference`; not
    computed for a record without any estimate)."""
    if reference is not None:
        return reference
    if run.truth is None and not estimate_sources(run):
        return VelocityReference(NONE, None, "no estimate recorded", reference_label())
    return velocity_reference(run)


def compute_run_metrics(
    run: RunRecord, options: MetricOptions = DEFAULT_METRIC_OPTIONS, reference: VelocityReference | None = None
) -> RunMetrics:
    """Tracking metrics (whole run and from ``window_start_s``), velocity-estimate errors, PWM statistics of
    one aligned closed-loop record (:func:`heli_analysis.runs.load_run`). IE/IAE/MSE and the velocity errors
    are :func:`heli_sim.batched_metrics.metrics_from_arrays`' (the in-process and batched engines' function).
    The velocity errors are against :func:`record_reference` (``reference`` when given): plant truth, or for a
    record without it the offline reference, said in ``against``."""
    if run.tracking is None or run.command is None:
        raise ValueError(f"{run.name}: a closed-loop run needs command and tracking")
    values = _run_values(run, {}, run.truth, options)
    whole = {axis: _tracking(values, axis, "whole") for axis in AXES}
    window = {axis: _tracking(values, axis, "window") for axis in AXES}
    pwm = {axis: mt.pwm_stats(run.command[f"u_{axis}_pwm"], -options.pwm_limit, options.pwm_limit) for axis in AXES}
    against = record_reference(run, reference)
    if against.table is None:
        return RunMetrics(run, whole, window, {}, pwm, {}, against)
    return RunMetrics(
        run,
        whole,
        window,
        _velocity_results(run, against.table, options),
        pwm,
        {label: name for label, (name, _) in estimate_sources(run).items()},
        against,
    )


def compute_replay_metrics(
    run: RunRecord, options: MetricOptions = DEFAULT_METRIC_OPTIONS, reference: VelocityReference | None = None
) -> ReplayMetrics:
    """Every estimator of a replay bag against the copied plant truth, or without it against the offline
    reference (:func:`record_reference`; estimator name → axis → result; a name seen twice keeps its source
    label)."""
    out: dict[str, dict[str, VelocityResult]] = {}
    against = record_reference(run, reference)
    if against.table is not None:
        for label, (name, table) in estimate_sources(run).items():
            key = name if name not in out else label
            out[key] = estimate_results(run.t_s, table, against.table, options)
    return ReplayMetrics(run, out, against)


# ---------------------------------------------------------------- aggregation


def is_cnn(estimator: str | None) -> bool:
    """A CNN estimator (``cnn`` or a variant named ``cnn…``)."""
    return bool(estimator) and str(estimator).lower().startswith("cnn")


def is_cnn_scheme(run: RunRecord) -> bool:
    """A run of the paper's scheme fed by the CNN."""
    return run_group(run) == paper.GROUP_CNN


def case_key(case: int | None) -> tuple[bool, int | None]:
    """Sort key of cases: 1, 2, 3, then unknown."""
    return case is None, case


def sorted_by_case(results: list[RunMetrics]) -> list[RunMetrics]:
    """Runs by case (unknown last), group, name."""
    return sorted(results, key=lambda r: (r.run.case is None, r.run.case or 0, run_group(r.run), r.run.name))


def by_case(results: list[RunMetrics]) -> dict[int | None, list[RunMetrics]]:
    """Runs per case, in the order given."""
    out: dict[int | None, list[RunMetrics]] = defaultdict(list)
    for r in results:
        out[r.run.case].append(r)
    return out


def cells(results: list[RunMetrics]) -> dict[Cell, list[RunMetrics]]:
    """Runs per (case, group), in the order given."""
    out: dict[Cell, list[RunMetrics]] = defaultdict(list)
    for r in results:
        out[(r.run.case, run_group(r.run))].append(r)
    return out


def groups(results: list[RunMetrics]) -> list[str]:
    """The groups present, sorted."""
    return sorted({run_group(r.run) for r in results})


def mean_cells(results: list[RunMetrics], windowed: bool) -> dict[Cell, dict[str, mt.TrackingMetrics]]:
    """(case, group) → axis → tracking metrics averaged over the cell's runs (as in the tables)."""
    out: dict[Cell, dict[str, mt.TrackingMetrics]] = {}
    for key, runs in cells(results).items():
        out[key] = {}
        for axis in AXES:
            ms = [(r.window if windowed else r.whole)[axis] for r in runs]
            # an empty window (run shorter than window_start_s) has MSE NaN: it measures nothing
            ms = [m if math.isfinite(m.mse_rad2) else mt.TrackingMetrics(math.nan, math.nan, math.nan) for m in ms]
            out[key][axis] = mt.TrackingMetrics(
                float(np.mean([m.ie_rad_s for m in ms])),
                float(np.mean([m.iae_rad_s for m in ms])),
                float(np.mean([m.mse_rad2 for m in ms])),
            )
    return out


def versus_suffix(against: VelocityReference | None) -> str:
    """`` (vs offline reference (RTS))`` for results not against plant truth, '' for truth."""
    return "" if against is None or against.is_truth else f" ({against.versus})"


def versus_labels(items: list[RunMetrics] | list[ReplayMetrics]) -> str:
    """What the results' velocity errors are against, for a heading: ``truth``, ``offline reference (RTS)`` or
    both (``truth / offline reference (RTS)``); ``truth`` when there is none."""
    labels = [i.against.label for i in items if i.against is not None and i.against.table is not None]
    return " / ".join(dict.fromkeys(labels)) or "truth"


def convergence_entries(results: list[RunMetrics], replays: list[ReplayMetrics]) -> list[paper.ConvergenceEntry]:
    """Every CNN velocity estimate with plant truth (or the offline reference, said in the source): the
    CNN-scheme runs' estimate, CNN shadows of any run, CNN estimators of the replay bags."""
    out = []
    for r in results:
        vs = versus_suffix(r.against)
        for source, per_axis in r.velocity.items():
            if is_cnn(r.velocity_estimators.get(source)):
                for axis, v in per_axis.items():
                    out.append(
                        paper.ConvergenceEntry(
                            r.run.case, f"run {r.run.name} ({run_group(r.run)}), {source}{vs}", axis, v.convergence_s
                        )
                    )
    for rp in replays:
        vs = versus_suffix(rp.against)
        for name, per_axis in rp.estimators.items():
            if is_cnn(name):
                for axis, v in per_axis.items():
                    out.append(
                        paper.ConvergenceEntry(rp.run.case, f"replay {rp.label}, {name}{vs}", axis, v.convergence_s)
                    )
    return out
