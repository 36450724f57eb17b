"""The shipped identification experiment's excitation: staggered random steps of θ* and ψ*, tracked by a
stabilising feedback (docs/decisions.md#identification).

Why steps under feedback: a rig cannot fly pitch open loop above the horizontal (every θ > 0 equilibrium of
eq. (6) is unstable), so the catalogue's ``pid`` keeps it in range while the reference moves. Each step makes
the feedback kick the PWM (fast input changes: what separates the rotor lag τ from the inertias); the two
axes step at different times, so U_θ and U_ψ vary independently (what separates the cross-couplings k_yp,
k_py from the direct gains); the pitch levels span [−0.5, 0.5] rad, so gravity's cos θ, the yaw inertia's
m L² cos² θ and the Coriolis coupling vary (what pins the yaw axis' scale, which otherwise only ratios fix).

    python -m heli_sim.identify_experiment [--duration 300] [--seed 24]

prints the ``reference:`` block of ``bringup/scenarios/identification_steps.yaml`` (the shipped file holds
this function's output for :data:`SHIPPED_SEED` over :data:`SHIPPED_SPAN_S`, so a longer run with
``--set duration_s=...`` stays excited; tests/test_identify.py checks the two agree).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from heli_common.command_line import parse_args, prog

SHIPPED_SEED = 24
SHIPPED_SPAN_S = 300.0
THETA_RANGE_RAD = (-0.5, 0.5)
PSI_RANGE_RAD = (-0.6, 0.6)
HOLD_RANGE_S = (0.4, 1.25)  # between two steps (of either axis): each axis holds 0.8–2.5 s
SETTLE_S = 1.0  # the first step after this long at (0, 0)
TIME_RESOLUTION_S = 0.01
VALUE_DECIMALS = 3


def identification_steps(
    duration_s: float = SHIPPED_SPAN_S,
    seed: int = SHIPPED_SEED,
    theta_range: tuple[float, float] = THETA_RANGE_RAD,
    psi_range: tuple[float, float] = PSI_RANGE_RAD,
    hold_range: tuple[float, float] = HOLD_RANGE_S,
) -> dict[str, Any]:
    """A ``steps`` reference mapping (``{kind: steps, t_s, theta_rad, psi_rad}``): from (0, 0), after
    :data:`SETTLE_S`, θ* and ψ* step in turn to levels drawn uniformly from their ranges, the time between two
    steps drawn uniformly from ``hold_range``, until ``duration_s``."""
    rng = np.random.default_rng(seed)
    t_s, theta, psi = [0.0], [0.0], [0.0]
    t, axis = SETTLE_S, 0
    level = [0.0, 0.0]
    while t < duration_s:
        span = theta_range if axis == 0 else psi_range
        level[axis] = round(float(rng.uniform(*span)), VALUE_DECIMALS)
        t_s.append(round(t / TIME_RESOLUTION_S) * TIME_RESOLUTION_S)
        theta.append(level[0])
        psi.append(level[1])
        axis = 1 - axis
        t += float(rng.uniform(*hold_range))
    return {"kind": "steps", "t_s": [round(v, 2) for v in t_s], "theta_rad": theta, "psi_rad": psi}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_sim.identify_experiment"), description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--duration", type=float, default=SHIPPED_SPAN_S, help="span of the steps [s]")
    ap.add_argument("--seed", type=int, default=SHIPPED_SEED, help="seed of the levels and times")
    args = parse_args(ap, argv)
    reference = identification_steps(args.duration, args.seed)
    sys.stdout.write(yaml.safe_dump({"reference": reference}, sort_keys=False, default_flow_style=None, width=118))
    return 0


if __name__ == "__main__":
    sys.exit(main())
