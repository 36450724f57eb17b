"""The objective of ``heli-sil tune``: a trial's score from its runs on the validation plants (pure).

Per plant p (a run of the trial and, with a reference, the reference method's run on the same plant: the same
``pair_id``),

    s_p = mean over the metrics m of  m_p / m_p(reference)      (or m_p itself without a reference),

e.g. the IAE from 45 s of both axes, each as a multiple of the truth oracle's (the paper's scheme fed by the
plant's true velocities) on that plant: dimensionless, θ and ψ weighed alike, an easy plant as much as a hard
one. A run that failed, a non-finite metric, and any s_p above ``failure_score`` score ``failure_score``
(a diverged run does not swamp the sampler's model). Over the plants (:func:`aggregate`):

* ``mean``: the mean of the s_p;
* ``cvar``: the mean of the worst ⌈cvar_fraction · P⌉ of them (:func:`heli_sweep.stats.cvar`), for a tuning
  that looks at the bad plants.

Lower is better (the study minimises).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from heli_common.execution import STATUS_OK
from heli_sweep.stats import cvar

AGGREGATES = ("mean", "cvar")
DEFAULT_METRICS = ("iae_theta_window", "iae_psi_window")


@dataclass(frozen=True)
class ObjectiveSpec:
    """``objective`` of a tune file."""

    metrics: tuple[str, ...] = DEFAULT_METRICS
    reference: dict[str, Any] | None = None  # the reference method's scenario overrides (None: raw metrics)
    aggregate: str = AGGREGATES[0]
    cvar_fraction: float = 0.1
    failure_score: float = 100.0

    def describe(self) -> str:
        """One sentence for the report."""
        metrics = ", ".join(self.metrics)
        per_plant = f"mean of ({metrics})" + (
            f" each ÷ the reference's ({_method_name(self.reference)}) on the same plant" if self.reference else ""
        )
        over = (
            "the mean over the plants"
            if self.aggregate == "mean"
            else f"the mean of the worst {self.cvar_fraction:.0%} of the plants (CVaR)"
        )
        return (
            f"{over} of the per-plant score = {per_plant}; a failed run or a score above "
            f"{self.failure_score:g} scores {self.failure_score:g}; lower is better"
        )


def _method_name(method: Mapping[str, Any] | None) -> str:
    if not method:
        return "—"
    controller = method["controller"]["name"]
    estimator = method.get("estimator")
    name = estimator if isinstance(estimator, str) or estimator is None else estimator.get("name")
    return f"{controller} + {name}" if name else controller


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def plant_score(row: Mapping[str, Any] | None, reference: Mapping[str, Any] | None, spec: ObjectiveSpec) -> float:
    """s_p of one plant (module docstring) from the trial's row and the reference's (None without one)."""
    cap = spec.failure_score
    if row is None or row.get("status") != STATUS_OK:
        return cap
    parts = []
    for m in spec.metrics:
        raw = row.get(m)
        if not _finite(raw):
            return cap
        value = float(raw)  # type: ignore[arg-type]
        if spec.reference is not None:
            den = None if reference is None else reference.get(m)
            if not _finite(den) or not float(den) > 0.0:  # type: ignore[arg-type]
                raise ValueError(f"the reference has no positive {m} on plant {row.get('pair_id')}")
            value /= float(den)  # type: ignore[arg-type]
        parts.append(value)
    score = float(np.mean(parts))
    return min(score, cap) if math.isfinite(score) else cap


def aggregate(scores: Sequence[float], spec: ObjectiveSpec) -> float:
    """The trial's objective from its plants' scores."""
    if not scores:
        raise ValueError("a trial needs at least one plant")
    if spec.aggregate == "cvar":
        return cvar(scores, spec.cvar_fraction)
    return float(np.mean(scores))
