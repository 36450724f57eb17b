"""Plant core (no rclpy): eq. (6), RK4, disturbance cases, saturation, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_common.model import input_entries
from heli_common.params import HeliParams, hover_pwm
from heli_common.signals import NonFiniteSignal
from heli_plant.core import PlantConfig, PlantSimulator, Saturation, heli_rhs, make_disturbance
from heli_plant.core.disturbance import (
    SINUSOID_AMPLITUDE_RAD,
    SINUSOID_FREQUENCY_HZ,
    STEP_AMPLITUDE_RANGE_RAD,
    STEP_DURATION_RANGE_S,
    STEP_FIRST_AFTER_S,
    STEP_GAP_RANGE_S,
)
from heli_plant.core.kernels import integrate_period

P = HeliParams()


def rest_inputs(theta_rad: float) -> tuple[float, float]:
    """U with K(0) U = [m g L cos θ, 0]: no net torque on either axis at rest."""
    b, d = input_entries(P.constants, 0.0)  # K(0) = [[k_pp, b], [k_yp, d]], as the plant's kernels build it
    rhs = np.array([P.gravity_torque_nm(theta_rad), 0.0])
    return tuple(np.linalg.solve(np.array([[P.k_pp, b], [P.k_yp, d]]), rhs))


@pytest.mark.parametrize("theta_rad", [-0.7, -0.2, 0.0, 0.5, 0.92])
def test_hover_pwm_matches_gravity_torque(theta_rad):
    # k_pp U_θ = m g L cos θ cancels gravity: zero pitch acceleration at rest with U_ψ = 0.
    u = hover_pwm(theta_rad, P)
    assert u * P.k_pp == pytest.approx(P.m_h_kg * P.g_m_s2 * P.l_cm_m * math.cos(theta_rad), rel=1e-15)
    _, _, theta_ddot, _ = heli_rhs(0.0, (theta_rad, 0.0, 0.0, 0.0), (u, 0.0), P)
    assert abs(theta_ddot) < 1e-12


def test_hover_holds_pitch_constant_over_time():
    # θ = -0.5 rad (below the horizontal, a stable equilibrium): the rest inputs hold θ and ψ for 10 s.
    theta0 = -0.5
    sim = PlantSimulator(P, PlantConfig(theta0_rad=theta0, psi0_rad=0.3))
    u = rest_inputs(theta0)
    for _ in range(1000):
        sim.advance(*u)
    theta, psi, theta_dot, psi_dot = sim.state
    assert abs(theta - theta0) < 1e-12 and abs(psi - 0.3) < 1e-12
    assert abs(theta_dot) < 1e-12 and abs(psi_dot) < 1e-12


def test_free_yaw_decay_matches_analytic_solution():
    # θ ≡ 0 (sin θ = 0: no centripetal or Coriolis coupling), no net yaw torque, ψ̇(0) = 1 rad/s:
    # ψ̇(t) = ψ̇0 e^{-t/τ}, ψ(t) = ψ̇0 τ (1 - e^{-t/τ}), τ = (J_y + m L²)/B_ψ.
    psi_dot0 = 1.0
    sim = PlantSimulator(P, PlantConfig(theta0_rad=0.0, psi0_rad=0.0, psi_dot0_rad_s=psi_dot0))
    u = rest_inputs(0.0)
    tau_s = (P.j_eq_y_kgm2 + P.m_h_kg * P.l_cm_m**2) / P.b_psi_nms_rad
    for _ in range(300):
        sim.advance(*u)
        t = sim.t_s
        assert sim.state[3] == pytest.approx(psi_dot0 * math.exp(-t / tau_s), abs=1e-10)
        assert sim.state[1] == pytest.approx(psi_dot0 * tau_s * (1 - math.exp(-t / tau_s)), abs=1e-10)
    assert abs(sim.state[0]) < 1e-12


def _integrate(dt_s: float, horizon_s: float) -> np.ndarray:
    """The plant's RK4 (:func:`integrate_period`, the code every engine runs) over ``horizon_s`` at ``dt_s``."""
    x = (0.6, 0.1, 0.5, -0.8)
    n = int(round(horizon_s / dt_s))
    out = integrate_period(
        0.0,
        *x,
        0.0,
        0.0,
        dt_s,
        n,
        2.0,
        -0.5,
        P.constants,
        P.b_theta_nms_rad,
        P.b_psi_nms_rad,
        0.0,
        0.0,
        *make_disturbance(3).kernel_args(),
    )
    return np.array(out[:4])


def test_rk4_global_error_is_fourth_order():
    horizon = 1.0
    reference = _integrate(1e-4, horizon)
    errors = [np.max(np.abs(_integrate(dt, horizon) - reference)) for dt in (0.02, 0.01, 0.005)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.7 < o < 4.3 for o in orders), (errors, orders)


def _run(case: int, seed: int, steps: int = 2000) -> np.ndarray:
    sim = PlantSimulator(P, PlantConfig(), make_disturbance(case, seed=seed, duration_s=steps * 0.01))
    out = []
    for k in range(steps):
        sim.advance(2.0 + 0.5 * math.sin(0.01 * k), 0.3)
        out.append(sim.state)
    return np.array(out)


def test_runs_are_deterministic_for_a_fixed_seed():
    a, b = _run(2, seed=11), _run(2, seed=11)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _run(2, seed=12))


def test_case1_is_zero():
    d = make_disturbance(1)
    assert np.all(d.phi_array(np.linspace(0, 120, 1001)) == 0.0)


def test_case2_random_steps_follow_their_definition():
    d = make_disturbance(2, seed=5, duration_s=120.0, dt_s=1e-3)
    steps = d.steps
    assert len(steps) >= 5
    assert steps[0][0] >= STEP_FIRST_AFTER_S
    for i, (start, end, amplitude) in enumerate(steps):
        assert STEP_DURATION_RANGE_S[0] - 1e-3 <= end - start <= STEP_DURATION_RANGE_S[1] + 1e-3
        assert STEP_AMPLITUDE_RANGE_RAD[0] <= abs(amplitude) <= STEP_AMPLITUDE_RANGE_RAD[1]
        assert abs(start / 1e-3 - round(start / 1e-3)) < 1e-6  # on the integration grid
        assert d.phi_rad(start) == amplitude and d.phi_rad(0.5 * (start + end)) == amplitude
        assert d.phi_rad(end) == 0.0
        if i:
            assert STEP_GAP_RANGE_S[0] - 1e-3 <= start - steps[i - 1][1] <= STEP_GAP_RANGE_S[1] + 1e-3
    assert {math.copysign(1, s[2]) for s in steps} == {1.0, -1.0}
    assert make_disturbance(2, seed=5, duration_s=120.0).steps == steps
    assert make_disturbance(2, seed=6, duration_s=120.0).steps != steps


def test_case3_is_the_documented_sinusoid():
    d = make_disturbance(3)
    t = np.linspace(0, 10, 777)
    expected = SINUSOID_AMPLITUDE_RAD * np.sin(2 * np.pi * SINUSOID_FREQUENCY_HZ * t)
    assert np.allclose(d.phi_array(t), expected, atol=1e-15)


def test_bad_disturbance_case_is_named():
    with pytest.raises(ValueError, match="case must be 1, 2 or 3"):
        make_disturbance(4)


def test_saturation_is_applied_and_reported():
    sim = PlantSimulator(P, PlantConfig(saturation=Saturation(-5, 5, -3, 3)))
    applied = sim.advance(50.0, -50.0)
    assert applied == (5.0, -3.0)
    m = sim.measurement()
    assert (m.u_theta_pwm, m.u_psi_pwm) == (5.0, -3.0)
    assert m.tau_theta_nominal_nm == pytest.approx(P.k_pp * 5.0 + P.k_py * -3.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_command_is_rejected_without_integrating(bad):
    sim = PlantSimulator(P, PlantConfig())
    sim.advance(1.0, 0.0)
    state, step = sim.state, sim.step
    with pytest.raises(NonFiniteSignal):
        sim.advance(bad, 0.0)
    assert sim.state == state and sim.step == step


def test_measurement_never_leaks_the_disturbance():
    # With φ ≠ 0 the measurement carries nominal torques K(0)U; the truth carries K(φ)U and φ.
    sim = PlantSimulator(P, PlantConfig(), make_disturbance(3))
    for _ in range(50):
        sim.advance(3.0, 1.0)
    m, t = sim.measurement(), sim.truth()
    assert t.phi_rad != 0.0
    assert m.tau_psi_nominal_nm == pytest.approx(P.k_yp * 3.0 + P.k_yy * 1.0)
    assert t.tau_psi_nm != pytest.approx(m.tau_psi_nominal_nm)
    assert not hasattr(m, "phi_rad")


@pytest.mark.parametrize("ts_s", [0.01, 0.001])
def test_command_is_held_over_the_control_period(ts_s):
    # One advance integrates ts/dt RK4 steps with the same input: equal to doing them one at a time.
    sim = PlantSimulator(P, PlantConfig(ts_s=ts_s))
    x = (*sim.state, 0.0, 0.0)
    sim.advance(2.5, -0.4)
    for i in range(int(round(ts_s / 1e-3))):
        x = integrate_period(
            i * 1e-3,
            *x,
            1e-3,
            1,
            2.5,
            -0.4,
            P.constants,
            P.b_theta_nms_rad,
            P.b_psi_nms_rad,
            0.0,
            0.0,
            *make_disturbance(1).kernel_args(),
        )
    assert sim.state == x[:4]


def test_ts_must_be_a_multiple_of_dt():
    with pytest.raises(ValueError, match="whole multiple"):
        PlantConfig(ts_s=0.0105, dt_s=0.001)


def test_a_case_2_period_without_an_edge_has_one_phi_at_every_stage_time():
    """The kernel samples φ once in a period that :func:`steps_constant_over` finds free of edges: there every
    RK4 stage time must give the same φ as its start, including periods that end or begin just at an edge."""
    from heli_plant.core.kernels import phi_at, steps_constant_over

    dist = make_disturbance(2, seed=7, duration_s=120.0, dt_s=0.001)
    args = dist.kernel_args()
    starts, ends = args[3], args[4]
    edges = np.concatenate([starts, ends])
    t0s = np.concatenate([np.arange(0.0, 120.0, 0.01), *(np.round(edges / 0.01) * 0.01 + d for d in (-0.01, 0.0))])
    checked = 0
    for t0 in t0s:
        if not steps_constant_over(starts, ends, t0, t0 + 10 * 0.001):
            assert np.any(np.abs(edges - t0) < 0.0101), t0
            continue
        first = phi_at(*args, t0)
        for i in range(10):
            t = t0 + i * 0.001
            assert phi_at(*args, t) == phi_at(*args, t + 0.0005) == phi_at(*args, t + 0.001) == first, t0
        checked += 1
    assert checked > 10_000
