"""``levant``: Levant's robust exact first-order differentiator (super-twisting form), per axis.

Continuous form (Levant, Int. J. Control 76, 2003), L a bound on |f''|:

    ż₀ = −1.5·L^½·|z₀ − f|^½·sign(z₀ − f) + z₁,      ż₁ = −1.1·L·sign(z₀ − f),

z₁ → f' in finite time on noise-free signals with |f''| ≤ L, with an error of order L·τ for sampling step
τ and of order (L·ε)^½ for noise of magnitude ε. Discretisation: between samples k−1 and k the signal is the
first-order hold of the two samples (nothing after sample k is used), integrated by explicit Euler with
``substeps`` steps per period. θ̇̂ = z₁, β̂ = B̄·θ̇̂. It starts at z₀ = f₀, z₁ = 0 and is ``warmed_up`` from the
second sample (convergence is finite-time but not instantaneous; :func:`convergence_time_bound_s`).
"""

from __future__ import annotations

import math
from typing import Any

from heli_common.params import HeliParams
from heli_common.signals import Estimate, Measurement, PlantTruth
from heli_estimator.core.base import velocity_estimate
from heli_estimator.core.defaults import DEFAULT_L_PSI_RAD_S2 as DEFAULT_L_PSI_RAD_S2
from heli_estimator.core.defaults import DEFAULT_L_THETA_RAD_S2 as DEFAULT_L_THETA_RAD_S2
from heli_estimator.core.defaults import DEFAULT_SUBSTEPS as DEFAULT_SUBSTEPS
from heli_estimator.core.kernels import levant_step

NAME = "levant"
GAIN_0 = 1.5  # λ₀ of the first-order differentiator
GAIN_1 = 1.1  # λ₁
# The defaults (DEFAULT_L_*_RAD_S2, DEFAULT_SUBSTEPS) are in heli_estimator.core.defaults.


def gains(lipschitz: float) -> tuple[float, float]:
    """(c0, c1) = (−λ₀ L^½, −λ₁ L) of :func:`~heli_estimator.core.kernels.levant_step`."""
    return -GAIN_0 * math.sqrt(lipschitz), -GAIN_1 * lipschitz


class AxisDifferentiator:
    """One axis of the differentiator; :meth:`update` consumes one sample and returns z₁."""

    def __init__(self, lipschitz: float, ts_s: float, substeps: int) -> None:
        if not (lipschitz > 0.0 and ts_s > 0.0 and substeps >= 1):
            raise ValueError("levant: need L > 0, Ts > 0 and substeps >= 1")
        self.lipschitz, self.ts_s, self.substeps = lipschitz, ts_s, substeps
        self.reset()

    def reset(self) -> None:
        self.z0: float | None = None
        self.z1 = 0.0
        self._last_f = 0.0

    def update(self, f: float) -> float:
        if self.z0 is None:
            self.z0, self._last_f = f, f
            return self.z1
        c0, c1 = gains(self.lipschitz)
        self.z0, self.z1 = levant_step(
            self.z0, self.z1, self._last_f, f, self.ts_s / self.substeps, self.substeps, c0, c1
        )
        self._last_f = f
        return self.z1


class LevantDifferentiator:
    """Estimator contract of :mod:`heli_estimator.core.base` (both axes)."""

    name = NAME
    needs_truth = False

    def __init__(
        self, ts_s: float, params: HeliParams, lipschitz_theta: float, lipschitz_psi: float, substeps: int
    ) -> None:
        self.theta = AxisDifferentiator(lipschitz_theta, ts_s, substeps)
        self.psi = AxisDifferentiator(lipschitz_psi, ts_s, substeps)
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.theta.reset()
        self.psi.reset()
        self._last_step: int | None = None

    def update(self, measurement: Measurement, truth: PlantTruth | None = None) -> Estimate:
        del truth
        measurement.check_finite()
        if self._last_step is not None and measurement.step != self._last_step + 1:
            self.theta.reset()
            self.psi.reset()
        warmed = self._last_step is not None and measurement.step == self._last_step + 1
        self._last_step = measurement.step
        theta_dot = self.theta.update(measurement.theta_rad)
        psi_dot = self.psi.update(measurement.psi_rad)
        return velocity_estimate(measurement, theta_dot, psi_dot, self.params, NAME, warmed)


def make_levant(ts_s: float, params: HeliParams, **options: Any) -> LevantDifferentiator:
    return LevantDifferentiator(
        ts_s,
        params,
        float(options.get("lipschitz_theta_rad_s2", DEFAULT_L_THETA_RAD_S2)),
        float(options.get("lipschitz_psi_rad_s2", DEFAULT_L_PSI_RAD_S2)),
        int(options.get("substeps", DEFAULT_SUBSTEPS)),
    )
