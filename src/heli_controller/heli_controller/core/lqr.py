"""Baseline ``lqr``: discrete LQR with integral action on the nominal model linearised about the reference
operating point, gain-scheduled on θ*, fed by an estimator.

Model and linearisation: the nominal model of eq. (6) (φ = 0, nominal friction B̄), the one definition the
engines run (:func:`heli_common.model.accel`), driven by the nominal torques K(0)·U. State x = (θ, ψ, θ̇, ψ̇),
linearised by central differences
about the operating point (θ₀, ψ, 0, 0) with its equilibrium input U₀(θ₀) = K(0)⁻¹ (m g L cos θ₀, 0);
discretised for a zero-order hold at Ts (``control.c2d``); augmented with the integrals
I_{k+1} = I_k + Ts e_k of both angle errors. Gains K(θ₀) = ``control.dlqr`` of (Q, R) with
Q = diag(q_θ, q_ψ, q_θ̇, q_ψ̇, q_Iθ, q_Iψ), R = diag(r, r).

Gain schedule: K is computed on a grid of θ₀ over [−1.4, 1.4] rad (29 points) once, and each entry
interpolated linearly at θ₀ = θ*(t_k). Law (:func:`lqr_law`, one definition over a run axis):

    U = sat(U₀(θ*) − K(θ*) (e_θ, e_ψ, ê̇_θ, ê̇_ψ, I_θ, I_ψ)),

with conditional integration (an integrator is frozen while its input is saturated and its update pushes
further into the limit). Defaults tuned on validation seeds (docs/decisions.md#baseline-controllers).
"""

from __future__ import annotations

import bisect
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from heli_common import model
from heli_common.params import HeliParams, PwmLimits, nominal_torques_nm
from heli_common.paramspec import ParamSpec
from heli_common.signals import Measurement
from heli_controller.core.contract import ControllerSetup
from heli_controller.core.error_feedback import ErrorFeedbackController, ErrorState
from heli_controller.core.feedforward import solve_nominal_inputs
from heli_controller.core.kernels import error_integrals_next
from heli_controller.core.reference import ReferencePoint

NAME = "lqr"
SCHEDULE_THETA_RAD = tuple(np.linspace(-1.4, 1.4, 29))
N_STATES = 6  # e_θ, e_ψ, ė_θ, ė_ψ, I_θ, I_ψ
JACOBIAN_STEP = 1e-6
# From a 14-setting grid on validation seeds (docs/decisions.md#baseline-controllers); heli-sil tune tunes them now.
DEFAULT_Q_THETA = 1e7
DEFAULT_Q_PSI = 1e7

LQR_OPTIONS = (
    ParamSpec("q_theta", DEFAULT_Q_THETA, "state weight of the pitch error [1/rad^2]", 1e-6, 1e9),
    ParamSpec("q_psi", DEFAULT_Q_PSI, "state weight of the yaw error [1/rad^2]", 1e-6, 1e9),
    ParamSpec("q_theta_dot", 1.0, "state weight of the pitch-rate error [s^2/rad^2]", 0.0, 1e9),
    ParamSpec("q_psi_dot", 1.0, "state weight of the yaw-rate error [s^2/rad^2]", 0.0, 1e9),
    ParamSpec("q_int_ratio", 1.0, "weight of each error integral / the weight of that error [1/s^2]", 0.0, 1e6),
    ParamSpec("r", 1.0, "input weight of each PWM [1/%PWM^2]", 1e-9, 1e9),
    ParamSpec("anti_windup", True, "conditional integration when the PWM saturates"),
)


def nominal_acceleration(params: HeliParams, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(θ̈, ψ̈) of the nominal model (φ = 0, B̄) at state x = (θ, ψ, θ̇, ψ̇) and input u: eq. (6) as the
    engines run it (:func:`heli_common.model.accel`) with the nominal torques K(0)·U."""
    theta, _psi, theta_dot, psi_dot = (float(v) for v in x)
    tau_theta, tau_psi = nominal_torques_nm(float(u[0]), float(u[1]), params)
    return np.array(
        model.accel(
            params.constants,
            params.b_theta_nms_rad,
            params.b_psi_nms_rad,
            tau_theta,
            tau_psi,
            theta,
            theta_dot,
            psi_dot,
        )
    )


def equilibrium_input(params: HeliParams, theta0_rad: Any) -> tuple[Any, Any]:
    """U₀ = K(0)⁻¹ (m g L cos θ₀, 0): the input that holds θ₀ at rest."""
    cos_theta0 = np.atleast_1d(np.cos(np.asarray(theta0_rad, dtype=float)))
    gravity: Any = model.gravity_torque_batch(params.constants, cos_theta0)
    if np.ndim(theta0_rad) == 0:
        gravity = float(gravity[0])
    return solve_nominal_inputs(params, gravity, 0.0 * gravity)


def linearise(params: HeliParams, theta0_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of the nominal model about (θ₀, 0, 0, 0), U₀(θ₀), by central differences."""
    x0 = np.array([theta0_rad, 0.0, 0.0, 0.0])
    u0 = np.array(equilibrium_input(params, theta0_rad), dtype=float)
    a = np.zeros((4, 4))
    b = np.zeros((4, 2))
    a[0, 2] = a[1, 3] = 1.0
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = JACOBIAN_STEP
        a[2:, j] = (nominal_acceleration(params, x0 + dx, u0) - nominal_acceleration(params, x0 - dx, u0)) / (
            2 * JACOBIAN_STEP
        )
    for j in range(2):
        du = np.zeros(2)
        du[j] = JACOBIAN_STEP
        b[2:, j] = (nominal_acceleration(params, x0, u0 + du) - nominal_acceleration(params, x0, u0 - du)) / (
            2 * JACOBIAN_STEP
        )
    return a, b


def lqr_gain(params: HeliParams, ts_s: float, theta0_rad: float, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The (2, 6) gain of the ZOH-discretised, integral-augmented linearisation at θ₀ (``control.dlqr``)."""
    import control  # type: ignore[import-untyped]

    a, b = linearise(params, theta0_rad)
    sys_d = control.c2d(control.ss(a, b, np.eye(4), np.zeros((4, 2))), ts_s, method="zoh")
    ad, bd = np.asarray(sys_d.A), np.asarray(sys_d.B)
    a_aug = np.zeros((N_STATES, N_STATES))
    a_aug[:4, :4] = ad
    a_aug[4, 0] = a_aug[5, 1] = ts_s
    a_aug[4, 4] = a_aug[5, 5] = 1.0
    b_aug = np.zeros((N_STATES, 2))
    b_aug[:4] = bd
    k, _s, _e = control.dlqr(a_aug, b_aug, q, r)
    return np.asarray(k)


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """K(θ₀) on a θ₀ grid; :meth:`at` interpolates every entry (θ₀ a float or an (N,) array)."""

    theta_rad: np.ndarray  # (G,)
    gains: np.ndarray  # (G, 2, 6)

    @functools.cached_property
    def _grid_list(self) -> list[float]:
        return [float(v) for v in self.theta_rad]

    def at(self, theta0_rad: Any) -> np.ndarray:
        """(2, 6) gains for a float θ₀, (2, 6, N) for an (N,) array: linear interpolation between the two grid
        points around θ₀ (the end values outside the grid), as ``np.interp`` of every entry."""
        grid = self.theta_rad
        if isinstance(theta0_rad, float):  # the scalar loop: the same interpolation without array overheads
            g = self._grid_list
            x = min(max(theta0_rad, g[0]), g[-1])
            j = min(max(bisect.bisect_right(g, x) - 1, 0), len(g) - 2)
            frac = (x - g[j]) / (g[j + 1] - g[j])
            return self.gains[j] + frac * (self.gains[j + 1] - self.gains[j])
        t = np.clip(theta0_rad, grid[0], grid[-1])
        i = np.clip(np.searchsorted(grid, t, side="right") - 1, 0, len(grid) - 2)
        w = (t - grid[i]) / (grid[i + 1] - grid[i])
        if np.ndim(t) == 0:
            return self.gains[i] + w * (self.gains[i + 1] - self.gains[i])
        lo, hi = np.moveaxis(self.gains[i], 0, -1), np.moveaxis(self.gains[i + 1], 0, -1)
        return lo + w * (hi - lo)


def gain_schedule(params: HeliParams, ts_s: float, options: dict[str, Any]) -> GainSchedule:
    """The schedule of the weights in ``options`` (computed once per parameters, Ts and weights)."""
    weights = tuple(float(options[k]) for k in ("q_theta", "q_psi", "q_theta_dot", "q_psi_dot", "q_int_ratio", "r"))
    return _gain_schedule(params, ts_s, weights)


@functools.lru_cache(maxsize=64)
def _gain_schedule(params: HeliParams, ts_s: float, weights: tuple[float, ...]) -> GainSchedule:
    options = dict(zip(("q_theta", "q_psi", "q_theta_dot", "q_psi_dot", "q_int_ratio", "r"), weights, strict=True))
    ratio = options["q_int_ratio"]
    q = np.diag(
        [
            options["q_theta"],
            options["q_psi"],
            options["q_theta_dot"],
            options["q_psi_dot"],
            ratio * options["q_theta"],
            ratio * options["q_psi"],
        ]
    )
    r = np.diag([options["r"], options["r"]])
    grid = np.asarray(SCHEDULE_THETA_RAD)
    return GainSchedule(grid, np.stack([lqr_gain(params, ts_s, float(t), q, r) for t in grid]))


@njit(cache=True)
def state_feedback(k: np.ndarray, x0: Any, x1: Any, x2: Any, x3: Any, x4: Any, x5: Any) -> Any:
    """Σ_j K_j x_j of one row ``k`` of K(θ*) (entries floats or (N,) rows), summed from 0 in the order
    j = 0 … 5 as Python's ``sum`` does; compiled, so that on (N,) arrays it is one fused loop (the same
    products and sums per run, not twelve array operations)."""
    return 0.0 + k[0] * x0 + k[1] * x1 + k[2] * x2 + k[3] * x3 + k[4] * x4 + k[5] * x5


def lqr_law(
    params: HeliParams,
    limits: PwmLimits,
    ts_s: float,
    gains: np.ndarray,
    theta_ref_rad: Any,
    x: tuple[Any, Any, Any, Any, Any, Any],
    anti_windup: bool,
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """(U_θ, U_ψ, U_θ unsat, U_ψ unsat, I_θ next, I_ψ next); ``gains`` (2, 6[, N]) = K(θ*), x = (e_θ, e_ψ,
    ê̇_θ, ê̇_ψ, I_θ, I_ψ), each a float or an (N,) array."""
    u0_theta, u0_psi = equilibrium_input(params, theta_ref_rad)
    fb_theta = state_feedback(gains[0], *x)
    fb_psi = state_feedback(gains[1], *x)
    u_theta_unsat = u0_theta - fb_theta
    u_psi_unsat = u0_psi - fb_psi
    u_theta, u_psi = limits.apply(u_theta_unsat, u_psi_unsat)
    e_theta, e_psi, i_theta, i_psi = x[0], x[1], x[4], x[5]
    k_int = (gains[0, 4], gains[1, 5])  # the gains of the integrals on U
    i_theta_next, i_psi_next = error_integrals_next(
        limits, ts_s, (e_theta, e_psi), (i_theta, i_psi), (u_theta_unsat, u_psi_unsat), k_int, anti_windup
    )
    return u_theta, u_psi, u_theta_unsat, u_psi_unsat, i_theta_next, i_psi_next


class LqrController(ErrorFeedbackController):
    """The scalar (N = 1) LQR of the contract: :func:`lqr_law` of the shared error-state step, the gains
    K(θ*) of the schedule."""

    name = NAME

    def __init__(self, setup: ControllerSetup, **options: Any) -> None:
        self.anti_windup = bool(options["anti_windup"])
        self.schedule = gain_schedule(setup.params, setup.ts_s, options)
        super().__init__(setup)

    def law(self, measurement: Measurement, ref_theta: ReferencePoint, x: ErrorState) -> tuple[Any, ...]:
        s = self.setup
        gains = self.schedule.at(ref_theta.pos_rad)
        return lqr_law(s.params, s.pwm_limits, s.ts_s, gains, ref_theta.pos_rad, x, self.anti_windup)


def make_lqr(setup: ControllerSetup, **options: Any) -> LqrController:
    return LqrController(setup, **options)
