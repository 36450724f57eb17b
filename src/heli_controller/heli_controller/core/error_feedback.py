"""The step the baselines ``pid`` and ``lqr`` share (pure): a contract controller
(:class:`~heli_controller.core.contract.LoopController`) whose law maps the error state

    x = (e_θ, e_ψ, ê̇_θ, ê̇_ψ, I_θ, I_ψ),     e = γ − γ*,  ê̇ = γ̇̂ − γ̇*  (γ̇̂ from Estimate(k)),

to (U_θ, U_ψ, U_θ unsat, U_ψ unsat, I_θ next, I_ψ next), the error integrals I_{k+1} = I_k + Ts e_k kept
between steps (conditional integration inside the law, :func:`~heli_controller.core.kernels.error_integrals_next`).
A subclass gives the law (:meth:`ErrorFeedbackController.law`); measurement and estimate checks, the error
state, the integrals and the Command are here, once.
"""

from __future__ import annotations

from typing import Any

from heli_common.signals import Command, Estimate, Measurement
from heli_controller.core.contract import ControllerSetup
from heli_controller.core.controller import check_estimate
from heli_controller.core.reference import ReferencePoint

ErrorState = tuple[float, float, float, float, float, float]


class ErrorFeedbackController:
    """The scalar (N = 1) step of an error-state law with error integrals; reads an estimate."""

    name: str
    reads_estimate = True

    def __init__(self, setup: ControllerSetup) -> None:
        self.setup = setup
        self.reset()

    def reset(self) -> None:
        self.i_theta = self.i_psi = 0.0

    def law(self, measurement: Measurement, ref_theta: ReferencePoint, x: ErrorState) -> tuple[Any, ...]:
        """(U_θ, U_ψ, U_θ unsat, U_ψ unsat, I_θ next, I_ψ next) of the error state ``x`` (the subclass's law)."""
        raise NotImplementedError

    def step(
        self, measurement: Measurement, estimate: Estimate | None, reference: tuple[ReferencePoint, ReferencePoint]
    ) -> Command:
        measurement.check_finite()
        est = check_estimate(estimate, measurement)
        ref_theta, ref_psi = reference
        x = (
            measurement.theta_rad - ref_theta.pos_rad,
            measurement.psi_rad - ref_psi.pos_rad,
            est.theta_dot_rad_s - ref_theta.vel_rad_s,
            est.psi_dot_rad_s - ref_psi.vel_rad_s,
            self.i_theta,
            self.i_psi,
        )
        u_t, u_p, uu_t, uu_p, self.i_theta, self.i_psi = (float(v) for v in self.law(measurement, ref_theta, x))
        return Command(measurement.step, measurement.t_s, u_t, u_p, 0.0, 0.0, uu_t, uu_p)
