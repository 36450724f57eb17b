"""GPI auxiliary control, eq. (26), with the gains of Table 1, discretised at the control period Ts.

Continuous law (26), for γ = θ, ψ:

    V_γ = γ̈* − K3 ê̇_γ − K2 e_γ − K1 ∫₀ᵗ e_γ − K0 ∫₀ᵗ∫₀^τ₁ e_γ,
    e_γ = γ − γ*,  ê̇_γ = γ̇̂ − γ̇*.

With an exact linearisation (γ̈ = V_γ) the error obeys (31)/(32), whose characteristic polynomial is (33):
s⁴ + K3 s³ + K2 s² + K1 s + K0.

Discretisation (documented, tested): the two integrators are the *exact zero-order-hold discretisation* of
the chain ``İ1 = e, İ2 = I1`` with e held over [t_k, t_{k+1}):

    I1_{k+1} = I1_k + Ts·e_k,
    I2_{k+1} = I2_k + Ts·I1_k + (Ts²/2)·e_k,      I1_0 = I2_0 = 0.

I1 is thus the forward-Euler (left-rectangle) integral of the sampled error. Ordering within step k
(:func:`~heli_controller.core.kernels.feedforward_gpi_step`, the one step every engine runs): V_k
(:func:`~heli_controller.core.kernels.gpi_output`) from e_k, ê̇_k, γ̈*_k and the stored I1_k, I2_k (which
depend on e_0..e_{k−1} only); then the integrators advance with e_k
(:func:`~heli_controller.core.kernels.gpi_increments`). So Command(k) uses data of step k and earlier only,
and the integrator update can be skipped by the anti-windup after the saturation of step k is known —
conditional integration (:func:`~heli_controller.core.kernels.integrator_update`), see
:mod:`heli_controller.core.controller`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GpiGains:
    """K3, K2, K1, K0 of eq. (26); characteristic polynomial (33)."""

    k3: float
    k2: float
    k1: float
    k0: float

    def __post_init__(self) -> None:
        for name in ("k3", "k2", "k1", "k0"):
            if not getattr(self, name) > 0.0:
                raise ValueError(
                    f"GpiGains.{name} must be > 0 (Hurwitz necessary condition), got {getattr(self, name)!r}"
                )

    def characteristic_polynomial(self) -> tuple[float, float, float, float, float]:
        """Coefficients of (33), highest power first: (1, K3, K2, K1, K0)."""
        return (1.0, self.k3, self.k2, self.k1, self.k0)


# Table 1. (The printed pitch poles s0 = 0.78, s1 = 0.56 are sign typos, docs/decisions.md#table-1-pole-signs:
# these gains put all roots of (33) at ≈ −0.79, −0.56, −5.33 ± 2.05j.)
THETA_GAINS_TABLE1 = GpiGains(k3=12.0, k2=47.39, k1=48.69, k0=14.44)
PSI_GAINS_TABLE1 = GpiGains(k3=7.69, k2=18.93, k1=15.79, k0=4.06)


class GpiAxis:
    """The state (I1, I2) of one axis between steps; the law is
    :func:`~heli_controller.core.kernels.feedforward_gpi_step`, with the gains of the controller's config
    (read every step, so that a live change takes effect at the next one)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.integral_rad_s = 0.0  # I1 ≈ ∫ e dt
        self.double_integral_rad_s2 = 0.0  # I2 ≈ ∫∫ e dt dt
