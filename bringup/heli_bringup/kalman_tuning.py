"""``python -m heli_bringup.kalman_tuning``: the validation runs behind the ``kalman`` estimator's default
process noise (docs/decisions.md#kalman-tuning).

For each validation scenario (cases 2 and 3, truth scheme, realistic encoders, seed 4242 — a seed no shipped
scenario uses) the in-process loop runs once; the backward difference and the Kalman filter with every σ_a
of the grid (both axes) are replayed on its measurements; the table is the velocity RMSE from
``--from-s`` relative to the backward difference of the same run, averaged over the scenarios. The defaults
are the argmin per axis.

    python -m heli_bringup.kalman_tuning [--duration 120] [--grid 0.01,0.02,...]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.record import RunRecord, Table
from heli_common.signals import AXES

VALIDATION_SEED = 4242
VALIDATION_CASES = ("case2_feedforward_truth", "case3_feedforward_truth")
VALIDATION_SENSORS = "realistic"
DEFAULT_GRID = (0.01, 0.02, 0.03, 0.07, 0.1, 0.15, 0.2, 0.5, 1.0, 10.0)


@dataclass(frozen=True)
class TuningResult:
    """Velocity RMSE ÷ backward difference per σ_a (rows) and axis (columns), averaged over the runs."""

    grid: tuple[float, ...]
    relative_rmse: np.ndarray  # (len(grid), 2)

    def best(self) -> dict[str, float]:
        return {axis: self.grid[int(np.argmin(self.relative_rmse[:, j]))] for j, axis in enumerate(AXES)}


def velocity_rmse(estimate: Table, truth: Table, first: int) -> np.ndarray:
    return np.array(
        [np.sqrt(np.mean((estimate[f"{a}_dot_rad_s"][first:] - truth[f"{a}_dot_rad_s"][first:]) ** 2)) for a in AXES]
    )


def replayed_rmse(
    record: RunRecord, ts_s: float, sensors: Any, first: int, name: str, options: dict[str, float] | None = None
) -> np.ndarray:
    """θ̇, ψ̇ RMSE from sample ``first`` of estimator ``name`` replayed on the record's measurements."""
    from heli_estimator.core.registry import make_estimator
    from heli_sim.closed_loop import replay_estimator

    assert record.truth is not None
    est = make_estimator(name, ts_s=ts_s, params=HeliParams(), sensors=sensors, options=options)
    return velocity_rmse(replay_estimator(est, record, ts_s), record.truth, first)


def tune(duration_s: float, grid: tuple[float, ...], from_s: float) -> TuningResult:
    from heli_sim.scenario import load_scenario
    from heli_sim.scenario_run import run_inprocess
    from heli_sim.shipped import shipped_scenario

    ratios = []
    for name in VALIDATION_CASES:
        s = load_scenario(
            shipped_scenario(name),
            {"sensors": {"preset": VALIDATION_SENSORS}, "seed": VALIDATION_SEED, "duration_s": duration_s},
        )
        record = run_inprocess(s.config)
        args = (record, s.ts_s, s.config.plant.config.sensors, int(round(from_s / s.ts_s)))
        floor = replayed_rmse(*args, "backward_difference")
        ratios.append(
            [
                replayed_rmse(*args, "kalman", {"accel_stddev_theta_rad_s2": g, "accel_stddev_psi_rad_s2": g}) / floor
                for g in grid
            ]
        )
    return TuningResult(tuple(grid), np.mean(np.asarray(ratios), axis=0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="kalman_tuning", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds of each validation run")
    ap.add_argument("--from-s", type=float, default=5.0, help="RMSE from this time [s]")
    ap.add_argument("--grid", default=",".join(f"{g:g}" for g in DEFAULT_GRID), help="σ_a values, comma-separated")
    args = ap.parse_args(argv)
    grid = tuple(float(v) for v in args.grid.split(","))
    result = tune(args.duration, grid, args.from_s)
    print("| σ_a [rad/s²/√Hz] | " + " | ".join(f"{g:g}" for g in grid) + " |")
    print("|---" * (len(grid) + 1) + "|")
    for j, axis in enumerate(AXES):
        print(f"| {axis} RMSE ÷ difference | " + " | ".join(f"{v:.2f}" for v in result.relative_rmse[:, j]) + " |")
    print("best: " + ", ".join(f"{axis} {g:g}" for axis, g in result.best().items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
