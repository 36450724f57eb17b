"""The classical estimators a reviewer compares the CNN with, each on a signal with a known derivative."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_common.params import HeliParams
from heli_common.sensing import AxisSensor, SensorConfig
from heli_common.signals import Measurement
from heli_estimator.core.kalman import AxisKalman, process_noise
from heli_estimator.core.kernels import zoh_entries
from heli_estimator.core.levant import AxisDifferentiator
from heli_estimator.core.registry import make_estimator

TS_S = 0.01
P = HeliParams()


def measurements(theta: np.ndarray, psi: np.ndarray, ts_s: float = TS_S) -> list[Measurement]:
    return [
        Measurement(k, k * ts_s, float(a), float(b), 0.0, 0.0, 0.0, 0.0)
        for k, (a, b) in enumerate(zip(theta, psi, strict=True))
    ]


def run(name: str, ms: list[Measurement], **kwargs) -> np.ndarray:
    est = make_estimator(name, ts_s=TS_S, params=P, **kwargs)
    return np.array(
        [[e.theta_dot_rad_s, e.psi_dot_rad_s, e.beta_theta_nm, e.beta_psi_nm] for e in (est.update(m) for m in ms)]
    )


def test_backward_difference_on_a_sinusoid():
    t = np.arange(2000) * TS_S
    w, a = 2.0, 0.5
    out = run("backward_difference", measurements(a * np.sin(w * t), -a * np.cos(w * t)))
    exact = a * w * np.cos(w * t)
    err = np.abs(out[1:, 0] - exact[1:])
    assert np.max(err) <= TS_S / 2 * a * w**2 * 1.01 + 1e-9  # (γ_k − γ_{k−1})/Ts = γ̇(t_k) − Ts/2 γ̈ + O(Ts²)
    assert out[0, 0] == 0.0
    assert np.allclose(out[:, 2], P.b_theta_nms_rad * out[:, 0]) and np.allclose(out[:, 3], P.b_psi_nms_rad * out[:, 1])


def test_levant_converges_in_finite_time_on_a_noise_free_parabola():
    accel, v0, lipschitz = 2.0, -1.5, 4.0
    t = np.arange(0, 8.0, TS_S)
    f = 0.3 + v0 * t + 0.5 * accel * t**2
    diff = AxisDifferentiator(lipschitz, TS_S, substeps=10)
    z1 = np.array([diff.update(float(x)) for x in f])
    err = np.abs(z1 - (v0 + accel * t))
    bound = 0.75 * lipschitz * TS_S  # the sampled differentiator's accuracy is O(L·τ) (Levant 2003); 0.42 L·τ seen
    outside = np.flatnonzero(err > bound)
    t_conv = t[outside[-1] + 1] if outside.size else 0.0
    assert t_conv < 1.5, t_conv  # reached in finite time ...
    assert np.max(err[t >= t_conv]) <= bound  # ... and it stays there, no drift
    assert err[0] > 1.0  # it really started far off


def test_levant_in_the_catalogue_uses_its_options():
    t = np.arange(600) * TS_S
    out = run(
        "levant", measurements(np.sin(t), np.zeros_like(t)), options={"lipschitz_theta_rad_s2": 3.0, "substeps": 20}
    )
    assert abs(out[-1, 0] - math.cos(t[-1])) < 0.02


def test_kalman_steady_state_error_is_within_its_predicted_covariance():
    """The per-axis filter on data from its own model: the empirical velocity error matches √P."""
    rng = np.random.default_rng(3)
    sigma_a, sigma_z, b = 4.0, 1e-3, 0.5
    kf = AxisKalman(TS_S, sigma_a, sigma_z**2)
    g, e, gam0, gam1 = zoh_entries(b, TS_S)  # the filter's own model (kalman_step)
    phi, gamma = np.array([[1.0, g], [0.0, e]]), np.array([gam0, gam1])
    q = process_noise(sigma_a, TS_S)
    x = np.array([0.0, 0.0])
    kf.start(0.0)
    errors, predicted = [], []
    chol = np.linalg.cholesky(q)
    for k in range(40_000):
        u = math.sin(0.01 * k)
        x = phi @ x + gamma * u + chol @ rng.standard_normal(2)
        z = x[0] + sigma_z * rng.standard_normal()
        est = kf.step(z, b, u)
        if k > 500:
            errors.append(est - x)
            predicted.append(np.sqrt(np.diag(kf.p)))
    errors, predicted = np.array(errors), np.array(predicted)
    ratio = np.std(errors, axis=0) / np.mean(predicted, axis=0)
    assert np.all((ratio > 0.95) & (ratio < 1.05)), ratio
    assert np.mean(np.abs(errors[:, 1]) < 2 * predicted[:, 1]) == pytest.approx(0.954, abs=0.01)


def test_kalman_takes_r_from_the_sensor_model():
    counts = 4096
    sensors = SensorConfig(AxisSensor(counts), AxisSensor(8192, noise_stddev_rad=1e-3))
    est = make_estimator("kalman", ts_s=TS_S, params=P, sensors=sensors)
    q = 2 * math.pi / counts
    assert math.isclose(est.theta.r, q * q / 12.0)
    assert math.isclose(est.psi.r, 1e-6 + (2 * math.pi / 8192) ** 2 / 12.0)
    exact = make_estimator("kalman", ts_s=TS_S, params=P)
    assert math.isclose(exact.theta.r, 1e-10)  # the floor, with exact sensors


def test_kalman_tracks_the_plant_velocity():
    """On the real plant (exact angles, no disturbance) the model is right: velocity error well below 0.05."""
    from heli_plant.core import PlantConfig, PlantSimulator

    sim = PlantSimulator(P, PlantConfig(ts_s=TS_S))
    est = make_estimator("kalman", ts_s=TS_S, params=P)
    errs = []
    for k in range(1500):
        m, tr = sim.measurement(), sim.truth()
        e = est.update(m)
        if k > 100:
            errs.append((e.theta_dot_rad_s - tr.theta_dot_rad_s, e.psi_dot_rad_s - tr.psi_dot_rad_s))
        sim.advance(8.0 + 2.0 * math.sin(0.01 * k), 1.0 * math.cos(0.013 * k))
    assert np.max(np.abs(np.array(errs))) < 0.05


def test_kalman_defaults_are_the_validation_argmin_and_beat_the_first_guess():
    """The tuning command's runs (short here): the default σ_a beat the first defaults (10 and 5, read as
    amplitudes) and the backward difference with encoders, on runs no shipped scenario uses."""
    from heli_bringup.kalman_tuning import tune
    from heli_estimator.core.kalman import DEFAULT_ACCEL_STDDEV_PSI_RAD_S2, DEFAULT_ACCEL_STDDEV_THETA_RAD_S2

    grid = (DEFAULT_ACCEL_STDDEV_PSI_RAD_S2, DEFAULT_ACCEL_STDDEV_THETA_RAD_S2, 10.0)
    result = tune(duration_s=20.0, grid=grid, from_s=5.0)
    assert result.relative_rmse.shape == (3, 2) and np.all(np.isfinite(result.relative_rmse))
    theta = result.relative_rmse[:, 0]
    psi = result.relative_rmse[:, 1]
    assert theta[1] < theta[2] and psi[0] < psi[2]  # the tuned values beat 10 rad/s²/√Hz
    assert theta[1] < 1.0 and psi[0] < 1.0  # and the backward difference
