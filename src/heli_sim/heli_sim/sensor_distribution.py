"""The distribution of sensor models that the ``randomised`` training data draws from, one model per data
segment (docs/decisions.md#randomised-sensor-training).

Per segment and per axis, independently (θ and ψ):

* encoder resolution: ``counts_per_rev`` drawn from :attr:`SensorDistribution.counts_support` — exact
  angles (0) or a power of two from 2¹⁰ = 1024 to 2¹⁵ = 32768 counts/rev, equally likely;
* white noise: ``noise_stddev_rad`` = ν · q with ν drawn from :attr:`SensorDistribution.noise_counts_support`
  ({0, 0.5, 1, 2} counts) and q the axis' count 2π/counts (for an exact axis the Quanser count of that axis,
  2π/4096 on θ, 2π/8192 on ψ: noise on an otherwise exact angle);
* bias: mean 0, ``bias_stddev_rad`` = β · q with β from :attr:`SensorDistribution.bias_counts_support`
  ({0, 1, 2} counts), drawn once per segment by the plant's sensor model;

and per segment, for both axes: a delay of 0, 1 or 2 samples (equally likely). Optional (off in the shipped
family, :attr:`friction_scale_range` / :attr:`rotor_lag_range_s`): the TRUE plant friction scaled by a
factor uniform in a range (±30 %: (0.7, 1.3)), and a first-order rotor lag τ uniform in a range on both
rotors. The targets stay the true friction B·γ̇ of the segment's plant.

The support is discrete on purpose: a held-out sensor setting (the generalisation study,
``sweeps/sensor_generalisation.yaml``) is one whose resolution and noise level lie *between* these values,
so no training segment ever measured with it (:func:`SensorDistribution.on_support` checks a setting).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from heli_common.sensing import (
    QUANSER_PITCH_COUNTS,
    QUANSER_YAW_COUNTS,
    SENSOR_FAMILY_RANDOMISED,
    AxisSensor,
    SensorConfig,
)

__all__ = ["DEFAULT_SENSOR_DISTRIBUTION", "SegmentDraw", "SensorDistribution"]

# The count of an exact axis that its noise / bias levels are measured in (the Quanser encoders').
_REFERENCE_COUNTS = {"theta": QUANSER_PITCH_COUNTS, "psi": QUANSER_YAW_COUNTS}


@dataclass(frozen=True)
class SegmentDraw:
    """One segment's draw: the sensor model, the true-friction scale and the rotor lag."""

    sensors: SensorConfig
    friction_scale: float = 1.0
    rotor_lag_s: float = 0.0

    def describe(self) -> dict[str, Any]:
        return {
            "sensors": {
                "theta": asdict(self.sensors.theta),
                "psi": asdict(self.sensors.psi),
                "delay_steps": self.sensors.delay_steps,
            },
            "friction_scale": self.friction_scale,
            "rotor_lag_s": self.rotor_lag_s,
        }


@dataclass(frozen=True)
class SensorDistribution:
    """A documented distribution of sensor models (module docstring); :meth:`draw` takes one."""

    counts_support: tuple[int, ...] = (0, 1024, 2048, 4096, 8192, 16384, 32768)
    noise_counts_support: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0)
    bias_counts_support: tuple[float, ...] = (0.0, 1.0, 2.0)
    delay_support: tuple[int, ...] = (0, 1, 2)
    friction_scale_range: tuple[float, float] | None = None  # e.g. (0.7, 1.3): ±30 % true friction
    rotor_lag_range_s: tuple[float, float] | None = None  # e.g. (0.0, 0.03): first-order rotor lag

    @staticmethod
    def count_rad(axis: str, counts: int) -> float:
        """One count of ``axis`` [rad]: 2π/counts, for an exact axis (0) the Quanser encoder's."""
        return 2.0 * math.pi / (counts or _REFERENCE_COUNTS[axis])

    def _axis(self, rng: np.random.Generator, axis: str) -> AxisSensor:
        counts = int(rng.choice(self.counts_support))
        q = self.count_rad(axis, counts)
        noise = float(rng.choice(self.noise_counts_support))
        bias = float(rng.choice(self.bias_counts_support))
        return AxisSensor(counts, noise * q, 0.0, bias * q)

    def draw(self, rng: np.random.Generator) -> SegmentDraw:
        """One segment's sensor model (and, when enabled, friction scale and rotor lag)."""
        theta = self._axis(rng, "theta")
        psi = self._axis(rng, "psi")
        delay = int(rng.choice(self.delay_support))
        scale = float(rng.uniform(*self.friction_scale_range)) if self.friction_scale_range else 1.0
        lag = float(rng.uniform(*self.rotor_lag_range_s)) if self.rotor_lag_range_s else 0.0
        return SegmentDraw(SensorConfig(theta, psi, delay, preset=SENSOR_FAMILY_RANDOMISED), scale, lag)

    def on_support(self, axis: str, sensor: AxisSensor) -> bool:
        """Whether a training segment can have measured ``axis`` with ``sensor``'s resolution and noise level
        (to 1e-9): the held-out settings of the generalisation study must not."""
        if sensor.counts_per_rev not in self.counts_support:
            return False
        q = self.count_rad(axis, sensor.counts_per_rev)
        return any(abs(sensor.noise_stddev_rad - v * q) <= 1e-9 * q for v in self.noise_counts_support)

    def describe(self) -> dict[str, Any]:
        d = asdict(self)
        d["kind"] = (
            "per segment and axis: counts_per_rev from counts_support (0 = exact), noise and bias stddev in "
            "counts of that axis (exact axis: the Quanser count), per segment a delay from delay_support"
        )
        return d


DEFAULT_SENSOR_DISTRIBUTION = SensorDistribution()
