"""``backward_difference``: θ̇̂_k = (θ_k − θ_{k−1})/Ts per axis and β̂ = B̄·θ̇̂ (eq. (7) read backwards).

The floor any learned or model-based estimator must beat: on exact angles it is accurate to about Ts/2·γ̈,
on encoder angles its error is up to one count per Ts (0.15 rad/s on pitch at Ts = 10 ms), and it
amplifies white noise by √2/Ts. The first sample after a start or a step gap publishes zero velocity with
``warmed_up`` False.
"""

from __future__ import annotations

from typing import Any

from heli_common.params import HeliParams
from heli_common.signals import Estimate, Measurement, PlantTruth
from heli_estimator.core.base import velocity_estimate
from heli_estimator.core.kernels import backward_difference

NAME = "backward_difference"


class BackwardDifference:
    """Estimator contract of :mod:`heli_estimator.core.base`."""

    name = NAME
    needs_truth = False

    def __init__(self, ts_s: float, params: HeliParams) -> None:
        if not ts_s > 0.0:
            raise ValueError(f"{NAME}: ts_s must be > 0, got {ts_s!r}")
        self.ts_s = ts_s
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._last: Measurement | None = None

    def update(self, measurement: Measurement, truth: PlantTruth | None = None) -> Estimate:
        del truth
        measurement.check_finite()
        last, self._last = self._last, measurement
        warmed = last is not None and measurement.step == last.step + 1
        if warmed:
            assert last is not None
            theta_dot = backward_difference(measurement.theta_rad, last.theta_rad, self.ts_s)
            psi_dot = backward_difference(measurement.psi_rad, last.psi_rad, self.ts_s)
        else:
            theta_dot = psi_dot = 0.0
        return velocity_estimate(measurement, theta_dot, psi_dot, self.params, NAME, warmed)


def make_backward_difference(ts_s: float, params: HeliParams, **options: Any) -> BackwardDifference:
    if options:
        raise ValueError(f"estimator {NAME!r} takes no options, got {sorted(options)}")
    return BackwardDifference(ts_s, params)
