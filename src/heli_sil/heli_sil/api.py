"""The public Python API of heli-sil: what a bringup script may rely on (README, "Python API").

Scenarios are built in code or read from files and validated exactly as ``heli-sil run`` validates a file;
runs go through the ROS graph (:func:`run`) or in process (:func:`run_inprocess`); sweeps through
:func:`run_sweep`. A run's result (:class:`Run`) gives its :class:`RunRecord` (read from the bag for a graph
run), its metrics and its summary. Names here are stable within a minor version; every other module of the
testbed is internal and may change.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_analysis.run_metrics import MetricOptions, RunMetrics, compute_run_metrics
from heli_bringup.supervisor import RunResult, default_run_dir, run_scenario
from heli_common.record import CLOSED_LOOP_REQUIRED, RunRecord
from heli_sim.config import LOOP_CONTROLLER
from heli_sim.scenario import Scenario, ScenarioError, merge_overrides, parse_set, upgrade_controller
from heli_sim.scenario import load_scenario as _load_scenario_file
from heli_sim.scenario import scenario_from_mapping as _scenario_from_mapping
from heli_sim.scenario_run import run_inprocess as _run_config_inprocess
from heli_sim.shipped import scenario_source, shipped_scenario
from heli_sim.velocity_reference import velocity_reference
from heli_sweep.runner import SweepOptions, SweepOutcome
from heli_sweep.runner import run_sweep as _run_sweep
from heli_sweep.spec import SweepError, SweepSpec, load_sweep, with_base_overrides

__all__ = [
    "MetricOptions",
    "Run",
    "RunMetrics",
    "RunRecord",
    "Scenario",
    "ScenarioError",
    "SweepError",
    "SweepOutcome",
    "build_scenario",
    "load_scenario",
    "parse_set",
    "run",
    "run_inprocess",
    "run_sweep",
    "shipped_scenario",
    "with_overrides",
]

DEFAULT_RUNS_DIR = Path("runs")
OPEN_LOOP_REQUIRED = ("measurement", "command")
# What the ``controller=`` keyword takes: a catalogue name or a whole section ``{name, options, pwm_limits}``.
ControllerSection = str | Mapping[str, Any]


def build_scenario(
    fields: Mapping[str, Any] | None = None, /, overrides: Mapping[str, Any] | None = None, **more: Any
) -> Scenario:
    """A scenario built in code: the fields a scenario file would hold (a mapping and/or keywords, e.g.
    ``build_scenario(name="x", duration_s=10, plant={"disturbance_case": 2})``), then ``overrides`` (dotted keys
    such as ``"plant.disturbance_case"``), validated exactly like a file; raises :class:`ScenarioError`. The
    controller is a field like the others: ``controller="lqr"`` or ``controller={"name": "pid", "options":
    {...}}``."""
    base = upgrade_controller(dict(fields or {}), "<code>")
    return _scenario_from_mapping(merge_overrides(base, upgrade_controller(more, "<code>")), overrides, where="<code>")


def _controller_replaced(controller: ControllerSection | None) -> dict[str, Any]:
    """The section the ``controller=`` keyword sets: all of it, as ``heli-sil run --controller`` does."""
    if controller is None:
        return {}
    return {"controller": controller if isinstance(controller, str) else dict(controller)}


def load_scenario(
    source: str | os.PathLike[str],
    overrides: Mapping[str, Any] | None = None,
    *,
    controller: ControllerSection | None = None,
) -> Scenario:
    """A scenario file, or a shipped scenario by name (``"case2_feedforward_cnn"``), with ``overrides`` (dotted
    keys) applied; ``controller`` (a name, or ``{name, options, pwm_limits}``) replaces the scenario's whole
    controller section first, as ``heli-sil run --controller`` does (an override naming another controller,
    ``{"controller.name": "lqr"}``, does the same: docs/decisions.md#naming-a-controller); raises
    :class:`ScenarioError` naming the file and the field."""
    replace = _controller_replaced(controller)
    return _load_scenario_file(scenario_source(source), overrides, "overrides", replace=replace)


def with_overrides(
    scenario: Scenario, overrides: Mapping[str, Any] | None = None, *, controller: ControllerSection | None = None
) -> Scenario:
    """The scenario with ``controller`` (replacing its controller section, as in :func:`load_scenario`) and
    ``overrides`` (dotted keys) applied, validated again."""
    data = scenario.mapping() | _controller_replaced(controller)
    return _scenario_from_mapping(data, overrides, where=scenario.name)


@dataclass
class Run:
    """The result of one run. ``graph`` is the supervisor's account of a graph run (message counts, wall time,
    failure); an in-process run has none and no bag."""

    scenario: Scenario
    exit_code: int
    run_dir: Path | None = None
    bag_path: Path | None = None
    graph: RunResult | None = None
    _record: RunRecord | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.exit_code == 0

    def record(self) -> RunRecord:
        """The run's record: read from the bag (on the steps every required topic has) for a graph run, kept
        from memory for an in-process one."""
        if self._record is None:
            if self.bag_path is None:
                raise ValueError(f"run {self.scenario.name} has neither a record nor a bag")
            required = CLOSED_LOOP_REQUIRED if self.scenario.loop == LOOP_CONTROLLER else OPEN_LOOP_REQUIRED
            self._record = RunRecord.from_bag(self.bag_path).aligned(required)
        return self._record

    def metrics(self, options: MetricOptions | None = None) -> RunMetrics:
        """Tracking metrics (IE, IAE, MSE per axis, whole run and tracking window), velocity-estimate errors and
        PWM statistics of a closed-loop run (``heli-sil report`` computes the same). Without plant truth in the
        record (a rig's bag), the velocity errors are against the offline reference of its measurement with the
        run's nominal model and sensors, and ``against`` says so (docs/decisions.md#bags-without-truth)."""
        record = self.record()
        reference = None
        if record.truth is None:
            config = self.scenario.config
            reference = velocity_reference(record, nominal=config.nominal, sensors=config.plant.config.sensors)
        return compute_run_metrics(record, options or MetricOptions(), reference)

    def summary(self) -> str:
        """What ``heli-sil run`` prints for a graph run; steps and tracking metrics for an in-process run."""
        if self.graph is not None:
            return self.graph.summary()
        lines = [f"scenario      : {self.scenario.name} (in process)", f"steps         : {self.scenario.n_steps}"]
        if self.scenario.loop == LOOP_CONTROLLER:
            m, start = self.metrics(), MetricOptions().window_start_s
            for axis in m.whole:
                window = (
                    f", {m.window[axis].iae_rad_s:.4g} from {start:g} s" if self.scenario.duration_s > start else ""
                )
                lines.append(f"IAE {axis:<9s} : {m.whole[axis].iae_rad_s:.4g} rad·s{window}")
        return "\n".join(lines)


def _resolve(
    scenario: Scenario | str | os.PathLike[str],
    overrides: Mapping[str, Any] | None,
    controller: ControllerSection | None,
) -> Scenario:
    if isinstance(scenario, Scenario):
        if not overrides and controller is None:
            return scenario
        return with_overrides(scenario, overrides, controller=controller)
    return load_scenario(scenario, overrides, controller=controller)


def run(
    scenario: Scenario | str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    layout: str | None = None,
    realtime: bool | None = None,
    domain_id: int | None = None,
    view: bool | int | None = None,
    controller: ControllerSection | None = None,
    overrides: Mapping[str, Any] | None = None,
    echo: bool = False,
) -> Run:
    """Run a scenario (or a file, or a shipped name) through the ROS graph into ``out`` (default
    ``runs/<name>-<time>``; it must not exist): ``layout`` ``"separate"`` or ``"composed"``, ``realtime`` the
    plant's wall-clock pacing instead of lockstep, ``domain_id`` a ROS domain instead of a free one,
    ``view`` the live Foxglove viewer (``True``: on its default port; an int: on that port, 0 a free one),
    ``controller`` a controller replacing the scenario's (a name or ``{name, options}``, as ``--controller``),
    ``overrides`` any other field; ``echo`` prints the bringup's log lines. Returns when every process has
    stopped; a failed run is a :class:`Run` whose ``exit_code`` is not 0 (``graph.failure`` says why)."""
    extra: dict[str, Any] = dict(overrides or {})
    if layout is not None:
        extra["layout"] = layout
    if realtime is not None:
        extra["mode"] = "realtime" if realtime else "lockstep"
    if view is not None and view is not False:
        extra["view.enabled"] = True
        if not isinstance(view, bool):
            extra["view.port"] = int(view)
    resolved = _resolve(scenario, extra, controller)
    run_dir = Path(out) if out is not None else default_run_dir(DEFAULT_RUNS_DIR, resolved)
    if run_dir.exists():
        raise FileExistsError(f"run directory {run_dir} exists already")
    result = run_scenario(resolved, run_dir, domain_id=domain_id, echo=echo)
    return Run(resolved, result.exit_code, result.run_dir, result.bag_path, result)


def run_inprocess(
    scenario: Scenario | str | os.PathLike[str],
    *,
    controller: ControllerSection | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Run:
    """Run a scenario in this process with the same cores as the graph (no ROS; the graph's bag equals this
    record to 1e-9); ``controller`` and ``overrides`` as in :func:`run`."""
    resolved = _resolve(scenario, overrides, controller)
    record = _run_config_inprocess(resolved.config, resolved.mapping())
    return Run(resolved, 0, _record=record)


def run_sweep(
    sweep: str | os.PathLike[str] | SweepSpec,
    out: str | os.PathLike[str] | None = None,
    *,
    backend: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    jobs: int | None = None,
    max_runs: int | None = None,
    progress: bool = False,
    report: bool = True,
) -> SweepOutcome:
    """Run a sweep file (or spec) into ``out`` (default ``runs/sweep-<name>``), resumable: finished runs are
    skipped. ``backend`` ``"batched"``, ``"inprocess"`` or ``"graph"`` (default: the file's, else batched);
    ``overrides`` apply to the base scenario, under the sweep's ``set`` and axes (``heli-sil sweep run --set``);
    raises :class:`SweepError` / :class:`ScenarioError` for a bad file."""
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(Path(sweep))
    spec = with_base_overrides(spec, overrides or {}, "overrides")
    directory = Path(out) if out is not None else DEFAULT_RUNS_DIR / f"sweep-{spec.name}"
    opts = SweepOptions(directory, backend=backend, progress=progress, report=report, max_runs=max_runs)
    if jobs is not None:
        opts.jobs = max(1, jobs)
    return _run_sweep(spec, opts)
