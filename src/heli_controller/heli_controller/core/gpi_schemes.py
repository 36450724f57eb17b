"""The paper's two schemes as controllers of the contract (:mod:`.contract`): thin wrappers of
:class:`heli_controller.core.controller.Controller`, whose equations ((25), (26), the anti-windup, the integral
reconstructor) are not repeated here.

* ``feedforward_estimates`` — feedforward (25) + GPI (26) fed by an estimator (Section III, the paper's scheme);
* ``integral_reconstructor`` — GPI (26) with velocities from the integral reconstructor (Section V's [15]).

Options are the GPI settings of :class:`~heli_controller.core.controller.ControllerConfig` with their dotted
names (``theta_gains.k3``, ``anti_windup``, ...; Table 1 by default); Ts and the PWM limits come from the
:class:`~heli_controller.core.contract.ControllerSetup`, the reference from the loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from heli_common.paramspec import ParamSpec
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_common.signals import Command, Estimate, Measurement
from heli_controller.core.contract import ControllerSetup
from heli_controller.core.controller import Controller, ControllerConfig, controller_param_specs
from heli_controller.core.reference import ReferenceConfig, ReferencePoint

# ControllerConfig settings that are not options: the setup gives Ts and the limits, the loop the reference.
_NOT_OPTIONS = ("scheme", "ts_s")
_NOT_OPTION_PREFIXES = ("reference.", "pwm_limits.")
_RECONSTRUCTOR_ONLY = ("theta_dot0_rad_s", "psi_dot0_rad_s")


def gpi_option_specs(scheme: str) -> tuple[ParamSpec, ...]:
    """The option table of a GPI scheme (the ControllerConfig parameter specs it uses)."""
    return tuple(
        spec
        for spec in controller_param_specs()
        if spec.name not in _NOT_OPTIONS
        and not spec.name.startswith(_NOT_OPTION_PREFIXES)
        and (scheme == SCHEME_INTEGRAL_RECONSTRUCTOR or spec.name not in _RECONSTRUCTOR_ONLY)
    )


def gpi_config(
    scheme: str, setup: ControllerSetup, options: Mapping[str, Any], reference: ReferenceConfig | None = None
) -> ControllerConfig:
    """The :class:`ControllerConfig` of a scheme from the setup and resolved options (``reference``: the Table
    3 configuration the batched engine evaluates; the contract's loop passes reference points instead)."""
    values = dict(options) | {
        "scheme": scheme,
        "ts_s": setup.ts_s,
        "pwm_limits": {
            "u_theta_min_pwm": setup.pwm_limits.u_theta_min_pwm,
            "u_theta_max_pwm": setup.pwm_limits.u_theta_max_pwm,
            "u_psi_min_pwm": setup.pwm_limits.u_psi_min_pwm,
            "u_psi_max_pwm": setup.pwm_limits.u_psi_max_pwm,
        },
    }
    config = ControllerConfig.from_mapping(values, where="controller")
    if reference is not None:
        import dataclasses

        config = dataclasses.replace(config, reference=reference)
    return config


class GpiScheme:
    """One of the paper's schemes behind the controller contract."""

    def __init__(self, scheme: str, setup: ControllerSetup, **options: Any) -> None:
        self.name = scheme
        self.config = gpi_config(scheme, setup, options)
        self.reads_estimate = self.config.needs_estimate
        self.core = Controller(self.config, setup.params)

    def reset(self) -> None:
        self.core.reset()

    def step(
        self, measurement: Measurement, estimate: Estimate | None, reference: tuple[ReferencePoint, ReferencePoint]
    ) -> Command:
        return self.core.step_at(measurement, estimate, reference[0], reference[1])


def make_feedforward_estimates(setup: ControllerSetup, **options: Any) -> GpiScheme:
    return GpiScheme(SCHEME_FEEDFORWARD_ESTIMATES, setup, **options)


def make_integral_reconstructor(setup: ControllerSetup, **options: Any) -> GpiScheme:
    return GpiScheme(SCHEME_INTEGRAL_RECONSTRUCTOR, setup, **options)
