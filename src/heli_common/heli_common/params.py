"""Physical parameters of the 2-DOF helicopter (Sánchez-Meza et al. 2022, Table 4) and eq. (6) helpers.

The paper does not print the viscous friction coefficients; the defaults are the published Quanser
2-DOF helicopter values (a rig of the same class), see docs/decisions.md#model-parameters.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numba import vectorize

from heli_common import model

GRAVITY_M_S2 = 9.81

# Table 4.
R_P_M = 0.432
R_Y_M = 0.233
L_CM_M = 0.164
M_H_KG = 1.03
J_EQ_P_KGM2 = 0.09359
J_EQ_Y_KGM2 = 0.0947
K_PP_NM_PER_PWM = 0.7901
K_YP_NM_PER_PWM = 0.1426
K_YY_NM_PER_PWM = -0.5078
K_PY_NM_PER_PWM = 0.0329
DEFAULT_PWM_LIMIT = 100.0  # %PWM, both rotors, both signs
# Friction defaults: the Quanser 2-DOF helicopter data sheet (docs/decisions.md#model-parameters).
B_THETA_NMS_RAD = 0.8
B_PSI_NMS_RAD = 0.318


@dataclass(frozen=True)
class HeliParams:
    """Table 4 parameters plus viscous friction; every field in SI units (N·m per %PWM for the k's)."""

    r_p_m: float = R_P_M
    r_y_m: float = R_Y_M
    l_cm_m: float = L_CM_M
    m_h_kg: float = M_H_KG
    j_eq_p_kgm2: float = J_EQ_P_KGM2
    j_eq_y_kgm2: float = J_EQ_Y_KGM2
    k_pp: float = K_PP_NM_PER_PWM
    k_yp: float = K_YP_NM_PER_PWM
    k_yy: float = K_YY_NM_PER_PWM
    k_py: float = K_PY_NM_PER_PWM
    b_theta_nms_rad: float = B_THETA_NMS_RAD
    b_psi_nms_rad: float = B_PSI_NMS_RAD
    g_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"HeliParams.{field.name} must be a finite number, got {value!r}")
        for name in ("l_cm_m", "m_h_kg", "j_eq_p_kgm2", "j_eq_y_kgm2", "g_m_s2"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"HeliParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("b_theta_nms_rad", "b_psi_nms_rad"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"HeliParams.{name} must be >= 0, got {getattr(self, name)!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None, where: str = "params") -> HeliParams:
        """Build from a (scenario-file) mapping; unknown keys are an error naming the key."""
        values = dict(values or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{where}: unknown parameter(s) {unknown}; known: {sorted(known)}")
        try:
            return cls(**{k: float(v) for k, v in values.items()})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from exc

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    # Derived quantities of eq. (6), from the one compiled definition (heli_common.model).
    @cached_property
    def constants(self) -> np.ndarray:
        """The constants vector of eq. (6) (:func:`heli_common.model.model_constants`; read-only)."""
        c = model.model_constants(self)
        c.flags.writeable = False
        return c

    def pitch_inertia_kgm2(self) -> float:
        """J_eq,p + m_h L_cm² (coefficient of θ̈ in eq. (6))."""
        return float(model.pitch_inertia(self.constants))

    def yaw_inertia_kgm2(self, theta_rad: float) -> float:
        """J_eq,y + m_h (cos θ L_cm)² (coefficient of ψ̈ in eq. (6))."""
        return float(model.yaw_inertia(self.constants, math.cos(theta_rad)))

    def gravity_torque_nm(self, theta_rad: float) -> float:
        """m_h g L_cm cos θ (eq. (6))."""
        return float(model.gravity_torque(self.constants, math.cos(theta_rad)))


def torques_nm(u_theta_pwm: float, u_psi_pwm: float, phi_rad: float, p: HeliParams) -> tuple[float, float]:
    """τ = K(φ) U [N·m] (eq. (6))."""
    return model.torques(p.constants, u_theta_pwm, u_psi_pwm, phi_rad)


def nominal_torques_nm(u_theta_pwm: float, u_psi_pwm: float, p: HeliParams) -> tuple[float, float]:
    """τ = K(φ = 0) U [N·m]: what the rig can compute from the applied PWM without knowing φ."""
    return torques_nm(u_theta_pwm, u_psi_pwm, 0.0, p)


def hover_pwm(theta_rad: float, p: HeliParams) -> float:
    """U_θ that holds θ constant at rest with U_ψ = 0 and φ = 0: k_pp U_θ = m_h g L_cm cos θ."""
    return p.gravity_torque_nm(theta_rad) / p.k_pp


@vectorize(cache=True)
def clip_pwm(u: float, low: float, high: float) -> float:
    """U clipped to [low, high]: the one PWM clamp — the controllers' output limit (the compiled kernels call it
    per run, :meth:`PwmLimits.apply` on floats or (N,) arrays) and the plant's actuator saturation and slew
    limit (:func:`heli_plant.core.kernels.limit_command`). A compiled ufunc: elementwise on arrays, inlined in
    a compiled caller; NaN stays NaN."""
    return min(max(u, low), high)


# The numpy ufunc behind clip_pwm, its float64 loop compiled at import: Python callers on floats or arrays
# (PwmLimits.apply, so the PID and LQR laws) call it directly, without the DUFunc wrapper's per-call
# argument checks (~2 µs a call, paid every step by a batch of few runs); compiled callers inline clip_pwm.
clip_pwm.add("float64(float64, float64, float64)")
CLIP_PWM_UFUNC = clip_pwm.ufunc


@dataclass(frozen=True)
class PwmLimits:
    """PWM limits [%PWM] of both rotors: the plant's actuator saturation and the controller's output limit."""

    u_theta_min_pwm: float = -DEFAULT_PWM_LIMIT
    u_theta_max_pwm: float = DEFAULT_PWM_LIMIT
    u_psi_min_pwm: float = -DEFAULT_PWM_LIMIT
    u_psi_max_pwm: float = DEFAULT_PWM_LIMIT

    def __post_init__(self) -> None:
        if not self.u_theta_min_pwm < self.u_theta_max_pwm:
            raise ValueError(f"{type(self).__name__}: u_theta_min_pwm must be < u_theta_max_pwm")
        if not self.u_psi_min_pwm < self.u_psi_max_pwm:
            raise ValueError(f"{type(self).__name__}: u_psi_min_pwm must be < u_psi_max_pwm")

    def apply(self, u_theta_pwm: Any, u_psi_pwm: Any) -> tuple[Any, Any]:
        """(U_θ, U_ψ) clipped to the limits (:func:`clip_pwm`); floats or arrays of shape (N,) alike."""
        return (
            CLIP_PWM_UFUNC(u_theta_pwm, self.u_theta_min_pwm, self.u_theta_max_pwm),
            CLIP_PWM_UFUNC(u_psi_pwm, self.u_psi_min_pwm, self.u_psi_max_pwm),
        )
