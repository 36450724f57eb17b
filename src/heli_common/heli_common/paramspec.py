"""Parameter specifications (name, default, unit, range) shared by ROS nodes and scenario validation.

Pure Python: the bringup validates a scenario file with the same specs the nodes declare, so a bad value is
named the same way whether it comes from a scenario file or from ``--ros-args -p``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any


class ParameterValidationError(ValueError):
    """A parameter or scenario field is out of range or inconsistent; the message names it."""


@dataclass(frozen=True)
class ParamSpec:
    """A node parameter: name, default, description with unit, optional numeric range or choices.

    ``live`` parameters can be changed while the node runs (``ros2 param set``; the node applies the value at
    its next step); every other parameter is ``read_only`` in its descriptor (set at start-up only)."""

    name: str
    default: object
    description: str
    min_value: float | None = None
    max_value: float | None = None
    choices: tuple[str, ...] = ()
    live: bool = False


def validate_value(spec: ParamSpec, value: object, where: str = "parameter") -> object:
    """Check a value against its spec; returns it (ints promoted to float where the spec is float)."""
    if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not type(spec.default) and not (isinstance(spec.default, list) and isinstance(value, list)):
        raise ParameterValidationError(
            f"{where} '{spec.name}' must be of type {type(spec.default).__name__}, got {value!r}"
        )
    if isinstance(value, float) and not math.isfinite(value):
        raise ParameterValidationError(f"{where} '{spec.name}' must be finite, got {value!r}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if spec.min_value is not None and value < spec.min_value:
            raise ParameterValidationError(
                f"{where} '{spec.name}' = {value!r} is below its minimum {spec.min_value!r} ({spec.description})"
            )
        if spec.max_value is not None and value > spec.max_value:
            raise ParameterValidationError(
                f"{where} '{spec.name}' = {value!r} is above its maximum {spec.max_value!r} ({spec.description})"
            )
    if spec.choices and value not in spec.choices:
        raise ParameterValidationError(f"{where} '{spec.name}' = {value!r} is not one of {list(spec.choices)}")
    return value


def validate_section(section: str, values: Mapping[str, Any], specs: Mapping[str, ParamSpec]) -> dict[str, Any]:
    """A scenario section (``view``, ``realtime``) checked against its specs by name: unknown keys, then each
    value (:func:`validate_value`); a mistake raises :class:`ParameterValidationError` naming the field as
    ``<section>.<name>``. Returns the checked values."""
    unknown = sorted(str(k) for k in set(values) - set(specs))
    if unknown:
        raise ParameterValidationError(
            f"unknown field(s) {[f'{section}.' + k for k in unknown]}; known: {sorted(specs)}"
        )
    checked: dict[str, Any] = {}
    for key, value in values.items():
        try:
            checked[key] = validate_value(specs[key], value, where="field")
        except ParameterValidationError as exc:
            raise ParameterValidationError(str(exc).replace("field '", f"field '{section}.", 1)) from exc
    return checked


def resolve_options(
    specs: Iterable[ParamSpec], options: Mapping[str, Any] | None, kind: str, name: str, where: str = "options"
) -> dict[str, Any]:
    """Every option of the ``kind`` (controller, estimator) ``name`` of a catalogue entry validated against its
    ``specs`` (an unknown or ill-typed one is a :class:`ParameterValidationError` naming it, the entry and the
    known ones), defaults filled in: :meth:`heli_controller.core.contract.ControllerEntry.resolve_options` and
    :meth:`heli_estimator.core.base.EstimatorEntry.resolve_options`."""
    given = dict(options or {})
    by_name = {spec.name: spec for spec in specs}
    unknown = sorted(set(given) - set(by_name))
    if unknown:
        raise ParameterValidationError(
            f"{where}: {kind} {name!r}: unknown option(s) {unknown}; known: {sorted(by_name)}"
        )
    return {
        option: validate_value(spec, given.get(option, spec.default), where=f"{where}.{name}")
        for option, spec in by_name.items()
    }


def min_subscriber_specs(labels: Iterable[str], default: int = 1) -> list[ParamSpec]:
    return [
        ParamSpec(
            f"min_subscribers.{label}",
            default,
            f"matched subscriptions required on the {label} publisher before the node reports ready",
            0,
            64,
        )
        for label in labels
    ]


def min_publisher_specs(labels: Iterable[str]) -> list[ParamSpec]:
    """``min_publishers.<label>`` (default 0): matched publishers a node's subscription needs before the node
    reports ready. The bringup sets them for topics published by a node it does not start (a user's own
    estimator or plant), whose publisher cannot be asked to wait for its readers."""
    return [
        ParamSpec(
            f"min_publishers.{label}",
            0,
            f"matched {label} publishers required before the node reports ready (1 when the {label} comes "
            "from an external node the bringup does not start)",
            0,
            64,
        )
        for label in labels
    ]


def spec_defaults(specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Default values of a node's parameters, without the bringup-set ``min_subscribers.*`` gate counts."""
    return {s.name: s.default for s in specs if not s.name.startswith("min_subscribers.")}
