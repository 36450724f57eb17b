"""heli_sil: the ``heli-sil`` command and the public Python API, above every layer of the testbed.

    import heli_sil
    scenario = heli_sil.build_scenario(name="mine", duration_s=10, estimator="cnn")
    result = heli_sil.run(scenario, "runs/mine", layout="composed")
    print(result.summary(), result.metrics().window["theta"].iae_rad_s)

The names of :mod:`heli_sil.api` (its ``__all__``) are the public API (README, "Python API"); they are loaded
when first used, so that the ``heli-sil`` command starts without them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from heli_sil.api import (
        MetricOptions,
        Run,
        RunMetrics,
        RunRecord,
        Scenario,
        ScenarioError,
        SweepError,
        SweepOutcome,
        build_scenario,
        load_scenario,
        parse_set,
        run,
        run_inprocess,
        run_sweep,
        shipped_scenario,
        with_overrides,
    )

__all__ = [
    "MetricOptions",
    "Run",
    "RunMetrics",
    "RunRecord",
    "Scenario",
    "ScenarioError",
    "SweepError",
    "SweepOutcome",
    "build_scenario",
    "load_scenario",
    "parse_set",
    "run",
    "run_inprocess",
    "run_sweep",
    "shipped_scenario",
    "with_overrides",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("heli_sil.api"), name)
    raise AttributeError(f"module 'heli_sil' has no attribute {name!r}")
