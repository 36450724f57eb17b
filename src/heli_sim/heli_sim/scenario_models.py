"""A scenario's two models (docs/decisions.md#plant-and-nominal-model): the plant's — the TRUE rig — and the
nominal model the controller and every estimator use, each Table 4 (ideal rotors, ±100) unless the scenario
says otherwise, each optionally from a model file (:mod:`heli_common.model_file`).

    plant:
      model: {file: rig.yaml, j_eq_p_kgm2: 0.1}   # the file, then fields over it
      b_theta_nms_rad: 0.6                       # eq. (6)'s fields and the limits may also sit flat, as today
    actuators: {preset: realistic}               # the rotors: a preset over the file's, fields over both
    nominal_model: {file: identified.yaml, k_pp: 0.78}

Precedence, per model: Table 4 / ideal / ±100 ← the file ← (plant only) ``actuators.preset`` ← the explicit
fields. A parameter given twice explicitly (``plant.model.b_theta_nms_rad`` and ``plant.b_theta_nms_rad``,
``plant.model.tau_theta_s`` and ``actuators.tau_theta_s``) is a mistake naming both. A file path is relative to
the scenario file (to the working directory for a scenario built in code); :func:`embed_model_files` replaces
it by the file's content (its every value, name, intervals and provenance, and the path as written), which is
what a bag records, so that it stands alone. A ``file`` given as such a mapping is read as the file would be.

Pure: a mistake raises :class:`ModelSectionError`, one line naming the field (the scenario adds its file).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from heli_common.model_file import ACTUATOR_FIELDS, PARAMETER_NAMES, ModelFileError, RigModel, parse_model, read_model
from heli_common.model_params import PLANT_FLAT_FIELDS, build_model, check_nominal, validate_fields
from heli_common.paramspec import ParameterValidationError
from heli_common.sensing import actuator_config

PLANT_SECTION = "plant"
PLANT_MODEL_KEY = "model"  # plant.model
NOMINAL_SECTION = "nominal_model"
FILE_KEY = "file"
EMBEDDED_PATH_KEY = "path"  # in an embedded file: where it was read from, as the scenario wrote it
DEFAULT_NAME = "table4"


class ModelSectionError(ValueError):
    """A model section of a scenario is malformed; the message names the field."""


def _mapping(value: Any, field: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ModelSectionError(f"field '{field}' must be a mapping, got {type(value).__name__}")
    return dict(value)


def _file_path(value: str, base_dir: Path | None) -> Path:
    path = Path(value)
    return base_dir / path if base_dir is not None and not path.is_absolute() else path


def _from_file(value: Any, field: str, base_dir: Path | None) -> RigModel:
    """The model a ``file`` field names: a path (relative to ``base_dir``), or a file's content embedded."""
    try:
        if isinstance(value, str) and value:
            return read_model(_file_path(value, base_dir))
        if isinstance(value, Mapping):
            content = {k: v for k, v in value.items() if k != EMBEDDED_PATH_KEY}
            return parse_model(content, f"{value.get(EMBEDDED_PATH_KEY, '(embedded)')} (embedded)")
    except ModelFileError as exc:
        raise ModelSectionError(f"field '{field}': {exc}") from exc
    raise ModelSectionError(f"field '{field}' must be the path of a model file (or its content), got {value!r}")


def _base(section: Mapping[str, Any], field: str, base_dir: Path | None) -> RigModel:
    if section.get(FILE_KEY) is None:
        return RigModel(name=DEFAULT_NAME)
    return _from_file(section[FILE_KEY], f"{field}.{FILE_KEY}", base_dir)


def _fields(section: Mapping[str, Any], prefix: str) -> dict[str, float]:
    try:
        return validate_fields({k: v for k, v in section.items() if k != FILE_KEY}, "field", prefix)
    except ParameterValidationError as exc:
        raise ModelSectionError(str(exc)) from exc


def plant_model(
    plant: Mapping[str, Any], actuators: Mapping[str, Any] | None, base_dir: Path | None = None
) -> RigModel:
    """The plant's (true) model of a scenario: ``plant`` is its ``plant`` section (``model`` and the flat fields,
    already checked against the plant node's ranges), ``actuators`` its ``actuators`` section."""
    section = _mapping(plant.get(PLANT_MODEL_KEY), f"{PLANT_SECTION}.{PLANT_MODEL_KEY}")
    prefix = f"{PLANT_SECTION}.{PLANT_MODEL_KEY}."
    base = _base(section, prefix[:-1], base_dir)
    given = _fields(section, prefix)
    flat = {}
    for key in PLANT_FLAT_FIELDS:
        if key in plant:
            value = plant[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ModelSectionError(f"field '{PLANT_SECTION}.{key}' must be a number, got {value!r}")
            flat[key] = float(value)
    act = _mapping(actuators, "actuators")
    names = {f: f"{PLANT_SECTION}.{f}" for f in PLANT_FLAT_FIELDS} | {f: f"actuators.{f}" for f in ACTUATOR_FIELDS}
    for key in given:
        if key in flat or (key in ACTUATOR_FIELDS and key in act):
            raise ModelSectionError(f"field '{prefix}{key}' is also given as '{names[key]}': give it once")
        names[key] = prefix + key
    try:
        base = dataclasses.replace(base, actuators=actuator_config(act, where="actuators", base=base.actuators))
        return build_model(given | flat, names, "field", base)
    except ValueError as exc:  # ParameterValidationError is one
        raise ModelSectionError(str(exc)) from exc


def nominal_model(section: Any, base_dir: Path | None = None) -> RigModel:
    """The nominal model of a scenario from its ``nominal_model`` section (``file`` and fields); a singular K(0)
    is refused."""
    section = _mapping(section, NOMINAL_SECTION)
    prefix = f"{NOMINAL_SECTION}."
    base = _base(section, NOMINAL_SECTION, base_dir)
    given = _fields(section, prefix)
    names = {f: prefix + f for f in PARAMETER_NAMES}
    try:
        rig = build_model(given, names, "field", base)
        check_nominal(rig, names, "fields")
    except ParameterValidationError as exc:
        raise ModelSectionError(str(exc)) from exc
    return rig


def _sections(data: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """(field, section) of the scenario's model sections that are mappings (others: the parser's mistake)."""
    out = []
    plant = data.get(PLANT_SECTION)
    if isinstance(plant, Mapping) and isinstance(plant.get(PLANT_MODEL_KEY), Mapping):
        out.append((f"{PLANT_SECTION}.{PLANT_MODEL_KEY}", plant[PLANT_MODEL_KEY]))
    if isinstance(data.get(NOMINAL_SECTION), Mapping):
        out.append((NOMINAL_SECTION, data[NOMINAL_SECTION]))
    return out


def names_a_file(data: Mapping[str, Any]) -> bool:
    """Whether a model section of the scenario names a model file by its path."""
    return any(isinstance(section.get(FILE_KEY), str) for _, section in _sections(data))


def embedded(rig: RigModel, path: str) -> dict[str, Any]:
    """What a bag records for a model file: its content (every value) and the path as the scenario wrote it."""
    return {EMBEDDED_PATH_KEY: path} | rig.mapping()


def embed_model_files(data: Mapping[str, Any], base_dir: Path | None = None) -> dict[str, Any]:
    """The scenario with each model file named by its path replaced by the file's content (:func:`embedded`),
    the same run; a file that cannot be read raises :class:`ModelSectionError` naming the field."""
    out = copy.deepcopy(dict(data))
    for field, section in _sections(out):
        value = section.get(FILE_KEY)
        if isinstance(value, str):
            rig = _from_file(value, f"{field}.{FILE_KEY}", base_dir)
            section[FILE_KEY] = embedded(rig, value)  # type: ignore[index]
    return out


def scenario_models(data: Mapping[str, Any], base_dir: Path | None = None) -> tuple[RigModel, RigModel]:
    """(the plant's model, the nominal model) of a scenario mapping alone — what a sweep's relative axes
    multiply. The flat ``plant`` fields are taken as written (the scenario checks their ranges)."""
    plant = _mapping(data.get(PLANT_SECTION), PLANT_SECTION)
    return plant_model(plant, data.get("actuators"), base_dir), nominal_model(data.get(NOMINAL_SECTION), base_dir)
