"""``python -m heli_bringup.controller_tuning``: the validation runs behind the default gains of the baseline
controllers ``pid`` and ``lqr`` (docs/decisions.md#baseline-controllers).

Equal budget for both: one tuning parameter per axis (``pid``: the bandwidth ω of the triple pole;
``lqr``: the error weight q of the axis, its integral weighted alike), a grid of :data:`GRID_POINTS` values
per axis, coordinate search (pitch first with yaw at its starting value, then yaw with the best pitch):
2 × 7 = 14 settings per controller, each run on the same validation scenarios — cases 2 and 3, the
``realistic`` encoders, the Kalman filter in the loop, seeds 4242 and 4243 (seeds no shipped scenario, study
or comparison uses), nominal friction, 120 s. The score of an axis is its IAE from 45 s summed over the
validation runs (a run that fails scores inf). The defaults are the argmin.

    python -m heli_bringup.controller_tuning [--controllers pid,lqr] [--duration 120]
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

VALIDATION_SEEDS = (4242, 4243)
VALIDATION_CASES = (2, 3)
VALIDATION_SENSORS = "realistic"
VALIDATION_ESTIMATOR = "kalman"
GRID_POINTS = 7
# One parameter per axis and controller, the grid of each, and the value the other axis starts at.
SEARCH: dict[str, tuple[tuple[str, str], tuple[float, ...], float]] = {
    "pid": (("omega_theta_rad_s", "omega_psi_rad_s"), (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0), 2.0),
    "lqr": (("q_theta", "q_psi"), (1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7), 1e3),
}
AXES = ("theta", "psi")


@dataclass(frozen=True)
class AxisSearch:
    """The scores of one axis' grid (the other axis held) and the chosen value."""

    controller: str
    option: str
    grid: tuple[float, ...]
    scores: tuple[float, ...]  # IAE from 45 s summed over the validation runs [rad·s]

    @property
    def best(self) -> float:
        finite = [(s, g) for s, g in zip(self.scores, self.grid, strict=True) if math.isfinite(s)]
        return min(finite)[1] if finite else math.nan


def validation_configs(controller: str, options: dict[str, Any], duration_s: float) -> list[Any]:
    from heli_sim.scenario import load_scenario
    from heli_sim.shipped import shipped_scenario

    out = []
    for case in VALIDATION_CASES:
        for seed in VALIDATION_SEEDS:
            s = load_scenario(
                shipped_scenario(f"case{case}_feedforward_truth"),
                {
                    "sensors": {"preset": VALIDATION_SENSORS},
                    "seed": seed,
                    "duration_s": duration_s,
                    "estimator": VALIDATION_ESTIMATOR,
                },
                replace={"controller": {"name": controller, "options": options}},
            )
            out.append(s.config)
    return out


def scores(controller: str, settings: Sequence[dict[str, Any]], duration_s: float) -> list[tuple[float, float]]:
    """(Σ IAE θ, Σ IAE ψ) from 45 s over the validation runs, per setting; inf for an axis when a run fails.
    The runs go through the batched engine (equal to the in-process loop, tests/test_batched_controllers.py),
    one batch of validation runs per setting."""
    from heli_sim.batched import run_batched

    configs = [validation_configs(controller, options, duration_s) for options in settings]
    results = run_batched([c for group in configs for c in group])
    out = []
    per = len(configs[0])
    for i in range(len(settings)):
        total = [0.0, 0.0]
        for r in results[i * per : (i + 1) * per]:
            for j, axis in enumerate(AXES):
                value = float(r.metrics.get(f"iae_{axis}_window", math.nan)) if r.ok else math.inf
                total[j] += value if math.isfinite(value) else math.inf
        out.append((total[0], total[1]))
    return out


def tune(controller: str, duration_s: float, progress: Any = None) -> tuple[AxisSearch, AxisSearch]:
    """The coordinate search of the module docstring for one controller."""
    (opt_theta, opt_psi), grid, start = SEARCH[controller]
    theta_scores = [s[0] for s in scores(controller, [{opt_theta: g, opt_psi: start} for g in grid], duration_s)]
    theta = AxisSearch(controller, opt_theta, grid, tuple(theta_scores))
    if progress:
        progress(f"{controller} {opt_theta}: {dict(zip(grid, theta_scores, strict=True))}")
    psi_scores = [s[1] for s in scores(controller, [{opt_theta: theta.best, opt_psi: g} for g in grid], duration_s)]
    if progress:
        progress(f"{controller} {opt_psi}: {dict(zip(grid, psi_scores, strict=True))}")
    return theta, AxisSearch(controller, opt_psi, grid, tuple(psi_scores))


def table(searches: Sequence[AxisSearch]) -> str:
    lines = []
    for s in searches:
        lines.append(f"| {s.controller} `{s.option}` | " + " | ".join(f"{g:g}" for g in s.grid) + " | best |")
        lines.append("|---" * (len(s.grid) + 2) + "|")
        lines.append("| Σ IAE from 45 s [rad·s] | " + " | ".join(f"{v:.4g}" for v in s.scores) + f" | {s.best:g} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="controller_tuning", description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", default=",".join(SEARCH), help="comma-separated: pid, lqr")
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds of each validation run")
    args = ap.parse_args(argv)
    searches: list[AxisSearch] = []
    for name in args.controllers.split(","):
        if name not in SEARCH:
            print(f"error: unknown controller {name!r}; tunable: {sorted(SEARCH)}", file=sys.stderr)
            return 2
        searches.extend(tune(name, args.duration, progress=lambda line: print(line, file=sys.stderr, flush=True)))
    print(table(searches))
    return 0


if __name__ == "__main__":
    sys.exit(main())
