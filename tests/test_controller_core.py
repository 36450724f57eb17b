"""Controller core: feedforward (25) solve, exact linearisation, estimate faults, config parsing,
anti-windup, and the in-process closed loop (case 1 with the truth oracle; both schemes with disturbance)."""

import math

import numpy as np
import pytest

from heli_common import topics
from heli_common.params import DEFAULT_PWM_LIMIT, HeliParams, nominal_torques_nm
from heli_common.signals import Estimate, Measurement
from heli_controller.core.controller import (
    SCHEME_FEEDFORWARD_ESTIMATES,
    SCHEME_INTEGRAL_RECONSTRUCTOR,
    Controller,
    ControllerConfig,
    EstimateFault,
    PwmLimits,
    StepSequenceError,
)
from heli_controller.core.feedforward import model_torques_nm, solve_nominal_inputs
from heli_controller.core.gpi import THETA_GAINS_TABLE1
from heli_estimator.core.registry import make_estimator
from heli_plant.core import PlantConfig, PlantSimulator, heli_rhs, make_disturbance
from heli_sim.closed_loop import run_closed_loop

TS_S = 0.01
TRACKING_WINDOW_S = 45.0
RUN_S = 120.0


def _measurement(step=0, theta=0.3, psi=-0.1, u=(0.0, 0.0)):
    return Measurement(step, step * TS_S, theta, psi, u[0], u[1], 0.0, 0.0)


NOMINAL = HeliParams()  # frozen, safe to share


def _estimate(step=0, theta_dot=0.2, psi_dot=-0.15, p=NOMINAL):
    return Estimate(
        step, step * TS_S, p.b_theta_nms_rad * theta_dot, p.b_psi_nms_rad * psi_dot, theta_dot, psi_dot, "test", True
    )


def _loop(scheme, estimator_name, case, duration_s, params=NOMINAL):
    plant = PlantSimulator(params, PlantConfig(ts_s=TS_S), make_disturbance(case, seed=0, duration_s=duration_s))
    estimator = make_estimator(estimator_name, ts_s=TS_S, params=params)
    controller = Controller(ControllerConfig(scheme=scheme, ts_s=TS_S), params)
    return run_closed_loop(plant, estimator, controller, int(round(duration_s / TS_S)))


def test_controller_limit_matches_plant_default():
    assert ControllerConfig().pwm_limits == PlantConfig().saturation


def test_solve_nominal_inputs_inverts_k0():
    p = HeliParams()
    u_theta, u_psi = solve_nominal_inputs(p, 1.3, -0.4)
    assert nominal_torques_nm(u_theta, u_psi, p) == pytest.approx((1.3, -0.4))


def test_feedforward_estimates_is_exact_linearisation_with_true_velocities():
    """With the true velocities and friction, eq. (6) at φ = 0 under Command(k) gives θ̈ = V_θ, ψ̈ = V_ψ."""
    p = HeliParams()
    ctrl = Controller(ControllerConfig(scheme=SCHEME_FEEDFORWARD_ESTIMATES, ts_s=TS_S), p)
    m, est = _measurement(), _estimate()
    cmd, _ = ctrl.step(m, est)
    x = (m.theta_rad, m.psi_rad, est.theta_dot_rad_s, est.psi_dot_rad_s)
    _, _, theta_ddot, psi_ddot = heli_rhs(0.0, x, (cmd.u_theta_pwm, cmd.u_psi_pwm), p, 0.0)
    assert theta_ddot == pytest.approx(cmd.v_theta_rad_s2, abs=1e-10)
    assert psi_ddot == pytest.approx(cmd.v_psi_rad_s2, abs=1e-10)


def test_integral_reconstructor_feedforward_has_no_velocity_terms():
    p = HeliParams()
    ctrl = Controller(ControllerConfig(scheme=SCHEME_INTEGRAL_RECONSTRUCTOR, ts_s=TS_S), p)
    m = _measurement()
    cmd, _ = ctrl.step(m, None)  # estimate unused in this scheme
    expected = solve_nominal_inputs(p, *model_torques_nm(p, m.theta_rad, cmd.v_theta_rad_s2, cmd.v_psi_rad_s2))
    assert (cmd.u_theta_pwm, cmd.u_psi_pwm) == pytest.approx(expected)
    # ê̇ used the reconstructed velocity, which is the constant of integration (0) at the first step.
    assert ctrl.velocity_used_rad_s == (0.0, 0.0)


def test_tracking_record_and_first_gpi_output():
    ctrl = Controller(ControllerConfig(ts_s=TS_S), HeliParams())
    m = _measurement(theta=0.92, psi=0.0)
    cmd, trk = ctrl.step(m, _estimate(theta_dot=0.0, psi_dot=0.0))
    assert (trk.theta_ref_rad, trk.psi_ref_rad) == (-0.7, -0.3)
    assert trk.e_theta_rad == pytest.approx(0.92 + 0.7)
    assert trk.e_psi_rad == pytest.approx(0.3)
    assert cmd.v_theta_rad_s2 == pytest.approx(-THETA_GAINS_TABLE1.k2 * 1.62)
    assert cmd.step == m.step and trk.step == m.step


@pytest.mark.parametrize("bad", [None, "other_step", "nan"])
def test_bad_estimate_raises(bad):
    ctrl = Controller(ControllerConfig(ts_s=TS_S), HeliParams())
    estimate = {None: None, "other_step": _estimate(step=1), "nan": _estimate(theta_dot=math.nan)}[bad]
    with pytest.raises(EstimateFault):
        ctrl.step(_measurement(step=0), estimate)


def test_non_consecutive_steps_raise():
    ctrl = Controller(ControllerConfig(ts_s=TS_S), HeliParams())
    ctrl.step(_measurement(step=5), _estimate(step=5))
    with pytest.raises(StepSequenceError):
        ctrl.step(_measurement(step=7), _estimate(step=7))
    ctrl.reset()
    ctrl.step(_measurement(step=7), _estimate(step=7))


def test_from_mapping_nested_dotted_and_errors():
    cfg = ControllerConfig.from_mapping(
        {
            "scheme": "integral_reconstructor",
            "ts_s": 0.001,
            "theta_gains": {"k3": 10},
            "reference.psi.t_start_s": 70.0,
            "pwm_limits.u_theta_max_pwm": 50,
        },
        "scenario.controller",
    )
    assert cfg.scheme == "integral_reconstructor" and cfg.ts_s == 0.001
    assert cfg.theta_gains.k3 == 10.0 and cfg.theta_gains.k2 == THETA_GAINS_TABLE1.k2
    assert cfg.reference.psi.t_start_s == 70.0 and cfg.reference.psi.t_end_s == 105.0
    assert cfg.pwm_limits.u_theta_max_pwm == 50.0
    with pytest.raises(ValueError, match=r"scenario\.controller.*'gain'"):
        ControllerConfig.from_mapping({"gain": 1.0}, "scenario.controller")
    with pytest.raises(ValueError, match=r"theta_gains.*'k5'"):
        ControllerConfig.from_mapping({"theta_gains.k5": 1.0})
    with pytest.raises(ValueError, match="anti_windup"):
        ControllerConfig.from_mapping({"anti_windup": "yes"})
    with pytest.raises(ValueError, match="scheme"):
        ControllerConfig.from_mapping({"scheme": "pid"})
    with pytest.raises(ValueError, match="t_end_s"):
        ControllerConfig.from_mapping({"reference": {"theta": {"t_end_s": 10.0}}})


def _tight_limit_run(anti_windup: bool, n_steps: int = 300):
    p = HeliParams()
    limits = PwmLimits(u_theta_min_pwm=-3.0, u_theta_max_pwm=3.0)
    plant = PlantSimulator(p, PlantConfig(ts_s=TS_S))
    ctrl = Controller(ControllerConfig(ts_s=TS_S, pwm_limits=limits, anti_windup=anti_windup), p)
    out = run_closed_loop(plant, make_estimator("truth", ts_s=TS_S, params=p), ctrl, n_steps)
    return out, ctrl


def test_saturation_and_anti_windup():
    """With ±3 %PWM on U_θ the initial pull-down saturates. The command is clipped (unsat reported), and
    clamping keeps the pitch integrators far smaller than without it."""
    out, ctrl_aw = _tight_limit_run(anti_windup=True)
    cmd = out.command
    assert np.all(np.abs(cmd["u_theta_pwm"]) <= 3.0)
    assert np.any(cmd["u_theta_unsat_pwm"] < -3.0)
    _, ctrl_free = _tight_limit_run(anti_windup=False)
    assert abs(ctrl_aw.theta_gpi.integral_rad_s) < 0.5 * abs(ctrl_free.theta_gpi.integral_rad_s)


def test_closed_loop_records_shape():
    out = _loop(SCHEME_FEEDFORWARD_ESTIMATES, "truth", 1, 0.05)
    assert set(out.tables()) == {
        topics.MEASUREMENT,
        topics.PLANT_TRUTH,
        topics.ESTIMATE,
        topics.COMMAND,
        topics.TRACKING,
    }
    assert list(out.measurement["step"]) == [0, 1, 2, 3, 4]
    assert np.array_equal(out.command["step"], out.tracking["step"])
    # Measurement(k + 1) carries the saturated Command(k).
    assert np.array_equal(out.measurement["u_theta_pwm"][1:], out.command["u_theta_pwm"][:-1])


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_closed_loop_case1_truth_tracks_exactly():
    """Case 1, truth oracle, 120 s. The initial error (1.62 rad) decays with the slowest root of (33),
    −0.56 s⁻¹, so by 45 s it is down by e^(−25) ≈ 1e−11. What remains is the zero-order-hold error of a
    linearisation computed at t_k and held over Ts (gravity and inertia change within the period while
    the reference moves at ≤ 0.08 rad/s): O(Ts) torque mismatches of ~1e−3 N·m, filtered by the GPI's
    integral actions, measured ~1e−5 rad. Bound: 1e−4 rad from 45 s on. Also: the whole-run IE tends to
    0 (the integrator state I1 = ∫e of a linear Hurwitz loop goes to 0), and the PWM stays far inside ±100 %."""
    out = _loop(SCHEME_FEEDFORWARD_ESTIMATES, "truth", 1, RUN_S)
    trk = out.tracking
    window = trk["t_s"] >= TRACKING_WINDOW_S
    assert np.max(np.abs(trk["e_theta_rad"][window])) < 1e-4
    assert np.max(np.abs(trk["e_psi_rad"][window])) < 1e-4
    assert abs(np.sum(trk["e_theta_rad"]) * TS_S) < 1e-3
    cmd = out.command
    assert np.all(cmd["u_theta_pwm"] == cmd["u_theta_unsat_pwm"])
    assert np.max(np.abs(cmd["u_theta_pwm"])) < 0.5 * DEFAULT_PWM_LIMIT


def test_reconstructor_scheme_velocities_exact_without_friction():
    """Faithfulness of the comparison scheme: with B = 0 the reconstructor drops nothing, so the velocities
    the integral_reconstructor scheme feeds to ê̇ equal the plant's (≤ 1e−3 rad/s; measured 2.5e−4 rad/s,
    the quadrature error while θ̇ reaches 5 rad/s in the initial transient). (The tracking errors of the
    two schemes still differ because this scheme's feedforward omits the Coriolis/centripetal terms.)"""
    p = HeliParams(b_theta_nms_rad=0.0, b_psi_nms_rad=0.0)
    plant = PlantSimulator(p, PlantConfig(ts_s=TS_S))
    ctrl = Controller(ControllerConfig(scheme=SCHEME_INTEGRAL_RECONSTRUCTOR, ts_s=TS_S), p)
    worst = 0.0
    for _ in range(1000):
        m, tr = plant.measurement(), plant.truth()
        cmd, _ = ctrl.step(m, None)
        used = ctrl.velocity_used_rad_s
        worst = max(worst, abs(used[0] - tr.theta_dot_rad_s), abs(used[1] - tr.psi_dot_rad_s))
        plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)
    assert worst < 1e-3


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_case3_estimates_scheme_beats_reconstructor_scheme():
    """Case 3 (φ = 0.3 sin(πt)), 60 s: the truth-fed feedforward_estimates scheme has lower IAE than the
    integral_reconstructor scheme on the tracking window [45, 60) s (observed ~10× lower for θ)."""
    duration_s = 60.0
    ff = _loop(SCHEME_FEEDFORWARD_ESTIMATES, "truth", 3, duration_s)
    ir = _loop(SCHEME_INTEGRAL_RECONSTRUCTOR, "reconstructor", 3, duration_s)
    window = ff.tracking["t_s"] >= TRACKING_WINDOW_S
    for axis in ("theta", "psi"):
        iae_ff = np.sum(np.abs(ff.tracking[f"e_{axis}_rad"][window])) * TS_S
        iae_ir = np.sum(np.abs(ir.tracking[f"e_{axis}_rad"][window])) * TS_S
        assert iae_ff < iae_ir
