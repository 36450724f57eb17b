"""A rig's model as a file: every parameter of eq. (6) and of the actuator model, with its units, the input
scale of the rig, and — when the values were identified from data — their 95 % intervals and where they came
from. ``heli-sil identify`` writes one; a scenario names one for the plant (the "true" rig) or for the
nominal model the controllers and estimators use (docs/decisions.md#model-files).

The file (YAML)::

    format: heli_sil.model/1
    name: my_rig                      # letters, digits, '_', '-', '.'
    input_unit: "%PWM"                # the unit of U_θ, U_ψ (and of the K's, the limits, the slew): %PWM or V
    parameters:                       # any subset; the rest keep Table 4 / the ideal actuators
      j_eq_p_kgm2: 0.0912
      k_pp: 0.781
      tau_theta_s: 0.021
      u_theta_max_pwm: 100.0
    intervals95: {j_eq_p_kgm2: [0.0890, 0.0934]}   # optional, identified parameters only
    fixed: [m_h_kg, l_cm_m]           # optional: not identified (weighed, measured, or assumed)
    source: {tool: heli-sil identify, bags: [...]}  # optional, free-form provenance

Pure: PyYAML and the standard library; the values are validated as :class:`HeliParams`,
:class:`ActuatorConfig` and :class:`PwmLimits` validate them, and a mistake is one line naming the file and
the field (:class:`ModelFileError`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from heli_common.params import HeliParams, PwmLimits
from heli_common.sensing import ActuatorConfig, labelled_actuators

FORMAT = "heli_sil.model/1"
INPUT_UNITS = ("%PWM", "V")
TOP_LEVEL_KEYS = ("format", "name", "description", "input_unit", "parameters", "intervals95", "fixed", "source")

# Every parameter a model file may set, in the order it is written, with its unit ({u}: the input unit).
MODEL_FIELDS = tuple(f.name for f in dataclasses.fields(HeliParams))
ACTUATOR_FIELDS = tuple(f.name for f in dataclasses.fields(ActuatorConfig) if f.name != "preset")
LIMIT_FIELDS = tuple(f.name for f in dataclasses.fields(PwmLimits))
PARAMETER_NAMES = MODEL_FIELDS + ACTUATOR_FIELDS + LIMIT_FIELDS
UNITS = {
    "r_p_m": "m",
    "r_y_m": "m",
    "l_cm_m": "m",
    "m_h_kg": "kg",
    "j_eq_p_kgm2": "kg*m^2",
    "j_eq_y_kgm2": "kg*m^2",
    "k_pp": "N*m/{u}",
    "k_yp": "N*m/{u}",
    "k_yy": "N*m/{u}",
    "k_py": "N*m/{u}",
    "b_theta_nms_rad": "N*m*s/rad",
    "b_psi_nms_rad": "N*m*s/rad",
    "g_m_s2": "m/s^2",
    "tau_theta_s": "s",
    "tau_psi_s": "s",
    "slew_theta_pwm_s": "{u}/s",
    "slew_psi_pwm_s": "{u}/s",
    "u_theta_min_pwm": "{u}",
    "u_theta_max_pwm": "{u}",
    "u_psi_min_pwm": "{u}",
    "u_psi_max_pwm": "{u}",
}


class ModelFileError(ValueError):
    """A model file that cannot be read or is not valid: one line naming the file and the field."""


@dataclass(frozen=True)
class RigModel:
    """A rig's model: eq. (6)'s parameters, the actuators (rotor lag, slew limit) and the input limits, in the
    rig's input unit; ``intervals95`` and ``fixed`` say what was identified and how well."""

    # Factories, not instances: a default is the class's default when the model is made (Table 4 today).
    params: HeliParams = field(default_factory=HeliParams)
    actuators: ActuatorConfig = field(default_factory=ActuatorConfig)
    limits: PwmLimits = field(default_factory=PwmLimits)
    name: str = "table4"
    description: str = ""
    input_unit: str = "%PWM"
    intervals95: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    fixed: tuple[str, ...] = ()
    source: Mapping[str, Any] = field(default_factory=dict)

    def values(self) -> dict[str, float]:
        """Every parameter by its file name (:data:`PARAMETER_NAMES`)."""
        out: dict[str, float] = {}
        for part, names in (
            (self.params, MODEL_FIELDS),
            (self.actuators, ACTUATOR_FIELDS),
            (self.limits, LIMIT_FIELDS),
        ):
            out.update({n: float(getattr(part, n)) for n in names})
        return out

    def unit(self, name: str) -> str:
        """The unit of parameter ``name`` in this model's input unit."""
        return UNITS[name].format(u=self.input_unit)

    def with_values(self, values: Mapping[str, float], where: str = "model") -> RigModel:
        """This model with some parameters replaced (validated as a file's would be)."""
        return _build(self.values() | dict(values), where, self)

    def mapping(self) -> dict[str, Any]:
        """The file's content (what :func:`write_model` writes)."""
        out: dict[str, Any] = {"format": FORMAT, "name": self.name}
        if self.description:
            out["description"] = self.description
        out["input_unit"] = self.input_unit
        out["parameters"] = self.values()
        out["units"] = {k: self.unit(k) for k in PARAMETER_NAMES}
        if self.intervals95:
            out["intervals95"] = {k: [float(lo), float(hi)] for k, (lo, hi) in self.intervals95.items()}
        if self.fixed:
            out["fixed"] = list(self.fixed)
        if self.source:
            out["source"] = dict(self.source)
        return out


def _fail(where: str, message: str) -> ModelFileError:
    return ModelFileError(f"model file {where}: {message}")


def _number(value: Any, where: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise _fail(where, f"field '{key}' must be a finite number, got {value!r}")
    return float(value)


def _build(values: Mapping[str, float], where: str, base: RigModel) -> RigModel:
    def part(cls: type, names: tuple[str, ...]) -> Any:
        try:
            return cls(**{n: values[n] for n in names})
        except ValueError as exc:
            raise _fail(where, str(exc)) from exc

    return dataclasses.replace(
        base,
        params=part(HeliParams, MODEL_FIELDS),
        actuators=labelled_actuators(part(ActuatorConfig, ACTUATOR_FIELDS)),
        limits=part(PwmLimits, LIMIT_FIELDS),
    )


def parse_model(data: Any, where: str = "<memory>") -> RigModel:
    """A :class:`RigModel` from a model file's content; a mistake raises :class:`ModelFileError` naming the
    field."""
    if not isinstance(data, Mapping):
        raise _fail(where, f"must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - set(TOP_LEVEL_KEYS) - {"units"})
    if unknown:
        raise _fail(where, f"unknown field(s) {unknown}; known: {sorted(TOP_LEVEL_KEYS)}")
    if data.get("format") != FORMAT:
        raise _fail(where, f"field 'format' must be {FORMAT!r}, got {data.get('format')!r}")
    name = data.get("name", "model")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "_-." for c in name):
        raise _fail(where, f"field 'name' must be letters, digits, '_', '-', '.', got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(where, "field 'description' must be a string")
    unit = data.get("input_unit", "%PWM")
    if unit not in INPUT_UNITS:
        raise _fail(where, f"field 'input_unit' = {unit!r} is not one of {list(INPUT_UNITS)}")
    given = data.get("parameters") or {}
    if not isinstance(given, Mapping):
        raise _fail(where, "field 'parameters' must be a mapping")
    bad = sorted(set(map(str, given)) - set(PARAMETER_NAMES))
    if bad:
        raise _fail(where, f"unknown parameter(s) {bad}; known: {list(PARAMETER_NAMES)}")
    values = RigModel().values() | {k: _number(v, where, f"parameters.{k}") for k, v in given.items()}
    intervals: dict[str, tuple[float, float]] = {}
    raw_intervals = data.get("intervals95") or {}
    if not isinstance(raw_intervals, Mapping):
        raise _fail(where, "field 'intervals95' must be a mapping")
    for key, pair in raw_intervals.items():
        if key not in PARAMETER_NAMES:
            raise _fail(where, f"field 'intervals95.{key}' is not a parameter")
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise _fail(where, f"field 'intervals95.{key}' must be [low, high]")
        lo, hi = (_number(v, where, f"intervals95.{key}") for v in pair)
        if not lo <= hi:
            raise _fail(where, f"field 'intervals95.{key}': low {lo} above high {hi}")
        intervals[key] = (lo, hi)
    fixed = data.get("fixed") or []
    if not isinstance(fixed, (list, tuple)) or any(k not in PARAMETER_NAMES for k in fixed):
        raise _fail(where, f"field 'fixed' must be a list of parameters, got {fixed!r}")
    source = data.get("source") or {}
    if not isinstance(source, Mapping):
        raise _fail(where, "field 'source' must be a mapping")
    base = RigModel(
        name=name,
        description=description,
        input_unit=unit,
        intervals95=intervals,
        fixed=tuple(fixed),
        source=dict(source),
    )
    return _build(values, where, base)


def read_model(path: str | os.PathLike[str]) -> RigModel:
    """The model file at ``path`` (:func:`parse_model`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(str(path), f"cannot read: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise _fail(str(path), f"not YAML: {str(exc).splitlines()[0]}") from exc
    return parse_model(data, str(path))


def write_model(model: RigModel, path: str | os.PathLike[str]) -> Path:
    """Write ``model`` to ``path`` whole or not at all (a temporary file in the same directory, renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(model.mapping(), sort_keys=False, allow_unicode=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
