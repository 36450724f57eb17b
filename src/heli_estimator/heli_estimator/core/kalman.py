"""``kalman``: a linear Kalman filter per axis on the nominal model of eq. (6), R from the sensor model.

Per axis the state is x = [γ, γ̇] and the model a damped double integrator driven by the nominal torque,

    γ̈ = (τ_nom − B̄ γ̇ − d) / J + w,      w white with spectral density σ_a² (unmodelled acceleration),

with d the known terms of eq. (6) evaluated at the previous estimate (pitch: gravity m g L cos θ and the
centripetal m L² sθ cθ ψ̇²; yaw: the Coriolis term −2 m L² θ̇ sθ cθ ψ̇, and J = J_y + m L² cos²θ). Given those,
the filter is linear and exact in discrete time: Φ, Γ by the zero-order hold of the damped double integrator
over Ts, Q the double-integrator noise over Ts, R = σ² + q²/12 of the sensor (white noise plus the
encoder's uniform rounding error, :mod:`heli_common.sensing`), floored at ``min_measurement_stddev_rad``.
It is not an EKF: the nonlinear terms enter as known inputs, not through a Jacobian. Written out (a few
lines of numpy) rather than through pykalman or python-control: those libraries fix the model at
construction, and here Φ and the input change every step with θ; the update is the textbook one and is
tested against its own predicted covariance. A measurement delay of the sensor model is not modelled.

The recursion is :func:`heli_estimator.core.kernels.kalman_run` (per run; the batched engine loops it over N
runs): a start on the first sample and after a step gap, then predict + update.

θ̇̂ = x̂[1], β̂ = B̄·θ̇̂. ``warmed_up`` from the second sample.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.sensing import AxisSensor, SensorConfig
from heli_common.signals import Estimate, Measurement, PlantTruth
from heli_estimator.core.base import velocity_estimate
from heli_estimator.core.defaults import DEFAULT_ACCEL_STDDEV_PSI_RAD_S2 as DEFAULT_ACCEL_STDDEV_PSI_RAD_S2
from heli_estimator.core.defaults import DEFAULT_ACCEL_STDDEV_THETA_RAD_S2 as DEFAULT_ACCEL_STDDEV_THETA_RAD_S2
from heli_estimator.core.defaults import DEFAULT_MIN_MEASUREMENT_STDDEV_RAD as DEFAULT_MIN_MEASUREMENT_STDDEV_RAD
from heli_estimator.core.kernels import kalman_run, kalman_start, kalman_step

NAME = "kalman"
# σ_a is the square root of a spectral density [rad/s²/√Hz], not an acceleration amplitude: Q = σ_a²·[[Ts³/3,
# Ts²/2], [Ts²/2, Ts]]. Tuned on validation runs (cases 2 and 3 with the realistic encoders, seed 4242, which
# no shipped scenario or comparison uses) by velocity RMSE from a grid: docs/decisions.md#kalman-tuning. The
# defaults (DEFAULT_ACCEL_STDDEV_*, DEFAULT_MIN_MEASUREMENT_STDDEV_RAD) are in heli_estimator.core.defaults.
INITIAL_VELOCITY_STDDEV_RAD_S = 1.0


def process_noise(accel_stddev: float, ts_s: float) -> np.ndarray:
    """Q of white acceleration noise of spectral density σ_a² over one period (double integrator)."""
    t = ts_s
    return accel_stddev**2 * np.array([[t**3 / 3.0, t**2 / 2.0], [t**2 / 2.0, t]])


class AxisKalman:
    """One axis: :meth:`step` predicts with the period's input and updates with the sample
    (:func:`~heli_estimator.core.kernels.kalman_step`)."""

    def __init__(self, ts_s: float, accel_stddev: float, measurement_var: float) -> None:
        if not (ts_s > 0.0 and accel_stddev > 0.0 and measurement_var > 0.0):
            raise ValueError("kalman: need Ts > 0, accel stddev > 0 and measurement variance > 0")
        self.ts_s, self.q = ts_s, process_noise(accel_stddev, ts_s)
        self.r = measurement_var
        self.x: np.ndarray | None = None
        self.p = np.zeros((2, 2))

    def _set(self, s: tuple[float, float, float, float, float, float]) -> None:
        self.x = np.array(s[:2])
        self.p = np.array(s[2:]).reshape(2, 2)

    def start(self, z: float) -> None:
        self._set(kalman_start(z, self.r, INITIAL_VELOCITY_STDDEV_RAD_S**2))

    def step(self, z: float, damping_per_s: float, accel_input: float) -> np.ndarray:
        """Predict over one period with the held acceleration input, then update with sample z."""
        assert self.x is not None
        q, x, p = self.q, self.x, self.p
        self._set(
            kalman_step(
                x[0],
                x[1],
                p[0, 0],
                p[0, 1],
                p[1, 0],
                p[1, 1],
                z,
                damping_per_s,
                accel_input,
                self.ts_s,
                q[0, 0],
                q[0, 1],
                q[1, 0],
                q[1, 1],
                self.r,
            )
        )
        assert self.x is not None
        return self.x


def measurement_variance(sensor: AxisSensor, floor_stddev: float) -> float:
    return max(sensor.noise_variance_rad2, floor_stddev**2)


class KalmanEstimator:
    """Estimator contract of :mod:`heli_estimator.core.base` (both axes, coupled through known inputs)."""

    name = NAME
    needs_truth = False

    def __init__(
        self,
        ts_s: float,
        params: HeliParams,
        sensors: SensorConfig,
        accel_stddev_theta: float,
        accel_stddev_psi: float,
        min_measurement_stddev: float,
    ) -> None:
        self.params, self.ts_s = params, ts_s
        self.theta = AxisKalman(ts_s, accel_stddev_theta, measurement_variance(sensors.theta, min_measurement_stddev))
        self.psi = AxisKalman(ts_s, accel_stddev_psi, measurement_variance(sensors.psi, min_measurement_stddev))
        self.reset()

        self._q = np.array([self.theta.q.ravel(), self.psi.q.ravel()])
        self._state = np.zeros(12)

    def reset(self) -> None:
        self._last_step: int | None = None

    def update(self, measurement: Measurement, truth: PlantTruth | None = None) -> Estimate:
        del truth
        measurement.check_finite()
        m = measurement
        restart = self._last_step is None or m.step != self._last_step + 1
        p = self.params
        kalman_run(
            p.constants,
            p.b_theta_nms_rad,
            p.b_psi_nms_rad,
            self.ts_s,
            self._q,
            self.theta.r,
            self.psi.r,
            INITIAL_VELOCITY_STDDEV_RAD_S**2,
            restart,
            self._state,
            m.theta_rad,
            m.psi_rad,
            m.tau_theta_nominal_nm,
            m.tau_psi_nominal_nm,
        )
        self._last_step = m.step
        return velocity_estimate(m, float(self._state[1]), float(self._state[7]), self.params, NAME, not restart)


def make_kalman(
    ts_s: float, params: HeliParams, sensors: SensorConfig | None = None, **options: Any
) -> KalmanEstimator:
    return KalmanEstimator(
        ts_s,
        params,
        sensors if sensors is not None else SensorConfig(),
        float(options.get("accel_stddev_theta_rad_s2", DEFAULT_ACCEL_STDDEV_THETA_RAD_S2)),
        float(options.get("accel_stddev_psi_rad_s2", DEFAULT_ACCEL_STDDEV_PSI_RAD_S2)),
        float(options.get("min_measurement_stddev_rad", DEFAULT_MIN_MEASUREMENT_STDDEV_RAD)),
    )
