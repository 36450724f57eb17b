"""Feedforward (feedback-linearising) control, eq. (25) with φ = 0, solved as one 2×2 linear system.

Eq. (25) written as rows of eq. (6) with φ = 0 (nominal input matrix K(0) = [[k_pp, k_py], [k_yp, k_yy]],
:func:`heli_common.model.input_entries`):

    k_pp U_θ + k_py U_ψ = (J_p + m L²) V_θ + β̂_θ + m L² sθ cθ ψ̇̂² + m g L cθ
    k_yp U_θ + k_yy U_ψ = (J_y + m (cθ L)²) V_ψ + β̂_ψ − 2 m L² θ̇̂ sθ cθ ψ̇̂

The paper prints each row solved for "its" input with the other input moved to the right-hand side
(−k_py U_ψ in row θ, −k_yp U_θ in row ψ); solving both rows together is the same law. Following
docs/decisions.md#feedforward-eq-25, the printed term "β̂_θ θ̇̂" is the friction-torque estimate β̂_θ
(= B̂_θ θ̇̂), likewise β̂_ψ.

The right-hand side is split into

* :func:`model_torques_nm` — inertia·V + gravity (no velocities, no friction): all that the comparison scheme
  of Section V (integral reconstructor, the paper's [15]) keeps, and
* the friction estimates plus the Coriolis/centripetal terms in the estimated velocities: added by the
  paper's scheme only.

Both parts are :func:`heli_controller.core.kernels.feedforward_torques` (``velocity_terms`` on or off), the
one definition the controller runs.
"""

from __future__ import annotations

import math

from heli_common import model
from heli_common.model import CORIOLIS_FACTOR
from heli_common.params import HeliParams
from heli_controller.core.kernels import feedforward_torques

NOMINAL_PHI_RAD = 0.0  # the feedforward is designed for φ = 0 (Section III)
__all__ = ["CORIOLIS_FACTOR", "NOMINAL_PHI_RAD", "model_torques_nm", "solve_nominal_inputs"]


def model_torques_nm(
    params: HeliParams, theta_rad: float, v_theta_rad_s2: float, v_psi_rad_s2: float
) -> tuple[float, float]:
    """Velocity-free part of the right-hand side of (25): ((J_p + mL²) V_θ + m g L cθ, J_y(θ) V_ψ) [N·m]."""
    return feedforward_torques(
        params.constants,
        math.sin(theta_rad),
        math.cos(theta_rad),
        v_theta_rad_s2,
        v_psi_rad_s2,
        0.0,
        0.0,
        0.0,
        0.0,
        False,
    )


def solve_nominal_inputs(params: HeliParams, tau_theta_nm: float, tau_psi_nm: float) -> tuple[float, float]:
    """U = K(0)⁻¹ τ [%PWM] (Cramer's rule on the 2×2 nominal input matrix, :func:`heli_common.model.solve_nominal`)."""
    if model.nominal_determinant(params.constants) == 0.0:
        raise ZeroDivisionError("nominal input matrix K(0) is singular")
    return model.solve_nominal(params.constants, tau_theta_nm, tau_psi_nm)
