"""Eq. (6) of Sánchez-Meza et al. (2022), written once and compiled: every engine's only copy.

The plant (:mod:`heli_plant.core.kernels`, RK4), the controller's feedforward (25)
(:mod:`heli_controller.core.kernels`), the integral reconstructor (:mod:`heli_common.reconstructor`), the
Kalman filter's nominal model and :class:`heli_common.params.HeliParams`' derived quantities all call these
functions, in the scalar loop, the ROS nodes and the batched engine alike. They are numba ``njit`` functions
of plain floats and the constants vector of :func:`model_constants` (the friction is an argument: it is per
run in a batch, and the estimators and controller use the nominal B̄), so a compiled caller inlines them and
a Python caller pays one dispatch.

    θ̈ (J_p + m L²)     = k_pp U_θ + (k_yy sφ + k_py cφ) U_ψ − B_θ θ̇ − m L² sθ cθ ψ̇² − m g L cθ
    ψ̈ (J_y + m (L cθ)²) = k_yp U_θ + (k_yy cφ + k_py sφ) U_ψ − B_ψ ψ̇ + 2 m L² θ̇ sθ cθ ψ̇

(``NUMBA_DISABLE_JIT=1`` runs the same functions as Python; the single-source test uses that to perturb one
of them and watch every engine move, ``tests/test_single_source.py``.)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

# Layout of the constants vector (model_constants).
K_PP, K_YP, K_YY, K_PY, ML2, MGL, J_P, J_Y = range(8)
N_CONSTANTS = 8
CORIOLIS_FACTOR = 2.0  # 2 m L² θ̇ sθ cθ ψ̇ in row ψ of eq. (6)


def model_constants(p: Any) -> np.ndarray:
    """The constants of eq. (6) (all but the friction) of a :class:`~heli_common.params.HeliParams`, in the
    layout above: k_pp, k_yp, k_yy, k_py, m L², m g L, J_p + m L² (the pitch inertia), J_y."""
    ml2 = p.m_h_kg * p.l_cm_m * p.l_cm_m
    out = np.empty(N_CONSTANTS)
    out[K_PP], out[K_YP], out[K_YY], out[K_PY] = p.k_pp, p.k_yp, p.k_yy, p.k_py
    out[ML2] = ml2
    out[MGL] = p.m_h_kg * p.g_m_s2 * p.l_cm_m
    out[J_P] = p.j_eq_p_kgm2 + ml2
    out[J_Y] = p.j_eq_y_kgm2
    return out


@njit(cache=True)
def pitch_inertia(c: np.ndarray) -> float:
    """J_eq,p + m L² (coefficient of θ̈)."""
    return c[J_P]


@njit(cache=True)
def yaw_inertia(c: np.ndarray, cos_theta: float) -> float:
    """J_eq,y + m (L cos θ)² (coefficient of ψ̈)."""
    return c[J_Y] + c[ML2] * cos_theta * cos_theta


@njit(cache=True)
def gravity_torque(c: np.ndarray, cos_theta: float) -> float:
    """m g L cos θ."""
    return c[MGL] * cos_theta


@njit(cache=True)
def gravity_torque_batch(c: np.ndarray, cos_theta: np.ndarray) -> np.ndarray:
    """:func:`gravity_torque` for every run (``cos_theta`` of shape (N,))."""
    out = np.empty(cos_theta.shape[0])
    for i in range(cos_theta.shape[0]):
        out[i] = gravity_torque(c, cos_theta[i])
    return out


@njit(cache=True)
def centripetal_torque(c: np.ndarray, sin_cos_theta: float, psi_dot: float) -> float:
    """m L² sθ cθ ψ̇² (row θ, subtracted)."""
    return c[ML2] * sin_cos_theta * psi_dot * psi_dot


@njit(cache=True)
def coriolis_torque(c: np.ndarray, sin_cos_theta: float, theta_dot: float, psi_dot: float) -> float:
    """2 m L² θ̇ sθ cθ ψ̇ (row ψ, added)."""
    return CORIOLIS_FACTOR * c[ML2] * theta_dot * sin_cos_theta * psi_dot


@njit(cache=True)
def input_entries(c: np.ndarray, phi: float) -> tuple[float, float]:
    """The φ-dependent entries of the input matrix K(φ) = [[k_pp, B(φ)], [k_yp, D(φ)]]:
    B = k_yy sφ + k_py cφ, D = k_yy cφ + k_py sφ."""
    s_phi = math.sin(phi)
    c_phi = math.cos(phi)
    return c[K_YY] * s_phi + c[K_PY] * c_phi, c[K_YY] * c_phi + c[K_PY] * s_phi


@njit(cache=True)
def torques_from_entries(c: np.ndarray, b: float, d: float, u_theta: float, u_psi: float) -> tuple[float, float]:
    """τ = K(φ)·U [N·m] from the entries B(φ), D(φ) of :func:`input_entries`."""
    return c[K_PP] * u_theta + b * u_psi, c[K_YP] * u_theta + d * u_psi


@njit(cache=True)
def torques(c: np.ndarray, u_theta: float, u_psi: float, phi: float) -> tuple[float, float]:
    """τ = K(φ)·U [N·m]."""
    b, d = input_entries(c, phi)
    return torques_from_entries(c, b, d, u_theta, u_psi)


@njit(cache=True)
def accel(
    c: np.ndarray,
    b_theta: float,
    b_psi: float,
    tau_theta: float,
    tau_psi: float,
    theta: float,
    theta_dot: float,
    psi_dot: float,
) -> tuple[float, float]:
    """(θ̈, ψ̈) of eq. (6) from the torques τ = K(φ)·U, the friction coefficients and the state."""
    s_th = math.sin(theta)
    c_th = math.cos(theta)
    sc = s_th * c_th
    a_th = (tau_theta - b_theta * theta_dot - centripetal_torque(c, sc, psi_dot) - gravity_torque(c, c_th)) / (
        pitch_inertia(c)
    )
    a_ps = (tau_psi - b_psi * psi_dot + coriolis_torque(c, sc, theta_dot, psi_dot)) / yaw_inertia(c, c_th)
    return a_th, a_ps


@njit(cache=True)
def solve_nominal(c: np.ndarray, tau_theta: float, tau_psi: float) -> tuple[float, float]:
    """U = K(0)⁻¹ τ (Cramer's rule; K(0) = [[k_pp, k_py], [k_yp, k_yy]])."""
    a, b, cc, d = c[K_PP], c[K_PY], c[K_YP], c[K_YY]
    det = a * d - b * cc
    return (d * tau_theta - b * tau_psi) / det, (a * tau_psi - cc * tau_theta) / det


@njit(cache=True)
def nominal_determinant(c: np.ndarray) -> float:
    """det K(0)."""
    return c[K_PP] * c[K_YY] - c[K_PY] * c[K_YP]
