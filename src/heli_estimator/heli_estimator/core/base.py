"""The estimator contract shared by every estimator (truth oracle, integral reconstructor, CNN, MLP, DNN).

An estimator is a small stateful object:

* ``name``: the string it puts in ``Estimate.estimator``;
* ``needs_truth``: True only for the ``truth`` oracle (the node then also subscribes to plant truth);
* ``reset()``: forget all history;
* ``update(measurement, truth=None) -> Estimate``: consume Measurement(k) (sample k, see
  :mod:`heli_common.signals` for the timing convention) and return Estimate(k), computed from
  measurements 0..k only.

Estimators are registered by name in :data:`ESTIMATOR_FACTORIES` (see :func:`register` and
:func:`make_estimator`), so the bringup and the in-process loop pick one by name.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Protocol

from heli_common.signals import Estimate, Measurement, PlantTruth


class Estimator(Protocol):
    name: str
    needs_truth: bool

    def reset(self) -> None: ...

    def update(self, measurement: Measurement, truth: PlantTruth | None = None) -> Estimate: ...


EstimatorFactory = Callable[..., Estimator]
ESTIMATOR_FACTORIES: dict[str, EstimatorFactory] = {}
ESTIMATORS_NEEDING_TRUTH: set[str] = set()


def register(name: str, *, needs_truth: bool = False) -> Callable[[EstimatorFactory], EstimatorFactory]:
    """Decorator: register a factory ``f(ts_s: float, params: HeliParams, **options) -> Estimator``.

    ``needs_truth`` marks the oracle, so that the graph can be wired (plant truth subscription) without
    building the estimator."""

    def deco(factory: EstimatorFactory) -> EstimatorFactory:
        ESTIMATOR_FACTORIES[name] = factory
        if needs_truth:
            ESTIMATORS_NEEDING_TRUTH.add(name)
        return factory

    return deco


def known_estimators() -> dict[str, EstimatorFactory]:
    """All registered estimator factories by name."""
    from heli_estimator.core import registry  # noqa: F401  (registers built-in estimators)

    return dict(ESTIMATOR_FACTORIES)


def needs_truth(name: str) -> bool:
    known_estimators()
    return name in ESTIMATORS_NEEDING_TRUTH


def make_estimator(name: str, *, ts_s: float, params, options: Mapping[str, Any] | None = None) -> Estimator:
    """Build an estimator by name; unknown names are an error listing the known ones."""
    # Import the modules that register estimators (kept lazy so that importing base stays cheap).
    from heli_estimator.core import registry  # noqa: F401  (registers built-in estimators)

    if name not in ESTIMATOR_FACTORIES:
        raise ValueError(f"unknown estimator {name!r}; known: {sorted(ESTIMATOR_FACTORIES)}")
    return ESTIMATOR_FACTORIES[name](ts_s=ts_s, params=params, **dict(options or {}))
