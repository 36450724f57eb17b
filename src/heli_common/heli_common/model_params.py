"""A rig model's parameters as node parameters: one :class:`~heli_common.paramspec.ParamSpec` per field of a
:class:`~heli_common.model_file.RigModel` (eq. (6), the actuators, the input limits), with its unit and range —
the one table every node declares the model from (docs/decisions.md#plant-and-nominal-model).

* the ``plant`` node's TRUE model under the names it always had: eq. (6)'s fields and the limits flat
  (``j_eq_p_kgm2``, ``k_pp``, ``b_theta_nms_rad``, ``u_theta_max_pwm``), the actuators as ``actuators.*``
  (:data:`PLANT_NAMES`);
* the NOMINAL model the controllers and estimators use, ``nominal.<field>`` on the controller, estimator,
  scripted commander and plant nodes (:data:`NOMINAL_PARAMS`; the plant reports the measurement's nominal
  torques K̄(0)·U with it).

The ranges refuse what is physically impossible (an inertia, mass, arm or g ≤ 0 is below the minimum); the
nominal model must also have an invertible K(0) (:func:`check_nominal`), since the feedforward (25) solves
with it. Pure Python.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from heli_common import model
from heli_common.model_file import ACTUATOR_FIELDS, LIMIT_FIELDS, MODEL_FIELDS, PARAMETER_NAMES, UNITS, RigModel
from heli_common.params import HeliParams, PwmLimits
from heli_common.paramspec import ParameterValidationError, ParamSpec, validate_value
from heli_common.sensing import ACTUATOR_PARAMS, ActuatorConfig, labelled_actuators

NOMINAL_PREFIX = "nominal."
INPUT_UNIT = "%PWM"  # what the descriptions say; a model file may be in another input unit (V)
POSITIVE_MIN = 1e-9  # the smallest inertia, mass, arm, g accepted: "> 0" as an inclusive range
# |det K(0)| at or below this fraction of |k_pp k_yy| + |k_py k_yp| is a singular K(0) (zero up to rounding).
SINGULAR_RELATIVE = 1e-12

# field: (what it is, min, max); units from heli_common.model_file.UNITS.
_TABLE: dict[str, tuple[str, float, float]] = {
    "r_p_m": ("main-rotor arm r_p (not in eq. (6))", 0.0, 10.0),
    "r_y_m": ("tail-rotor arm r_y (not in eq. (6))", 0.0, 10.0),
    "l_cm_m": ("centre-of-mass distance L_cm", POSITIVE_MIN, 10.0),
    "m_h_kg": ("helicopter mass m_h", POSITIVE_MIN, 1000.0),
    "j_eq_p_kgm2": ("equivalent pitch inertia J_eq,p", POSITIVE_MIN, 1000.0),
    "j_eq_y_kgm2": ("equivalent yaw inertia J_eq,y", POSITIVE_MIN, 1000.0),
    "k_pp": ("pitch torque per main-rotor input K_pp", -1000.0, 1000.0),
    "k_yp": ("yaw torque per main-rotor input K_yp", -1000.0, 1000.0),
    "k_yy": ("yaw torque per tail-rotor input K_yy", -1000.0, 1000.0),
    "k_py": ("pitch torque per tail-rotor input K_py", -1000.0, 1000.0),
    "b_theta_nms_rad": ("pitch viscous friction B_theta", 0.0, 100.0),
    "b_psi_nms_rad": ("yaw viscous friction B_psi", 0.0, 100.0),
    "g_m_s2": ("gravity g", POSITIVE_MIN, 100.0),
    # the actuators: the plant's actuators.* specs (heli_common.sensing), one definition of their ranges
    **{
        s.name.removeprefix("actuators."): (s.description.rsplit(" [", 1)[0], float(s.min_value), float(s.max_value))
        for s in ACTUATOR_PARAMS
        if s.min_value is not None and s.max_value is not None
    },
    "u_theta_min_pwm": ("main-rotor input lower saturation", -100.0, 100.0),
    "u_theta_max_pwm": ("main-rotor input upper saturation", -100.0, 100.0),
    "u_psi_min_pwm": ("tail-rotor input lower saturation", -100.0, 100.0),
    "u_psi_max_pwm": ("tail-rotor input upper saturation", -100.0, 100.0),
}
assert tuple(_TABLE) == PARAMETER_NAMES, "model_params: one row per RigModel parameter, in its order"

# The plant node's name of each model parameter (today's names: flat, the actuators under actuators.*).
PLANT_NAMES: dict[str, str] = {f: (f"actuators.{f}" if f in ACTUATOR_FIELDS else f) for f in PARAMETER_NAMES}
PLANT_FLAT_FIELDS = MODEL_FIELDS + LIMIT_FIELDS  # declared by the plant from this table; actuators.* by sensing


def default_values() -> dict[str, float]:
    """Every parameter's default — Table 4 (``HeliParams()``), ideal rotors, ±100 — read when called (so a
    changed class default reaches every engine, tests/test_single_source.py)."""
    return RigModel().values()


def spec(field: str, name: str | None = None, role: str = "", default: float | None = None) -> ParamSpec:
    """The parameter spec of model field ``field`` (named ``name``, default ``field``), ``role`` prefixed to its
    description ("true", "nominal model:")."""
    what, low, high = _TABLE[field]
    unit = UNITS[field].format(u=INPUT_UNIT)
    text = f"{role} {what} [{unit}]".strip()
    value = default_values()[field] if default is None else default
    return ParamSpec(name or field, float(value), text, low, high)


def plant_specs() -> list[ParamSpec]:
    """The plant node's flat parameters of the TRUE model (eq. (6), the limits; the actuators are
    :data:`heli_common.sensing.ACTUATOR_PARAMS`, the same rows)."""
    return [spec(f, PLANT_NAMES[f], "true") for f in PLANT_FLAT_FIELDS]


def nominal_specs() -> list[ParamSpec]:
    """``nominal.<field>``: the nominal model of the controllers and estimators."""
    return [spec(f, NOMINAL_PREFIX + f, "nominal model:") for f in PARAMETER_NAMES]


NOMINAL_PARAMS = nominal_specs()


def nominal_parameters(rig: RigModel) -> dict[str, float]:
    """The ``nominal.*`` parameter values of a model (what the bringup gives the nodes)."""
    return {NOMINAL_PREFIX + k: v for k, v in rig.values().items()}


def plant_parameters(rig: RigModel) -> dict[str, Any]:
    """The plant node's model parameters of a model (:data:`PLANT_NAMES`, and ``actuators.preset``)."""
    return {PLANT_NAMES[k]: v for k, v in rig.values().items()} | {"actuators.preset": rig.actuators.preset}


def build_model(values: Mapping[str, float], names: Mapping[str, str], where: str, base: RigModel) -> RigModel:
    """``base`` with every parameter of ``values`` (by field; each already in range) — the cross-field rules
    checked, a mistake a :class:`ParameterValidationError` naming ``where`` and the parameter as ``names`` gives
    it (``plant.model.u_theta_min_pwm``, ``nominal.k_pp``)."""
    full = base.values() | dict(values)
    for lo, hi in (("u_theta_min_pwm", "u_theta_max_pwm"), ("u_psi_min_pwm", "u_psi_max_pwm")):
        if not full[lo] < full[hi]:
            raise ParameterValidationError(
                f"{where} '{names[lo]}' ({full[lo]}) must be below '{names[hi]}' ({full[hi]})"
            )
    try:
        params = HeliParams(**{k: full[k] for k in MODEL_FIELDS})
        actuators = ActuatorConfig(**{k: full[k] for k in ACTUATOR_FIELDS}, preset=base.actuators.preset)
        limits = PwmLimits(**{k: full[k] for k in LIMIT_FIELDS})
    except ValueError as exc:  # every single value was in range: nothing should reach here
        raise ParameterValidationError(f"{where}: {exc}") from exc
    if actuators != base.actuators:
        actuators = labelled_actuators(actuators)
    return dataclasses.replace(base, params=params, actuators=actuators, limits=limits)


def check_nominal(rig: RigModel, names: Mapping[str, str], where: str) -> None:
    """Refuse a nominal model whose K(0) = [[k_pp, k_py], [k_yp, k_yy]] is singular: the feedforward (25),
    the equilibrium input of LQR and the yaw decoupling solve with it."""
    p = rig.params
    det = model.nominal_determinant(p.constants)
    scale = abs(p.k_pp * p.k_yy) + abs(p.k_py * p.k_yp)
    if not abs(det) > SINGULAR_RELATIVE * scale:
        ks = ", ".join(f"'{names[k]}' = {getattr(p, k)!r}" for k in ("k_pp", "k_py", "k_yp", "k_yy"))
        raise ParameterValidationError(
            f"{where} {ks}: det K(0) = k_pp k_yy - k_py k_yp = {det!r} is singular (the feedforward (25) solves "
            "with K(0))"
        )


def nominal_from_parameters(p: Mapping[str, Any]) -> RigModel:
    """The nominal model from validated ``nominal.*`` parameter values (each in range); a mistake (limits out of
    order, a singular K(0)) a :class:`ParameterValidationError` naming the parameter."""
    names = {f: NOMINAL_PREFIX + f for f in PARAMETER_NAMES}
    values = {f: float(p[names[f]]) for f in PARAMETER_NAMES}
    rig = build_model(values, names, "parameter", RigModel(name="nominal"))
    check_nominal(rig, names, "parameters")
    return rig


def validate_fields(values: Mapping[str, Any], where: str, prefix: str) -> dict[str, float]:
    """Scenario fields ``prefix<field>`` of a model section, each checked against its spec (an unknown one or
    a value out of range a :class:`ParameterValidationError` naming ``prefix<field>``)."""
    out = {}
    for key, value in values.items():
        if key not in _TABLE:
            raise ParameterValidationError(
                f"unknown field '{prefix}{key}'; known: 'file' and the model parameters {list(PARAMETER_NAMES)}"
            )
        out[key] = float(validate_value(spec(key, f"{prefix}{key}"), value, where=where))  # type: ignore[arg-type]
    return out
