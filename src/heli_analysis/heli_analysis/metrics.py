"""Tracking, estimation and actuation metrics — pure functions, arrays in, numbers out.

Tracking metrics of Section V (Tables 5–7), with e = γ − γ*:

    IE = ∫ e dt,   IAE = ∫ |e| dt,   MSE = mean(e²).

Integration rule: the *rectangle rule matching the sampled, zero-order-hold loop* — sample k stands for its
interval of length Ts (the record's median spacing), IE = Ts·Σ e_k. A window [start, end) keeps the samples
with start ≤ t_k < end. IE/IAE/MSE are the engines' own reduction (:mod:`heli_sim.batched_metrics`, N = 1),
so a bag, an in-process run and a batched run are measured by one function, as are the velocity errors and
the convergence time (:func:`heli_analysis.run_metrics.estimate_results`); :func:`sample_weights_s` and
:func:`cumulative_integral_error` (the curve of Fig. 10) keep the per-sample spacing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from heli_common.params import DEFAULT_PWM_LIMIT
from heli_sim.batched_metrics import kept_tracking, pwm_at_limit, record_period_s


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
    """Statistics of (estimate − truth) after the warm-up [rad/s]
    (:func:`heli_analysis.run_metrics.estimate_results`)."""

    rmse_rad_s: float
    max_abs_rad_s: float
    mean_rad_s: float
    n_samples: int


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of (estimate − truth) after the warm-up, in the signal's unit (N·m for the friction torque β̂,
    :func:`heli_analysis.run_metrics.estimate_results`)."""

    rmse: float
    max_abs: float
    mean: float
    n_samples: int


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
    at_limit = pwm_at_limit(u, u_min_pwm, u_max_pwm)
    return PwmStats(float(np.mean(u)), float(np.std(u)), float(np.min(u)), float(np.max(u)), float(np.mean(at_limit)))
