"""Sensor and actuator models of the plant, each term alone (pure cores, no ROS), and their presets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_common.params import HeliParams, hover_pwm
from heli_common.sensing import (
    ACTUATOR_PRESETS,
    SENSOR_PRESETS,
    ActuatorConfig,
    AxisSensor,
    SensorConfig,
    actuator_config,
    sensor_config,
)
from heli_plant.core import PlantConfig, PlantSimulator
from heli_plant.core.kernels import limit_command
from heli_plant.core.sensors import SensorModel

TWO_PI = 2.0 * math.pi


def measure_series(config: SensorConfig, seed: int, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    model = SensorModel(config, seed)
    return np.array([model.measure(float(a), float(b)) for a, b in zip(theta, psi, strict=True)])


def test_defaults_are_exact_and_leave_the_plant_unchanged():
    assert SensorConfig().exact and ActuatorConfig().ideal
    ramp = np.linspace(-1.0, 1.0, 500)
    assert np.array_equal(measure_series(SensorConfig(), 3, ramp, -ramp), np.stack([ramp, -ramp], axis=1))


@pytest.mark.parametrize("counts", [4096, 8192, 1000])
def test_quantisation_step_is_two_pi_over_counts(counts):
    q = TWO_PI / counts
    ramp = np.linspace(-0.7, 0.9, 20_000)  # many samples per count
    y = measure_series(SensorConfig(AxisSensor(counts), AxisSensor(counts)), 0, ramp, ramp)[:, 0]
    steps = np.diff(np.unique(y))
    assert np.allclose(steps, q, rtol=0, atol=1e-12)
    assert np.max(np.abs(y - ramp)) <= q / 2 + 1e-12  # rounding to the nearest count
    assert np.allclose(y / q, np.round(y / q), atol=1e-9)


def test_noise_stddev_over_a_long_seeded_run():
    sigma = 2e-3
    config = SensorConfig(AxisSensor(noise_stddev_rad=sigma), AxisSensor(noise_stddev_rad=2 * sigma))
    n = 200_000
    zeros = np.zeros(n)
    y = measure_series(config, 7, zeros, zeros)
    for axis, expected in ((0, sigma), (1, 2 * sigma)):
        assert abs(np.std(y[:, axis]) / expected - 1.0) < 0.01  # 1 % at n = 2e5 (std error ≈ 0.16 %)
        assert abs(np.mean(y[:, axis])) < 5 * expected / math.sqrt(n)
    assert np.array_equal(y, measure_series(config, 7, zeros, zeros))  # reproducible
    assert not np.array_equal(y, measure_series(config, 8, zeros, zeros))


def test_bias_is_constant_within_a_run_and_differs_across_seeds():
    config = SensorConfig(AxisSensor(bias_mean_rad=0.01, bias_stddev_rad=0.005), AxisSensor(bias_stddev_rad=0.002))
    zeros = np.zeros(300)
    biases = []
    for seed in range(40):
        y = measure_series(config, seed, zeros, zeros)
        assert np.all(y == y[0]), "bias drifts within a run"
        biases.append(y[0])
    biases = np.array(biases)
    assert len({tuple(b) for b in biases}) == 40
    assert abs(np.mean(biases[:, 0]) - 0.01) < 4 * 0.005 / math.sqrt(40)
    model = SensorModel(config, 5)
    first = model.bias_rad
    model.reset()
    assert model.bias_rad == first  # reset redraws the same bias (same seed)


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_shifts_by_exactly_d_samples(delay):
    theta = np.sin(np.linspace(0.0, 6.0, 400))
    psi = np.cos(np.linspace(0.0, 3.0, 400))
    y = measure_series(SensorConfig(delay_steps=delay), 0, theta, psi)
    assert np.array_equal(y[delay:, 0], theta[:-delay]) and np.array_equal(y[delay:, 1], psi[:-delay])
    assert np.all(y[:delay, 0] == theta[0])  # the first sample is held until d samples exist


def test_plant_reports_measured_angles_and_keeps_truth():
    config = PlantConfig(sensors=SENSOR_PRESETS["noisy"], sensor_seed=11)
    sim = PlantSimulator(HeliParams(), config)
    for _ in range(50):
        m, tr = sim.measurement(), sim.truth()
        assert m.step == tr.step
        q = TWO_PI / 4096
        assert abs((m.theta_rad / q) - round(m.theta_rad / q)) < 1e-9
        sim.advance(hover_pwm(0.5, sim.params), 0.0)
    assert sim.measurement().theta_rad != sim.truth().theta_rad


def test_actuator_lag_step_response_is_first_order():
    tau = 0.05
    sim = PlantSimulator(
        HeliParams(), PlantConfig(ts_s=0.01, actuators=ActuatorConfig(tau_theta_s=tau, tau_psi_s=2 * tau))
    )
    u_step = (20.0, -10.0)
    for k in range(1, 60):
        sim.advance(*u_step)
        t = k * 0.01
        assert sim.u_applied_pwm == u_step
        assert math.isclose(sim.u_effective_pwm[0], u_step[0] * (1.0 - math.exp(-t / tau)), abs_tol=1e-8)
        assert math.isclose(sim.u_effective_pwm[1], u_step[1] * (1.0 - math.exp(-t / (2 * tau))), abs_tol=1e-8)
    tr = sim.truth()
    k = sim.params
    assert math.isclose(
        tr.tau_theta_nm, k.k_pp * sim.u_effective_pwm[0] + k.k_py * sim.u_effective_pwm[1], rel_tol=1e-12
    )


def test_slew_limit_ramps_the_applied_pwm():
    config = ActuatorConfig(slew_theta_pwm_s=100.0, slew_psi_pwm_s=50.0)
    assert limit_command(5.0, -5.0, 0.0, 0.0, -100.0, 100.0, -100.0, 100.0, 100.0 * 0.01, 50.0 * 0.01) == (1.0, -0.5)
    sim = PlantSimulator(HeliParams(), PlantConfig(ts_s=0.01, actuators=config))
    applied = [sim.advance(10.0, 10.0) for _ in range(25)]
    assert [round(a[0], 9) for a in applied[:11]] == [round(min(1.0 * (i + 1), 10.0), 9) for i in range(11)]
    assert applied[-1] == (10.0, 10.0)
    assert sim.measurement().u_theta_pwm == 10.0  # the rig reports what it applied


def test_lag_changes_the_motion_but_zero_lag_is_bitwise_the_old_plant():
    base = PlantSimulator(HeliParams(), PlantConfig())
    zero = PlantSimulator(HeliParams(), PlantConfig(actuators=ActuatorConfig()))
    lag = PlantSimulator(HeliParams(), PlantConfig(actuators=ACTUATOR_PRESETS["realistic"]))
    for _ in range(100):
        for sim in (base, zero, lag):
            sim.advance(15.0, 3.0)
    assert base.state == zero.state and lag.state != base.state


def test_presets_and_overrides():
    assert sensor_config({"preset": "realistic"}) == SENSOR_PRESETS["realistic"]
    custom = sensor_config({"preset": "realistic", "delay_steps": 2, "psi": {"noise_stddev_rad": 1e-4}})
    assert custom.preset == "custom" and custom.delay_steps == 2 and custom.theta.counts_per_rev == 4096
    assert actuator_config({"preset": "realistic"}).tau_theta_s == 0.02
    with pytest.raises(ValueError, match=r"field 'sensors.theta': unknown field"):
        sensor_config({"theta": {"counts": 5}})
    with pytest.raises(ValueError, match=r"field 'sensors.preset' = 'perfect'"):
        sensor_config({"preset": "perfect"})
    with pytest.raises(ValueError, match="tau_theta_s"):
        actuator_config({"tau_theta_s": -1.0})
