"""Scenario files (YAML): one run of the testbed, validated field by field before anything starts.

A scenario names the run, its timing, the plant (same parameter names, units and ranges as the ``plant``
node), what closes the loop (the scripted open-loop commander or the feedforward-GPI controller), the
estimator (picked by name) and estimators run in shadow. Example: ``bringup/scenarios/*.yaml``; the
README lists every field. Any unknown or ill-typed field fails with a message naming it, e.g.
``scenario openloop.yaml: field 'plant.disturbance_case' = 4 is above its maximum 3``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from heli_common.paramspec import ParameterValidationError, ParamSpec, spec_defaults, validate_value
from heli_controller.scripted import COMMANDER_PARAMS
from heli_plant.plant_config import PLANT_PARAMS

LOOP_TYPES = ("scripted", "controller")
MODES = ("lockstep", "realtime")
EXECUTORS = ("events", "single_threaded")
NAME_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")
ESTIMATOR_NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]*$")
DEFAULT_TS_S = 0.01
DEFAULT_DT_S = 0.001
DEFAULT_DURATION_S = 120.0
# Fields set by the bringup itself, not by a scenario.
PLANT_FIELDS_FROM_TOP = ("n_steps", "ts_s", "dt_s", "mode", "autostart")
COMMANDER_FIELDS_FROM_TOP = ("ts_s",)

TOP_SPECS = {
    "ts_s": ParamSpec("ts_s", DEFAULT_TS_S, "control sample period Ts [s]", 1e-4, 1.0),
    "dt_s": ParamSpec("dt_s", DEFAULT_DT_S, "plant RK4 step [s]", 1e-5, 0.1),
    "duration_s": ParamSpec("duration_s", DEFAULT_DURATION_S, "simulated duration [s]", 1e-3, 1e6),
    "mode": ParamSpec("mode", "lockstep", "lockstep or realtime", choices=MODES),
    "executor": ParamSpec("executor", "events", "rclpy executor of every node", choices=EXECUTORS),
    "seed": ParamSpec("seed", 0, "run seed (default for the disturbance seed)", 0, 2**31 - 1),
}
TIMEOUT_SPECS = {
    "startup_s": ParamSpec("startup_s", 60.0, "wall time allowed for all nodes to come up and match [s]",
                           0.1, 3600.0),
    "command_s": ParamSpec("command_s", 5.0, "lockstep: wall time the plant waits for a command [s]", 0.01, 3600.0),
    "drain_s": ParamSpec("drain_s", 30.0, "wall time the recorder may take to finish after the plant [s]",
                         0.1, 3600.0),
    "run_s": ParamSpec("run_s", 0.0, "wall-time limit of the whole run, 0 = none [s]", 0.0, 1e6),
}
TOP_LEVEL_KEYS = {"name", "description", *TOP_SPECS, "plant", "loop", "scripted", "controller", "estimator",
                  "shadow_estimators", "timeouts"}


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class EstimatorChoice:
    name: str
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    ts_s: float
    dt_s: float
    duration_s: float
    mode: str
    executor: str
    seed: int
    plant: dict[str, Any]            # plant node parameters (validated, complete)
    loop: str                        # 'scripted' | 'controller'
    scripted: dict[str, Any]         # scripted commander parameters (validated, complete)
    controller: dict[str, Any]       # controller options (validated by the controller core)
    estimator: EstimatorChoice | None
    shadow_estimators: tuple[EstimatorChoice, ...]
    timeouts: dict[str, float]
    source_text: str = ""

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.ts_s))

    def estimator_names(self) -> list[str]:
        names = [self.estimator.name] if self.estimator else []
        return names + [s.name for s in self.shadow_estimators]


def _fail(where: str, message: str) -> ScenarioError:
    return ScenarioError(f"scenario {where}: {message}")


def _mapping(value: Any, where: str, field_name: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise _fail(where, f"field '{field_name}' must be a mapping, got {type(value).__name__}")
    return dict(value)


def _validate_section(values: Mapping[str, Any], specs: list[ParamSpec], where: str, section: str,
                      reserved: tuple[str, ...]) -> dict[str, Any]:
    by_name = {s.name: s for s in specs}
    out = {}
    for key, value in values.items():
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
    value = _mapping(value, where, field_name)
    unknown = sorted(set(value) - {"name", "options"})
    if unknown:
        raise _fail(where, f"unknown field(s) {[f'{field_name}.{k}' for k in unknown]}; known: name, options")
    name = value.get("name")
    if not isinstance(name, str) or not ESTIMATOR_NAME_PATTERN.match(name):
        raise _fail(where, f"field '{field_name}.name' must be an estimator name like 'cnn', got {name!r}")
    return EstimatorChoice(name, _mapping(value.get("options"), where, f"{field_name}.options"))


def parse_scenario(data: Any, where: str = "<memory>", source_text: str = "") -> Scenario:
    """Validate a loaded YAML document; raises :class:`ScenarioError` naming the field."""
    data = _mapping(data, where, "<document>")
    unknown = sorted(set(data) - TOP_LEVEL_KEYS)
    if unknown:
        raise _fail(where, f"unknown field(s) {unknown}; known: {sorted(TOP_LEVEL_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise _fail(where, f"field 'name' is required: letters, digits, '_', '-', '.', got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(where, "field 'description' must be a string")
    top = {}
    for key, spec in TOP_SPECS.items():
        try:
            top[key] = validate_value(spec, data.get(key, spec.default), where="field")
        except ParameterValidationError as exc:
            raise _fail(where, str(exc)) from exc
    ratio = top["ts_s"] / top["dt_s"]
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise _fail(where, f"field 'ts_s' ({top['ts_s']}) must be a whole multiple of 'dt_s' ({top['dt_s']})")
    if round(top["duration_s"] / top["ts_s"]) < 1:
        raise _fail(where, "field 'duration_s' must cover at least one sample period")

    plant = _validate_section(_mapping(data.get("plant"), where, "plant"), PLANT_PARAMS, where, "plant",
                              PLANT_FIELDS_FROM_TOP)
    plant_full = spec_defaults(PLANT_PARAMS)
    plant_full["disturbance_seed"] = top["seed"]
    plant_full.update(plant)
    plant_full.update(n_steps=int(round(top["duration_s"] / top["ts_s"])), ts_s=top["ts_s"], dt_s=top["dt_s"],
                      mode=top["mode"], autostart=False)
    for lo, hi in (("u_theta_min_pwm", "u_theta_max_pwm"), ("u_psi_min_pwm", "u_psi_max_pwm")):
        if not plant_full[lo] < plant_full[hi]:
            raise _fail(where, f"field 'plant.{lo}' must be below 'plant.{hi}'")

    loop = data.get("loop", "controller")
    if loop not in LOOP_TYPES:
        raise _fail(where, f"field 'loop' must be one of {list(LOOP_TYPES)}, got {loop!r}")
    scripted = _validate_section(_mapping(data.get("scripted"), where, "scripted"), COMMANDER_PARAMS, where,
                                 "scripted", COMMANDER_FIELDS_FROM_TOP)
    scripted_full = spec_defaults(COMMANDER_PARAMS)
    scripted_full.update(scripted, ts_s=top["ts_s"])
    controller = _mapping(data.get("controller"), where, "controller")
    if "ts_s" in controller:
        raise _fail(where, "field 'controller.ts_s' is set by the bringup from the top-level field 'ts_s'")
    if loop == "controller":
        controller = validate_controller_options(controller, where)
    elif "controller" in data:
        raise _fail(where, "field 'controller' is only used with loop: controller")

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
    if estimator is not None:
        validate_estimator_choice(estimator, where, "estimator")
    for i, choice in enumerate(shadows):
        validate_estimator_choice(choice, where, f"shadow_estimators[{i}]")

    timeouts_raw = _mapping(data.get("timeouts"), where, "timeouts")
    timeouts = {}
    for key, value in timeouts_raw.items():
        if key not in TIMEOUT_SPECS:
            raise _fail(where, f"unknown field 'timeouts.{key}'; known: {sorted(TIMEOUT_SPECS)}")
        try:
            timeouts[key] = validate_value(TIMEOUT_SPECS[key], value, where="field")
        except ParameterValidationError as exc:
            raise _fail(where, str(exc).replace("field '", "field 'timeouts.", 1)) from exc
    timeouts = {k: s.default for k, s in TIMEOUT_SPECS.items()} | timeouts
    plant_full["command_timeout_s"] = timeouts["command_s"]

    return Scenario(name, description, top["ts_s"], top["dt_s"], top["duration_s"], top["mode"], top["executor"],
                    top["seed"], plant_full, loop, scripted_full, controller, estimator, shadows, timeouts,
                    source_text)


def validate_controller_options(options: dict[str, Any], where: str) -> dict[str, Any]:
    """Controller options are validated by the controller core's own config (names the field)."""
    try:
        from heli_controller.core.controller import ControllerConfig
    except ImportError as exc:  # the controller core is part of the workspace; its absence is a set-up error
        raise _fail(where, f"loop: controller needs heli_controller.core ({exc})") from exc
    try:
        ControllerConfig.from_mapping(options, where="field 'controller'")
    except ValueError as exc:
        raise _fail(where, str(exc)) from exc
    return options


def validate_estimator_choice(choice: EstimatorChoice, where: str, field_name: str) -> None:
    from heli_estimator.core.base import known_estimators

    known = known_estimators()
    if choice.name not in known:
        raise _fail(where, f"field '{field_name}.name' = {choice.name!r} is not a known estimator; "
                           f"known: {sorted(known)}")


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file; ``overrides`` (top-level keys) win over the file's values."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"scenario {path}: cannot read: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"scenario {path}: not valid YAML: {exc}") from exc
    if overrides:
        data = dict(data or {}) | dict(overrides)
        text = yaml.safe_dump(data, sort_keys=False)
    return parse_scenario(data, where=str(path), source_text=text)
