"""``make bench``: how long a run takes to stop after a fault, measured where timings belong (tests only check
a generous bound, ``tests/test_graph_faults.py``).

    python -m heli_bringup.bench_stops [--trials 4] [--duration 600] [--seed 1] [--targets plant,...] [--out runs/]

Each target process (the loop nodes, the recorder, the bringup itself) is SIGKILLed at seeded random moments
of a CNN-scheme run by :mod:`heli_bringup.fault_trials`; per trial the stop time is the supervisor's
``stop_s`` (from the failure to every process stopped), for the bringup the time its orphaned children take
to exit. The table gives p50 / max per target beside :data:`STOP_TARGET_S`, the trials above it, and whether
every fault was named and left no process behind; the rows go to ``runs/bench-stops-<time>.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import tempfile
from datetime import datetime
from pathlib import Path

from heli_bringup.fault_trials import KILL_WINDOW_S, TARGETS, TrialRow, bringup_trial, loop_node_trial

__all__ = ["STOP_TARGET_S", "main", "run_trials", "summary_rows"]

STOP_TARGET_S = 1.5  # every stop after a fault within this (issue 14: 20 trials)


def run_trials(targets: list[str], trials: int, duration_s: float, seed: int, tmp: Path) -> list[TrialRow]:
    """``trials`` SIGKILL trials per target, each at a seeded moment of :data:`KILL_WINDOW_S` after the start."""
    rng = random.Random(seed)
    rows: list[TrialRow] = []
    for target in targets:
        for _ in range(trials):
            delay = rng.uniform(*KILL_WINDOW_S)
            rows.append(
                bringup_trial(delay, duration_s, tmp)
                if target == "bringup"
                else loop_node_trial(target, delay, duration_s, tmp)
            )
            print(f"  {target}: stop {rows[-1]['stop_s']:.2f} s, exit {rows[-1]['exit_code']}", flush=True)
    return rows


def summary_rows(rows: list[TrialRow]) -> list[dict[str, object]]:
    """Per target: trials, stop p50 / max [s], trials over :data:`STOP_TARGET_S`, all named, orphans."""
    out: list[dict[str, object]] = []
    for target in dict.fromkeys(r["target"] for r in rows):
        rs = [r for r in rows if r["target"] == target]
        stops = [float(r["stop_s"]) for r in rs]
        out.append(
            {
                "target": target,
                "trials": len(rs),
                "stop_p50_s": statistics.median(stops),
                "stop_max_s": max(stops),
                "over_target": sum(1 for s in stops if not s <= STOP_TARGET_S),
                "all_named": all(r["killed"] and r["exit_code"] != 0 and r["named"] for r in rs),
                "orphans": sum(int(r["orphans"]) for r in rs),
            }
        )
    return out


def _finite(row: TrialRow | dict[str, object]) -> dict[str, object]:
    """A row for JSON: an infinite stop time (the orphans never exited) as null."""
    return {k: None if isinstance(v, float) and math.isinf(v) else v for k, v in row.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m heli_bringup.bench_stops", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=4, help="trials per target (default 4: 20 in all)")
    ap.add_argument(
        "--duration",
        type=float,
        default=600.0,
        help="the run's simulated length [s] (default 600: far longer than the kill window on any machine)",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--targets", default=",".join(TARGETS), help=f"comma-separated, of {','.join(TARGETS)}")
    ap.add_argument("--out", type=Path, default=Path("runs"), help="directory of the JSON table")
    args = ap.parse_args(argv)
    targets = [t for t in args.targets.split(",") if t]
    unknown = sorted(set(targets) - set(TARGETS))
    if unknown or args.trials < 1:
        print(f"error: unknown target(s) {unknown} or --trials < 1", file=sys.stderr)
        return 3
    print(f"stop after a SIGKILL: {args.trials} trial(s) per target, target ≤ {STOP_TARGET_S:g} s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        rows = run_trials(targets, args.trials, args.duration, args.seed, Path(tmp))
    summary = summary_rows(rows)
    print(f"\n| process killed | trials | stop p50 / max [s] | over {STOP_TARGET_S:g} s | named, exit ≠ 0 | orphans |")
    print("|---|---|---|---|---|---|")
    for s in summary:
        print(
            f"| {s['target']} | {s['trials']} | {s['stop_p50_s']:.2f} / {s['stop_max_s']:.2f} | {s['over_target']} | "
            f"{'all' if s['all_named'] else 'NOT all'} | {s['orphans']} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-stops-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"
    table = {
        "stop_target_s": STOP_TARGET_S,
        "summary": [_finite(s) for s in summary],
        "trials": [_finite(r) for r in rows],
    }
    path.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
