"""``heli-sil run`` / ``python -m heli_bringup.run``: run one scenario file through the ROS graph.

    heli-sil run bringup/scenarios/case1_feedforward_truth.yaml --estimator cnn --set plant.disturbance_case=3
    heli-sil run case2_feedforward_cnn --controller lqr --print-scenario     # a shipped scenario by name
    heli-sil run case2_feedforward_cnn --mode realtime --rt --set realtime.cpus=[1]

``--set KEY=VALUE`` (repeatable) overrides one field of the file, dotted, the value read as YAML; it is
validated like the file's fields (a mistake: one line, exit 3). ``--print-scenario`` prints the resolved
scenario and exits. ``--rt`` sets the scenario field ``realtime`` to SCHED_FIFO priority 50, mlockall and the
garbage collector frozen and at safe points for the loop's processes (``--set realtime.X=...`` adjusts it;
heli_common.realtime); each process says in one line what it could apply and what was refused.

Exit code 0 when the run completed and the bag holds exactly N messages per per-step topic; non-zero
otherwise, with the cause printed: 1 a run failure, 3 a bad scenario or run directory, 130 Ctrl-C, and
4 (``EXIT_DISK_FULL``) a full disk — before the start (the free space of ``--out``'s filesystem is below the
estimated size of the bag; ``--no-space-check`` skips the check) or during the run (the bag holds what
reached the disk and is readable as it stands). Each failure is one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import yaml

from heli_bringup.graph import scenario_plan
from heli_bringup.supervisor import EXIT_DISK_FULL, EXIT_SETUP_FAILED, default_run_dir, run_scenario, space_problem
from heli_common.command_line import add_set_option, exit_command, prog
from heli_common.command_line import parse_args as parse_command_line
from heli_common.execution import LAYOUTS, MODES
from heli_common.realtime import RT_PROFILE
from heli_sim.scenario import ScenarioError, load_scenario, parse_set
from heli_sim.shipped import scenario_source

DEFAULT_RUNS_DIR = Path("runs")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_bringup.run"), description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", help="scenario YAML file, or a shipped scenario's name (case2_feedforward_cnn)")
    ap.add_argument("--estimator", help="estimator by name (overrides the scenario's 'estimator')")
    ap.add_argument(
        "--controller", help="controller by catalogue name, default options (replaces the scenario's 'controller')"
    )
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
        "--rt",
        action="store_true",
        help="real-time settings for the loop's processes: SCHED_FIFO 50, mlockall, gc frozen and at safe points "
        "(the scenario field 'realtime'; what is refused is said, the run goes on)",
    )
    ap.add_argument(
        "--layout",
        choices=LAYOUTS,
        help="override layout (separate: a process per node; composed: every node in one process)",
    )
    ap.add_argument(
        "--view",
        action="store_true",
        help="live viewer: a Foxglove WebSocket server (ws://127.0.0.1:8765) with every topic and the parameters",
    )
    ap.add_argument("--view-port", type=int, help="viewer port (default 8765; 0: a free one, see logs/viewer.json)")
    ap.add_argument(
        "--view-writable", action="store_true", help="let viewer clients set parameters (live tuning from Foxglove)"
    )
    ap.add_argument("--out", type=Path, help="run directory (default runs/<name>-<time>)")
    ap.add_argument("--domain-id", type=int, help="use this ROS_DOMAIN_ID instead of a free one")
    ap.add_argument(
        "--no-space-check",
        action="store_true",
        help="start even if the free space of the run directory's filesystem is below the bag's estimated size",
    )
    add_set_option(ap)
    ap.add_argument(
        "--print-scenario",
        action="store_true",
        help="print the resolved scenario (the file with every option applied, as the bag records it) and exit",
    )
    return parse_command_line(ap, argv)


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
    if args.rt:
        out["realtime"] = RT_PROFILE.mapping()
    if args.view or args.view_port is not None or args.view_writable:
        out["view.enabled"] = True
    if args.view_port is not None:
        out["view.port"] = args.view_port
    if args.view_writable:
        out["view.parameter_writes"] = True
    return out


def replace_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Whole sections the command line replaces (a controller's options belong to that controller)."""
    return {"controller": {"name": args.controller}} if args.controller else {}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        scenario = load_scenario(
            scenario_source(args.scenario),
            overrides_from_args(args) | parse_set(args.set),
            "the command-line options",
            replace=replace_from_args(args),
        )
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_SETUP_FAILED
    if args.print_scenario:
        print(yaml.safe_dump(scenario.mapping(), sort_keys=False), end="", flush=True)
        return 0
    run_dir = args.out or default_run_dir(DEFAULT_RUNS_DIR, scenario)
    if run_dir.exists():
        print(f"error: run directory {run_dir} exists already", file=sys.stderr)
        return EXIT_SETUP_FAILED
    if not args.no_space_check:
        problem = space_problem(scenario_plan(scenario, run_dir / "bag"), run_dir)
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return EXIT_DISK_FULL
    result = run_scenario(scenario, run_dir, domain_id=args.domain_id)
    if result.exit_code == EXIT_DISK_FULL:
        print(f"error: {result.failure}", file=sys.stderr, flush=True)
    else:
        print(result.summary(), flush=True)
    return result.exit_code


if __name__ == "__main__":
    exit_command(main())  # no interpreter finalisation after the summary (docs/decisions.md#start-up)
