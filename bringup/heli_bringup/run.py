"""``run_scenario`` / ``python -m heli_bringup.run``: run one scenario file through the ROS graph.

    python -m heli_bringup.run bringup/scenarios/case1_feedforward_truth.yaml --estimator cnn --out runs/x

Exit code 0 when the run completed and the bag holds exactly N messages per per-step topic; non-zero
otherwise, with the cause printed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from heli_bringup.supervisor import EXIT_SETUP_FAILED, default_run_dir, run_scenario
from heli_common.execution import LAYOUTS, MODES
from heli_sim.scenario import ScenarioError, load_scenario

DEFAULT_RUNS_DIR = Path("runs")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="run_scenario", description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", type=Path, help="scenario YAML file")
    ap.add_argument("--estimator", help="estimator by name (overrides the scenario's 'estimator')")
    ap.add_argument(
        "--shadow",
        action="append",
        default=None,
        metavar="NAME",
        help="run this estimator in shadow too (repeatable; replaces the scenario's list)",
    )
    ap.add_argument("--duration", type=float, help="override duration_s [s]")
    ap.add_argument("--ts", type=float, help="override ts_s [s]")
    ap.add_argument("--mode", choices=MODES, help="override mode")
    ap.add_argument(
        "--layout",
        choices=LAYOUTS,
        help="override layout (separate: a process per node; composed: every node in one process)",
    )
    ap.add_argument("--out", type=Path, help="run directory (default runs/<name>-<time>)")
    ap.add_argument("--domain-id", type=int, help="use this ROS_DOMAIN_ID instead of a free one")
    return ap.parse_args(argv)


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if args.estimator:
        out["estimator"] = {"name": args.estimator}
    if args.shadow is not None:
        out["shadow_estimators"] = [{"name": n} for n in args.shadow]
    if args.duration is not None:
        out["duration_s"] = args.duration
    if args.ts is not None:
        out["ts_s"] = args.ts
    if args.mode:
        out["mode"] = args.mode
    if args.layout:
        out["layout"] = args.layout
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        scenario = load_scenario(args.scenario, overrides_from_args(args))
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_SETUP_FAILED
    run_dir = args.out or default_run_dir(DEFAULT_RUNS_DIR, scenario)
    if run_dir.exists():
        print(f"error: run directory {run_dir} exists already", file=sys.stderr)
        return EXIT_SETUP_FAILED
    result = run_scenario(scenario, run_dir, domain_id=args.domain_id)
    print(result.summary(), flush=True)
    return result.exit_code


if __name__ == "__main__":
    sys.exit(main())
