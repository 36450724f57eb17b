"""Scenario files (YAML): one run of the testbed, validated field by field before anything starts.

A scenario names the run, its timing, the plant (same parameter names, units and ranges as the ``plant``
node; its true model, and the nominal model the controller and estimators use, from fields or model files:
:mod:`heli_sim.scenario_models`), what closes the loop (the scripted open-loop commander or the feedforward-GPI
controller), the estimator (picked by name) and estimators run in shadow. Example: ``bringup/scenarios/*.yaml``;
docs/running.md ("Scenario files") lists every field. Any unknown or ill-typed field fails with a message
naming it, e.g. ``scenario openloop.yaml: field 'plant.disturbance_case' = 4 is above its maximum 3``.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from heli_common.execution import EXECUTOR_CHOICES, LAYOUT_SEPARATE, LAYOUTS, MODES
from heli_common.model_file import RigModel
from heli_common.model_params import NOMINAL_PARAMS, NOMINAL_PREFIX, nominal_parameters, plant_parameters
from heli_common.params import PwmLimits
from heli_common.paramspec import ParameterValidationError, ParamSpec, spec_defaults, validate_value
from heli_common.realtime import RealtimeConfig, realtime_config
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES
from heli_common.sensing import ACTUATOR_PARAMS, SENSOR_PARAMS, flatten, sensor_config
from heli_common.timing import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_TS_S, is_whole_multiple
from heli_common.view_config import ViewConfig, view_config
from heli_controller.core.catalogue import ControllerPluginError, controller_entry
from heli_controller.core.controller import ControllerConfig, controller_param_specs
from heli_controller.core.gpi_schemes import gpi_option_specs
from heli_controller.core.references import reference_from_mapping
from heli_controller.scripted import COMMANDER_PARAMS
from heli_estimator.core.registry import EstimatorPluginError, estimator_entry, needs_truth
from heli_plant.plant_config import PLANT_PARAMS, PlantSetup
from heli_sim.config import (
    LOOP_CONTROLLER,
    LOOP_TYPES,
    ControllerChoice,
    EstimatorChoice,
    ExternalPlant,
    RunConfig,
)
from heli_sim.scenario_models import (
    NOMINAL_SECTION,
    PLANT_MODEL_KEY,
    ModelSectionError,
    embed_model_files,
    names_a_file,
    nominal_model,
    plant_model,
)

NAME_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")
ESTIMATOR_NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]*$")
EXTERNAL_ESTIMATOR_NAME = "external"
MAX_NESTING = 32
# Fields set by the bringup itself, not by a scenario.
PLANT_FIELDS_FROM_TOP = (
    "n_steps",
    "ts_s",
    "dt_s",
    "mode",
    "autostart",
    "sensor_seed",
    "command_timeout_s",
    "watchdog_s",
    "min_publishers.command",
    *(s.name for s in SENSOR_PARAMS + ACTUATOR_PARAMS + NOMINAL_PARAMS),
)
COMMANDER_FIELDS_FROM_TOP = ("ts_s",)

TOP_SPECS = {
    "ts_s": ParamSpec("ts_s", DEFAULT_TS_S, "control sample period Ts [s]", 1e-4, 1.0),
    "dt_s": ParamSpec("dt_s", DEFAULT_DT_S, "plant RK4 step [s]", 1e-5, 0.1),
    "duration_s": ParamSpec("duration_s", DEFAULT_DURATION_S, "simulated duration [s]", 1e-3, 1e6),
    "mode": ParamSpec("mode", "lockstep", "lockstep or realtime", choices=MODES),
    "executor": ParamSpec("executor", "events", "rclpy executor of every node", choices=EXECUTOR_CHOICES),
    "layout": ParamSpec(
        "layout",
        LAYOUT_SEPARATE,
        "process layout: one process per node, or all nodes in one process and one executor",
        choices=LAYOUTS,
    ),
    "seed": ParamSpec("seed", 0, "run seed (default for the disturbance seed)", 0, 2**31 - 1),
}
TIMEOUT_SPECS = {
    "startup_s": ParamSpec("startup_s", 60.0, "wall time allowed for all nodes to come up and match [s]", 0.1, 3600.0),
    "command_s": ParamSpec("command_s", 5.0, "lockstep: wall time the plant waits for a command [s]", 0.01, 3600.0),
    "drain_s": ParamSpec("drain_s", 30.0, "wall time the recorder may take to finish after the plant [s]", 0.1, 3600.0),
    "run_s": ParamSpec("run_s", 0.0, "wall-time limit of the whole run, 0 = none [s]", 0.0, 1e6),
    "watchdog_s": ParamSpec(
        "watchdog_s",
        0.0,
        "realtime: the plant's command watchdog, zero PWM after this long without a valid command, 0 = 2·Ts [s]",
        0.0,
        3600.0,
    ),
}
TOP_LEVEL_KEYS = {
    "name",
    "description",
    *TOP_SPECS,
    "plant",
    "sensors",
    "actuators",
    NOMINAL_SECTION,
    "loop",
    "scripted",
    "controller",
    "reference",
    "estimator",
    "shadow_estimators",
    "timeouts",
    "view",
    "realtime",
}


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the typed run (:class:`~heli_sim.config.RunConfig`) plus what only the bringup
    uses (name, mode, executor, timeouts, the source text recorded in the bag)."""

    name: str
    description: str
    dt_s: float
    duration_s: float
    mode: str
    executor: str
    seed: int
    config: RunConfig
    plant_node: dict[str, Any]  # the plant node's parameters (physics + mode, timeout, autostart)
    timeouts: dict[str, float]
    source_text: str = ""
    layout: str = LAYOUT_SEPARATE
    view: ViewConfig = ViewConfig()
    realtime: RealtimeConfig = RealtimeConfig()  # the loop processes' scheduling, memory locking, gc, CPUs

    @property
    def ts_s(self) -> float:
        return self.config.ts_s

    @property
    def n_steps(self) -> int:
        return self.config.n_steps

    @property
    def loop(self) -> str:
        return self.config.loop

    @property
    def estimator(self) -> EstimatorChoice | None:
        return self.config.estimator

    @property
    def external_plant(self) -> ExternalPlant | None:
        """The plant the user starts (``plant: {external: true}``), or None: heli-sil's plant node."""
        return self.config.external_plant

    @property
    def shadow_estimators(self) -> tuple[EstimatorChoice, ...]:
        return self.config.shadows

    def estimator_names(self) -> list[str]:
        return self.config.estimator_names()

    def mapping(self) -> dict[str, Any]:
        """The scenario as a mapping (its source text parsed), e.g. to label a run record."""
        data = load_yaml(self.source_text, "<scenario>") if self.source_text else {}
        return data if isinstance(data, dict) else {}


def _fail(where: str, message: str) -> ScenarioError:
    return ScenarioError(f"scenario {where}: {message}")


def mapping_field(
    value: Any,
    where: str,
    field_name: str,
    fail: Callable[[str, str], Exception] = _fail,
    known: Iterable[str] | None = None,
) -> dict[str, Any]:
    """A field that must be a mapping with string keys, as a dict (``None``: empty), with only ``known`` keys
    when given (:func:`reject_unknown`); anything else raises ``fail(where, message)`` naming the field
    (scenario files here, sweep and tune files in ``heli_sweep``)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise fail(where, f"field '{field_name}' must be a mapping, got {type(value).__name__}")
    for key in value:
        if not isinstance(key, str):
            raise fail(where, f"field '{field_name}': keys must be strings, got {key!r}")
    if known is not None:
        reject_unknown(value, known, where, field_name, fail)
    return dict(value)


def reject_unknown(
    data: Mapping[str, Any],
    known: Iterable[str],
    where: str,
    field_name: str = "",
    fail: Callable[[str, str], Exception] = _fail,
) -> None:
    """``fail(where, "unknown field(s) ['<field_name>.<key>', ...]; known: a, b")`` when ``data`` has a key not in
    ``known`` (no ``field_name``: the document's top level, the keys alone)."""
    known = sorted(set(known))
    unknown = sorted(set(data) - set(known))
    if unknown:
        names = [f"{field_name}.{k}" if field_name else k for k in unknown]
        raise fail(where, f"unknown field(s) {names}; known: {', '.join(known)}")


def document_header(
    data: Mapping[str, Any], where: str, known: Iterable[str], fail: Callable[[str, str], Exception] = _fail
) -> tuple[str, str]:
    """The top level of a document (a scenario file here, a sweep file in ``heli_sweep.spec``), already a
    mapping (:func:`mapping_field`): only ``known`` fields, a ``name`` (letters, digits, '_', '-', '.') and an
    optional string ``description``; returns ``(name, description)``. A mistake raises ``fail(where, message)``
    naming the field."""
    reject_unknown(data, known, where, fail=fail)
    name = data.get("name")
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise fail(where, f"field 'name' is required: letters, digits, '_', '-', '.', got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail(where, "field 'description' must be a string")
    return name, description


def _check_keys(value: Any, where: str, path: str, depth: int = 0) -> None:
    """Every mapping key of the document is a string (YAML allows others), and nesting stays sane."""
    if depth > MAX_NESTING:
        raise _fail(where, f"field '{path or '<document>'}' is nested deeper than {MAX_NESTING} levels")
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                raise _fail(where, f"field '{path or '<document>'}': keys must be strings, got {key!r}")
            _check_keys(item, where, f"{path}.{key}" if path else key, depth + 1)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_keys(item, where, f"{path}[{i}]", depth + 1)


def _validate_section(
    values: Mapping[str, Any], specs: list[ParamSpec], where: str, section: str, reserved: tuple[str, ...]
) -> dict[str, Any]:
    by_name = {s.name: s for s in specs}
    out = {}
    for key, value in values.items():
        if key.startswith(NOMINAL_PREFIX) and key in reserved:
            raise _fail(where, f"field '{section}.{key}' is set from the top-level field '{NOMINAL_SECTION}'")
        if key in reserved:
            raise _fail(where, f"field '{section}.{key}' is set by the bringup from the top-level fields")
        if key not in by_name or key.startswith("min_subscribers."):
            allowed = sorted(k for k in by_name if k not in reserved and not k.startswith("min_subscribers."))
            raise _fail(where, f"unknown field '{section}.{key}'; known: {allowed}")
        try:
            out[key] = validate_value(by_name[key], value, where="field")
        except ParameterValidationError as exc:
            raise _fail(where, str(exc).replace("field '", f"field '{section}.", 1)) from exc
    return out


def _estimator_choice(value: Any, where: str, field_name: str) -> EstimatorChoice:
    if isinstance(value, str):
        value = {"name": value}
    value = mapping_field(value, where, field_name, known=("name", "options", "external"))
    external = value.get("external", False)
    if not isinstance(external, bool):
        raise _fail(where, f"field '{field_name}.external' must be true or false, got {external!r}")
    if external:
        if field_name != "estimator":
            raise _fail(where, f"field '{field_name}.external': only the estimator in the loop can be external")
        if value.get("options"):
            raise _fail(where, f"field '{field_name}.options': an external estimator takes its options itself")
        label = value.get("name", EXTERNAL_ESTIMATOR_NAME)
        if not isinstance(label, str) or not ESTIMATOR_NAME_PATTERN.match(label):
            raise _fail(where, f"field '{field_name}.name' must be a name like 'my_observer', got {label!r}")
        return EstimatorChoice(label, {}, external=True)
    name = value.get("name")
    if not isinstance(name, str) or not ESTIMATOR_NAME_PATTERN.match(name):
        raise _fail(where, f"field '{field_name}.name' must be an estimator name like 'cnn', got {name!r}")
    try:
        entry = estimator_entry(name)
    except (ValueError, EstimatorPluginError) as exc:
        raise _fail(where, f"field '{field_name}.name': {exc}") from exc
    try:
        options = entry.resolve_options(
            mapping_field(value.get("options"), where, f"{field_name}.options"), where=f"field '{field_name}.options'"
        )
    except ParameterValidationError as exc:
        raise _fail(where, str(exc)) from exc
    return EstimatorChoice(name, options)


def estimator_choice(
    name: str, options: Mapping[str, Any] | None = None, where: str = "command line"
) -> EstimatorChoice:
    """A validated estimator choice outside a scenario file (``--estimator NAME``, replay)."""
    return _estimator_choice({"name": name, "options": dict(options or {})}, where, "estimator")


CONTROLLER_KEYS = ("name", "options", "external", "pwm_limits")
EXTERNAL_CONTROLLER_NAME = "external"
DEFAULT_CONTROLLER = SCHEME_FEEDFORWARD_ESTIMATES  # a scenario with loop: controller and no controller section
LEGACY_NAME_KEY = "scheme"
# The settings the legacy form ``controller: {scheme, ...}`` held beside the scheme (ControllerConfig's fields):
# the GPI options (these), the PWM limits (kept), the reference (moved to the top) and Ts (set by the bringup).
LEGACY_OPTION_KEYS = tuple(
    f.name for f in dataclasses.fields(ControllerConfig) if f.name not in ("scheme", "ts_s", "pwm_limits", "reference")
)


class ScenarioDeprecationWarning(FutureWarning):
    """A scenario (or an override) uses a form that still works but is going: the legacy controller form
    ``controller: {scheme: ...}`` (docs/decisions.md#naming-a-controller). Shown once per file (or per calling line)."""


_FILE_WARNING_REGISTRIES: dict[str, dict[Any, Any]] = {}


def _deprecated(message: str, where: str, source_text: str = "") -> None:
    """One :class:`ScenarioDeprecationWarning`. For a file (``where``, with its ``source_text``): attributed to
    ``scenario <file>`` at its ``controller:`` line, once per file — one line on stderr
    (``scenario x.yaml:7: ScenarioDeprecationWarning: ...``: the label is no source file the warnings module
    would quote a line of). Else: to the first calling line outside the testbed's packages (``heli_*``), once per
    line, the message prefixed by ``scenario <where>:`` when ``where`` is given."""
    if source_text and Path(where).is_file():
        match = re.search(r"^controller\s*:", source_text, re.M)
        lineno = source_text.count("\n", 0, match.start()) + 1 if match else 1
        registry = _FILE_WARNING_REGISTRIES.setdefault(str(Path(where).resolve()), {})
        warnings.warn_explicit(message, ScenarioDeprecationWarning, f"scenario {where}", lineno, registry=registry)
        return
    message = f"scenario {where}: {message}" if where else message
    frame = sys._getframe(1)
    while frame.f_back is not None and str(frame.f_globals.get("__name__", "")).startswith("heli_"):
        frame = frame.f_back
    warnings.warn_explicit(
        message,
        ScenarioDeprecationWarning,
        frame.f_code.co_filename,
        frame.f_lineno,
        registry=frame.f_globals.setdefault("__warningregistry__", {}),
    )


def is_legacy_controller(section: Any) -> bool:
    """The legacy form: a non-empty ``controller`` mapping naming none of ``name``, ``options``, ``external``
    (``{scheme: integral_reconstructor, theta_gains: {...}}``, or only GPI settings: the paper's scheme)."""
    return (
        isinstance(section, Mapping)
        and bool(section)
        and all(isinstance(k, str) for k in section)  # else not a form at all: the parser names the key
        and not any(k in section for k in ("name", "options", "external"))
    )


def _legacy_validated(section: Mapping[str, Any], where: str) -> ControllerConfig:
    """The legacy section checked as it always was (:class:`ControllerConfig` and the node's ranges), so that a
    mistake names the field as written (``controller.theta_gains.k3``), not its new place."""
    if "ts_s" in section:
        raise _fail(where, "field 'controller.ts_s' is set by the bringup from the top-level field 'ts_s'")
    try:
        values = copy.deepcopy(dict(section)) | {"ts_s": DEFAULT_TS_S}  # from_mapping may write into nested ones
        legacy = ControllerConfig.from_mapping(values, where="field 'controller'")
        values = legacy.to_parameters()
        for spec in controller_param_specs():  # the node's descriptor ranges (e.g. the gains')
            try:
                validate_value(spec, values[spec.name], where="field")
            except ParameterValidationError as exc:
                raise ValueError(str(exc).replace("field '", "field 'controller.", 1)) from exc
    except ValueError as exc:
        raise _fail(where, str(exc)) from exc
    return legacy


def _upgraded(data: Mapping[str, Any], where: str) -> tuple[dict[str, Any], str]:
    """:func:`upgrade_controller` without the warning: the document and the warning's text ("" for a document
    not in the legacy form)."""
    out = dict(data)
    section = out.get("controller")
    if not is_legacy_controller(section):
        return out, ""
    assert isinstance(section, Mapping)
    legacy = _legacy_validated(section, where)
    scheme_options = {spec.name.split(".")[0] for spec in gpi_option_specs(legacy.scheme)}
    converted: dict[str, Any] = {"name": legacy.scheme}
    options: dict[str, Any] = {}
    reference: dict[str, Any] = {}
    for key, value in section.items():
        head, _, rest = key.partition(".")
        target = reference if head == "reference" else converted if head == "pwm_limits" else options
        if head == LEGACY_NAME_KEY or (target is options and head not in scheme_options):
            continue  # the name; or a setting the scheme never read (theta_dot0_rad_s of feedforward_estimates)
        if target is options:
            options[key] = copy.deepcopy(value)
        elif rest:  # a dotted key of the legacy form: nested in its new place
            _set_path(target, ([] if target is reference else [head]) + rest.split("."), value)
        elif target is reference:
            reference = _merged(reference, mapping_field(value, where, "controller.reference"))
        else:
            target[head] = _merged(target.get(head) or {}, mapping_field(value, where, "controller.pwm_limits"))
    if options:
        converted["options"] = options
    if reference:
        if out.get("reference") is not None:
            raise _fail(where, "field 'reference': give the reference once ('reference' or 'controller.reference')")
        out["reference"] = reference
    out["controller"] = converted
    written = "".join(f", {k}: {{...}}" for k in ("options", "pwm_limits") if k in converted)
    hint = f" (heli-sil run {where} --print-scenario prints it converted)" if Path(where).is_file() else ""
    note = (
        f"the legacy controller form 'controller: {{{LEGACY_NAME_KEY}: {legacy.scheme}, ...}}' is deprecated: "
        f"write 'controller: {{name: {legacy.scheme}{written}}}'"
        + (" and the reference as the top-level 'reference'" if reference else "")
        + hint
    )
    return out, note


def upgrade_controller(data: Mapping[str, Any], where: str = "<memory>", source_text: str = "") -> dict[str, Any]:
    """The document with a legacy ``controller: {scheme: S, <GPI settings>, pwm_limits, reference}`` in the
    ``{name, options}`` form, meaning the same run (docs/decisions.md#naming-a-controller): ``name: S``
    (default the paper's scheme), the GPI settings as written under ``options`` (``theta_dot0_rad_s`` /
    ``psi_dot0_rad_s`` dropped for ``feedforward_estimates``, which never read them), ``pwm_limits`` kept,
    ``reference`` moved to the top-level ``reference`` (a Bezier reference there). Validated first as the
    legacy form was, a mistake naming the field as written; one :class:`ScenarioDeprecationWarning` naming
    ``where``. Any other document: a shallow copy."""
    out, note = _upgraded(data, where)
    if note:
        _deprecated(note, where, source_text)
    return out


def _pwm_limits(value: Any, where: str, default: PwmLimits) -> PwmLimits:
    """``controller.pwm_limits``: each field not given is the nominal model's limit (±100 by default)."""
    given = mapping_field(value, where, "controller.pwm_limits")
    try:
        return ControllerConfig.from_mapping(
            {"pwm_limits": dataclasses.asdict(default) | given}, where="field 'controller'"
        ).pwm_limits
    except ValueError as exc:
        raise _fail(where, str(exc)) from exc


def _controller_options(value: Any, where: str) -> dict[str, Any]:
    """``controller.options`` with nested mappings as dotted names: ``{theta_gains: {k3: 11}}`` is
    ``{"theta_gains.k3": 11}`` (what ``--set controller.options.theta_gains.k3=11`` builds); a name given both
    ways is a mistake naming it."""
    out: dict[str, Any] = {}

    def walk(mapping: Mapping[str, Any], prefix: str) -> None:
        for key, item in mapping.items():
            name = f"{prefix}{key}"
            if isinstance(item, Mapping):
                walk(item, f"{name}.")
            elif name in out:
                raise _fail(where, f"field 'controller.options.{name}' is given twice (nested and dotted)")
            else:
                out[name] = item

    walk(mapping_field(value, where, "controller.options"), "")
    return out


def _controller_choice(data: Mapping[str, Any], where: str, nominal: RigModel) -> ControllerChoice:
    """``controller: NAME`` or ``controller: {name, options, pwm_limits}`` (any catalogue entry; no section: the
    paper's scheme, :data:`DEFAULT_CONTROLLER`), or ``controller: {external: true, name}`` (a node the user
    starts); the legacy form is converted before (:func:`upgrade_controller`). Plus the top-level ``reference``.
    The PWM limits not given are the nominal model's (docs/decisions.md#plant-and-nominal-model)."""
    raw = data.get("controller")
    controller = {"name": raw} if isinstance(raw, str) else mapping_field(raw, where, "controller")
    if not controller:
        controller = {"name": DEFAULT_CONTROLLER}
    if "ts_s" in controller:
        raise _fail(where, "field 'controller.ts_s' is set by the bringup from the top-level field 'ts_s'")
    reject_unknown(controller, CONTROLLER_KEYS, where, "controller")
    external = controller.get("external", False)
    if not isinstance(external, bool):
        raise _fail(where, f"field 'controller.external' must be true or false, got {external!r}")
    name = controller.get("name", EXTERNAL_CONTROLLER_NAME if external else None)
    if not isinstance(name, str) or not ESTIMATOR_NAME_PATTERN.match(name):
        raise _fail(where, f"field 'controller.name' must be a controller name like 'lqr', got {name!r}")
    limits = _pwm_limits(controller.get("pwm_limits"), where, nominal.limits)
    if external:
        if controller.get("options"):
            raise _fail(where, "field 'controller.options': an external controller takes its options itself")
        choice = ControllerChoice(name, {}, external=True, reads_estimate=False, pwm_limits=limits)
    else:
        try:
            entry = controller_entry(name)
        except (ValueError, ControllerPluginError) as exc:
            raise _fail(where, f"field 'controller.name': {exc}") from exc
        try:
            options = entry.resolve_options(
                _controller_options(controller.get("options"), where), where="field 'controller.options'"
            )
        except ParameterValidationError as exc:
            raise _fail(where, str(exc)) from exc
        choice = ControllerChoice(name, options, reads_estimate=entry.reads_estimate, pwm_limits=limits)
    if data.get("reference") is not None:
        base_dir = Path(where).parent if Path(where).is_file() else None
        try:
            reference = reference_from_mapping(
                mapping_field(data["reference"], where, "reference"), "reference", base_dir
            )
        except ValueError as exc:
            raise _fail(where, str(exc)) from exc
        choice = dataclasses.replace(choice, reference=reference)
    return choice


EXTERNAL_PLANT_KEYS = ("external", "name", "truth")
EXTERNAL_PLANT_NAME = "plant"  # the node name a user's plant has unless the scenario says another


def _external_plant(data: Mapping[str, Any], where: str) -> ExternalPlant | None:
    """``plant: {external: true, name, truth}``: a plant node the user starts (docs/plant.md); None for
    heli-sil's own plant (no ``external``, or ``external: false``). An external plant takes its parameters
    itself, and its rotors too (no ``actuators``); ``sensors`` may describe its encoders for the estimators."""
    section = mapping_field(data.get("plant"), where, "plant")
    external = section.get("external", False)
    if not isinstance(external, bool):
        raise _fail(where, f"field 'plant.external' must be true or false, got {external!r}")
    if not external:
        return None
    unknown = sorted(set(section) - set(EXTERNAL_PLANT_KEYS))
    if unknown:
        raise _fail(
            where,
            f"field(s) {[f'plant.{k}' for k in unknown]}: an external plant takes its parameters itself; "
            f"known with external: true: {', '.join(EXTERNAL_PLANT_KEYS)}",
        )
    name = section.get("name", EXTERNAL_PLANT_NAME)
    if not isinstance(name, str) or not ESTIMATOR_NAME_PATTERN.match(name):
        raise _fail(where, f"field 'plant.name' must be a node name like 'my_rig', got {name!r}")
    truth = section.get("truth", False)
    if not isinstance(truth, bool):
        raise _fail(where, f"field 'plant.truth' must be true or false, got {truth!r}")
    if data.get("actuators") is not None:
        raise _fail(where, "field 'actuators': an external plant has rotors of its own (docs/plant.md)")
    return ExternalPlant(name, truth)


def _check_truth_readers(
    external: ExternalPlant | None, estimators: Sequence[tuple[EstimatorChoice, str]], where: str
) -> None:
    """An estimator that reads /heli/plant_truth needs a plant that publishes it."""
    if external is None or external.truth:
        return
    for choice, field_name in estimators:
        if not choice.external and needs_truth(choice.name):
            raise _fail(
                where,
                f"field '{field_name}': estimator {choice.name!r} reads /heli/plant_truth, which the external "
                f"plant {external.name!r} does not publish (plant.truth: false)",
            )


def _timeouts(data: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The ``timeouts`` section, validated, with every default filled in."""
    timeouts: dict[str, Any] = {k: spec.default for k, spec in TIMEOUT_SPECS.items()}
    for key, value in mapping_field(data.get("timeouts"), where, "timeouts").items():
        if key not in TIMEOUT_SPECS:
            raise _fail(where, f"unknown field 'timeouts.{key}'; known: {sorted(TIMEOUT_SPECS)}")
        try:
            timeouts[key] = validate_value(TIMEOUT_SPECS[key], value, where="field")
        except ParameterValidationError as exc:
            raise _fail(where, str(exc).replace("field '", "field 'timeouts.", 1)) from exc
    return timeouts


@dataclass(frozen=True)
class ReplaySettings:
    """What a replay takes besides the recorded bag: the estimators (the first on /heli/estimate), the
    executor, the layout and the timeouts; fields named as in a scenario."""

    estimators: tuple[EstimatorChoice, ...]
    executor: str
    layout: str
    timeouts: dict[str, Any]


REPLAY_KEYS = ("estimator", "shadow_estimators", "executor", "layout", "timeouts")


def parse_replay_settings(data: Mapping[str, Any], where: str = "of the replay") -> ReplaySettings:
    """Validate a replay's settings (the scenario fields a replay has: :data:`REPLAY_KEYS`) like a scenario's."""
    data = mapping_field(data, where, "<document>")
    unknown = sorted(set(data) - set(REPLAY_KEYS))
    if unknown:
        raise _fail(where, f"unknown field(s) {unknown}; a replay has {list(REPLAY_KEYS)} (the rest was recorded)")
    if data.get("estimator") is None:
        raise _fail(where, "field 'estimator' is required: the estimator to replay the bag into")
    shadows = data.get("shadow_estimators") or []
    if not isinstance(shadows, list):
        raise _fail(where, "field 'shadow_estimators' must be a list")
    estimators = (_estimator_choice(data["estimator"], where, "estimator"),) + tuple(
        _estimator_choice(v, where, f"shadow_estimators[{i}]") for i, v in enumerate(shadows)
    )
    names = [e.name for e in estimators]
    if len(set(names)) != len(names):
        raise _fail(where, f"estimators must have distinct names, got {names}")
    top: dict[str, Any] = {}
    for key in ("executor", "layout"):
        try:
            top[key] = validate_value(TOP_SPECS[key], data.get(key, TOP_SPECS[key].default), where="field")
        except ParameterValidationError as exc:
            raise _fail(where, str(exc)) from exc
    return ReplaySettings(estimators, top["executor"], top["layout"], _timeouts(data, where))


def parse_scenario(data: Any, where: str = "<memory>", source_text: str = "") -> Scenario:
    """Validate a loaded YAML document into a typed :class:`Scenario`; raises :class:`ScenarioError` naming
    the field."""
    data = mapping_field(data, where, "<document>")
    _check_keys(data, where, "")
    data, note = _upgraded(data, where)  # the legacy controller form, noted once the scenario is valid
    written_text = source_text
    if note and source_text:
        source_text = yaml.safe_dump(data, sort_keys=False)
    name, description = document_header(data, where, TOP_LEVEL_KEYS)
    base_dir = Path(where).parent if Path(where).is_file() else None  # of model files named by a relative path
    if names_a_file(data):  # recorded with the files' content, so that a bag stands alone
        try:
            data = embed_model_files(data, base_dir)
        except ModelSectionError as exc:
            raise _fail(where, str(exc)) from exc
        if source_text:
            source_text = yaml.safe_dump(data, sort_keys=False)
    top: dict[str, Any] = {}
    for key, spec in TOP_SPECS.items():
        try:
            top[key] = validate_value(spec, data.get(key, spec.default), where="field")
        except ParameterValidationError as exc:
            raise _fail(where, str(exc)) from exc
    if not is_whole_multiple(top["ts_s"], top["dt_s"]):
        raise _fail(where, f"field 'ts_s' ({top['ts_s']}) must be a whole multiple of 'dt_s' ({top['dt_s']})")
    n_steps = int(round(top["duration_s"] / top["ts_s"]))
    if n_steps < 1:
        raise _fail(where, "field 'duration_s' must cover at least one sample period")

    timeouts = _timeouts(data, where)

    external_plant = _external_plant(data, where)
    plant_section = {} if external_plant is not None else mapping_field(data.get("plant"), where, "plant")
    plant = _validate_section(
        {k: v for k, v in plant_section.items() if k != PLANT_MODEL_KEY},
        PLANT_PARAMS,
        where,
        "plant",
        PLANT_FIELDS_FROM_TOP,
    )
    try:  # the two models (docs/decisions.md#plant-and-nominal-model)
        true_model = plant_model(
            plant | {PLANT_MODEL_KEY: plant_section.get(PLANT_MODEL_KEY)}, data.get("actuators"), base_dir
        )
        nominal = nominal_model(data.get(NOMINAL_SECTION), base_dir)
    except ModelSectionError as exc:
        raise _fail(where, str(exc)) from exc
    plant_node = spec_defaults(PLANT_PARAMS)
    plant_node["disturbance_seed"] = top["seed"]
    plant_node["sensor_seed"] = top["seed"]
    try:
        plant_node.update(flatten(sensor_config(mapping_field(data.get("sensors"), where, "sensors")), "sensors"))
    except ValueError as exc:
        raise _fail(where, str(exc)) from exc
    plant_node.update(plant)
    plant_node.update(plant_parameters(true_model) | nominal_parameters(nominal))
    plant_node.update(
        n_steps=n_steps,
        ts_s=top["ts_s"],
        dt_s=top["dt_s"],
        mode=top["mode"],
        autostart=False,
        command_timeout_s=timeouts["command_s"],
        watchdog_s=timeouts["watchdog_s"],
    )
    try:
        plant_setup = PlantSetup.from_parameters(plant_node)
    except ParameterValidationError as exc:
        raise _fail(where, f"field 'plant': {exc}") from exc

    loop = data.get("loop", LOOP_CONTROLLER)
    if loop not in LOOP_TYPES:
        raise _fail(where, f"field 'loop' must be one of {list(LOOP_TYPES)}, got {loop!r}")
    scripted = _validate_section(
        mapping_field(data.get("scripted"), where, "scripted"),
        COMMANDER_PARAMS,
        where,
        "scripted",
        COMMANDER_FIELDS_FROM_TOP,
    )
    scripted_full = spec_defaults(COMMANDER_PARAMS)
    scripted_full.update(scripted, ts_s=top["ts_s"])
    controller = None
    if loop == LOOP_CONTROLLER:
        controller = _controller_choice(data, where, nominal)
    else:
        for key in ("controller", "reference"):
            if key in data:
                raise _fail(where, f"field '{key}' is only used with loop: controller")

    estimator = None
    if data.get("estimator") is not None:
        estimator = _estimator_choice(data["estimator"], where, "estimator")
    shadows_raw = data.get("shadow_estimators") or []
    if not isinstance(shadows_raw, list):
        raise _fail(where, "field 'shadow_estimators' must be a list")
    shadows = tuple(_estimator_choice(v, where, f"shadow_estimators[{i}]") for i, v in enumerate(shadows_raw))
    names = ([estimator.name] if estimator else []) + [s.name for s in shadows]
    if len(set(names)) != len(names):
        raise _fail(where, f"estimators must have distinct names, got {names}")
    _check_truth_readers(
        external_plant,
        ([(estimator, "estimator")] if estimator else [])
        + [(c, f"shadow_estimators[{i}]") for i, c in enumerate(shadows)],
        where,
    )
    if controller is not None and controller.reads_estimate and estimator is None:
        raise _fail(
            where,
            f"field 'estimator' is required: controller {controller.name!r} (field 'controller') reads an estimate",
        )
    try:
        view = view_config(mapping_field(data.get("view"), where, "view"))
        realtime = realtime_config(data.get("realtime"))
    except ParameterValidationError as exc:
        raise _fail(where, str(exc)) from exc
    config = RunConfig(
        ts_s=top["ts_s"],
        n_steps=n_steps,
        plant=plant_setup,
        plant_parameters=plant_node,
        loop=loop,
        controller_choice=controller,
        scripted=scripted_full,
        estimator=estimator,
        shadows=shadows,
        nominal=nominal,
        external_plant=external_plant,
    )
    if note:
        _deprecated(note, where, written_text)
    return Scenario(
        name,
        description,
        top["dt_s"],
        top["duration_s"],
        top["mode"],
        top["executor"],
        top["seed"],
        config,
        plant_node,
        timeouts,
        source_text,
        top["layout"],
        view,
        realtime,
    )


class _Loader(yaml.SafeLoader):
    """YAML 1.1 safe loader that also reads exponent floats without a dot or sign (``1e-3``, ``1e3``), as
    users write them (YAML 1.1 alone reads them as strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+][0-9]+)?
                |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def read_text(path: Path, error: Callable[[str], Exception], kind: str) -> str:
    """A YAML file's text; unreadable or not UTF-8 raises ``error`` with one line naming the file."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{kind} {path}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise error(
            f"{kind} {path}: not UTF-8 text (byte {exc.start}: {exc.object[exc.start : exc.start + 1]!r})"
        ) from exc


def load_yaml(text: str, where: str) -> Any:
    """Parse YAML text (exponent floats accepted); a syntax error is a :class:`ScenarioError` naming ``where``."""
    try:
        return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except (yaml.YAMLError, ValueError, TypeError, RecursionError) as exc:  # PyYAML raises ValueError for `!!float x`
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ScenarioError(f"scenario {where}: not valid YAML: {first}") from exc


def merge_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` with ``overrides`` applied in order: nested mappings merge key by key, and a dotted key
    (``"plant.b_theta_nms_rad"``) sets one nested field (or the key of that dotted name where the data holds
    one, as ``controller.options`` may); anything else replaces the value. An estimator written by name
    (``estimator: cnn``) is its mapping ``{name: cnn}`` here, so that ``estimator.options.x`` keeps the name.

    The controller section (docs/decisions.md#naming-a-controller): an override that names a controller other
    than the current one — ``controller: lqr``, ``controller.name: lqr``, or a mapping ``controller: {name:
    lqr, ...}`` — replaces the whole section (the old one's options and PWM limits belong to it), as
    ``--controller`` does; one that names the current controller, or none (``controller.options.X``,
    ``controller.pwm_limits.X``, ``controller: {options: ...}``), merges into it as above. The legacy keys
    still work, each with one :class:`ScenarioDeprecationWarning`: ``controller.scheme`` is
    ``controller.name``, a GPI setting (``controller.theta_gains.k3``) is ``controller.options.theta_gains.k3``,
    ``controller.reference`` is the top-level ``reference``; a legacy section in ``data`` is converted first
    (:func:`upgrade_controller`). The plant section likewise: an override that makes the plant external
    (``plant.external: true``) replaces it, since the simulated plant's fields are not the user's plant's."""
    out = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        path = str(key).split(".")
        if path[0] == "controller":
            _override_controller(out, path[1:], value)
        else:
            if path[0] == "plant" and _makes_plant_external(path[1:], value):
                out["plant"] = {}  # heli-sil's plant's fields belong to it, not to the user's plant
            _set_path(out, path, value)
    return out


def _makes_plant_external(path: list[str], value: Any) -> bool:
    """An override ``plant.external: true`` or ``plant: {external: true, ...}`` (it replaces the section)."""
    if path == ["external"]:
        return value is True
    return not path and isinstance(value, Mapping) and value.get("external") is True


def _merged(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` deep-merged with ``overrides`` (dotted keys nest), no section treated apart."""
    out = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        _set_path(out, str(key).split("."), value)
    return out


def _set_path(node: dict[str, Any], path: list[str], value: Any) -> None:
    i = 0
    while i < len(path) - 1 and ".".join(path[i:]) not in node:
        part = path[i]
        if part == "estimator" and isinstance(node.get(part), str):
            node[part] = {"name": node[part]}
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
        i += 1
    leaf = ".".join(path[i:])
    if leaf == "estimator" and isinstance(value, Mapping) and isinstance(node.get(leaf), str):
        node[leaf] = {"name": node[leaf]}
    if isinstance(value, Mapping) and isinstance(node.get(leaf), dict):
        node[leaf] = _merged(node[leaf], value)
    else:
        node[leaf] = copy.deepcopy(value)


def _controller_name(section: Any) -> str | None:
    """The name a (new-form) controller section gives: ``None`` for no section."""
    if isinstance(section, str):
        return section
    if isinstance(section, Mapping) and section:
        name = section.get("name", EXTERNAL_CONTROLLER_NAME if section.get("external") else DEFAULT_CONTROLLER)
        return name if isinstance(name, str) else None
    return None


def _override_controller(out: dict[str, Any], path: list[str], value: Any) -> None:
    """Apply one override of the controller section (``path`` below ``controller``): see :func:`merge_overrides`."""
    if is_legacy_controller(out.get("controller")):
        out.update(upgrade_controller(out))
    section = out.get("controller")
    current = _controller_name(section)
    if not path and not isinstance(value, Mapping):  # a name, null, or a mistake the parser names
        if not (isinstance(value, str) and value == current):
            out["controller"] = copy.deepcopy(value)
        return
    items = [(str(k).split("."), v) for k, v in value.items()] if not path else [(path, value)]
    changes: list[tuple[list[str], Any]] = []
    for keys, item in items:
        if keys[0] == "reference":  # the reference is the run's, not the controller's
            _deprecated(f"override 'controller.{'.'.join(keys)}' is deprecated: write '{'.'.join(keys)}'", "")
            _set_path(out, keys, item)
            continue
        new = ["name", *keys[1:]] if keys[0] == LEGACY_NAME_KEY else keys
        new = ["options", *keys] if keys[0] in LEGACY_OPTION_KEYS else new
        if new != keys:
            _deprecated(f"override 'controller.{'.'.join(keys)}' is deprecated: write 'controller.{'.'.join(new)}'", "")
        changes.append((new, item))
    names = [item for keys, item in changes if keys == ["name"]]
    if names and names[-1] != current:  # another controller: the section is the override's alone
        out["controller"] = {}
    elif isinstance(section, str) or not section:
        out["controller"] = {"name": current or DEFAULT_CONTROLLER}
    elif not isinstance(section, dict):  # not a mapping: the file's own mistake, reported as the file's
        out["controller"] = {}
    for keys, item in changes:
        _set_path(out["controller"], keys, item)


SET_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def parse_set(items: Sequence[str], where: str = "--set") -> dict[str, Any]:
    """``KEY=VALUE`` pairs (``--set plant.disturbance_case=3``) as dotted overrides for :func:`merge_overrides`:
    the key a dotted field name, the value read as YAML like a file's (``3`` an integer, ``1e-3`` a float,
    ``true``, ``null`` or nothing, ``[mlp, kalman]``); later pairs win. A malformed pair raises :class:`ScenarioError`
    naming it (whether the field exists is checked with the scenario)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not SET_KEY.match(key):
            raise ScenarioError(
                f"{where} {item!r}: expected KEY=VALUE with a dotted field name, e.g. plant.disturbance_case=3"
            )
        try:
            out[key] = load_yaml(text, f"{where} {key}")
        except ScenarioError as exc:
            raise ScenarioError(str(exc).removeprefix("scenario ")) from exc
    return out


def scenario_from_mapping(
    data: Mapping[str, Any], overrides: Mapping[str, Any] | None = None, where: str = "<memory>"
) -> Scenario:
    """A scenario built in code: ``data`` (what a file would hold, e.g. ``{"name": "x", "plant":
    {"disturbance_case": 2}}``) with ``overrides`` applied (:func:`merge_overrides`: deep-merged, dotted keys,
    a controller of another name replacing the section), validated exactly like a file; the source text
    recorded in the bag is the merged mapping as YAML."""
    base, note = _upgraded(data, where)
    merged = merge_overrides(base, overrides or {})
    scenario = parse_scenario(merged, where=where, source_text=yaml.safe_dump(merged, sort_keys=False))
    if note:  # once the scenario is valid: a mistake stays one line
        _deprecated(note, where)
    return scenario


INCLUDE_KEY = "include"


def resolve_include(
    value: Mapping[str, Any],
    base_dir: Path | None,
    where: str,
    field_name: str,
    fail: Callable[[str, str], Exception] = _fail,
) -> dict[str, Any]:
    """A mapping of scenario fields with its ``include: FILE`` (if any) replaced by that scenario fragment's
    fields, the mapping's own merged over them (:func:`merge_overrides`); FILE relative to ``base_dir`` (the
    including file's directory). A fragment is a YAML mapping of scenario fields (nested or dotted keys, e.g.
    the best options ``heli-sil tune`` writes) and includes no other. Scenario files include at their top
    level (:func:`load_scenario`), sweep files in ``set``, ``base`` and the choices of choice axes
    (docs/decisions.md#scenario-fragments). A mistake raises ``fail(where, message)`` naming
    ``field_name.include`` and the file."""
    if INCLUDE_KEY not in value:
        return dict(value)
    name = f"{field_name}.{INCLUDE_KEY}" if field_name else INCLUDE_KEY
    target = value[INCLUDE_KEY]
    if not isinstance(target, str) or not target:
        raise fail(where, f"field '{name}' must be the path of a scenario fragment (a YAML file), got {target!r}")
    path = Path(target)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        fragment = load_yaml(read_text(path, ScenarioError, "fragment"), str(path))
    except ScenarioError as exc:
        raise fail(where, f"field '{name}': {str(exc).removeprefix('scenario ')}") from exc
    if fragment is None:
        fragment = {}
    if not isinstance(fragment, Mapping) or not all(isinstance(k, str) for k in fragment):
        raise fail(where, f"field '{name}': fragment {path} must hold a mapping of scenario fields")
    if INCLUDE_KEY in fragment:
        raise fail(where, f"field '{name}': fragment {path} includes another fragment (one level only)")
    return merge_overrides(dict(fragment), {k: v for k, v in value.items() if k != INCLUDE_KEY})


def load_scenario(
    path: str | Path,
    overrides: Mapping[str, Any] | None = None,
    overrides_from: str = "overrides",
    replace: Mapping[str, Any] | None = None,
) -> Scenario:
    """Read and validate a scenario file; ``overrides`` win over the file's values (:func:`merge_overrides`:
    deep-merged, dotted keys such as ``"plant.b_theta_nms_rad"``, a controller of another name replacing the
    section). ``replace`` sets whole top-level sections first (``--controller`` replaces ``controller``). A
    legacy controller section is converted (:func:`upgrade_controller`: one deprecation warning naming the
    file), and the source text recorded is then the converted file. A mistake the overrides or ``replace``
    bring in names them (``scenario x.yaml with --set: field ...``), one of the file's the file."""
    path = Path(path)
    text = read_text(path, ScenarioError, "scenario")
    data = load_yaml(text, str(path))
    if isinstance(data, Mapping) and INCLUDE_KEY in data:
        data = resolve_include(data, path.parent, str(path), "")
        text = yaml.safe_dump(data, sort_keys=False)
    if data is not None and not isinstance(data, Mapping):
        raise ScenarioError(f"scenario {path}: field '<document>' must be a mapping")
    written, note = text, ""
    if data is not None:
        data, note = _upgraded(data, str(path))
        text = yaml.safe_dump(data, sort_keys=False) if note else text
    if not overrides and not replace:
        scenario = parse_scenario(data, where=str(path), source_text=text)
    else:
        merged = merge_overrides(dict(data or {}) | copy.deepcopy(dict(replace or {})), overrides or {})
        try:
            scenario = parse_scenario(merged, where=str(path), source_text=yaml.safe_dump(merged, sort_keys=False))
        except ScenarioError as exc:
            parse_scenario(data, where=str(path), source_text=text)  # the file's own mistake, if it has one
            prefix = f"scenario {path}: "
            raise ScenarioError(f"scenario {path} with {overrides_from}: {str(exc).removeprefix(prefix)}") from exc
    if note:  # once the scenario is valid: a mistake stays one line
        _deprecated(note, str(path), written)
    return scenario
