"""The estimator contract shared by every estimator (truth oracle, integral reconstructor, CNN, MLP, DNN, and
a user's own), and the catalogue entry that names one.

An estimator is a small stateful object:

* ``name``: the string it puts in ``Estimate.estimator``;
* ``needs_truth``: True only for the ``truth`` oracle (the node then also subscribes to plant truth);
* ``reset()``: forget all history;
* ``update(measurement, truth=None) -> Estimate``: consume Measurement(k) (sample k, see
  :mod:`heli_common.signals` for the timing convention) and return Estimate(k), computed from
  measurements 0..k only.

An :class:`EstimatorEntry` is what a run names: the factory, whether it reads plant truth (so the graph can be
wired without building the estimator), and its options as :class:`~heli_common.paramspec.ParamSpec` — the
estimator node declares each as a ROS parameter ``options.<name>``. The catalogue of built-in entries and the
discovery of third-party ones is :mod:`heli_estimator.core.registry`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from heli_common.params import HeliParams
from heli_common.paramspec import ParamSpec, resolve_options
from heli_common.sensing import SensorConfig
from heli_common.signals import Estimate, Measurement, PlantTruth

OPTION_PREFIX = "options."


def velocity_estimate(
    measurement: Measurement, theta_dot: float, psi_dot: float, params: HeliParams, name: str, warmed_up: bool = True
) -> Estimate:
    """Estimate(k) of an estimator that estimates velocities: β̂ = B̄·velocity with the nominal friction
    constants B̄ of ``params`` (eq. (7) read backwards)."""
    return Estimate(
        measurement.step,
        measurement.t_s,
        params.b_theta_nms_rad * theta_dot,
        params.b_psi_nms_rad * psi_dot,
        theta_dot,
        psi_dot,
        name,
        warmed_up,
    )


class Estimator(Protocol):
    name: str
    needs_truth: bool

    def reset(self) -> None: ...

    def update(self, measurement: Measurement, truth: PlantTruth | None = None) -> Estimate: ...


EstimatorFactory = Callable[..., Estimator]


@dataclass(frozen=True)
class LazyFactory:
    """A factory named by module and function, imported when first called: the catalogue lists every built-in
    estimator without loading its kernels (numba, torch) in a process that only names or validates them
    (docs/decisions.md#start-up). Picklable, like the function it names."""

    module: str
    function: str

    def __call__(self, **kwargs: Any) -> Estimator:
        factory: EstimatorFactory = getattr(importlib.import_module(self.module), self.function)
        return factory(**kwargs)


WARM_UP_STEPS = 2  # steps 0 and 1: the difference, Kalman and Levant kernels run from the second sample on


def warm_up(estimator: Estimator) -> None:
    """Two throwaway updates (steps 0 and 1, the rig at rest at zero) and a reset: the compiled kernels' JIT
    load (1-4 s under load) happens when the estimator is built, before its node reports ready, not inside
    the run's first estimates (where it also delays any stop by as much). Like the plant node's throwaway
    period and :class:`heli_estimator.core.learned.AxisModel`'s throwaway forward pass."""
    for step in range(WARM_UP_STEPS):
        measurement = Measurement(step, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        truth = PlantTruth(step, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) if estimator.needs_truth else None
        estimator.update(measurement, truth)
    estimator.reset()


@dataclass(frozen=True)
class EstimatorEntry:
    """One estimator a run can name: ``factory(ts_s=..., params=..., **options) -> Estimator``."""

    name: str
    factory: EstimatorFactory
    description: str
    needs_truth: bool = False
    options: tuple[ParamSpec, ...] = ()
    uses_sensors: bool = False  # the factory also takes ``sensors=SensorConfig`` (the run's sensor data sheet)

    def resolve_options(self, options: Mapping[str, Any] | None, where: str = "options") -> dict[str, Any]:
        """Every option of this estimator, validated, defaults filled in
        (:func:`heli_common.paramspec.resolve_options`)."""
        return resolve_options(self.options, options, "estimator", self.name, where)

    def build(
        self,
        *,
        ts_s: float,
        params: HeliParams,
        options: Mapping[str, Any] | None = None,
        sensors: SensorConfig | None = None,
    ) -> Estimator:
        """The estimator, from resolved options (an empty string option means "the estimator's default");
        ``sensors`` (default: exact) is passed on when the entry ``uses_sensors``."""
        resolved = {k: v for k, v in self.resolve_options(options).items() if v != ""}
        if self.uses_sensors:
            resolved["sensors"] = sensors if sensors is not None else SensorConfig()
        return self.factory(ts_s=ts_s, params=params, **resolved)
