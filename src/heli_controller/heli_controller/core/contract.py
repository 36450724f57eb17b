"""The controller contract: what every controller of a run implements, built-in or a user's own (pure).

A controller is configured once with a :class:`ControllerSetup` — the control period Ts, the PWM limits, the
run's nominal model (Table 4 by default; docs/decisions.md#plant-and-nominal-model) — and its own options
(validated against its entry's :class:`~heli_common.paramspec.ParamSpec` table), then stepped once per sample k:

* ``reads_estimate``: True when ``step`` needs Estimate(k) (the loop then pairs it by step, as the paper's
  scheme does); False when it uses the measurement alone (the integral-reconstructor scheme);
* ``reset()``: forget all state (integrators, observers);
* ``step(measurement, estimate, reference) -> Command``: Command(k) from Measurement(k), Estimate(k) (None
  when the controller reads none) and the reference point (θ*, ψ*) at t_k (:class:`ReferencePoint` of γ*,
  γ̇*, γ̈*, evaluated by the loop from the run's :class:`~heli_controller.core.references.ReferenceSpec`, so
  every controller gets the same reference the same way).

A Command must be finite and saturated to the PWM limits; ``u_*_unsat_pwm`` carry the value before the
clip, ``v_*_rad_s2`` the auxiliary input of a GPI (0 for a controller that has none). :func:`control_step` is
the one place the loop (node, in-process) calls a controller: it evaluates the reference, calls ``step``,
checks the result and builds Tracking(k).

A :class:`ControllerEntry` names a controller in a run: its factory ``f(setup, **options)``, whether it reads
an estimate, its options, and any :class:`Parametrisation` of them for tuning (``heli-sil tune``: other
coordinates for some options, e.g. the GPI's gains by the poles of (33)). The built-ins are the explicit table
of :mod:`heli_controller.core.catalogue`; third parties come through the entry-point group
``heli_sil.controllers``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

from heli_common.params import HeliParams, PwmLimits
from heli_common.paramspec import ParamSpec, resolve_options
from heli_common.signals import Command, Estimate, Measurement, Tracking
from heli_controller.core.reference import ReferencePoint
from heli_controller.core.references import ReferenceSpec

# Node parameters every controller has; a controller's options may not reuse these names.
COMMON_PARAMETER_PREFIXES = (
    "scheme",
    "ts_s",
    "pwm_limits.",
    "reference.",
    "nominal.",
    "min_",
    "max_pending_steps",
    "fault_",
)


class ControllerFault(ValueError):
    """A controller raised or returned an invalid command; the message names the controller and the step."""


@dataclass(frozen=True)
class ControllerSetup:
    """What every controller is configured with besides its own options."""

    ts_s: float
    params: HeliParams = field(default_factory=HeliParams)  # the nominal model
    pwm_limits: PwmLimits = field(default_factory=PwmLimits)

    def __post_init__(self) -> None:
        if not (self.ts_s > 0.0 and math.isfinite(self.ts_s)):
            raise ValueError(f"ControllerSetup.ts_s must be finite and > 0, got {self.ts_s!r}")


class LoopController(Protocol):
    name: str
    reads_estimate: bool

    def reset(self) -> None: ...

    def step(
        self, measurement: Measurement, estimate: Estimate | None, reference: tuple[ReferencePoint, ReferencePoint]
    ) -> Command: ...


ControllerFactory = Callable[..., LoopController]


@dataclass(frozen=True)
class Parametrisation:
    """Other coordinates for some of a controller's options, for tuning: parameters with their ranges
    (:class:`ParamSpec`, min and max given) and the map ``to_options(values) -> options`` (a parameter
    missing from ``values`` takes its default). Example: the GPI's gains by the poles of (33),
    :data:`heli_controller.core.gpi_poles.GPI_POLES`, where every value of the parameters is a Hurwitz (33)."""

    name: str
    description: str
    params: tuple[ParamSpec, ...]
    to_options: Callable[[Mapping[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class ControllerEntry:
    """One controller a run can name: ``factory(setup, **options) -> LoopController``."""

    name: str
    factory: ControllerFactory
    description: str
    reads_estimate: bool
    options: tuple[ParamSpec, ...] = ()
    batched: bool = False  # the batched engine steps it (heli_sim.batched); else a sweep runs it in process
    parametrisations: tuple[Parametrisation, ...] = ()  # for tuning (heli-sil tune), by name

    def __post_init__(self) -> None:
        for spec in self.options:
            if spec.name.startswith(COMMON_PARAMETER_PREFIXES):
                raise ValueError(f"controller {self.name!r}: option {spec.name!r} reuses a common parameter name")

    def parametrisation(self, name: str) -> Parametrisation:
        """The parametrisation called ``name``; an unknown one is a ValueError listing the known ones."""
        for p in self.parametrisations:
            if p.name == name:
                return p
        known = [p.name for p in self.parametrisations]
        raise ValueError(f"controller {self.name!r} has no parametrisation {name!r}; known: {known}")

    def resolve_options(self, options: Mapping[str, Any] | None, where: str = "options") -> dict[str, Any]:
        """Every option of this controller, validated, defaults filled in
        (:func:`heli_common.paramspec.resolve_options`)."""
        return resolve_options(self.options, options, "controller", self.name, where)

    def build(self, setup: ControllerSetup, options: Mapping[str, Any] | None = None) -> LoopController:
        """The controller with resolved options."""
        return self.factory(setup, **self.resolve_options(options))


def tracking_of(m: Measurement, reference: tuple[ReferencePoint, ReferencePoint]) -> Tracking:
    """Tracking(k): the reference point given to the controller and the errors e = γ − γ*."""
    ref_theta, ref_psi = reference
    return Tracking(
        m.step,
        m.t_s,
        ref_theta.pos_rad,
        ref_theta.vel_rad_s,
        ref_theta.acc_rad_s2,
        ref_psi.pos_rad,
        ref_psi.vel_rad_s,
        ref_psi.acc_rad_s2,
        m.theta_rad - ref_theta.pos_rad,
        m.psi_rad - ref_psi.pos_rad,
    )


def control_step(
    controller: LoopController, reference: ReferenceSpec, measurement: Measurement, estimate: Estimate | None
) -> tuple[Command, Tracking]:
    """Command(k) and Tracking(k): the reference at t_k, the controller's step, its result checked. A
    controller that returns something else than a finite Command for step k is a :class:`ControllerFault`
    naming it (its own ValueErrors — a bad estimate, a step gap — pass through unchanged)."""
    point = reference.evaluate(measurement.t_s)
    name = getattr(controller, "name", type(controller).__name__)
    try:
        command = controller.step(measurement, estimate if controller.reads_estimate else None, point)
    except ValueError:
        raise
    except Exception as exc:
        raise ControllerFault(
            f"controller {name!r} raised {type(exc).__name__} at step {measurement.step}: {exc}"
        ) from exc
    if not isinstance(command, Command):
        raise ControllerFault(
            f"controller {name!r} returned {type(command).__name__} at step {measurement.step}, not a Command"
        )
    if command.step != measurement.step:
        raise ControllerFault(
            f"controller {name!r} returned a command for step {command.step} at step {measurement.step}"
        )
    for f in fields(Command):
        value = getattr(command, f.name)
        if f.name not in ("step", "source") and not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise ControllerFault(
                f"controller {name!r} returned non-finite {f.name} = {value!r} at step {measurement.step}"
            )
    return command, tracking_of(measurement, point)
