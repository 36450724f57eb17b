"""How long must the identification experiment run? The 95 % intervals ``heli-sil identify`` gives against
the experiment's duration (docs/decisions.md#identification): for each duration, hidden rigs
(:func:`heli_sim.identify_rigs.hidden_rig`) run the shipped experiment once (one bag) and are fitted; the
table gives each parameter's median relative half-width of its 95 % interval over the rigs, the worst
parameter's, and the fraction of (rig, parameter) pairs whose interval contains the truth.

    python -m heli_sim.identify_duration [--durations 30,60,120,240] [--rigs 5]

Not a test (minutes): its table is docs/decisions.md#identification's.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from heli_common.command_line import parse_args, prog
from heli_sim.grey_box import FitSettings, IdentificationError, fit
from heli_sim.identify_rigs import experiment_scenario, hidden_rig, rig_experiment


@dataclass(frozen=True)
class DurationRow:
    duration_s: float
    median_halfwidth_percent: dict[str, float]
    covered: float
    failed: int


def duration_row(duration_s: float, seeds: Sequence[int], settings: FitSettings) -> DurationRow:
    widths: dict[str, list[float]] = {}
    covered: list[bool] = []
    failed = 0
    scenario = experiment_scenario(duration_s)
    for seed in seeds:
        rig = hidden_rig(seed)
        try:
            result = fit([rig_experiment(rig, scenario, f"rig{seed}")], settings)
        except IdentificationError:
            failed += 1
            continue
        truth = rig.truth()
        for n in result.free:
            widths.setdefault(n, []).append(100.0 * result.relative_halfwidth(n))
            lo, hi = result.intervals95.get(n, (-np.inf, np.inf))
            covered.append(bool(lo <= truth[n] <= hi))
    medians = {n: float(np.median(v)) for n, v in widths.items()}
    return DurationRow(duration_s, medians, float(np.mean(covered)) if covered else float("nan"), failed)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_sim.identify_duration"), description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--durations", default="30,60,120,240", help="comma-separated durations [s]")
    ap.add_argument("--rigs", type=int, default=5, help="hidden rigs per duration (seeds 101..)")
    ap.add_argument("--segment", type=float, default=FitSettings.segment_s, help="segment length of the fit [s]")
    args = parse_args(ap, argv)
    durations = [float(d) for d in args.durations.split(",") if d.strip()]
    seeds = list(range(101, 101 + args.rigs))
    settings = FitSettings(segment_s=args.segment)
    rows = []
    for d in durations:
        rows.append(duration_row(d, seeds, settings))
        print(f"{d:g} s done", file=sys.stderr, flush=True)
    names = list(rows[0].median_halfwidth_percent)
    print(f"Median relative 95 % half-width [%] over {args.rigs} rigs (one bag each):")
    print("| duration | " + " | ".join(names) + " | worst | covered | failed |")
    print("|---:|" + "---:|" * (len(names) + 3))
    for row in rows:
        med = row.median_halfwidth_percent
        cells = [f"{med[n]:.2g}" for n in names]
        worst = max(med.values()) if med else float("nan")
        print(
            f"| {row.duration_s:g} s | "
            + " | ".join(cells)
            + f" | {worst:.2g} | {100 * row.covered:.0f} % | {row.failed} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
