"""Sweep files: a base scenario, axes, repeats and what to keep — validated like scenario files, every
mistake one line naming the file and the field.

    name: paper_robustness                 # required; the default output directory is runs/sweep-<name>
    description: free text
    base: ../bringup/scenarios/case2_feedforward_cnn.yaml   # a scenario file (relative to this file), a shipped
                                           # scenario's name (case2_feedforward_cnn) or a mapping
    set: {duration_s: 120}                 # overrides of every point (nested or dotted keys, as load_scenario)
    grid:                                  # the Cartesian product of its axes, in the order written
      plant.disturbance_case: [2, 3]                   # a list of values of a scenario field
      friction_scale: {range: [0.7, 1.3, 0.1]}         # range [start, stop, step] (stop included), or
                                                       # {linspace: [start, stop, count]}, or {values: [...]}
      method:                                          # choices: label -> overrides
        cnn: {controller: feedforward_estimates, estimator: cnn}
        integral_reconstructor: {controller: integral_reconstructor, estimator: null}
    random:                                # seeded sampling, combined with every grid point
      samples: 20
      seed: 7
      axes:
        plant.theta0_rad: {uniform: [0.8, 1.0]}        # uniform, loguniform, normal [mean, stddev],
        sensors.preset: {choice: [exact, realistic]}   # integers [low, high] (both included), choice
        plant.model.j_eq_p_kgm2: {relative: [0.8, 1.2], distribution: uniform}   # x the base's value
    repeats: 100                           # seeds per point (or seeds: [1, 2, 3])
    seed: 1                                # the seed of repeat r: derived from (seed, r), the same for every point
    keep: {trajectories: 2, bags: none}    # none | all | N (the first N runs) | {where: {axis: label}, first: N}
    metrics: {window_start_s: 45}          # heli_sim.batched_metrics.MetricOptions fields
    report: {group_by: [method, plant.disturbance_case], curve: friction_scale,
             compare: {a: cnn, b: integral_reconstructor},   # kind: study (default) | compare (make compare)
             pairwise: [cnn, kalman, pid+kalman]}   # every pair of these methods, same seed (optional)
    backend: batched                       # batched | inprocess | graph (the command line wins)
    engine: {exact_learned: false}         # true: the batched learned forward pass bitwise the scalar one

Any mapping of overrides (``set``, ``base``, a choice of a choice axis) may name a scenario fragment with
``include: FILE`` (relative to this file), e.g. a tuned controller ``{include: tuned/pid_kalman.yaml}``: the
fragment's fields, the mapping's own merged over them (:func:`heli_sim.scenario.resolve_include`).

An axis is a scenario field (dotted), the virtual ``friction_scale`` (the TRUE plant friction B_θ, B_ψ as a
multiple of the nominal B̄ of Table 4 / HeliParams; estimators and controller keep B̄), or a choice axis whose
labels stand for override mappings. A model parameter of the plant (``plant.model.<field>``, ``plant.<field>``,
``actuators.<field>``) or of the nominal model (``nominal_model.<field>``) can be a RELATIVE axis: ``{relative:
[0.8, 1.0, 1.2]}`` in the grid (or ``{relative: {linspace: [...]}}``), ``{relative: [low, high], distribution:
uniform | loguniform | normal}`` among the random axes (normal: [mean, stddev]); each value is the factor (the
label the results show) times that parameter's value in the base scenario with ``set`` applied — the base's
plant for a plant field, its nominal model for a nominal one (Table 4 unless the base says otherwise;
docs/decisions.md#plant-and-nominal-model). Model files named by a path are read relative to the base
scenario's file (those in ``set`` and the axes: relative to the sweep file) and inlined into every point, so
that run ids and bags hold the values. Every point of the product × random samples × repeats is a resolved
scenario (base ← set ← axes ← seed), validated by :func:`heli_sim.scenario.parse_scenario` before
anything runs, with a stable run id: the SHA-256 of its canonical JSON (name and description excluded). Runs
that differ only in the control method (``controller``, ``estimator``, ``shadow_estimators``) share a
``pair_id``: the pairs of the paired comparison.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.model_file import ACTUATOR_FIELDS, PARAMETER_NAMES, RigModel
from heli_common.model_params import PLANT_FLAT_FIELDS
from heli_common.params import B_PSI_NMS_RAD, B_THETA_NMS_RAD
from heli_sim.batched_metrics import MetricOptions
from heli_sim.scenario import (
    Scenario,
    ScenarioError,
    document_header,
    load_yaml,
    mapping_field,
    merge_overrides,
    parse_scenario,
    read_text,
    reject_unknown,
    resolve_include,
    upgrade_controller,
)
from heli_sim.scenario_models import (
    NOMINAL_SECTION,
    PLANT_MODEL_KEY,
    PLANT_SECTION,
    ModelSectionError,
    embed_model_files,
    scenario_models,
)
from heli_sim.shipped import scenario_source
from heli_sweep.report_settings import ReportSpec, parse_report

BACKENDS = ("batched", "inprocess", "graph")
DEFAULT_BACKEND = "batched"
FRICTION_SCALE = "friction_scale"
METHOD_FIELDS = ("controller", "estimator", "shadow_estimators")
NUMERIC_SPECS = ("range", "linspace", "values")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integers", "choice")
RELATIVE = "relative"
RELATIVE_DISTRIBUTIONS = ("uniform", "loguniform", "normal")
TOP_LEVEL = {
    "name",
    "description",
    "base",
    "set",
    "grid",
    "random",
    "repeats",
    "seed",
    "seeds",
    "keep",
    "metrics",
    "report",
    "backend",
    "engine",
}
RUN_ID_LENGTH = 16
MAX_POINTS = 1_000_000
AXIS_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


class SweepError(ValueError):
    """A sweep file is malformed; the message names the file and the field (or the point)."""


@dataclass(frozen=True)
class Axis:
    """One axis: its name, the label of each value (what the results table shows) and the overrides each
    value applies."""

    name: str
    labels: tuple[Any, ...]
    overrides: tuple[dict[str, Any], ...]
    choice: bool = False


@dataclass(frozen=True)
class RandomAxis:
    name: str
    distribution: str
    args: tuple[Any, ...]
    choice_overrides: tuple[dict[str, Any], ...] = ()
    reference: float | None = None  # a relative axis: the drawn factor times this value


@dataclass(frozen=True)
class Selector:
    """Which runs to keep something for: ``none``, ``all``, the first N, or those matching labels."""

    mode: str = "none"  # none | all | first | where
    first: int | None = None
    where: tuple[tuple[str, Any], ...] = ()

    def pick(self, points: Sequence[Point]) -> set[str]:
        if self.mode == "none":
            return set()
        chosen = [p for p in points if all(_same(p.labels.get(k), v) for k, v in self.where)]
        if self.first is not None:
            chosen = chosen[: self.first]
        return {p.run_id for p in chosen}


@dataclass
class SweepSpec:
    name: str
    description: str
    where: str
    base: dict[str, Any]
    base_source: str | None
    set: dict[str, Any]
    grid: list[Axis]
    random_axes: list[RandomAxis]
    random_samples: int
    random_seed: int
    seeds: list[int]
    keep_trajectories: Selector
    keep_bags: Selector
    metrics: MetricOptions
    report: ReportSpec
    backend: str | None
    source: dict[str, Any] = field(default_factory=dict)
    exact_learned: bool = False  # engine.exact_learned: the batched learned forward bitwise the scalar one
    files_dir: Path | None = None  # model files named in ``set`` and the axes are relative to it (the sweep's)

    @property
    def axis_names(self) -> list[str]:
        return [a.name for a in self.grid] + [a.name for a in self.random_axes]


@dataclass
class Point:
    """One run of a sweep: its position, labels, seed, resolved scenario and ids."""

    index: int
    labels: dict[str, Any]
    repeat: int
    seed: int
    scenario: dict[str, Any]
    run_id: str
    pair_id: str
    parsed: Scenario | None = None

    @property
    def name(self) -> str:
        return str(self.scenario["name"])


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)
        except (TypeError, ValueError):
            return False
    return a == b


def _fail(where: str, message: str) -> SweepError:
    return SweepError(f"sweep {where}: {message}")


def _mapping(value: Any, where: str, name: str, known: Iterable[str] | None = None) -> dict[str, Any]:
    return mapping_field(value, where, name, _fail, known)


def number_field(value: Any, where: str, name: str, fail: Callable[[str, str], Exception] = _fail) -> float:
    """A finite number (a sweep file's, or a tune file's with its ``fail``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(where, f"field '{name}' must be a finite number, got {value!r}")
    return float(value)


def integer_field(
    value: Any,
    where: str,
    name: str,
    low: int = 0,
    high: int | None = None,
    fail: Callable[[str, str], Exception] = _fail,
) -> int:
    """An integer in [low, high] (a sweep file's, or a tune file's with its ``fail``)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(where, f"field '{name}' must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        raise fail(where, f"field '{name}' = {value} must be in [{low}, {high if high is not None else '∞'}]")
    return int(value)


def _plain(value: Any, where: str, name: str) -> Any:
    """A scalar axis value (number, string, bool, null)."""
    if value is None or isinstance(value, (str, bool, int)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _fail(where, f"field '{name}' must be finite, got {value!r}")
        return value
    raise _fail(where, f"field '{name}' must be a number, string, true/false or null, got {type(value).__name__}")


def _axis_name(name: str, where: str, field_name: str) -> str:
    if not AXIS_NAME.match(name):
        raise _fail(
            where,
            f"field '{field_name}': axis name {name!r} must be a scenario field like "
            f"'plant.b_theta_nms_rad', '{FRICTION_SCALE}', or a label like 'method'",
        )
    if name in ("name", "description", "seed"):
        raise _fail(where, f"field '{field_name}': {name!r} cannot be an axis (seeds come from 'repeats' / 'seeds')")
    return name


def value_overrides(axis: str, value: Any) -> dict[str, Any]:
    """The scenario overrides of one value of a non-choice axis."""
    if axis == FRICTION_SCALE:
        return {
            "plant.b_theta_nms_rad": B_THETA_NMS_RAD * float(value),
            "plant.b_psi_nms_rad": B_PSI_NMS_RAD * float(value),
        }
    return {axis: value}


def relative_reference(axis: str, models: tuple[RigModel, RigModel]) -> float | None:
    """The value a relative axis multiplies — the parameter of the base's plant (``plant.model.<f>``,
    ``plant.<f>``, ``actuators.<f>``) or nominal model (``nominal_model.<f>``) — or None for an axis that is
    no model parameter."""
    plant, nominal = models
    head, _, rest = axis.partition(".")
    if head == NOMINAL_SECTION and rest in PARAMETER_NAMES:
        return nominal.values()[rest]
    if head == PLANT_SECTION and rest.startswith(f"{PLANT_MODEL_KEY}.") and rest[6:] in PARAMETER_NAMES:
        return plant.values()[rest[6:]]
    if (head == PLANT_SECTION and rest in PLANT_FLAT_FIELDS) or (head == "actuators" and rest in ACTUATOR_FIELDS):
        return plant.values()[rest]
    return None


def _reference(axis: str, models: tuple[RigModel, RigModel] | None, where: str, field_name: str) -> float:
    value = None if models is None else relative_reference(axis, models)
    if value is None:
        raise _fail(
            where,
            f"field '{field_name}': a relative axis must be a model parameter (plant.model.<p>, plant.<p>, "
            f"actuators.<p>, {NOMINAL_SECTION}.<p>; p one of {list(PARAMETER_NAMES)}), got {axis!r}",
        )
    return value


def _scaled(axis: str, factor: float, reference: float) -> dict[str, Any]:
    return {axis: float(factor) * reference}


def _overrides(value: Any, where: str, name: str, base_dir: Path | None) -> dict[str, Any]:
    """A mapping of scenario overrides, its ``include: FILE`` resolved (:func:`heli_sim.scenario.resolve_include`)."""
    return resolve_include(_mapping(value, where, name), base_dir, where, name, _fail)


def _choice_axis(name: str, value: Mapping[str, Any], where: str, field_name: str, base_dir: Path | None) -> Axis:
    labels, overrides = [], []
    for label, ov in value.items():
        if not isinstance(ov, Mapping):
            raise _fail(
                where,
                f"field '{field_name}.{label}' must be a mapping of scenario overrides (a choice axis), got {ov!r}",
            )
        labels.append(label)
        overrides.append(_overrides(ov, where, f"{field_name}.{label}", base_dir))
    if not labels:
        raise _fail(where, f"field '{field_name}' has no choices")
    return Axis(name, tuple(labels), tuple(overrides), choice=True)


def _values(spec: Any, where: str, name: str) -> list[Any]:
    if isinstance(spec, list):
        if not spec:
            raise _fail(where, f"field '{name}' is an empty list")
        return [_plain(v, where, f"{name}[{i}]") for i, v in enumerate(spec)]
    kind = next(iter(spec))
    args = spec[kind]
    if kind == "values":
        return _values(args, where, f"{name}.values")
    if not isinstance(args, list) or len(args) != 3:
        raise _fail(
            where, f"field '{name}.{kind}' must be a list [start, stop, {'step' if kind == 'range' else 'count'}]"
        )
    start, stop = number_field(args[0], where, f"{name}.{kind}[0]"), number_field(args[1], where, f"{name}.{kind}[1]")
    if kind == "range":
        step = number_field(args[2], where, f"{name}.range[2]")
        if step <= 0.0 or stop < start:
            raise _fail(where, f"field '{name}.range' needs start <= stop and step > 0, got {args}")
        count = int(math.floor((stop - start) / step + 1e-9)) + 1
        if count > MAX_POINTS:
            raise _fail(where, f"field '{name}.range' has {count} values (more than {MAX_POINTS})")
        return [round(start + i * step, 12) for i in range(count)]
    count = integer_field(args[2], where, f"{name}.linspace[2]", 1, MAX_POINTS)
    return [float(v) for v in np.linspace(start, stop, count)]


def _grid(value: Any, where: str, base_dir: Path | None, models: tuple[RigModel, RigModel] | None = None) -> list[Axis]:
    axes = []
    for name, spec in _mapping(value, where, "grid").items():
        field_name = f"grid.{name}"
        _axis_name(name, where, field_name)
        if isinstance(spec, Mapping) and set(spec) == {RELATIVE}:
            reference = _reference(name, models, where, field_name)
            raw = spec[RELATIVE]
            if not isinstance(raw, list) and not (
                isinstance(raw, Mapping) and len(raw) == 1 and next(iter(raw)) in NUMERIC_SPECS
            ):
                raise _fail(
                    where,
                    f"field '{field_name}.{RELATIVE}' must be a list of factors, {{range: ...}} or {{linspace: ...}}, "
                    f"got {raw!r}",
                )
            factors = _values(raw if isinstance(raw, list) else dict(raw), where, f"{field_name}.{RELATIVE}")
            for i, v in enumerate(factors):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise _fail(where, f"field '{field_name}.{RELATIVE}[{i}]' must be a number (a factor), got {v!r}")
            axes.append(Axis(name, tuple(factors), tuple(_scaled(name, f, reference) for f in factors)))
            continue
        if isinstance(spec, Mapping) and len(spec) == 1 and next(iter(spec)) in NUMERIC_SPECS:
            values = _values(dict(spec), where, field_name)
        elif isinstance(spec, Mapping):
            axes.append(_choice_axis(name, spec, where, field_name, base_dir))
            continue
        elif isinstance(spec, list):
            values = _values(spec, where, field_name)
        else:
            raise _fail(
                where,
                f"field '{field_name}' must be a list of values, {{range: ...}}, {{linspace: ...}} or "
                f"a mapping of choices, got {spec!r}",
            )
        if name == FRICTION_SCALE:
            for i, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0.0:
                    raise _fail(where, f"field '{field_name}[{i}]' must be a number >= 0, got {v!r}")
        axes.append(Axis(name, tuple(values), tuple(value_overrides(name, v) for v in values)))
    return axes


def _relative_random(
    name: str, spec: Mapping[str, Any], where: str, field_name: str, models: tuple[RigModel, RigModel] | None
) -> RandomAxis:
    """``{relative: [a, b], distribution: uniform | loguniform | normal}``: a factor drawn per run."""
    reject_unknown(spec, (RELATIVE, "distribution"), where, field_name, _fail)
    dist = spec.get("distribution", "uniform")
    if dist not in RELATIVE_DISTRIBUTIONS:
        raise _fail(
            where, f"field '{field_name}.distribution' must be one of {list(RELATIVE_DISTRIBUTIONS)}, got {dist!r}"
        )
    args = spec[RELATIVE]
    if not isinstance(args, list) or len(args) != 2:
        raise _fail(where, f"field '{field_name}.{RELATIVE}' must be a list of two numbers, got {args!r}")
    a, b = (number_field(v, where, f"{field_name}.{RELATIVE}[{i}]") for i, v in enumerate(args))
    if dist in ("uniform", "loguniform") and not a <= b:
        raise _fail(where, f"field '{field_name}.{RELATIVE}' needs low <= high, got {args}")
    if dist == "loguniform" and a <= 0.0:
        raise _fail(where, f"field '{field_name}.{RELATIVE}' needs low > 0 for loguniform, got {args}")
    if dist == "normal" and b < 0.0:
        raise _fail(where, f"field '{field_name}.{RELATIVE}' needs stddev >= 0 for normal, got {args}")
    return RandomAxis(name, dist, (a, b), reference=_reference(name, models, where, field_name))


def _random(
    value: Any, where: str, base_dir: Path | None, models: tuple[RigModel, RigModel] | None = None
) -> tuple[list[RandomAxis], int, int]:
    data = _mapping(value, where, "random", known=("samples", "seed", "axes"))
    if not data:
        return [], 1, 0
    samples = integer_field(data.get("samples", 1), where, "random.samples", 1, MAX_POINTS)
    seed = integer_field(data.get("seed", 0), where, "random.seed", 0, 2**63 - 1)
    axes = []
    for name, spec in _mapping(data.get("axes"), where, "random.axes").items():
        field_name = f"random.axes.{name}"
        _axis_name(name, where, field_name)
        if isinstance(spec, Mapping) and RELATIVE in spec:
            axes.append(_relative_random(name, spec, where, field_name, models))
            continue
        if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
            raise _fail(
                where,
                f"field '{field_name}' must be one of {{{', '.join(f'{d}: ...' for d in DISTRIBUTIONS)}}} "
                f"or {{{RELATIVE}: [low, high], distribution: ...}}, got {spec!r}",
            )
        dist, args = next(iter(spec.items()))
        if dist == "choice":
            if isinstance(args, Mapping):
                axis = _choice_axis(name, args, where, f"{field_name}.choice", base_dir)
                axes.append(RandomAxis(name, dist, axis.labels, axis.overrides))
            else:
                axes.append(RandomAxis(name, dist, tuple(_values(args, where, f"{field_name}.choice"))))
            continue
        if not isinstance(args, list) or len(args) != 2:
            raise _fail(where, f"field '{field_name}.{dist}' must be a list of two numbers, got {args!r}")
        a, b = (
            number_field(args[0], where, f"{field_name}.{dist}[0]"),
            number_field(args[1], where, f"{field_name}.{dist}[1]"),
        )
        if dist in ("uniform", "loguniform", "integers") and not a <= b:
            raise _fail(where, f"field '{field_name}.{dist}' needs low <= high, got {args}")
        if dist == "loguniform" and a <= 0.0:
            raise _fail(where, f"field '{field_name}.loguniform' needs low > 0, got {args}")
        if dist == "normal" and b < 0.0:
            raise _fail(where, f"field '{field_name}.normal' needs stddev >= 0, got {args}")
        if dist == "integers":
            a, b = (
                integer_field(args[0], where, f"{field_name}.integers[0]", -(2**62)),
                integer_field(args[1], where, f"{field_name}.integers[1]", -(2**62)),
            )
        axes.append(RandomAxis(name, dist, (a, b)))
    if not axes:
        raise _fail(where, "field 'random.axes' is empty (drop 'random' or give an axis)")
    return axes, samples, seed


def _selector(value: Any, where: str, name: str) -> Selector:
    if value is None or value == "none" or value is False:
        return Selector()
    if value == "all" or value is True:
        return Selector("all")
    if isinstance(value, int) and not isinstance(value, bool):
        return Selector("first", integer_field(value, where, name))
    if isinstance(value, Mapping):
        data = _mapping(value, where, name, known=("where", "first"))
        first = integer_field(data["first"], where, f"{name}.first") if "first" in data else None
        cond = tuple(
            (k, _plain(v, where, f"{name}.where.{k}"))
            for k, v in _mapping(data.get("where"), where, f"{name}.where").items()
        )
        return Selector("where", first, cond)
    raise _fail(where, f"field '{name}' must be none, all, a number of runs or {{where: ..., first: N}}, got {value!r}")


def _metrics(value: Any, where: str) -> MetricOptions:
    data = _mapping(value, where, "metrics", known=[f.name for f in fields(MetricOptions)])
    values = {k: number_field(v, where, f"metrics.{k}") for k, v in data.items()}
    for k, v in values.items():
        if v < 0.0:
            raise _fail(where, f"field 'metrics.{k}' must be >= 0, got {v}")
    return MetricOptions(**values)


def derive_seed(sweep_seed: int, repeat: int) -> int:
    """The run seed of repeat r (0 ≤ seed < 2³¹, the scenario field's range): the same for every point, so
    runs that differ only in their axes see the same disturbance schedule and sensor draws."""
    state = np.random.SeedSequence([int(sweep_seed), int(repeat)]).generate_state(1, dtype=np.uint32)
    return int(state[0]) & 0x7FFFFFFF


def parse_sweep(data: Any, where: str = "<memory>", base_dir: Path | None = None) -> SweepSpec:
    """Validate a loaded sweep document (the base scenario is read and checked here; the points are
    checked by :func:`expand`)."""
    data = _mapping(data, where, "<document>")
    name, description = document_header(data, where, TOP_LEVEL, _fail)
    base_value = data.get("base")
    base_source = None
    if isinstance(base_value, str):
        try:
            path = scenario_source(base_value, base_dir)  # a file, or a shipped scenario by name
        except ScenarioError as exc:
            raise _fail(where, f"field 'base': {exc}") from exc
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise _fail(where, f"field 'base': cannot read scenario {path}: {exc.strerror or exc}") from exc
        except UnicodeDecodeError as exc:
            raise _fail(where, f"field 'base': scenario {path} is not UTF-8 text (byte {exc.start})") from exc
        try:
            base = load_yaml(text, str(path))
        except ScenarioError as exc:
            raise _fail(where, f"field 'base': {exc}") from exc
        base = resolve_include(_mapping(base, where, "base"), path.parent, where, "base", _fail)
        base_source = str(path.resolve())
        where_base = str(path)
        base_files: Path | None = path.parent
    elif isinstance(base_value, Mapping):
        base, text, where_base = _overrides(base_value, where, "base", base_dir), "", f"{where}: base"
        base_files = base_dir
    else:
        raise _fail(where, f"field 'base' is required: a scenario file or a scenario mapping, got {base_value!r}")
    try:  # the legacy controller form as the {name, options} form, with its deprecation note
        base = upgrade_controller(base, where_base, text)
    except ScenarioError as exc:
        raise _fail(where, f"field 'base': {exc}") from exc
    try:  # the base's model files, read from its directory and inlined (docs/decisions.md#plant-and-nominal-model)
        base = embed_model_files(base, base_files)
    except ModelSectionError as exc:
        raise _fail(where, f"field 'base': {exc}") from exc
    overrides = _overrides(data.get("set"), where, "set", base_dir)
    models = _base_models(base, overrides, where, base_dir) if _has_relative(data) else None
    grid = _grid(data.get("grid"), where, base_dir, models)
    random_axes, samples, random_seed = _random(data.get("random"), where, base_dir, models)
    names = [a.name for a in grid] + [a.name for a in random_axes]
    if len(set(names)) != len(names):
        raise _fail(where, f"an axis appears twice: {names}")
    if "seeds" in data and "repeats" in data:
        raise _fail(where, "give 'repeats' (with 'seed') or 'seeds', not both")
    if "seeds" in data:
        raw = data["seeds"]
        if not isinstance(raw, list) or not raw:
            raise _fail(where, "field 'seeds' must be a non-empty list of integers")
        seeds = [integer_field(s, where, f"seeds[{i}]", 0, 2**31 - 1) for i, s in enumerate(raw)]
    else:
        repeats = integer_field(data.get("repeats", 1), where, "repeats", 1, MAX_POINTS)
        sweep_seed = integer_field(data.get("seed", 0), where, "seed", 0, 2**63 - 1)
        seeds = [derive_seed(sweep_seed, r) for r in range(repeats)]
    keep = _mapping(data.get("keep"), where, "keep", known=("trajectories", "bags"))
    engine = _mapping(data.get("engine"), where, "engine", known=("exact_learned",))
    exact_learned = engine.get("exact_learned", False)
    if not isinstance(exact_learned, bool):
        raise _fail(where, f"field 'engine.exact_learned' must be true or false, got {exact_learned!r}")
    backend = data.get("backend")
    if backend is not None and backend not in BACKENDS:
        raise _fail(where, f"field 'backend' must be one of {list(BACKENDS)}, got {backend!r}")
    spec = SweepSpec(
        name,
        description,
        where,
        base,
        base_source,
        overrides,
        grid,
        random_axes,
        samples,
        random_seed,
        seeds,
        _selector(keep.get("trajectories"), where, "keep.trajectories"),
        _selector(keep.get("bags"), where, "keep.bags"),
        _metrics(data.get("metrics"), where),
        parse_report(data.get("report"), where, _fail),
        backend,
        source=copy.deepcopy(data),
        exact_learned=exact_learned,
        files_dir=base_dir,
    )
    total = max(1, math.prod(len(a.labels) for a in grid)) * samples * len(seeds)
    if total > MAX_POINTS:
        raise _fail(where, f"the sweep has {total} runs (more than {MAX_POINTS})")
    return spec


def _has_relative(data: Mapping[str, Any]) -> bool:
    """Whether the sweep document has a relative axis (only then is the base's model resolved at parse)."""
    grid = data.get("grid")
    random = data.get("random")
    axes = list(grid.values()) if isinstance(grid, Mapping) else []
    if isinstance(random, Mapping) and isinstance(random.get("axes"), Mapping):
        axes += list(random["axes"].values())
    return any(isinstance(a, Mapping) and RELATIVE in a for a in axes)


def _base_models(
    base: Mapping[str, Any], overrides: Mapping[str, Any], where: str, files_dir: Path | None
) -> tuple[RigModel, RigModel]:
    """The plant's and the nominal model of the base scenario with ``set`` applied: what relative axes multiply."""
    try:
        resolved = embed_model_files(merge_overrides(base, overrides), files_dir)
        return scenario_models(resolved)
    except (ModelSectionError, ScenarioError) as exc:
        raise _fail(where, f"relative axes: the base scenario with 'set': {exc}") from exc


def with_base_overrides(spec: SweepSpec, overrides: Mapping[str, Any], overrides_from: str = "--set") -> SweepSpec:
    """The sweep with ``overrides`` (dotted keys, :func:`~heli_sim.scenario.merge_overrides`) merged into its base
    scenario, under ``set`` and the axes; a field they break is named like a file's (``sweep x.yaml with
    --set: field ...``). Where the base needs its axes to be complete, :func:`expand` checks every point."""
    if not overrides:
        return spec
    new = copy.copy(spec)
    new.base = merge_overrides(spec.base, overrides)
    try:
        parse_scenario(merge_overrides(new.base, new.set), where="resolved")
    except ScenarioError as exc:
        try:
            parse_scenario(merge_overrides(spec.base, spec.set), where="resolved")
        except ScenarioError:
            return new
        message = str(exc).removeprefix("scenario resolved: ")
        raise SweepError(f"sweep {spec.where} with {overrides_from}: base scenario: {message}") from exc
    return new


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (paths in it are relative to its directory)."""
    path = Path(path)
    text = read_text(path, SweepError, "sweep")
    try:
        data = load_yaml(text, str(path))
    except ScenarioError as exc:
        raise SweepError(str(exc).replace("scenario ", "sweep ", 1)) from exc
    return parse_sweep(data, str(path), path.parent)


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def _digest(value: Any) -> str:
    return hashlib.sha256(canonical(value).encode("utf-8")).hexdigest()[:RUN_ID_LENGTH]


def run_id_of(scenario: Mapping[str, Any]) -> str:
    """The stable id of a resolved scenario: its canonical JSON without name and description, hashed."""
    return _digest({k: v for k, v in scenario.items() if k not in ("name", "description")})


def pair_id_of(scenario: Mapping[str, Any]) -> str:
    """Runs that differ only in the control method (scheme, or the controller and its options in the catalogue
    form ``controller: NAME`` / ``{name, options}``; estimator, shadows) share this id."""
    rest = {k: v for k, v in scenario.items() if k not in ("name", "description", *METHOD_FIELDS)}
    section = scenario.get("controller") or {}
    if isinstance(section, str) or "name" in section:  # the catalogue form: name + options are the method
        section = {}
    controller = {k: v for k, v in _flat(section).items() if k != "scheme"}
    return _digest([rest, controller])


def _flat(value: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in value.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _sample(rng: np.random.Generator, axis: RandomAxis) -> tuple[Any, dict[str, Any]]:
    d, args = axis.distribution, axis.args
    if d == "choice":
        i = int(rng.integers(len(args)))
        if axis.choice_overrides:
            return args[i], axis.choice_overrides[i]
        value = args[i]
    elif d == "uniform":
        value = float(rng.uniform(args[0], args[1]))
    elif d == "loguniform":
        value = float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
    elif d == "normal":
        value = float(rng.normal(args[0], args[1]))
    else:
        value = int(rng.integers(args[0], args[1] + 1))
    if axis.reference is not None:  # a relative axis: the label is the factor
        return value, _scaled(axis.name, value, axis.reference)
    return value, value_overrides(axis.name, value)


def expand(spec: SweepSpec, validate: bool = True) -> list[Point]:
    """Every run of the sweep, in plan order (grid product, then random sample, then repeat), resolved and
    (``validate``) parsed; a point whose scenario is invalid raises a :class:`SweepError` naming the point."""
    rng = np.random.default_rng(spec.random_seed)
    samples = []
    for _ in range(spec.random_samples if spec.random_axes else 1):
        samples.append([_sample(rng, a) for a in spec.random_axes])
    base = merge_overrides(spec.base, spec.set) if spec.set else copy.deepcopy(spec.base)
    base = _inlined(base, spec.files_dir, spec.where, "set")
    points: list[Point] = []
    seen: dict[str, int] = {}
    combos = itertools.product(*[range(len(a.labels)) for a in spec.grid])
    for combo in combos:
        grid_labels = {a.name: a.labels[i] for a, i in zip(spec.grid, combo, strict=True)}
        grid_over = [a.overrides[i] for a, i in zip(spec.grid, combo, strict=True)]
        for sample in samples:
            labels = dict(grid_labels) | {a.name: v for a, (v, _) in zip(spec.random_axes, sample, strict=True)}
            scenario = base
            for ov in grid_over + [ov for _, ov in sample]:
                scenario = merge_overrides(scenario, ov)
            scenario = _inlined(scenario, spec.files_dir, spec.where, describe_labels(labels))
            for repeat, seed in enumerate(spec.seeds):
                resolved = merge_overrides(scenario, {"seed": seed})
                resolved.pop("name", None)
                rid = run_id_of(resolved)
                resolved = {"name": f"{spec.name}-{rid[:12]}"} | resolved
                index = len(points)
                point = Point(index, dict(labels), repeat, seed, resolved, rid, pair_id_of(resolved))
                where = f"{spec.where}: point {index} ({describe_labels(labels, repeat)})"
                if rid in seen:
                    raise SweepError(f"{where} is the same run as point {seen[rid]} (identical resolved scenarios)")
                seen[rid] = index
                if validate:
                    try:
                        point.parsed = parse_scenario(
                            copy.deepcopy(resolved), where="resolved", source_text=canonical(resolved)
                        )
                    except ScenarioError as exc:
                        raise SweepError(f"sweep {where}: {exc}") from exc
                points.append(point)
    return points


def _inlined(scenario: dict[str, Any], files_dir: Path | None, where: str, what: str) -> dict[str, Any]:
    """The scenario with model files named by a path (in ``set`` or an axis: relative to the sweep file)
    inlined, so that a point's run id and its bag hold the values."""
    try:
        return embed_model_files(scenario, files_dir)
    except ModelSectionError as exc:
        raise SweepError(f"sweep {where}: {what}: {exc}") from exc


def describe_labels(labels: Mapping[str, Any], repeat: int | None = None) -> str:
    parts = [f"{k}={v}" for k, v in labels.items()]
    if repeat is not None:
        parts.append(f"repeat {repeat}")
    return ", ".join(parts) or "the base scenario"


def resolved_document(spec: SweepSpec, n_points: int) -> dict[str, Any]:
    """What ``sweep.yaml`` of a sweep directory holds: the file as written, the base scenario inlined, the
    seeds and the number of runs."""
    doc = copy.deepcopy(spec.source)
    doc["base"] = copy.deepcopy(spec.base)
    doc.pop("repeats", None)
    doc.pop("seed", None)
    doc["seeds"] = list(spec.seeds)
    doc["_resolved"] = {"base_source": spec.base_source, "sweep_file": spec.where, "runs": n_points}
    return doc
