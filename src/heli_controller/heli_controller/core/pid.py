"""Baseline ``pid``: per-axis PID with gravity-compensation feedforward and conditional-integration
anti-windup, the derivative taken from the estimate (so it runs with any estimator).

Control law, one definition over a run axis (:func:`pid_law`: every argument a float or an array of shape
(N,); the scalar controller is N = 1, the batched engine calls it for N runs):

    τ_θ = m g L cos θ − (Kp_θ e_θ + Ki_θ I_θ + Kd_θ ê̇_θ),      τ_ψ = −(Kp_ψ e_ψ + Ki_ψ I_ψ + Kd_ψ ê̇_ψ),
    U = sat(K(0)⁻¹ τ),     e = γ − γ*,  ê̇ = γ̇̂ − γ̇*  (γ̇̂ from Estimate(k)),
    I_{k+1} = I_k + Ts e_k  unless U_γ is saturated and the update pushes U_γ further into the limit
    (conditional integration, judged with ∂U_γ/∂τ_γ of K(0)⁻¹, the cross-coupling ignored).

Gains are torques per radian, set from one closed-loop bandwidth ω per axis: on the nominal axis
J γ̈ + B̄ γ̇ = τ − (gravity, compensated) the PID gives J s³ + (B̄ + Kd) s² + Kp s + Ki; placing all three
poles at −ω gives Kd = 3 J ω − B̄, Kp = 3 J ω², Ki = J ω³ (:func:`pid_gains_from_bandwidth`, J the axis
inertia at θ = 0). The defaults of ω come from a 14-setting grid (docs/decisions.md#baseline-controllers);
``heli-sil tune sweeps/tune_pid_kalman.yaml`` tunes them now (docs/decisions.md#controller-tuning).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from heli_common.params import HeliParams, PwmLimits
from heli_common.paramspec import ParamSpec
from heli_common.signals import Measurement
from heli_controller.core.contract import ControllerSetup
from heli_controller.core.controller import EstimateFault
from heli_controller.core.error_feedback import ErrorFeedbackController, ErrorState
from heli_controller.core.feedforward import solve_nominal_inputs
from heli_controller.core.kernels import error_integrals_next
from heli_controller.core.reference import ReferencePoint

NAME = "pid"
# From a 14-setting grid on validation seeds (docs/decisions.md#baseline-controllers); heli-sil tune tunes them now.
DEFAULT_OMEGA_THETA_RAD_S = 12.0
DEFAULT_OMEGA_PSI_RAD_S = 12.0

PID_OPTIONS = (
    ParamSpec(
        "omega_theta_rad_s",
        DEFAULT_OMEGA_THETA_RAD_S,
        "pitch closed-loop bandwidth: triple pole at -omega [rad/s]",
        0.05,
        100.0,
    ),
    ParamSpec(
        "omega_psi_rad_s",
        DEFAULT_OMEGA_PSI_RAD_S,
        "yaw closed-loop bandwidth: triple pole at -omega [rad/s]",
        0.05,
        100.0,
    ),
    ParamSpec("anti_windup", True, "conditional integration when the PWM saturates"),
)


@dataclass(frozen=True)
class PidAxisGains:
    kp: float  # N·m/rad
    ki: float  # N·m/(rad·s)
    kd: float  # N·m·s/rad


def pid_gains_from_bandwidth(inertia_kgm2: float, friction_nms_rad: float, omega_rad_s: float) -> PidAxisGains:
    """Gains that put the three poles of J s³ + (B̄ + Kd) s² + Kp s + Ki at −ω."""
    w = omega_rad_s
    return PidAxisGains(
        kp=3.0 * inertia_kgm2 * w * w, ki=inertia_kgm2 * w**3, kd=max(3.0 * inertia_kgm2 * w - friction_nms_rad, 0.0)
    )


def pid_law(
    params: HeliParams,
    limits: PwmLimits,
    ts_s: float,
    gravity_nm: Any,
    e_theta: Any,
    e_psi: Any,
    e_dot_theta: Any,
    e_dot_psi: Any,
    i_theta: Any,
    i_psi: Any,
    g_theta: PidAxisGains,
    g_psi: PidAxisGains,
    anti_windup: bool,
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """(U_θ, U_ψ, U_θ unsat, U_ψ unsat, I_θ next, I_ψ next) of the module docstring's law; floats or (N,)
    arrays. ``gravity_nm`` = m g L cos θ of the measured pitch (the caller's model function)."""
    tau_theta = gravity_nm - (g_theta.kp * e_theta + g_theta.ki * i_theta + g_theta.kd * e_dot_theta)
    tau_psi = -(g_psi.kp * e_psi + g_psi.ki * i_psi + g_psi.kd * e_dot_psi)
    u_theta_unsat, u_psi_unsat = solve_nominal_inputs(params, tau_theta, tau_psi)
    u_theta, u_psi = limits.apply(u_theta_unsat, u_psi_unsat)
    # an integrator moves U by −∂U_γ/∂τ_γ·Ki·I (∂U_γ/∂τ_γ of K(0)⁻¹, the cross-coupling ignored)
    dudtau_theta = solve_nominal_inputs(params, 1.0, 0.0)[0]
    dudtau_psi = solve_nominal_inputs(params, 0.0, 1.0)[1]
    k_int = (dudtau_theta * g_theta.ki, dudtau_psi * g_psi.ki)
    i_theta_next, i_psi_next = error_integrals_next(
        limits, ts_s, (e_theta, e_psi), (i_theta, i_psi), (u_theta_unsat, u_psi_unsat), k_int, anti_windup
    )
    return u_theta, u_psi, u_theta_unsat, u_psi_unsat, i_theta_next, i_psi_next


def pid_axis_gains(params: HeliParams, omega_theta: float, omega_psi: float) -> tuple[PidAxisGains, PidAxisGains]:
    """Both axes' gains from their bandwidths (inertias at θ = 0, nominal friction)."""
    return (
        pid_gains_from_bandwidth(params.pitch_inertia_kgm2(), params.b_theta_nms_rad, omega_theta),
        pid_gains_from_bandwidth(params.yaw_inertia_kgm2(0.0), params.b_psi_nms_rad, omega_psi),
    )


class PidController(ErrorFeedbackController):
    """The scalar (N = 1) PID of the contract: :func:`pid_law` of the shared error-state step."""

    name = NAME

    def __init__(
        self, setup: ControllerSetup, omega_theta_rad_s: float, omega_psi_rad_s: float, anti_windup: bool
    ) -> None:
        self.anti_windup = anti_windup
        self.g_theta, self.g_psi = pid_axis_gains(setup.params, omega_theta_rad_s, omega_psi_rad_s)
        super().__init__(setup)

    def law(self, measurement: Measurement, ref_theta: ReferencePoint, x: ErrorState) -> tuple[Any, ...]:
        s = self.setup
        gravity_nm = s.params.gravity_torque_nm(measurement.theta_rad)
        return pid_law(s.params, s.pwm_limits, s.ts_s, gravity_nm, *x, self.g_theta, self.g_psi, self.anti_windup)


def make_pid(setup: ControllerSetup, **options: Any) -> PidController:
    return PidController(setup, **options)


__all__ = ["EstimateFault", "PidController", "make_pid", "pid_law", "PID_OPTIONS"]
