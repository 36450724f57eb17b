"""Eq. (6) of Sánchez-Meza et al. (2022) as an ODE right-hand side f(t, x, u, params), for analysis and tests.

State x = [θ, ψ, θ̇, ψ̇] (rad, rad, rad/s, rad/s); input u = [U_θ, U_ψ] (%PWM); φ (rad) is the tail-rotor
incidence angle, an exogenous disturbance, passed as ``phi_rad`` because it is not a control input (the style of
python-control's ``nlsys``). This is a view of the one definition every engine integrates,
:func:`heli_common.model.accel` with :func:`heli_common.model.torques` (RK4: :mod:`heli_plant.core.kernels`).
"""

from __future__ import annotations

from collections.abc import Sequence

from heli_common import model
from heli_common.params import HeliParams

State = tuple[float, float, float, float]


def heli_rhs(t: float, x: Sequence[float], u: Sequence[float], params: HeliParams, phi_rad: float = 0.0) -> State:
    """dx/dt of eq. (6), solved for θ̈ and ψ̈ (:func:`heli_common.model.accel`)."""
    del t  # autonomous given φ
    theta, _psi, theta_dot, psi_dot = x
    c = params.constants
    tau_theta, tau_psi = model.torques(c, float(u[0]), float(u[1]), float(phi_rad))
    theta_ddot, psi_ddot = model.accel(
        c,
        params.b_theta_nms_rad,
        params.b_psi_nms_rad,
        tau_theta,
        tau_psi,
        float(theta),
        float(theta_dot),
        float(psi_dot),
    )
    return (float(theta_dot), float(psi_dot), theta_ddot, psi_ddot)
