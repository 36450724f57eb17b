"""heli_analysis.metrics and the velocity results of heli_analysis.run_metrics on hand-computed cases."""

import math

import numpy as np
import pytest

from heli_analysis import metrics as mt
from heli_analysis.run_metrics import MetricOptions, estimate_result

T4 = np.array([0.0, 0.5, 1.0, 1.5])  # Ts = 0.5 s
E4 = np.array([1.0, -2.0, 3.0, -4.0])


def test_rectangle_weights():
    assert np.allclose(mt.sample_weights_s(T4), [0.5, 0.5, 0.5, 0.5])
    assert np.allclose(mt.sample_weights_s([0.0, 1.0, 3.0]), [1.0, 2.0, 1.5])  # last: median spacing


def test_ie_iae_mse_whole_run():
    m = mt.tracking_metrics(T4, E4)
    assert m.ie_rad_s == pytest.approx(0.5 * (1 - 2 + 3 - 4))  # −1.0
    assert m.iae_rad_s == pytest.approx(0.5 * (1 + 2 + 3 + 4))  # 5.0
    assert m.mse_rad2 == pytest.approx((1 + 4 + 9 + 16) / 4)  # 7.5


def test_window():
    # samples with t >= 1.0: e = 3, −4
    m = mt.tracking_metrics(T4, E4, start_s=1.0)
    assert (m.ie_rad_s, m.iae_rad_s, m.mse_rad2) == pytest.approx((-0.5, 3.5, 12.5))
    assert mt.tracking_metrics(T4, E4, start_s=0.5, end_s=1.5).ie_rad_s == pytest.approx(0.5)
    assert math.isnan(mt.tracking_metrics(T4, E4, start_s=10.0).mse_rad2)


def test_constant_error_integral_is_exact():
    t = np.arange(100) * 0.01
    assert mt.tracking_metrics(t, np.full(100, 0.2)).ie_rad_s == pytest.approx(0.2 * 1.0)


def test_cumulative_ie():
    assert np.allclose(mt.cumulative_integral_error(T4, E4), [0.0, 0.5, -0.5, 1.0])


def _velocity(t, theta_dot, true_theta_dot, **options):
    """The pitch result of :func:`estimate_result` (the report's and every engine's reduction) on arrays."""
    zeros = np.zeros_like(np.asarray(t, dtype=float))
    estimate = {"theta_dot_rad_s": np.asarray(theta_dot, dtype=float), "psi_dot_rad_s": zeros}
    truth = {"theta_dot_rad_s": np.asarray(true_theta_dot, dtype=float), "psi_dot_rad_s": zeros}
    return estimate_result(np.asarray(t, dtype=float), estimate, truth, "theta", MetricOptions(**options))


def test_velocity_error_stats():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    est = np.array([9.0, 1.0, 2.0, 3.0])
    tru = np.array([0.0, 0.0, 0.0, 4.0])
    s = _velocity(t, est, tru, velocity_warmup_s=1.0).stats  # errors 1, 2, −1
    assert s.n_samples == 3
    assert s.rmse_rad_s == pytest.approx(math.sqrt(6.0 / 3.0))
    assert s.max_abs_rad_s == pytest.approx(2.0)
    assert s.mean_rad_s == pytest.approx(2.0 / 3.0)


def test_friction_error_stats_in_the_signal_unit():
    t = np.arange(4.0)
    zeros = np.zeros(4)
    estimate = {"theta_dot_rad_s": zeros, "psi_dot_rad_s": zeros, "beta_theta_nm": np.array([5.0, 0.5, -1.0, 1.5])}
    truth = {"theta_dot_rad_s": zeros, "psi_dot_rad_s": zeros, "friction_theta_nm": np.array([0.0, 0.0, 0.0, 1.0])}
    f = estimate_result(t, estimate, truth, "theta", MetricOptions(velocity_warmup_s=1.0)).friction
    assert f is not None and f.n_samples == 3  # errors 0.5, −1, 0.5 after the warm-up
    assert (f.rmse, f.max_abs, f.mean) == pytest.approx((math.sqrt(1.5 / 3.0), 1.0, 0.0))


def test_convergence_time():
    """The first time after which |estimate − truth| < tolerance for every later sample."""
    t = np.arange(6) * 0.1
    err = np.array([1.0, 0.01, 0.5, 0.01, 0.02, 0.0])
    assert _velocity(t, err, np.zeros(6)).convergence_s == pytest.approx(0.3)
    assert _velocity(t, err, np.zeros(6), convergence_tolerance_rad_s=0.6).convergence_s == pytest.approx(0.1)
    assert _velocity(t, np.zeros(6), np.zeros(6)).convergence_s == 0.0
    assert math.isnan(_velocity(t, np.append(err[:-1], 1.0), np.zeros(6)).convergence_s)  # still outside


def test_pwm_stats():
    s = mt.pwm_stats([100.0, -100.0, 50.0, 0.0], -100.0, 100.0)
    assert s.mean_pwm == pytest.approx(12.5)
    assert s.std_pwm == pytest.approx(np.std([100.0, -100.0, 50.0, 0.0]))
    assert (s.min_pwm, s.max_pwm, s.fraction_saturated) == (-100.0, 100.0, 0.5)


def test_input_validation():
    with pytest.raises(ValueError, match="length"):
        mt.tracking_metrics([0.0, 1.0], [1.0])
    with pytest.raises(ValueError, match="increasing"):
        mt.tracking_metrics([0.0, 0.0], [1.0, 1.0])
