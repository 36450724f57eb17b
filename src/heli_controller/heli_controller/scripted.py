"""Scripted open-loop commander core (pure): parameters and Command(k) as a function of t_k."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from heli_common.params import HeliParams
from heli_common.paramspec import ParamSpec, min_subscriber_specs
from heli_common.signals import Command
from heli_common.timing import DEFAULT_TS_S
from heli_controller.core.excitation import DEFAULT_THETA_BIAS_RAD, HoverMultisine

SOURCE = "scripted"

COMMANDER_PARAMS = [
    ParamSpec("ts_s", DEFAULT_TS_S, "control sample period Ts [s]", 1e-4, 1.0),
    ParamSpec("theta_bias_rad", DEFAULT_THETA_BIAS_RAD, "pitch angle whose hover PWM biases U_theta [rad]", -1.5, 1.5),
] + min_subscriber_specs(("command",))


def make_profile(p: Mapping[str, Any]) -> HoverMultisine:
    return HoverMultisine(theta_bias_rad=p["theta_bias_rad"])


def scripted_command(profile: HoverMultisine, params: HeliParams, step: int, t_s: float) -> Command:
    """Command(k) of the open-loop excitation (shared with the in-process reference)."""
    u_theta, u_psi = profile.pwm(t_s, params)
    return Command(step, t_s, u_theta, u_psi, 0.0, 0.0, u_theta, u_psi)
