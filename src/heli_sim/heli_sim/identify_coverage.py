"""Do the 95 % intervals of ``heli-sil identify`` contain the truth? A study over hidden rigs
(docs/decisions.md#identification): for each rig (:func:`heli_sim.identify_rigs.hidden_rig`: ±25 % on every
identifiable parameter, its own encoders and rotor lags) the shipped identification experiment is run twice
in process (two excitations: the shipped steps and another seed's), both fitted together as identify fits
two bags, and a third run (a third seed) is held out; the study counts the (rig, parameter) pairs whose
interval contains the true value and reports each parameter's median relative error and half-width, and the
held-out fit %.

    python -m heli_sim.identify_coverage --rigs 20 [--duration 120] [--out runs/identify-coverage.json]

Not a test (minutes of simulation and fitting): its result is quoted in docs/decisions.md#identification.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.command_line import parse_args, prog
from heli_sim.grey_box import FitSettings, IdentificationError, fit, validate
from heli_sim.identify_experiment import SHIPPED_SEED, identification_steps
from heli_sim.identify_rigs import experiment_scenario, hidden_rig, rig_experiment

FIT_SEEDS = (SHIPPED_SEED, SHIPPED_SEED + 1)  # the shipped excitation and a second one: two bags
HELD_OUT_SEED = SHIPPED_SEED + 2


def study_rig(seed: int, duration_s: float | None, settings: FitSettings) -> dict[str, Any]:
    """One rig: fit two runs, validate on a third; per parameter the truth, estimate, interval and whether
    it covers."""
    rig = hidden_rig(seed)
    scenarios = [experiment_scenario(duration_s, identification_steps(seed=s)) for s in (*FIT_SEEDS, HELD_OUT_SEED)]
    exps = [
        rig_experiment(rig, sc, f"rig{seed}-steps{s}")
        for sc, s in zip(scenarios, (*FIT_SEEDS, HELD_OUT_SEED), strict=True)
    ]
    t0 = time.perf_counter()
    try:
        result = fit(exps[:2], settings)
    except IdentificationError as exc:
        return {"rig": seed, "error": str(exc)}
    wall = time.perf_counter() - t0
    held = validate(result.model, exps[2:], settings)
    truth = rig.truth()
    params = {}
    for n in result.free:
        lo, hi = result.intervals95.get(n, (-np.inf, np.inf))
        params[n] = {
            "true": truth[n],
            "estimate": result.values[n],
            "interval95": [lo, hi],
            "covered": bool(lo <= truth[n] <= hi),
            "relative_error": abs(result.values[n] / truth[n] - 1.0),
            "relative_halfwidth": result.relative_halfwidth(n),
            "z": (result.values[n] - truth[n]) / result.stddev[n] if result.stddev[n] > 0 else float("inf"),
        }
    return {
        "rig": seed,
        "encoders": list(rig.counts),
        "tau_s": list(rig.tau_s),
        "fit_time_s": wall,
        "fit_percent": [f.tolist() for f in result.fit_percent],
        "held_out_fit_percent": [f.tolist() for f in held.fit_percent],
        "parameters": params,
    }


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if "parameters" in r]
    names = list(ok[0]["parameters"]) if ok else []
    pairs = [(r["rig"], n, r["parameters"][n]["covered"]) for r in ok for n in names]
    per = {
        n: {
            "covered": float(np.mean([r["parameters"][n]["covered"] for r in ok])),
            "median_relative_error_percent": 100.0
            * float(np.median([r["parameters"][n]["relative_error"] for r in ok])),
            "median_relative_halfwidth_percent": 100.0
            * float(np.median([r["parameters"][n]["relative_halfwidth"] for r in ok])),
        }
        for n in names
    }
    held = np.array([r["held_out_fit_percent"][0] for r in ok]) if ok else np.zeros((0, 2))
    return {
        "rigs": len(rows),
        "failed": [r for r in rows if "error" in r],
        "coverage": float(np.mean([c for *_, c in pairs])) if pairs else float("nan"),
        "pairs": len(pairs),
        "per_parameter": per,
        "held_out_fit_percent_min": held.min(axis=0).tolist() if held.size else [],
        "fit_time_s_median": float(np.median([r["fit_time_s"] for r in ok])) if ok else float("nan"),
    }


def markdown(summary: dict[str, Any]) -> str:
    lines = [
        f"Coverage of the 95 % intervals: {100 * summary['coverage']:.1f} % of {summary['pairs']} (rig, parameter) "
        f"pairs over {summary['rigs']} rigs ({len(summary['failed'])} fits failed); held-out fit ≥ "
        + " / ".join(f"{v:.2f} %" for v in summary["held_out_fit_percent_min"])
        + " (θ / ψ, worst rig).",
        "",
        "| parameter | covered | median relative error | median 95 % half-width |",
        "|---|---:|---:|---:|",
    ]
    for n, v in summary["per_parameter"].items():
        lines.append(
            f"| {n} | {100 * v['covered']:.0f} % | {v['median_relative_error_percent']:.3g} % | "
            f"{v['median_relative_halfwidth_percent']:.3g} % |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_sim.identify_coverage"), description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--rigs", type=int, default=20, help="number of hidden rigs (seeds 1..N)")
    ap.add_argument("--first", type=int, default=1, help="seed of the first rig")
    ap.add_argument("--duration", type=float, help="duration of each run [s] (default: the shipped experiment's)")
    ap.add_argument("--segment", type=float, default=FitSettings.segment_s, help="segment length of the fit [s]")
    ap.add_argument("--out", type=Path, help="write every rig's numbers and the summary as JSON here")
    args = parse_args(ap, argv)
    settings = FitSettings(segment_s=args.segment)
    rows = []
    for seed in range(args.first, args.first + args.rigs):
        row = study_rig(seed, args.duration, settings)
        rows.append(row)
        if "error" in row:
            print(f"rig {seed}: {row['error']}", flush=True)
            continue
        covered = sum(p["covered"] for p in row["parameters"].values())
        print(
            f"rig {seed}: {covered}/{len(row['parameters'])} covered, fit {row['fit_time_s']:.1f} s, held-out fit "
            + " / ".join(f"{v:.2f}" for v in row["held_out_fit_percent"][0]),
            flush=True,
        )
    summary = summarise(rows)
    print(markdown(summary))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"summary": summary, "rigs": rows}, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
