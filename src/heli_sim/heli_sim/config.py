"""A run, typed: what the in-process simulation steps and what the ROS nodes are configured with.

A scenario file is turned into a :class:`RunConfig` once (by :mod:`heli_sim.scenario`); the in-process
loop (:func:`heli_sim.scenario_run.run_inprocess`) steps it, and the bringup hands the same values to the
nodes as declared ROS parameters (:meth:`RunConfig.node_parameters`). No YAML inside a run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from heli_common.model_file import RigModel
from heli_common.model_params import nominal_parameters
from heli_common.params import PwmLimits
from heli_common.schemes import SCHEMES
from heli_controller.core.contract import ControllerSetup
from heli_controller.core.controller import ControllerConfig
from heli_controller.core.gpi_schemes import gpi_config, gpi_option_specs
from heli_controller.core.references import KIND_BEZIER, ReferenceSpec
from heli_estimator.core.base import OPTION_PREFIX
from heli_plant.plant_config import PlantSetup

LOOP_SCRIPTED = "scripted"
LOOP_CONTROLLER = "controller"
LOOP_TYPES = (LOOP_SCRIPTED, LOOP_CONTROLLER)


@dataclass(frozen=True)
class EstimatorChoice:
    """An estimator by name with its options, validated and complete (every option of its entry)."""

    name: str
    options: Mapping[str, Any] = field(default_factory=dict)
    external: bool = False  # a node the user starts: the bringup starts none and waits for its /heli/estimate

    def node_parameters(self) -> dict[str, Any]:
        """The estimator node's parameters for this choice: ``estimator`` and ``options.<name>``."""
        return {"estimator": self.name} | {OPTION_PREFIX + k: v for k, v in self.options.items()}


@dataclass(frozen=True)
class ExternalPlant:
    """A plant the user starts (a rig's driver, another simulator; docs/plant.md): the bringup starts no plant,
    waits for its publisher on /heli/measurement and subscriber on /heli/command, calls its ``~/start`` and
    records what it publishes. ``truth``: it publishes /heli/plant_truth too (a simulator can, a rig cannot)."""

    name: str
    truth: bool = False


@dataclass(frozen=True)
class ControllerChoice:
    """The controller of a run by catalogue name with its options (validated, complete), the PWM limits it
    saturates to and the reference it is given (:mod:`heli_controller.core.contract`)."""

    name: str
    options: Mapping[str, Any] = field(default_factory=dict)
    external: bool = False  # a node the user starts: the bringup starts none and waits for its /heli/command
    reads_estimate: bool = True
    pwm_limits: PwmLimits = PwmLimits()
    reference: ReferenceSpec = ReferenceSpec()

    @property
    def is_gpi(self) -> bool:
        """One of the paper's two schemes (what :class:`ControllerConfig` describes)."""
        return self.name in SCHEMES and not self.external

    def setup(self, ts_s: float, nominal: RigModel) -> ControllerSetup:
        """Ts, the run's nominal model (docs/decisions.md#plant-and-nominal-model) and the PWM limits."""
        return ControllerSetup(ts_s, nominal.params, self.pwm_limits)

    def gpi_config(self, ts_s: float, nominal: RigModel) -> ControllerConfig:
        """The scheme's :class:`ControllerConfig` (Table 3 reference unless the reference is another Bezier)."""
        reference = self.reference.bezier if self.reference.kind == KIND_BEZIER else None
        return gpi_config(self.name, self.setup(ts_s, nominal), self.options, reference)

    def node_parameters(self, ts_s: float, nominal: RigModel) -> dict[str, Any]:
        """The controller node's parameters: ``scheme`` (the name), ``ts_s``, ``pwm_limits.*``,
        ``reference.*``, ``nominal.*`` (the nominal model) and each option under its own name
        (``theta_gains.k3``, ``omega_theta_rad_s``)."""
        limits = {f"pwm_limits.{k}": getattr(self.pwm_limits, k) for k in PwmLimits.__dataclass_fields__}
        return (
            {"scheme": self.name, "ts_s": ts_s}
            | limits
            | self.reference.to_parameters()
            | nominal_parameters(nominal)
            | dict(self.options)
        )

    @classmethod
    def from_gpi_config(cls, config: ControllerConfig) -> ControllerChoice:
        """The choice a legacy :class:`ControllerConfig` (``controller.scheme: ...``) stands for."""
        values = config.to_parameters()
        options = {s.name: values[s.name] for s in gpi_option_specs(config.scheme)}
        return cls(
            config.scheme,
            options,
            reads_estimate=config.needs_estimate,
            pwm_limits=config.pwm_limits,
            reference=ReferenceSpec(bezier=config.reference),
        )


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides the numbers of a run (timing, plant, loop, estimators)."""

    ts_s: float
    n_steps: int
    plant: PlantSetup
    plant_parameters: Mapping[str, Any]  # the plant node's validated parameters (PlantSetup's source)
    loop: str
    controller: ControllerConfig | None = None  # the GPI configuration when the controller is a paper scheme
    scripted: Mapping[str, Any] = field(default_factory=dict)  # scripted commander parameters (validated)
    estimator: EstimatorChoice | None = None
    shadows: tuple[EstimatorChoice, ...] = ()
    controller_choice: ControllerChoice | None = None  # the controller (any); derived from ``controller`` if None
    # The model the controller and every estimator use (feedforward (25), reconstructor, LQR, Kalman, PID's
    # gravity feedforward, B̄ of eq. (7)); default Table 4 (docs/decisions.md#plant-and-nominal-model).
    nominal: RigModel = field(default_factory=RigModel)
    # A plant the user starts (docs/plant.md): ``plant`` is then only the default simulator no node runs.
    external_plant: ExternalPlant | None = None

    def __post_init__(self) -> None:
        if self.loop not in LOOP_TYPES:
            raise ValueError(f"RunConfig.loop must be one of {list(LOOP_TYPES)}, got {self.loop!r}")
        if self.plant.nominal is not None and self.plant.nominal != self.nominal.params:
            raise ValueError("RunConfig: the plant's nominal model (its measurement's K̄(0)·U) is not the run's nominal")
        if self.controller_choice is None and self.controller is not None:
            object.__setattr__(self, "controller_choice", ControllerChoice.from_gpi_config(self.controller))
        choice = self.controller_choice
        if choice is not None and choice.is_gpi and self.controller is None:
            object.__setattr__(self, "controller", choice.gpi_config(self.ts_s, self.nominal))
        if self.loop == LOOP_CONTROLLER and choice is None:
            raise ValueError("RunConfig: loop 'controller' needs a controller")
        if choice is not None and choice.reads_estimate and not choice.external and self.estimator is None:
            raise ValueError(f"controller {choice.name!r} needs an estimator")

    def nominal_parameters(self) -> dict[str, float]:
        """The ``nominal.*`` parameters of every node that uses the nominal model."""
        return nominal_parameters(self.nominal)

    def estimators(self) -> list[tuple[EstimatorChoice, bool]]:
        """(choice, in shadow) for the estimator in the loop and each shadow."""
        return ([(self.estimator, False)] if self.estimator else []) + [(c, True) for c in self.shadows]

    def estimator_names(self) -> list[str]:
        return [choice.name for choice, _ in self.estimators()]
