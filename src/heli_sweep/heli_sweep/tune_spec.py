"""Tune files (``sweeps/tune_*.yaml``): which controller ``heli-sil tune`` tunes, fed by which estimator, which
of its options over which ranges, on which validation plants, by which objective, with which budget —
validated like sweep files, every mistake one line naming the file and the field (exit 3).

    name: tune_pid_kalman                  # required; the default output directory is runs/tune-<name>
    description: free text
    controller: pid                        # any catalogue entry or plug-in (entry point heli_sil.controllers)
    estimator: kalman                      # NAME, {name, options}, or null for a controller that reads none
    options: {anti_windup: true}           # options held fixed (every other option: the entry's default)
    parametrisation: poles                 # optional: tune this parametrisation's parameters instead of options
    tune:                                  # what is tuned: an option (or parameter) -> its search range
      omega_theta_rad_s: {}                          # the ParamSpec's bounds; log scale when positive and wide
      omega_psi_rad_s: {range: [1.0, 60.0], log: true}   # inside the ParamSpec's bounds
      anti_windup: {}                                # true/false and choices: categorical
    plants: tune_plants.yaml               # the validation plants: a file (relative to this one) or a mapping,
                                           # a sweep's base/set/grid/random/repeats/seed(s)/metrics (spec.py)
    objective:
      metrics: [iae_theta_window, iae_psi_window]    # per plant: the mean of these ...
      reference: {controller: feedforward_estimates, estimator: truth}   # ... each ÷ the reference's (null: raw)
      aggregate: mean                      # over the plants: mean | cvar (mean of the worst cvar_fraction)
      cvar_fraction: 0.1
      failure_score: 100                   # a failed run, or a larger score, scores this
    budget: {trials: 200, parallel: 8}     # trials (completed ones count), asked and run together per round
    sampler: {seed: 26, startup_trials: 16}   # Optuna's TPE, seeded; random for the first startup_trials
    backend: batched                       # batched | inprocess | graph (the command line wins)

The tuned method replaces the plants' controller, estimator and shadow estimators (the plants may not set them);
a trial's runs are the plants' points with ``controller: {name, options}`` of its options
(:meth:`TuneSpec.plants_for`). Ranges: a numeric option's search range lies inside its
:class:`~heli_common.paramspec.ParamSpec` bounds (an option without bounds needs ``range``); ``log`` defaults to
true when the range is positive and spans two decades or more ("wide"). The objective itself is
:mod:`heli_sweep.tune_objective`; the study :mod:`heli_sweep.tune_study`.
"""

from __future__ import annotations

import copy
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_common.paramspec import ParameterValidationError, ParamSpec
from heli_controller.core.catalogue import ControllerPluginError, controller_entry
from heli_controller.core.contract import ControllerEntry, Parametrisation
from heli_sim.batched_metrics import metric_names
from heli_sim.scenario import ScenarioError, document_header, load_yaml, mapping_field, merge_overrides, read_text
from heli_sweep.spec import (
    BACKENDS,
    METHOD_FIELDS,
    Point,
    SweepError,
    SweepSpec,
    canonical,
    expand,
    integer_field,
    number_field,
    parse_sweep,
)
from heli_sweep.tune_objective import AGGREGATES, DEFAULT_METRICS, ObjectiveSpec

TOP_LEVEL = {
    "name",
    "description",
    "controller",
    "estimator",
    "options",
    "parametrisation",
    "tune",
    "plants",
    "objective",
    "budget",
    "sampler",
    "backend",
}
PLANT_FIELDS = {"base", "set", "grid", "random", "repeats", "seed", "seeds", "metrics", "engine"}
DEFAULT_PARALLEL = 8
DEFAULT_STARTUP_TRIALS = 10
DEFAULT_FAILURE_SCORE = 100.0
DEFAULT_CVAR_FRACTION = 0.1
WIDE_RATIO = 100.0  # a positive range at least this wide (two decades) is searched on a log scale
MAX_TRIALS = 1_000_000
KIND_FLOAT, KIND_INT, KIND_CATEGORICAL = "float", "int", "categorical"


class TuneError(SweepError):
    """A tune file is malformed; the message names the file and the field."""


def _fail(where: str, message: str) -> TuneError:
    return TuneError(f"tune {where}: {message}")


@dataclass(frozen=True)
class Tunable:
    """One tuned option (or parameter of the parametrisation): its search range and scale."""

    name: str
    kind: str  # float | int | categorical
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] = ()
    bounds: tuple[float | None, float | None] = (None, None)  # the ParamSpec's

    def position(self, value: Any) -> float | None:
        """Where ``value`` lies in the range, 0 (low) … 1 (high), on the scale searched (log or linear); None
        for a categorical option."""
        if self.kind == KIND_CATEGORICAL or self.low is None or self.high is None or self.high <= self.low:
            return None
        if self.log:
            return (math.log(float(value)) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (float(value) - self.low) / (self.high - self.low)


@dataclass
class TuneSpec:
    name: str
    description: str
    where: str
    controller: str
    estimator: Any  # None, a name or {name, options}: the scenario field
    options: dict[str, Any]  # held fixed
    parametrisation: Parametrisation | None
    tunables: list[Tunable]
    plants: SweepSpec
    objective: ObjectiveSpec
    trials: int
    parallel: int
    sampler_seed: int
    startup_trials: int
    backend: str | None
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tunables]

    def options_of(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The controller options of a trial's values: the fixed options, and the values themselves or, with a
        parametrisation, the options it maps them to."""
        tuned = self.parametrisation.to_options(values) if self.parametrisation else dict(values)
        return dict(self.options) | tuned

    def method(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The scenario overrides of the tuned method with a trial's values."""
        return method_overrides(self.controller, self.options_of(values), self.estimator)

    def reference_method(self) -> dict[str, Any] | None:
        return self.objective.reference

    def plants_for(self, method: Mapping[str, Any]) -> SweepSpec:
        """The validation plants run by ``method`` (scenario overrides from :meth:`method`): the plants' base
        without its own controller, estimator and shadows, ``method`` over the plants' ``set``."""
        new = copy.copy(self.plants)
        new.base = {k: v for k, v in self.plants.base.items() if k not in METHOD_FIELDS}
        new.set = merge_overrides(self.plants.set, method)
        return new

    def points(self, method: Mapping[str, Any]) -> list[Point]:
        """Every plant's run of ``method``, validated (:func:`heli_sweep.spec.expand`)."""
        return expand(self.plants_for(method))

    def defaults(self) -> dict[str, Any]:
        """The tuned options' (parameters') default values."""
        specs = _tunable_specs(controller_entry(self.controller), self.parametrisation)
        return {t.name: specs[t.name].default for t in self.tunables}

    def fingerprint(self) -> str:
        """What the trials of one study must share: the method (controller, estimator, fixed options,
        parametrisation), the plants and the objective — not the ranges, the budget or the sampler, which may
        change between runs of one study ("widen and go on")."""
        identity = {
            "controller": self.controller,
            "estimator": self.estimator,
            "options": self.options,
            "parametrisation": self.parametrisation.name if self.parametrisation else None,
            "plants": {
                "base": self.plants.base,
                "set": self.plants.set,
                "grid": [(a.name, a.labels, a.overrides) for a in self.plants.grid],
                "random": [(a.name, a.distribution, a.args) for a in self.plants.random_axes],
                "samples": self.plants.random_samples,
                "random_seed": self.plants.random_seed,
                "seeds": self.plants.seeds,
                "metrics": vars(self.plants.metrics),
            },
            "objective": vars(self.objective),
        }
        return hashlib.sha256(canonical(identity).encode("utf-8")).hexdigest()[:16]


def method_overrides(controller: str, options: Mapping[str, Any], estimator: Any) -> dict[str, Any]:
    """A control method as scenario overrides: ``controller: {name, options}``, the estimator, no shadows."""
    return {
        "controller": {"name": controller, "options": dict(options)},
        "estimator": copy.deepcopy(estimator),
        "shadow_estimators": [],
    }


def _tunable_specs(entry: ControllerEntry, parametrisation: Parametrisation | None) -> dict[str, ParamSpec]:
    return {s.name: s for s in (parametrisation.params if parametrisation else entry.options)}


def _entry(name: Any, where: str, field_name: str) -> ControllerEntry:
    if not isinstance(name, str):
        raise _fail(where, f"field '{field_name}' must be a controller name like 'pid', got {name!r}")
    try:
        return controller_entry(name)
    except (ValueError, ControllerPluginError) as exc:
        raise _fail(where, f"field '{field_name}': {exc}") from exc


def _tunable(name: str, value: Any, spec: ParamSpec, where: str) -> Tunable:
    field_name = f"tune.{name}"
    data = mapping_field(value, where, field_name, _fail, known=("range", "log", "choices"))
    default = spec.default
    if isinstance(default, bool) or spec.choices:
        allowed = tuple(spec.choices) if spec.choices else (False, True)
        if "range" in data or "log" in data:
            raise _fail(where, f"field '{field_name}': a categorical option takes 'choices' (a subset of {allowed})")
        choices = data.get("choices", list(allowed))
        if not isinstance(choices, list) or not choices or any(c not in allowed for c in choices):
            raise _fail(where, f"field '{field_name}.choices' must be a non-empty subset of {list(allowed)}")
        return Tunable(name, KIND_CATEGORICAL, choices=tuple(choices))
    if isinstance(default, list) or not isinstance(default, (int, float)):
        raise _fail(where, f"field '{field_name}': option of type {type(default).__name__} cannot be tuned")
    if "choices" in data:
        raise _fail(where, f"field '{field_name}.choices': a numeric option takes 'range' [low, high]")
    kind = KIND_INT if isinstance(default, int) else KIND_FLOAT
    bounds = (spec.min_value, spec.max_value)
    if "range" in data:
        rng = data["range"]
        if not isinstance(rng, list) or len(rng) != 2:
            raise _fail(where, f"field '{field_name}.range' must be a list [low, high], got {rng!r}")
        if kind == KIND_INT:
            low: float = integer_field(rng[0], where, f"{field_name}.range[0]", -(2**62), fail=_fail)
            high: float = integer_field(rng[1], where, f"{field_name}.range[1]", -(2**62), fail=_fail)
        else:
            low = number_field(rng[0], where, f"{field_name}.range[0]", _fail)
            high = number_field(rng[1], where, f"{field_name}.range[1]", _fail)
        if not low < high:
            raise _fail(where, f"field '{field_name}.range' needs low < high, got {rng}")
        if (bounds[0] is not None and low < bounds[0]) or (bounds[1] is not None and high > bounds[1]):
            raise _fail(
                where,
                f"field '{field_name}.range' = {rng} is outside the option's range "
                f"[{_bound(bounds[0], '-∞')}, {_bound(bounds[1], '∞')}] ({spec.description})",
            )
    else:
        if bounds[0] is None or bounds[1] is None:
            raise _fail(where, f"field '{field_name}' needs a 'range' [low, high]: the option has no bounds")
        low, high = float(bounds[0]), float(bounds[1])
        if kind == KIND_INT:
            low, high = int(math.ceil(low)), int(math.floor(high))
    log = data.get("log", low > 0.0 and high / low >= WIDE_RATIO)
    if not isinstance(log, bool):
        raise _fail(where, f"field '{field_name}.log' must be true or false, got {log!r}")
    if log and not low > 0.0:
        raise _fail(where, f"field '{field_name}.log': a log scale needs low > 0, got [{low}, {high}]")
    return Tunable(name, kind, float(low), float(high), log, bounds=bounds)


def _bound(value: float | None, infinite: str) -> str:
    return infinite if value is None else f"{value:g}"


def _estimator(value: Any, where: str, field_name: str) -> Any:
    if value is None or isinstance(value, str):
        return value
    data = mapping_field(value, where, field_name, _fail, known=("name", "options"))
    return data


def _reference(value: Any, where: str) -> dict[str, Any] | None:
    if value is None:
        return None
    data = mapping_field(value, where, "objective.reference", _fail, known=("controller", "estimator", "options"))
    entry = _entry(data.get("controller"), where, "objective.reference.controller")
    options = mapping_field(data.get("options"), where, "objective.reference.options", _fail)
    try:
        entry.resolve_options(options, where="field 'objective.reference.options'")
    except ParameterValidationError as exc:
        raise _fail(where, str(exc)) from exc
    return method_overrides(
        entry.name, options, _estimator(data.get("estimator"), where, "objective.reference.estimator")
    )


def _objective(value: Any, where: str) -> ObjectiveSpec:
    known = ("metrics", "reference", "aggregate", "cvar_fraction", "failure_score")
    data = mapping_field(value, where, "objective", _fail, known)
    metrics = data.get("metrics", list(DEFAULT_METRICS))
    names = set(metric_names())
    if not isinstance(metrics, list) or not metrics or any(m not in names for m in metrics):
        raise _fail(where, f"field 'objective.metrics' must be a non-empty list of metric names, got {metrics!r}")
    aggregate = data.get("aggregate", AGGREGATES[0])
    if aggregate not in AGGREGATES:
        raise _fail(where, f"field 'objective.aggregate' must be one of {list(AGGREGATES)}, got {aggregate!r}")
    fraction = number_field(data.get("cvar_fraction", DEFAULT_CVAR_FRACTION), where, "objective.cvar_fraction", _fail)
    if not 0.0 < fraction <= 1.0:
        raise _fail(where, f"field 'objective.cvar_fraction' must be in (0, 1], got {fraction}")
    failure = number_field(data.get("failure_score", DEFAULT_FAILURE_SCORE), where, "objective.failure_score", _fail)
    if not failure > 0.0:
        raise _fail(where, f"field 'objective.failure_score' must be > 0, got {failure}")
    reference = _reference(data.get("reference"), where) if "reference" in data else None
    return ObjectiveSpec(tuple(metrics), reference, aggregate, fraction, failure)


def _plants(value: Any, where: str, base_dir: Path | None, name: str) -> SweepSpec:
    plants_where, plants_dir = where, base_dir
    if isinstance(value, str):
        path = Path(value) if Path(value).is_absolute() or base_dir is None else base_dir / value
        try:
            value = load_yaml(read_text(path, ScenarioError, "plants"), str(path))
        except ScenarioError as exc:
            raise _fail(where, f"field 'plants': {str(exc).removeprefix('scenario ')}") from exc
        plants_where, plants_dir = f"{where} (plants {path})", path.parent
    data = mapping_field(value, where, "plants", _fail, PLANT_FIELDS)
    if not data:
        raise _fail(where, "field 'plants' is required: the validation plants (a file or a mapping)")
    for key in _method_keys(data):
        raise _fail(where, f"field 'plants.{key}': the method is the tune file's 'controller' and 'estimator'")
    try:
        return parse_sweep({"name": name, **data}, plants_where, plants_dir)
    except SweepError as exc:
        raise _fail(where, "field 'plants': " + str(exc).removeprefix(f"sweep {plants_where}: ")) from exc


def _method_keys(plants: Mapping[str, Any]) -> list[str]:
    """Where the plants section sets a method field (controller, estimator, shadows): not allowed."""
    found: list[str] = []

    def check(overrides: Any, path: str) -> None:
        if isinstance(overrides, Mapping):
            found.extend(f"{path}.{k}" for k in overrides if str(k).split(".")[0] in METHOD_FIELDS)

    check(plants.get("set"), "set")
    for section in ("grid", "random"):
        axes = plants.get(section) or {}
        if section == "random" and isinstance(axes, Mapping):
            axes = axes.get("axes") or {}
        if not isinstance(axes, Mapping):
            continue
        for axis, spec in axes.items():
            if str(axis).split(".")[0] in METHOD_FIELDS:
                found.append(f"{section}.{axis}")
            if isinstance(spec, Mapping):
                choices = spec.get("choice") if section == "random" else spec
                if isinstance(choices, Mapping):
                    for label, ov in choices.items():
                        check(ov, f"{section}.{axis}.{label}")
    return found


def parse_tune(data: Any, where: str = "<memory>", base_dir: Path | None = None) -> TuneSpec:
    """Validate a loaded tune document: every field, the method and the reference on every plant (expanded
    and parsed like a sweep's points)."""
    data = mapping_field(data, where, "<document>", _fail)
    name, description = document_header(data, where, TOP_LEVEL, _fail)
    entry = _entry(data.get("controller"), where, "controller")
    estimator = _estimator(data.get("estimator"), where, "estimator")
    options = mapping_field(data.get("options"), where, "options", _fail)
    parametrisation = None
    if data.get("parametrisation") is not None:
        try:
            parametrisation = entry.parametrisation(str(data["parametrisation"]))
        except ValueError as exc:
            raise _fail(where, f"field 'parametrisation': {exc}") from exc
    specs = _tunable_specs(entry, parametrisation)
    tune = mapping_field(data.get("tune"), where, "tune", _fail)
    if not tune:
        raise _fail(where, "field 'tune' names no option to tune")
    tunables = []
    for key, value in tune.items():
        if key not in specs:
            what = f"parametrisation {parametrisation.name!r}" if parametrisation else f"controller {entry.name!r}"
            raise _fail(
                where,
                f"field 'tune.{key}': {what} has no {'parameter' if parametrisation else 'option'} "
                f"{key!r}; tunable: {sorted(specs)}",
            )
        tunables.append(_tunable(key, value, specs[key], where))
    set_by_parametrisation = set(parametrisation.to_options({})) if parametrisation else set()
    for key in options:
        if key in tune:
            raise _fail(where, f"field 'options.{key}': the option is tuned (field 'tune.{key}'), not fixed")
        if key in set_by_parametrisation:
            raise _fail(where, f"field 'options.{key}': parametrisation {parametrisation.name!r} sets it")  # type: ignore[union-attr]
    try:
        entry.resolve_options(options, where="field 'options'")
    except ParameterValidationError as exc:
        raise _fail(where, str(exc)) from exc
    budget = mapping_field(data.get("budget"), where, "budget", _fail, known=("trials", "parallel"))
    if "trials" not in budget:
        raise _fail(where, "field 'budget.trials' is required: the number of trials (at least 1)")
    trials = integer_field(budget["trials"], where, "budget.trials", 1, MAX_TRIALS, _fail)
    parallel = integer_field(budget.get("parallel", DEFAULT_PARALLEL), where, "budget.parallel", 1, 4096, _fail)
    sampler = mapping_field(data.get("sampler"), where, "sampler", _fail, known=("seed", "startup_trials"))
    seed = integer_field(sampler.get("seed", 0), where, "sampler.seed", 0, 2**32 - 1, _fail)
    startup = integer_field(
        sampler.get("startup_trials", DEFAULT_STARTUP_TRIALS), where, "sampler.startup_trials", 0, MAX_TRIALS, _fail
    )
    backend = data.get("backend")
    if backend is not None and backend not in BACKENDS:
        raise _fail(where, f"field 'backend' must be one of {list(BACKENDS)}, got {backend!r}")
    spec = TuneSpec(
        name,
        description,
        where,
        entry.name,
        estimator,
        dict(options),
        parametrisation,
        tunables,
        _plants(data.get("plants"), where, base_dir, name),
        _objective(data.get("objective"), where),
        trials,
        parallel,
        seed,
        startup,
        backend,
        source=copy.deepcopy(data),
    )
    _check_methods(spec)
    return spec


def _check_methods(spec: TuneSpec) -> None:
    """The tuned method (at its defaults and at every range's ends) and the reference run on every plant."""
    cases: list[tuple[str, dict[str, Any]]] = [("the tuned controller", spec.method(spec.defaults()))]
    for end in ("low", "high"):
        values = spec.defaults() | {
            t.name: (t.choices[0] if end == "low" else t.choices[-1])
            if t.kind == KIND_CATEGORICAL
            else (int(getattr(t, end)) if t.kind == KIND_INT else getattr(t, end))
            for t in spec.tunables
        }
        try:
            cases.append((f"the tuned controller at the {end} ends of the ranges", spec.method(values)))
        except ValueError as exc:  # a parametrisation refusing its own range
            raise _fail(spec.where, f"field 'tune': at the {end} ends of the ranges: {exc}") from exc
    reference = spec.reference_method()
    if reference is not None:
        cases.append(("the objective's reference", reference))
    for what, method in cases:
        try:
            spec.points(method)
        except SweepError as exc:
            message = str(exc).removeprefix(f"sweep {spec.plants.where}: ")
            raise _fail(spec.where, f"{what}: {message.replace('scenario resolved: ', '')}") from exc


def load_tune(path: str | Path, trials: int | None = None) -> TuneSpec:
    """Read and validate a tune file (paths in it relative to its directory); ``trials`` replaces the budget's
    (``--trials``)."""
    path = Path(path)
    text = read_text(path, TuneError, "tune")
    try:
        data = load_yaml(text, str(path))
    except ScenarioError as exc:
        raise TuneError(str(exc).replace("scenario ", "tune ", 1)) from exc
    spec = parse_tune(data, str(path), path.parent)
    if trials is not None:
        spec.trials = integer_field(trials, str(path), "--trials", 1, MAX_TRIALS, _fail)
    return spec


def edge_warnings(spec: TuneSpec, values: Mapping[str, Any], margin: float = 0.02) -> list[str]:
    """A line per tuned option whose value lies within ``margin`` (2 %) of an edge of its range, on the
    scale searched (log or linear): the optimum may lie outside the range."""
    out = []
    for t in spec.tunables:
        if t.name not in values:
            continue
        pos = t.position(values[t.name])
        if pos is None:
            continue
        for edge, near in (("lower", pos <= margin), ("upper", pos >= 1.0 - margin)):
            if near:
                out.append(
                    f"{t.name} = {values[t.name]:.6g} lies within {margin:.0%} of the {edge} edge of its range "
                    f"[{t.low:g}, {t.high:g}]{' (log scale)' if t.log else ''}: widen the range in the tune file "
                    "and run the same command again (the study goes on)"
                )
    return out


def tunable_table(tunables: Sequence[Tunable]) -> list[dict[str, Any]]:
    """The search space as plain data (the report's and summary.json's)."""
    return [
        {"name": t.name, "kind": t.kind, "low": t.low, "high": t.high, "log": t.log, "choices": list(t.choices)}
        for t in tunables
    ]
