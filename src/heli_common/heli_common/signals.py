"""Plain records of the signals exchanged once per control step (sample k, time t_k = k·Ts).

They mirror the heli_msgs interfaces field for field, so the in-process loop and the ROS graph use the
same values. Timing convention (used everywhere, including training data):

* ``Measurement(k)`` holds θ_k, ψ_k at t_k and the PWM that was applied over [t_{k-1}, t_k) (the command
  of step k-1 after saturation; zero for k = 0), with its nominal torques K(φ=0)·U.
* ``Estimate(k)`` is computed from measurements 0..k only.
* ``Command(k)`` is computed from ``Measurement(k)`` and ``Estimate(k)``; the plant holds it over
  [t_k, t_{k+1}).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

# The two axes, in the order every per-axis table, network pair and metric uses: pitch θ, then yaw ψ.
AXIS_THETA = "theta"
AXIS_PSI = "psi"
AXES = (AXIS_THETA, AXIS_PSI)


class NonFiniteSignal(ValueError):
    """A signal record holds NaN or inf."""


def attribute_getter(names: tuple[str, ...]) -> Callable[[Any], tuple[Any, ...]]:
    """One C-level fetch of several attributes of an object, always as a tuple (also for one name)."""
    if len(names) == 1:
        only = names[0]
        return lambda obj: (getattr(obj, only),)
    return operator.attrgetter(*names)


_FLOAT_FIELDS: dict[tuple[type, tuple[str, ...]], tuple[tuple[str, ...], Callable[[Any], tuple[Any, ...]]]] = {}


def _float_fields(cls: type, exclude: tuple[str, ...]) -> tuple[tuple[str, ...], Callable[[Any], tuple[Any, ...]]]:
    """The float fields of a record type (less ``exclude``) and one getter of all of them, built once per
    type: the per-step check is then one C-level attribute fetch and one ``all(map(isfinite, ...))``."""
    key = (cls, exclude)
    found = _FLOAT_FIELDS.get(key)
    if found is None:
        names = tuple(f.name for f in fields(cls) if f.type in ("float", float) and f.name not in exclude)
        found = _FLOAT_FIELDS.setdefault(key, (names, attribute_getter(names)))
    return found


def _check_finite(record: Any, exclude: tuple[str, ...] = ()) -> None:
    names, getter = _float_fields(type(record), exclude)
    values = getter(record)
    if all(map(math.isfinite, values)):
        return
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            raise NonFiniteSignal(f"{type(record).__name__}.{name} is not finite ({value!r})")


@dataclass(frozen=True)
class Measurement:
    step: int
    t_s: float
    theta_rad: float
    psi_rad: float
    u_theta_pwm: float
    u_psi_pwm: float
    tau_theta_nominal_nm: float
    tau_psi_nominal_nm: float

    def check_finite(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class PlantTruth:
    step: int
    t_s: float
    theta_rad: float
    psi_rad: float
    theta_dot_rad_s: float
    psi_dot_rad_s: float
    friction_theta_nm: float
    friction_psi_nm: float
    phi_rad: float
    tau_theta_nm: float
    tau_psi_nm: float


@dataclass(frozen=True)
class Estimate:
    step: int
    t_s: float
    beta_theta_nm: float
    beta_psi_nm: float
    theta_dot_rad_s: float
    psi_dot_rad_s: float
    estimator: str
    warmed_up: bool = True

    def check_finite(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class Command:
    step: int
    t_s: float
    u_theta_pwm: float
    u_psi_pwm: float
    v_theta_rad_s2: float = 0.0
    v_psi_rad_s2: float = 0.0
    u_theta_unsat_pwm: float = 0.0
    u_psi_unsat_pwm: float = 0.0

    def check_finite(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class Tracking:
    step: int
    t_s: float
    theta_ref_rad: float
    theta_ref_dot_rad_s: float
    theta_ref_ddot_rad_s2: float
    psi_ref_rad: float
    psi_ref_dot_rad_s: float
    psi_ref_ddot_rad_s2: float
    e_theta_rad: float
    e_psi_rad: float
