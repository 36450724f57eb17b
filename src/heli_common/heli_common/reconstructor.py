"""``reconstructor``: integral reconstruction of θ̇, ψ̇ from the nominal model — no friction, no φ.

The comparison scheme of Section V (the paper's [15]) gets its velocities from an *integral reconstructor*,
the GPI device of Fliess, Marquez, Delaleau and Sira-Ramírez ("Correcteurs proportionnels-intégraux
généralisés", ESAIM COCV 7, 2002; Sira-Ramírez et al., *Active Disturbance Rejection Control of Dynamic
Systems*, 2017, ch. 2): integrate the model's input–output relation with the unknown terms dropped; the
resulting velocity error (unknown constant of integration plus the integral of the neglected terms) is what
the GPI's extra integral actions absorb.

Form implemented — the generalised momenta of the Euler–Lagrange equation (2), without the friction B q̇
(the unknown) and without φ (unmeasured; the applied PWM enters through the nominal torques K(0)·U):

    p_θ = (J_p + m L²) θ̇,        ṗ_θ = τ_θ,nom − m L² sθ cθ ψ̇² − m g L cθ
    p_ψ = (J_y + m L² c²θ) ψ̇,    ṗ_ψ = τ_ψ,nom                       (∂L/∂ψ = 0)

    θ̇_rec = p_θ / (J_p + m L²),   ψ̇_rec = p_ψ / (J_y + m L² c²θ).

These are eq. (6) rewritten as d/dt(∂L/∂q̇) = τ + ∂L/∂q: the yaw Coriolis term 2 m L² θ̇ sθ cθ ψ̇ is
absorbed exactly by the θ-dependent inertia (no velocity needed), and only the small pitch centripetal term
needs a velocity, for which the reconstructed ψ̇ is used. The constant of integration is the initial
velocity: zero at rest (Section IV-B), configurable.

Discretisation over [t_{k−1}, t_k] at update k (Measurement(k) carries the PWM applied over that interval,
see :mod:`heli_common.signals`): the nominal torque is held there, so its integral Ts·τ_nom(k) is exact;
gravity by the trapezoid rule on θ_{k−1}, θ_k; the centripetal term at (θ_{k−1}, ψ̇_rec,k−1). Estimate(k)
thus uses measurements 0..k only; the first update after :meth:`IntegralReconstructor.reset` only sets the
initial momenta.

One implementation over a run axis: :func:`reconstructor_start` and :func:`reconstructor_step` are the
per-run functions (compiled); :func:`reconstructor_batch` loops them over N runs (the batched engine),
:class:`IntegralReconstructor` calls them for one run (controller and estimator nodes, in-process loop).

As an estimator (:mod:`heli_estimator.core.reconstructor`, name ``reconstructor``) it publishes θ̇̂ = θ̇_rec,
ψ̇̂ = ψ̇_rec and β̂ = B̄·velocity with B̄ the nominal friction
constants of the given :class:`~heli_common.params.HeliParams` (eq. (7) read backwards), so it can be swapped
in wherever the CNN is; it is always ``warmed_up`` (no history needed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from heli_common.model import centripetal_torque, gravity_torque, pitch_inertia, yaw_inertia
from heli_common.params import HeliParams
from heli_common.signals import Measurement

OPTION_NAMES = ("theta_dot0_rad_s", "psi_dot0_rad_s")


@njit(cache=True)
def reconstructor_start(
    c: np.ndarray, theta_dot0: float, psi_dot0: float, cos_theta: float
) -> tuple[float, float, float, float]:
    """The first sample: momenta (p_θ, p_ψ) from the initial velocities, and (θ̇_rec, ψ̇_rec)."""
    p_th = pitch_inertia(c) * theta_dot0
    p_ps = yaw_inertia(c, cos_theta) * psi_dot0
    return p_th, p_ps, p_th / pitch_inertia(c), p_ps / yaw_inertia(c, cos_theta)


@njit(cache=True)
def reconstructor_step(
    c: np.ndarray,
    ts: float,
    p_th: float,
    p_ps: float,
    sin_last: float,
    cos_last: float,
    psi_dot_last: float,
    tau_theta_nom: float,
    tau_psi_nom: float,
    cos_theta: float,
) -> tuple[float, float, float, float]:
    """Sample k from sample k − 1 (its sin θ, cos θ and ψ̇_rec): (p_θ, p_ψ, θ̇_rec, ψ̇_rec)."""
    gravity = 0.5 * (gravity_torque(c, cos_last) + gravity_torque(c, cos_theta))
    centripetal = centripetal_torque(c, sin_last * cos_last, psi_dot_last)
    p_th = p_th + ts * (tau_theta_nom - gravity - centripetal)
    p_ps = p_ps + ts * tau_psi_nom
    return p_th, p_ps, p_th / pitch_inertia(c), p_ps / yaw_inertia(c, cos_theta)


@njit(cache=True)
def reconstructor_batch(
    c: np.ndarray,
    ts: float,
    started: bool,
    state: np.ndarray,
    v0: np.ndarray,
    theta: np.ndarray,
    tau_theta_nom: np.ndarray,
    tau_psi_nom: np.ndarray,
    out: np.ndarray,
) -> None:
    """N runs: ``state`` (N, 5) = (p_θ, p_ψ, sin θ, cos θ, ψ̇_rec) of the last sample, advanced in place;
    ``v0`` (N, 2) the initial velocities; ``out`` (N, 2) = (θ̇_rec, ψ̇_rec)."""
    for r in range(theta.shape[0]):
        s_th = math.sin(theta[r])
        c_th = math.cos(theta[r])
        if started:
            p_th, p_ps, td, pd = reconstructor_step(
                c,
                ts,
                state[r, 0],
                state[r, 1],
                state[r, 2],
                state[r, 3],
                state[r, 4],
                tau_theta_nom[r],
                tau_psi_nom[r],
                c_th,
            )
        else:
            p_th, p_ps, td, pd = reconstructor_start(c, v0[r, 0], v0[r, 1], c_th)
        state[r, 0], state[r, 1], state[r, 2], state[r, 3], state[r, 4] = p_th, p_ps, s_th, c_th, pd
        out[r, 0], out[r, 1] = td, pd


class StepSequenceError(ValueError):
    """Measurements did not arrive as consecutive steps (an integrator would silently be wrong)."""


@dataclass(frozen=True)
class ReconstructorConfig:
    """Sample period and the constants of integration (initial velocities, 0 at rest)."""

    ts_s: float
    theta_dot0_rad_s: float = 0.0
    psi_dot0_rad_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.ts_s > 0.0 and math.isfinite(self.ts_s)):
            raise ValueError(f"ReconstructorConfig: ts_s must be > 0, got {self.ts_s!r}")
        for name in OPTION_NAMES:
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"ReconstructorConfig: {name} must be finite")


class IntegralReconstructor:
    """The reconstructor of the module docstring; :meth:`update` returns (θ̇_rec, ψ̇_rec) [rad/s]."""

    def __init__(self, params: HeliParams, config: ReconstructorConfig):
        self.params = params
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._last_step: int | None = None
        self._sin_last = self._cos_last = 0.0
        self._p_theta = 0.0
        self._p_psi = 0.0
        self.theta_dot_rad_s = self.config.theta_dot0_rad_s
        self.psi_dot_rad_s = self.config.psi_dot0_rad_s

    def update(self, measurement: Measurement) -> tuple[float, float]:
        """Consume Measurement(k), return (θ̇_rec(k), ψ̇_rec(k))."""
        measurement.check_finite()
        c = self.params.constants
        theta = measurement.theta_rad
        s_th, c_th = math.sin(theta), math.cos(theta)
        if self._last_step is None:
            self._p_theta, self._p_psi, td, pd = reconstructor_start(
                c, self.config.theta_dot0_rad_s, self.config.psi_dot0_rad_s, c_th
            )
        elif measurement.step == self._last_step + 1:
            self._p_theta, self._p_psi, td, pd = reconstructor_step(
                c,
                self.config.ts_s,
                self._p_theta,
                self._p_psi,
                self._sin_last,
                self._cos_last,
                self.psi_dot_rad_s,
                measurement.tau_theta_nominal_nm,
                measurement.tau_psi_nominal_nm,
                c_th,
            )
        else:
            raise StepSequenceError(
                f"reconstructor: got step {measurement.step} after step {self._last_step} (need consecutive steps)"
            )
        self._last_step = measurement.step
        self._sin_last, self._cos_last = s_th, c_th
        self.theta_dot_rad_s, self.psi_dot_rad_s = td, pd
        return td, pd
