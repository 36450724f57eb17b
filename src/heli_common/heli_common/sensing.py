"""What the rig's sensors and actuators are like: configurations and presets, shared by the plant (which
applies them, :mod:`heli_plant.core.sensors`, :mod:`heli_plant.core.kernels`) and by the estimators that
need to know them (a Kalman filter's R, the checkpoint of a learned estimator).

Sensor model per axis, in the parameter set of Gazebo's Gaussian sensor noise model: an encoder of
``counts_per_rev`` counts per revolution (the output is rounded to a multiple of the precision 2π/counts; 0
means exact), additive Gaussian noise ``noise_stddev_rad``, a constant bias drawn once per run from
N(``bias_mean_rad``, ``bias_stddev_rad``²), and a measurement delay of ``delay_steps`` whole samples (both
axes). Order: y_k = Q(γ_{k−d} + b + n_k).

Actuator model per rotor: a PWM slew-rate limit on the command (``slew_*_pwm_s``, %PWM/s; 0 = none) and a
first-order lag (``tau_*_s``; 0 = none) between the applied PWM and the thrust that enters eq. (6).

Presets (docs/decisions.md#sensor-and-actuator-presets):

* ``exact`` / ``ideal``: the paper's plant — exact angles, instantaneous rotors (the default);
* sensors ``realistic``: quadrature encoders of the Quanser 2-DOF helicopter, 4096 counts/rev on pitch and
  8192 on yaw (data sheet), nothing else;
* sensors ``noisy``: those encoders plus 1 count of white noise, a bias of 2 counts (1σ) and one sample of
  delay (assumptions: a stress test, not a data sheet);
* actuators ``realistic``: rotor lag τ = 20 ms on both rotors (an estimate: the Quanser Aero 2 motor's
  mechanical time constant J_m·R/(k_t·k_m) ≈ 19 ms, propeller inertia neglected) and a slew limit of
  1000 %PWM/s (an assumption: full scale in 0.2 s).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from heli_common.paramspec import ParamSpec

TWO_PI = 2.0 * math.pi
SENSOR_PRESET_EXACT = "exact"
ACTUATOR_PRESET_IDEAL = "ideal"
PRESET_CUSTOM = "custom"
# The training family whose data draw a sensor model per segment (heli_sim.sensor_distribution): not a
# sensor model a run can have, the name of checkpoints meant for any sensor model without its own.
SENSOR_FAMILY_RANDOMISED = "randomised"
QUANSER_PITCH_COUNTS = 4096
QUANSER_YAW_COUNTS = 8192


@dataclass(frozen=True)
class AxisSensor:
    """One angle sensor (all zero: exact)."""

    counts_per_rev: int = 0
    noise_stddev_rad: float = 0.0
    bias_mean_rad: float = 0.0
    bias_stddev_rad: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.counts_per_rev, int) or isinstance(self.counts_per_rev, bool) or self.counts_per_rev < 0:
            raise ValueError(f"AxisSensor.counts_per_rev must be an integer >= 0, got {self.counts_per_rev!r}")
        for name in ("noise_stddev_rad", "bias_mean_rad", "bias_stddev_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"AxisSensor.{name} must be finite")
        if self.noise_stddev_rad < 0.0 or self.bias_stddev_rad < 0.0:
            raise ValueError("AxisSensor: standard deviations must be >= 0")

    @property
    def precision_rad(self) -> float:
        """The quantisation step 2π/counts (0: exact)."""
        return TWO_PI / self.counts_per_rev if self.counts_per_rev else 0.0

    @property
    def noise_variance_rad2(self) -> float:
        """Variance of one sample's error about the bias: white noise plus uniform quantisation (q²/12)."""
        return self.noise_stddev_rad**2 + self.precision_rad**2 / 12.0


@dataclass(frozen=True)
class SensorConfig:
    """Both angle sensors and the common measurement delay."""

    theta: AxisSensor = field(default_factory=AxisSensor)
    psi: AxisSensor = field(default_factory=AxisSensor)
    delay_steps: int = 0
    preset: str = SENSOR_PRESET_EXACT

    def __post_init__(self) -> None:
        if not isinstance(self.delay_steps, int) or self.delay_steps < 0:
            raise ValueError(f"SensorConfig.delay_steps must be an integer >= 0, got {self.delay_steps!r}")

    @property
    def exact(self) -> bool:
        return self.theta == AxisSensor() and self.psi == AxisSensor() and self.delay_steps == 0


@dataclass(frozen=True)
class ActuatorConfig:
    """Rotor lag and PWM slew limit of both rotors (all zero: ideal)."""

    tau_theta_s: float = 0.0
    tau_psi_s: float = 0.0
    slew_theta_pwm_s: float = 0.0
    slew_psi_pwm_s: float = 0.0
    preset: str = ACTUATOR_PRESET_IDEAL

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != "preset" and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ActuatorConfig.{f.name} must be finite and >= 0, got {value!r}")

    @property
    def lagged(self) -> bool:
        return self.tau_theta_s > 0.0 or self.tau_psi_s > 0.0

    @property
    def slew_limited(self) -> bool:
        return self.slew_theta_pwm_s > 0.0 or self.slew_psi_pwm_s > 0.0

    @property
    def ideal(self) -> bool:
        return not (self.lagged or self.slew_limited)


SENSOR_PRESETS: dict[str, SensorConfig] = {
    SENSOR_PRESET_EXACT: SensorConfig(),
    "realistic": SensorConfig(AxisSensor(QUANSER_PITCH_COUNTS), AxisSensor(QUANSER_YAW_COUNTS), preset="realistic"),
    "noisy": SensorConfig(
        AxisSensor(QUANSER_PITCH_COUNTS, TWO_PI / QUANSER_PITCH_COUNTS, 0.0, 2 * TWO_PI / QUANSER_PITCH_COUNTS),
        AxisSensor(QUANSER_YAW_COUNTS, TWO_PI / QUANSER_YAW_COUNTS, 0.0, 2 * TWO_PI / QUANSER_YAW_COUNTS),
        delay_steps=1,
        preset="noisy",
    ),
}
# The sensor sets training data and checkpoints can be made for: every preset, and the randomised family.
TRAINING_SENSOR_SETS = (*SENSOR_PRESETS, SENSOR_FAMILY_RANDOMISED)
ACTUATOR_PRESETS: dict[str, ActuatorConfig] = {
    ACTUATOR_PRESET_IDEAL: ActuatorConfig(),
    "realistic": ActuatorConfig(0.020, 0.020, 1000.0, 1000.0, preset="realistic"),
}


# ROS parameters (dotted names) of a sensor and an actuator configuration: the plant node declares both, an
# estimator that reads the sensor data sheet (e.g. a Kalman filter) declares the sensor ones.
def _axis_sensor_specs(axis: str, label: str) -> list[ParamSpec]:
    return [
        ParamSpec(
            f"sensors.{axis}.counts_per_rev", 0, f"{label} encoder counts per revolution (0: exact angle)", 0, 2**31 - 1
        ),
        ParamSpec(f"sensors.{axis}.noise_stddev_rad", 0.0, f"{label} additive Gaussian noise, stddev [rad]", 0.0, 1.0),
        ParamSpec(f"sensors.{axis}.bias_mean_rad", 0.0, f"{label} bias, mean of its per-run draw [rad]", -1.0, 1.0),
        ParamSpec(f"sensors.{axis}.bias_stddev_rad", 0.0, f"{label} bias, stddev of its per-run draw [rad]", 0.0, 1.0),
    ]


SENSOR_PARAMS = (
    _axis_sensor_specs("theta", "pitch")
    + _axis_sensor_specs("psi", "yaw")
    + [
        ParamSpec("sensors.delay_steps", 0, "measurement delay of both angles [samples]", 0, 1000),
        ParamSpec(
            "sensors.preset",
            SENSOR_PRESET_EXACT,
            "name of the sensor preset these values come from (recorded; 'custom' when overridden)",
        ),
    ]
)
ACTUATOR_PARAMS = [
    ParamSpec("actuators.tau_theta_s", 0.0, "main-rotor first-order lag time constant (0: none) [s]", 0.0, 10.0),
    ParamSpec("actuators.tau_psi_s", 0.0, "tail-rotor first-order lag time constant (0: none) [s]", 0.0, 10.0),
    ParamSpec("actuators.slew_theta_pwm_s", 0.0, "main-rotor PWM slew-rate limit (0: none) [%PWM/s]", 0.0, 1e7),
    ParamSpec("actuators.slew_psi_pwm_s", 0.0, "tail-rotor PWM slew-rate limit (0: none) [%PWM/s]", 0.0, 1e7),
    ParamSpec(
        "actuators.preset",
        ACTUATOR_PRESET_IDEAL,
        "name of the actuator preset these values come from (recorded; 'custom' when overridden)",
    ),
]


def _override(base: Any, values: Mapping[str, Any], where: str) -> Any:
    """``base`` (a frozen dataclass) with the fields of ``values`` replaced; nested mappings recurse."""
    known = {f.name for f in fields(base)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"field '{where}': unknown field(s) {unknown}; known: {sorted(known)}")
    changes = {}
    for name, value in values.items():
        current = getattr(base, name)
        if hasattr(current, "__dataclass_fields__"):
            if not isinstance(value, Mapping):
                raise ValueError(f"field '{where}.{name}': expected a mapping, got {value!r}")
            changes[name] = _override(current, value, f"{where}.{name}")
        elif isinstance(current, bool) or isinstance(value, bool):
            raise ValueError(f"field '{where}.{name}': expected a number, got {value!r}")
        elif isinstance(current, int) and not isinstance(current, bool):
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"field '{where}.{name}': expected an integer, got {value!r}")
            changes[name] = value
        elif isinstance(current, float):
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"field '{where}.{name}': expected a finite number, got {value!r}")
            changes[name] = float(value)
        else:
            changes[name] = value
    try:
        return replace(base, **changes)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"field '{where}': {exc}") from exc


def sensor_config(values: Mapping[str, Any] | None, where: str = "sensors") -> SensorConfig:
    """A scenario's ``sensors`` mapping: ``preset`` (default ``exact``) and fields overriding it; any
    override makes the preset ``custom`` unless the values equal the preset's."""
    values = dict(values or {})
    name = values.pop("preset", SENSOR_PRESET_EXACT)
    if name not in SENSOR_PRESETS:
        raise ValueError(f"field '{where}.preset' = {name!r} is not one of {sorted(SENSOR_PRESETS)}")
    base = SENSOR_PRESETS[name]
    config = _override(base, values, where) if values else base
    return config if config == base else replace(config, preset=PRESET_CUSTOM)


def actuator_config(
    values: Mapping[str, Any] | None, where: str = "actuators", base: ActuatorConfig | None = None
) -> ActuatorConfig:
    """A scenario's ``actuators`` mapping: ``preset`` (default: ``base``, else ``ideal``) and fields overriding
    it."""
    values = dict(values or {})
    if "preset" in values or base is None:
        name = values.pop("preset", ACTUATOR_PRESET_IDEAL)
        if name not in ACTUATOR_PRESETS:
            raise ValueError(f"field '{where}.preset' = {name!r} is not one of {sorted(ACTUATOR_PRESETS)}")
        base = ACTUATOR_PRESETS[name]
    config = _override(base, values, where) if values else base
    return config if config == base else replace(config, preset=PRESET_CUSTOM)


def labelled_actuators(actuators: ActuatorConfig) -> ActuatorConfig:
    """The actuators with the preset label their values have (``ideal``, ``realistic``), else ``custom``."""
    for name, preset in ACTUATOR_PRESETS.items():
        if replace(preset, preset=actuators.preset) == actuators:
            return replace(actuators, preset=name)
    return replace(actuators, preset=PRESET_CUSTOM)


def flatten(config: Any, prefix: str) -> dict[str, Any]:
    """``{prefix.field[.sub]: value}`` of a sensor or actuator configuration (the plant node's parameters)."""
    out: dict[str, Any] = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if hasattr(value, "__dataclass_fields__"):
            out.update(flatten(value, f"{prefix}.{f.name}"))
        else:
            out[f"{prefix}.{f.name}"] = value
    return out


def sensor_from_parameters(p: Mapping[str, Any], prefix: str = "sensors") -> SensorConfig:
    """Inverse of :func:`flatten` for a :class:`SensorConfig`."""

    def axis(name: str) -> AxisSensor:
        return AxisSensor(
            int(p[f"{prefix}.{name}.counts_per_rev"]),
            float(p[f"{prefix}.{name}.noise_stddev_rad"]),
            float(p[f"{prefix}.{name}.bias_mean_rad"]),
            float(p[f"{prefix}.{name}.bias_stddev_rad"]),
        )

    return SensorConfig(axis("theta"), axis("psi"), int(p[f"{prefix}.delay_steps"]), str(p[f"{prefix}.preset"]))


def actuator_from_parameters(p: Mapping[str, Any], prefix: str = "actuators") -> ActuatorConfig:
    """Inverse of :func:`flatten` for an :class:`ActuatorConfig`."""
    return ActuatorConfig(
        float(p[f"{prefix}.tau_theta_s"]),
        float(p[f"{prefix}.tau_psi_s"]),
        float(p[f"{prefix}.slew_theta_pwm_s"]),
        float(p[f"{prefix}.slew_psi_pwm_s"]),
        preset=str(p[f"{prefix}.preset"]),
    )
