"""Tracking, estimation and actuation metrics — pure functions, arrays in, numbers out.

Tracking metrics of Section V (Tables 5–7), with e = γ − γ*:

    IE = ∫ e dt,   IAE = ∫ |e| dt,   MSE = mean(e²).

Integration rule: the *rectangle rule matching the sampled, zero-order-hold loop* — sample k stands for its
interval of length Ts (the record's median spacing), IE = Ts·Σ e_k. A window [start, end) keeps the samples
with start ≤ t_k < end. IE/IAE/MSE and the velocity errors are the engines' own reduction
(:mod:`heli_sim.batched_metrics`, N = 1), so a bag, an in-process run and a batched run are measured by one
function; :func:`sample_weights_s` and :func:`cumulative_integral_error` (the curve of Fig. 10) keep the
per-sample spacing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from heli_common.params import DEFAULT_PWM_LIMIT
from heli_sim.batched_metrics import kept_error_stats, kept_tracking, record_period_s

DEFAULT_TRACKING_WINDOW_START_S = 45.0  # Table 3: the first reference motion starts at 45 s
DEFAULT_VELOCITY_WARMUP_S = 1.0
DEFAULT_CONVERGENCE_TOLERANCE_RAD_S = 0.05
SATURATION_TOLERANCE_PWM = 1e-9


def _as_1d(name: str, values: ArrayLike) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
    return arr


def _pair(t_s: ArrayLike, values: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    t, v = _as_1d("t_s", t_s), _as_1d("values", values)
    if t.shape != v.shape:
        raise ValueError(f"t_s and values differ in length ({t.size} vs {v.size})")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        raise ValueError("t_s must be strictly increasing")
    return t, v


def sample_weights_s(t_s: ArrayLike) -> np.ndarray:
    """Rectangle-rule weights Δt_k = t_{k+1} − t_k; the last sample gets the median spacing [s]."""
    t = _as_1d("t_s", t_s)
    if t.size == 0:
        return t.copy()
    if t.size == 1:
        return np.zeros(1)
    dt = np.diff(t)
    return np.append(dt, np.median(dt))


def window_mask(t_s: ArrayLike, start_s: float | None = None, end_s: float | None = None) -> np.ndarray:
    """Samples with start_s ≤ t < end_s (None = unbounded)."""
    t = _as_1d("t_s", t_s)
    mask = np.ones(t.shape, dtype=bool)
    if start_s is not None:
        mask &= t >= start_s
    if end_s is not None:
        mask &= t < end_s
    return mask


def integral_error(t_s: ArrayLike, e: ArrayLike, start_s: float | None = None, end_s: float | None = None) -> float:
    """IE = ∫ e dt over the window [rad·s] (:func:`tracking_metrics`)."""
    return tracking_metrics(t_s, e, start_s, end_s).ie_rad_s


def integral_absolute_error(
    t_s: ArrayLike, e: ArrayLike, start_s: float | None = None, end_s: float | None = None
) -> float:
    """IAE = ∫ |e| dt over the window [rad·s] (:func:`tracking_metrics`)."""
    return tracking_metrics(t_s, e, start_s, end_s).iae_rad_s


def mean_squared_error(t_s: ArrayLike, e: ArrayLike, start_s: float | None = None, end_s: float | None = None) -> float:
    """MSE = mean of e² over the window's samples [rad²] (NaN for an empty window; :func:`tracking_metrics`)."""
    return tracking_metrics(t_s, e, start_s, end_s).mse_rad2


def cumulative_integral_error(t_s: ArrayLike, e: ArrayLike) -> np.ndarray:
    """IE(t_k) = Σ_{j<k} e_j Δt_j, same rule (IE(t_0) = 0): the curve of the paper's Fig. 10."""
    t, v = _pair(t_s, e)
    return np.concatenate(([0.0], np.cumsum(v * sample_weights_s(t))[:-1])) if t.size else t.copy()


TRACKING_METRIC_NAMES = ("IE", "IAE", "MSE")  # the names TrackingMetrics.value takes (Tables 5, 6, 7)


@dataclass(frozen=True)
class TrackingMetrics:
    ie_rad_s: float
    iae_rad_s: float
    mse_rad2: float

    def value(self, metric: str) -> float:
        """The metric named "IE", "IAE" or "MSE"."""
        return {"IE": self.ie_rad_s, "IAE": self.iae_rad_s, "MSE": self.mse_rad2}[metric]


def tracking_metrics(
    t_s: ArrayLike, e: ArrayLike, start_s: float | None = None, end_s: float | None = None
) -> TrackingMetrics:
    """IE, IAE, MSE of one error signal over one window: every sample weighs the record's Ts (its median
    spacing), by the engines' reduction (:func:`heli_sim.batched_metrics.kept_tracking`), so a bag, an
    in-process run and a batched run are measured by one function."""
    t, v = _pair(t_s, e)
    return TrackingMetrics(*kept_tracking(v, window_mask(t, start_s, end_s), record_period_s(t)))


@dataclass(frozen=True)
class VelocityErrorStats:
    """Statistics of (estimate − truth) after the warm-up [rad/s]."""

    rmse_rad_s: float
    max_abs_rad_s: float
    mean_rad_s: float
    n_samples: int


def velocity_error_stats(
    t_s: ArrayLike, estimate_rad_s: ArrayLike, truth_rad_s: ArrayLike, warmup_s: float = DEFAULT_VELOCITY_WARMUP_S
) -> VelocityErrorStats:
    """RMSE, max |error|, mean error of a velocity estimate for t ≥ t_0 + warmup_s (NaN if no sample)."""
    t, est = _pair(t_s, estimate_rad_s)
    _, tru = _pair(t_s, truth_rad_s)
    if t.size == 0:
        return VelocityErrorStats(float("nan"), float("nan"), float("nan"), 0)
    # the streamed metrics' reduction (heli_sim.batched_metrics): one definition for every engine and the report
    return VelocityErrorStats(*kept_error_stats(est - tru, t >= t[0] + warmup_s))


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of (estimate − truth) after the warm-up, in the signal's unit (e.g. N·m for β̂)."""

    rmse: float
    max_abs: float
    mean: float
    n_samples: int


def error_stats(
    t_s: ArrayLike, estimate: ArrayLike, truth: ArrayLike, warmup_s: float = DEFAULT_VELOCITY_WARMUP_S
) -> ErrorStats:
    """RMSE, max |error|, mean error of any estimate for t ≥ t_0 + warmup_s (NaN if no sample); the same
    numbers as :func:`velocity_error_stats`, unit-neutral (used for the friction torque β̂ vs truth)."""
    v = velocity_error_stats(t_s, estimate, truth, warmup_s)
    return ErrorStats(v.rmse_rad_s, v.max_abs_rad_s, v.mean_rad_s, v.n_samples)


def convergence_time_s(
    t_s: ArrayLike,
    estimate_rad_s: ArrayLike,
    truth_rad_s: ArrayLike,
    tolerance_rad_s: float = DEFAULT_CONVERGENCE_TOLERANCE_RAD_S,
    start_s: float | None = None,
) -> float:
    """First time t_c (≥ start_s) after which |estimate − truth| < tolerance for every later sample, measured
    from the first considered sample; NaN if the last sample is still outside the tolerance."""
    t, est = _pair(t_s, estimate_rad_s)
    _, tru = _pair(t_s, truth_rad_s)
    mask = window_mask(t, start_s)
    t, err = t[mask], np.abs(est - tru)[mask]
    if t.size == 0:
        return float("nan")
    outside = np.nonzero(~(err < tolerance_rad_s))[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    return float("nan") if last == t.size - 1 else float(t[last + 1] - t[0])


@dataclass(frozen=True)
class PwmStats:
    mean_pwm: float
    std_pwm: float
    min_pwm: float
    max_pwm: float
    fraction_saturated: float


def pwm_stats(
    u_pwm: ArrayLike, u_min_pwm: float = -DEFAULT_PWM_LIMIT, u_max_pwm: float = DEFAULT_PWM_LIMIT
) -> PwmStats:
    """Mean, std, min, max of a PWM signal and the fraction of samples at or beyond a limit."""
    u = _as_1d("u_pwm", u_pwm)
    if u.size == 0:
        nan = float("nan")
        return PwmStats(nan, nan, nan, nan, nan)
    at_limit = (u >= u_max_pwm - SATURATION_TOLERANCE_PWM) | (u <= u_min_pwm + SATURATION_TOLERANCE_PWM)
    return PwmStats(float(np.mean(u)), float(np.std(u)), float(np.min(u)), float(np.max(u)), float(np.mean(at_limit)))
