"""A controller from outside the heli-sil repository, found through the ``heli_sil.controllers`` entry point.

A PD law on each axis in torques, with the gravity torque at θ* as feedforward, mapped to the two PWMs
through the nominal input matrix (k_yy < 0: the tail rotor turns the helicopter the "wrong" way):

    τ_θ = m g L cos θ* − kp_θ e_θ − kd_θ ê̇_θ,   τ_ψ = −kp_ψ e_ψ − kd_ψ ê̇_ψ,   U = sat(K(0)⁻¹ τ),

with e = γ − γ* and ê̇ from the estimate. Its options (``kp_theta``, ...) become ROS parameters of the
controller node; it reads an estimate, so a run names an estimator too.
"""

from __future__ import annotations

from typing import Any

from heli_common.paramspec import ParamSpec
from heli_common.signals import Command, Estimate, Measurement
from heli_controller.core.contract import ControllerEntry, ControllerSetup
from heli_controller.core.feedforward import solve_nominal_inputs
from heli_controller.core.reference import ReferencePoint

NAME = "example_pd"


class ExamplePd:
    name = NAME
    reads_estimate = True

    def __init__(self, setup: ControllerSetup, **gains: float) -> None:
        self.setup, self.gains = setup, gains

    def reset(self) -> None:
        """No state."""

    def step(
        self, measurement: Measurement, estimate: Estimate | None, reference: tuple[ReferencePoint, ReferencePoint]
    ) -> Command:
        assert estimate is not None  # reads_estimate: the loop always passes Estimate(k)
        ref_theta, ref_psi = reference
        g = self.gains
        tau_theta = (
            self.setup.params.gravity_torque_nm(ref_theta.pos_rad)
            - g["kp_theta"] * (measurement.theta_rad - ref_theta.pos_rad)
            - g["kd_theta"] * (estimate.theta_dot_rad_s - ref_theta.vel_rad_s)
        )
        tau_psi = -g["kp_psi"] * (measurement.psi_rad - ref_psi.pos_rad) - g["kd_psi"] * (
            estimate.psi_dot_rad_s - ref_psi.vel_rad_s
        )
        u_theta, u_psi = solve_nominal_inputs(self.setup.params, tau_theta, tau_psi)
        sat_theta, sat_psi = self.setup.pwm_limits.apply(u_theta, u_psi)
        return Command(measurement.step, measurement.t_s, sat_theta, sat_psi, 0.0, 0.0, u_theta, u_psi)


def make(setup: ControllerSetup, **options: Any) -> ExamplePd:
    return ExamplePd(setup, **options)


ENTRY = ControllerEntry(
    NAME,
    make,
    "example plug-in: PD with hover feedforward",
    reads_estimate=True,
    options=(
        ParamSpec("kp_theta", 10.0, "pitch proportional gain [N*m/rad]", 0.0, 1e4),
        ParamSpec("kd_theta", 1.0, "pitch derivative gain [N*m*s/rad]", 0.0, 1e4),
        ParamSpec("kp_psi", 4.0, "yaw proportional gain [N*m/rad]", 0.0, 1e4),
        ParamSpec("kd_psi", 1.0, "yaw derivative gain [N*m*s/rad]", 0.0, 1e4),
    ),
)
