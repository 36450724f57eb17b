"""A run, typed: what the in-process simulation steps and what the ROS nodes are configured with.

A scenario file is turned into a :class:`RunConfig` once (by :mod:`heli_sim.scenario`); the in-process
loop (:func:`heli_sim.scenario_run.run_inprocess`) steps it, and the bringup hands the same values to the
nodes as declared ROS parameters (:meth:`RunConfig.node_parameters`). No YAML inside a run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from heli_controller.core.controller import ControllerConfig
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
class RunConfig:
    """Everything that decides the numbers of a run (timing, plant, loop, estimators)."""

    ts_s: float
    n_steps: int
    plant: PlantSetup
    plant_parameters: Mapping[str, Any]  # the plant node's validated parameters (PlantSetup's source)
    loop: str
    controller: ControllerConfig | None = None
    scripted: Mapping[str, Any] = field(default_factory=dict)  # scripted commander parameters (validated)
    estimator: EstimatorChoice | None = None
    shadows: tuple[EstimatorChoice, ...] = ()

    def __post_init__(self) -> None:
        if self.loop not in LOOP_TYPES:
            raise ValueError(f"RunConfig.loop must be one of {list(LOOP_TYPES)}, got {self.loop!r}")
        if self.loop == LOOP_CONTROLLER and self.controller is None:
            raise ValueError("RunConfig: loop 'controller' needs a ControllerConfig")
        if self.controller is not None and self.controller.needs_estimate and self.estimator is None:
            raise ValueError(f"scheme {self.controller.scheme!r} needs an estimator")

    def estimators(self) -> list[tuple[EstimatorChoice, bool]]:
        """(choice, in shadow) for the estimator in the loop and each shadow."""
        return ([(self.estimator, False)] if self.estimator else []) + [(c, True) for c in self.shadows]

    def estimator_names(self) -> list[str]:
        return [choice.name for choice, _ in self.estimators()]
