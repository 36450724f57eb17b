"""The offline reference's smoother: a non-causal estimate of θ, θ̇, ψ, ψ̇ over one whole contiguous record,
from what a rig records — the measured angles and the applied PWM — and a model of the rig
(docs/decisions.md#offline-reference).

``rts`` (the default): a Rauch–Tung–Striebel smoother on the model of the ``kalman`` estimator
(:mod:`heli_estimator.core.kalman`): per axis x = [γ, γ̇], γ̈ = (τ − B γ̇ − d) / J + w with the known terms d
of eq. (6) at the previous estimate, Φ, Γ by the zero-order hold over Ts, Q of white acceleration of density
σ_a², R = σ² + q²/12 of the sensor. The forward pass is that filter's own arithmetic
(:func:`heli_estimator.core.kernels.rts_smooth` calls ``kalman_inputs``, ``kalman_predict``,
``kalman_update``); the backward pass adds the samples after k. Two things the causal filter does not do,
because offline they cost nothing:

* the input is the torque of the rotors' *effective* PWM averaged over each period, through the first-order
  lag of the model's actuators (:func:`heli_estimator.core.kernels.lagged_torques`; τ = 0: the measured
  K(0)·U), computed with the model's K from the applied PWM;
* σ_a is the smoother's own (:data:`DEFAULT_ACCEL_STDDEV_THETA_RAD_S2`, :data:`DEFAULT_ACCEL_STDDEV_PSI_RAD_S2`,
  chosen on simulated bags, docs/decisions.md#offline-reference), not the filter's.

``savgol``: the derivative of a Savitzky–Golay fit (a polynomial of ``savgol_order`` over ``savgol_window_s``,
centred), model-free — the comparison the smoother is measured against, and the reference for a record
whose model is in doubt.

Pure: numpy and the compiled kernels.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from heli_common.params import HeliParams
from heli_common.sensing import ActuatorConfig, SensorConfig
from heli_estimator.core.defaults import DEFAULT_MIN_MEASUREMENT_STDDEV_RAD
from heli_estimator.core.kalman import INITIAL_VELOCITY_STDDEV_RAD_S, measurement_variance, process_noise
from heli_estimator.core.kernels import SMOOTHED_COLUMNS, lagged_torques, rts_smooth

METHOD_RTS = "rts"
METHOD_SAVGOL = "savgol"
METHODS = (METHOD_RTS, METHOD_SAVGOL)
# σ_a of the smoother [rad/s²/√Hz] (docs/decisions.md#offline-reference: chosen on simulated bags).
DEFAULT_ACCEL_STDDEV_THETA_RAD_S2 = 0.1
DEFAULT_ACCEL_STDDEV_PSI_RAD_S2 = 0.03
DEFAULT_SAVGOL_WINDOW_S = 0.15
DEFAULT_SAVGOL_ORDER = 3


@dataclass(frozen=True)
class SmootherSettings:
    """How the reference is computed (recorded beside every data set built with it)."""

    method: str = METHOD_RTS
    accel_stddev_theta_rad_s2: float = DEFAULT_ACCEL_STDDEV_THETA_RAD_S2
    accel_stddev_psi_rad_s2: float = DEFAULT_ACCEL_STDDEV_PSI_RAD_S2
    min_measurement_stddev_rad: float = DEFAULT_MIN_MEASUREMENT_STDDEV_RAD
    model_rotor_lag: bool = True  # the input through the model's rotor lag (rts)
    savgol_window_s: float = DEFAULT_SAVGOL_WINDOW_S
    savgol_order: int = DEFAULT_SAVGOL_ORDER

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"smoother method {self.method!r} is not one of {list(METHODS)}")
        for name in ("accel_stddev_theta_rad_s2", "accel_stddev_psi_rad_s2", "min_measurement_stddev_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"smoother {name} must be finite and > 0, got {value!r}")
        if not (self.savgol_window_s > 0.0 and 1 <= self.savgol_order <= 6):
            raise ValueError("smoother: savgol_window_s > 0 and 1 <= savgol_order <= 6 required")

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class SmoothedRun:
    """Smoothed angles and velocities of one contiguous record, sample by sample; the velocity standard
    deviations are the smoother's own (its covariance; NaN for ``savgol``), ``filtered_*`` the causal
    filter's velocities of the forward pass (NaN for ``savgol``)."""

    theta_rad: np.ndarray
    theta_dot_rad_s: np.ndarray
    psi_rad: np.ndarray
    psi_dot_rad_s: np.ndarray
    theta_dot_std_rad_s: np.ndarray
    psi_dot_std_rad_s: np.ndarray
    filtered_theta_dot_rad_s: np.ndarray
    filtered_psi_dot_rad_s: np.ndarray


def effective_torques(
    u_theta_pwm: np.ndarray, u_psi_pwm: np.ndarray, params: HeliParams, actuators: ActuatorConfig, ts_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """K(0)·ū of the model's rotors for a contiguous record of applied PWM (sample k: the PWM over
    [t_{k−1}, t_k)): ū the effective PWM through the model's first-order lag, averaged over each period."""
    u_theta = np.ascontiguousarray(u_theta_pwm, dtype=np.float64)
    u_psi = np.ascontiguousarray(u_psi_pwm, dtype=np.float64)
    out = np.empty((u_theta.size, 2))
    if u_theta.size:
        lagged_torques(params.constants, u_theta, u_psi, actuators.tau_theta_s, actuators.tau_psi_s, float(ts_s), out)
    return out[:, 0], out[:, 1]


def smooth_record(
    theta_rad: np.ndarray,
    psi_rad: np.ndarray,
    u_theta_pwm: np.ndarray,
    u_psi_pwm: np.ndarray,
    *,
    params: HeliParams,
    actuators: ActuatorConfig,
    sensors: SensorConfig,
    ts_s: float,
    settings: SmootherSettings | None = None,
) -> SmoothedRun:
    """The smoothed states of one contiguous record (no step gap; the angles aligned with the PWM, i.e. any
    sensor delay already removed), with the model ``params`` / ``actuators`` and the sensor model ``sensors``
    (its R). Raises ValueError for a record too short or columns of different lengths."""
    settings = settings if settings is not None else SmootherSettings()
    cols = [np.ascontiguousarray(a, dtype=np.float64).ravel() for a in (theta_rad, psi_rad, u_theta_pwm, u_psi_pwm)]
    n = cols[0].size
    if any(a.size != n for a in cols):
        raise ValueError(f"smoother: columns of different lengths {[a.size for a in cols]}")
    if n < 3:
        raise ValueError(f"smoother: a record of {n} samples is too short")
    if not all(np.all(np.isfinite(a)) for a in cols):
        raise ValueError("smoother: non-finite angle or PWM samples")
    theta, psi, u_theta, u_psi = cols
    if settings.method == METHOD_SAVGOL:
        return _savgol(theta, psi, ts_s, settings)
    lag = actuators if settings.model_rotor_lag else ActuatorConfig()
    tau_theta, tau_psi = effective_torques(u_theta, u_psi, params, lag, ts_s)
    q = np.array(
        [
            process_noise(settings.accel_stddev_theta_rad_s2, ts_s).ravel(),
            process_noise(settings.accel_stddev_psi_rad_s2, ts_s).ravel(),
        ]
    )
    floor = settings.min_measurement_stddev_rad
    out = np.empty((n, SMOOTHED_COLUMNS))
    filtered = np.empty((n, 4))
    rts_smooth(
        params.constants,
        params.b_theta_nms_rad,
        params.b_psi_nms_rad,
        float(ts_s),
        q,
        measurement_variance(sensors.theta, floor),
        measurement_variance(sensors.psi, floor),
        INITIAL_VELOCITY_STDDEV_RAD_S**2,
        theta,
        psi,
        np.ascontiguousarray(tau_theta),
        np.ascontiguousarray(tau_psi),
        out,
        filtered,
    )
    return SmoothedRun(
        out[:, 0],
        out[:, 1],
        out[:, 2],
        out[:, 3],
        np.sqrt(np.maximum(out[:, 5], 0.0)),
        np.sqrt(np.maximum(out[:, 7], 0.0)),
        filtered[:, 1],
        filtered[:, 3],
    )


def savgol_window_samples(window_s: float, ts_s: float, order: int) -> int:
    """The odd window length in samples nearest ``window_s`` (at least ``order`` + 2)."""
    n = int(round(window_s / ts_s))
    n = max(n, order + 2)
    return n if n % 2 else n + 1


def savgol_fit(x: np.ndarray, window: int, order: int, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The Savitzky–Golay value and first derivative of ``x`` (least-squares polynomial of ``order`` over
    ``window`` samples, centred; the first and last half windows evaluate the polynomial of the first and last
    full window at their own offsets)."""
    half = window // 2
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    vander = np.vander(offsets, order + 1, increasing=True)  # c₀ + c₁ j + …, j in samples
    fit = np.linalg.pinv(vander)  # (order + 1, window): the coefficients of a window's least-squares polynomial
    windows = np.lib.stride_tricks.sliding_window_view(x, window)
    coeffs = windows @ fit.T  # (n − window + 1, order + 1)
    value = np.empty_like(x)
    deriv = np.empty_like(x)
    value[half : x.size - half], deriv[half : x.size - half] = coeffs[:, 0], coeffs[:, 1]
    powers = np.arange(order + 1)
    for rows, centre, c in (
        (np.arange(half), half, coeffs[0]),
        (np.arange(x.size - half, x.size), x.size - 1 - half, coeffs[-1]),
    ):
        j = (rows - centre).astype(np.float64)[:, None]
        value[rows] = (j**powers) @ c
        deriv[rows] = (powers[1:] * j ** (powers[1:] - 1)) @ c[1:]
    return value, deriv / ts_s


def _savgol(theta: np.ndarray, psi: np.ndarray, ts_s: float, settings: SmootherSettings) -> SmoothedRun:
    window = savgol_window_samples(settings.savgol_window_s, ts_s, settings.savgol_order)
    if theta.size < window:
        raise ValueError(f"smoother: a record of {theta.size} samples is shorter than the window ({window})")
    theta_fit, theta_dot = savgol_fit(theta, window, settings.savgol_order, ts_s)
    psi_fit, psi_dot = savgol_fit(psi, window, settings.savgol_order, ts_s)
    nan = np.full(theta.size, np.nan)
    return SmoothedRun(theta_fit, theta_dot, psi_fit, psi_dot, nan, nan, nan, nan)
