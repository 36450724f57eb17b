"""Tail-rotor incidence disturbance φ(t), the three cases of Section IV-B (our definitions,
docs/decisions.md#disturbance-cases).

* case 1: φ ≡ 0.
* case 2: random steps, seeded: amplitude ±U[0.10, 0.35] rad (random sign), duration U[1, 4] s, gaps
  U[3, 10] s between steps, first step starting at U[5, 5 + gap] s, i.e. not before 5 s. Edges are rounded
  to the integration grid ``dt_s`` so that no RK4 step straddles a discontinuity.
* case 3: constant oscillation φ(t) = 0.3 sin(2π·0.5·t) rad.

Every case is a pure function of time once constructed; the same seed gives the same schedule.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from heli_plant.core.kernels import phi_at

CASE_NONE = 1
CASE_RANDOM_STEPS = 2
CASE_SINUSOID = 3

STEP_AMPLITUDE_RANGE_RAD = (0.10, 0.35)
STEP_DURATION_RANGE_S = (1.0, 4.0)
STEP_GAP_RANGE_S = (3.0, 10.0)
STEP_FIRST_AFTER_S = 5.0
SINUSOID_AMPLITUDE_RAD = 0.3
SINUSOID_FREQUENCY_HZ = 0.5
_EMPTY = np.zeros(0)


class Disturbance:
    """φ(t) in rad, evaluated by the plant kernel's :func:`~heli_plant.core.kernels.phi_at` (the one
    definition every engine samples). Subclasses implement :meth:`kernel_args`."""

    case: int = 0

    def phi_rad(self, t_s: float) -> float:
        args = self.__dict__.get("_args")
        if args is None:
            args = self.__dict__["_args"] = self.kernel_args()
        kind, amp, freq, starts, ends, amps = args
        return float(phi_at(kind, amp, freq, starts, ends, amps, t_s))

    def phi_array(self, t_s: np.ndarray) -> np.ndarray:
        return np.array([self.phi_rad(float(t)) for t in np.asarray(t_s, dtype=float)])

    def kernel_args(self) -> tuple[int, float, float, np.ndarray, np.ndarray, np.ndarray]:
        """φ(t) as the compiled plant kernel evaluates it (:mod:`heli_plant.core.kernels`): kind,
        sinusoid amplitude and frequency, step starts, ends and amplitudes."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        return {"case": self.case}


@dataclass
class NoDisturbance(Disturbance):
    case: int = CASE_NONE

    def kernel_args(self) -> tuple[int, float, float, np.ndarray, np.ndarray, np.ndarray]:
        return (CASE_NONE, 0.0, 0.0, _EMPTY, _EMPTY, _EMPTY)


@dataclass
class SinusoidDisturbance(Disturbance):
    amplitude_rad: float = SINUSOID_AMPLITUDE_RAD
    frequency_hz: float = SINUSOID_FREQUENCY_HZ
    case: int = CASE_SINUSOID

    def kernel_args(self) -> tuple[int, float, float, np.ndarray, np.ndarray, np.ndarray]:
        return (CASE_SINUSOID, self.amplitude_rad, self.frequency_hz, _EMPTY, _EMPTY, _EMPTY)

    def describe(self) -> dict[str, Any]:
        return {"case": self.case, "amplitude_rad": self.amplitude_rad, "frequency_hz": self.frequency_hz}


@dataclass
class RandomStepDisturbance(Disturbance):
    """Piecewise-constant φ: zero except on [start_i, end_i) where it equals amplitude_i."""

    seed: int
    duration_s: float
    dt_s: float = 1e-3
    amplitude_range_rad: tuple[float, float] = STEP_AMPLITUDE_RANGE_RAD
    step_duration_range_s: tuple[float, float] = STEP_DURATION_RANGE_S
    gap_range_s: tuple[float, float] = STEP_GAP_RANGE_S
    first_after_s: float = STEP_FIRST_AFTER_S
    case: int = CASE_RANDOM_STEPS
    steps: list[tuple[float, float, float]] = field(init=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        t = self.first_after_s + rng.uniform(0.0, self.gap_range_s[0])
        steps: list[tuple[float, float, float]] = []
        while t < self.duration_s:
            length = rng.uniform(*self.step_duration_range_s)
            amplitude = rng.uniform(*self.amplitude_range_rad) * (1.0 if rng.random() < 0.5 else -1.0)
            start = self._to_grid(t)
            end = self._to_grid(t + length)
            steps.append((start, end, float(amplitude)))
            t = t + length + rng.uniform(*self.gap_range_s)
        self.steps = steps

    def _to_grid(self, t_s: float) -> float:
        return round(t_s / self.dt_s) * self.dt_s

    def kernel_args(self) -> tuple[int, float, float, np.ndarray, np.ndarray, np.ndarray]:
        columns = np.array(self.steps, dtype=float).reshape(-1, 3)
        return (
            CASE_RANDOM_STEPS,
            0.0,
            0.0,
            np.ascontiguousarray(columns[:, 0]),
            np.ascontiguousarray(columns[:, 1]),
            np.ascontiguousarray(columns[:, 2]),
        )

    def describe(self) -> dict[str, Any]:
        return {"case": self.case, "seed": self.seed, "steps": [list(s) for s in self.steps]}


def make_disturbance(
    case: int, *, seed: int = 0, duration_s: float = 120.0, dt_s: float = 1e-3, options: Mapping[str, Any] | None = None
) -> Disturbance:
    """Build disturbance case 1, 2 or 3; ``options`` override the case's documented constants."""
    options = dict(options or {})
    if case == CASE_NONE:
        if options:
            raise ValueError(f"disturbance case 1 takes no options, got {sorted(options)}")
        return NoDisturbance()
    if case == CASE_RANDOM_STEPS:
        allowed = {"amplitude_range_rad", "step_duration_range_s", "gap_range_s", "first_after_s"}
        bad = sorted(set(options) - allowed)
        if bad:
            raise ValueError(f"disturbance case 2: unknown option(s) {bad}; known: {sorted(allowed)}")
        kw: dict[str, Any] = {
            k: (tuple(float(x) for x in v) if isinstance(v, (list, tuple)) else float(v)) for k, v in options.items()
        }
        return RandomStepDisturbance(seed=int(seed), duration_s=float(duration_s), dt_s=float(dt_s), **kw)
    if case == CASE_SINUSOID:
        allowed = {"amplitude_rad", "frequency_hz"}
        bad = sorted(set(options) - allowed)
        if bad:
            raise ValueError(f"disturbance case 3: unknown option(s) {bad}; known: {sorted(allowed)}")
        floats: dict[str, Any] = {k: float(v) for k, v in options.items()}  # names checked above
        return SinusoidDisturbance(**floats)
    raise ValueError(f"disturbance case must be 1, 2 or 3, got {case!r}")
