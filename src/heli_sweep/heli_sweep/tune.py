"""``heli-sil tune`` (``python -m heli_sweep.tune``): tune a controller's options on validation plants with
Optuna, resumably, and write the best as a scenario fragment.

    heli-sil tune sweeps/tune_pid_kalman.yaml [--out runs/tune-<name>] [--trials N] [--jobs N]
        [--backend batched|inprocess|graph] [--scheduler local|tcp://host:8786] [--batch-size 250]
        [--publish FILE] [--no-report] [--no-progress] [--report-only] [--dry-run]

The tune file (:mod:`heli_sweep.tune_spec`) is validated before anything runs — every mistake is one line
naming the file and the field, exit 3 (an unknown option, a range outside the option's ParamSpec, an empty
budget, ...). The study lives in ``DIR/tune.db`` (:mod:`heli_sweep.tune_study`): run the same command again
after Ctrl-C, a crash or a SIGKILL and it goes on where it stopped (a trial that was running is failed and run
again with the same values, its finished runs reused); two processes given the same ``--out`` share the study.
``--trials N`` replaces the budget (e.g. more trials after a widened range). When the budget is complete:
``DIR/best.yaml`` (the best options as a scenario fragment; ``--publish FILE`` copies it there, e.g.
``sweeps/tuned/pid_kalman.yaml``, which the study's sweep file includes) and the report ``DIR/report/report.md``
(:mod:`heli_sweep.tune_report`), with a warning for each tuned value within 2 % of its range's edge.

Exit codes: 0 done, 3 a bad tune file (or a directory of another tuning), 130 interrupted, 75 / 74 the
infrastructure failed / the disk is full (as ``heli-sil sweep run``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from heli_sweep.tune_spec import TuneSpec

EXIT_BAD_INPUT = 3
DEFAULT_RUNS_DIR = Path("runs")


def main(argv: Sequence[str] | None = None) -> int:
    from heli_common.command_line import parse_args, prog
    from heli_sim.scenario import ScenarioError
    from heli_sweep.planning import DEFAULT_BATCH
    from heli_sweep.spec import BACKENDS, SweepError

    ap = argparse.ArgumentParser(prog=prog("python -m heli_sweep.tune"), description=__doc__.split("\n\n")[0])
    ap.add_argument("tune", type=Path, help="tune YAML file (sweeps/tune_*.yaml)")
    ap.add_argument("--out", type=Path, help="tuning directory (default runs/tune-<name>)")
    ap.add_argument("--trials", type=int, help="the budget: complete trials (replaces the file's budget.trials)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (1: this process)")
    ap.add_argument("--backend", choices=BACKENDS, help="batched (default), inprocess or graph")
    ap.add_argument("--scheduler", help="Dask: 'local' (a LocalCluster) or tcp://host:8786")
    ap.add_argument("--batch-size", type=int, default=DEFAULT_BATCH, help="largest batch of the batched engine")
    ap.add_argument("--publish", type=Path, help="copy best.yaml here once the budget is complete")
    ap.add_argument("--no-report", action="store_true", help="do not write the report")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--report-only", action="store_true", help="write the report of DIR and run nothing")
    ap.add_argument("--dry-run", action="store_true", help="validate and print the search space, run nothing")
    args = parse_args(ap, argv)
    try:
        from heli_sweep.tune_spec import load_tune

        spec = load_tune(args.tune, args.trials)
        out = args.out or DEFAULT_RUNS_DIR / f"tune-{spec.name}"
        if args.dry_run:
            n = len(spec.points(spec.method(spec.defaults())))
            print(
                f"tune {spec.name}: controller {spec.controller}, {len(spec.tunables)} tuned "
                f"({', '.join(spec.names)}), {spec.trials} trials x {n} plants = {spec.trials * n} runs, "
                f"{spec.parallel} per round"
            )
            return 0
        return _tune(spec, out, args)
    except (SweepError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _tune(spec: TuneSpec, out: Path, args: argparse.Namespace) -> int:
    from heli_sweep.tune_report import write_report
    from heli_sweep.tune_study import TuneOptions, load_study, run_tuning

    if args.report_only:
        path, warnings = write_report(spec, out, load_study(spec, out))
        _warn(warnings)
        print(f"report: {path}")
        return 0
    outcome = run_tuning(
        spec,
        TuneOptions(
            out=out,
            backend=args.backend,
            scheduler=args.scheduler,
            jobs=max(1, args.jobs),
            batch_size=max(1, args.batch_size),
            progress=not args.no_progress,
        ),
    )
    if outcome.retried:
        print(f"tune: trial(s) {outcome.retried} of a process that is gone failed and run again", flush=True)
    state = "done" if outcome.finished else ("interrupted" if outcome.interrupted else "stopped")
    best = "" if outcome.best_value is None else f"; best trial {outcome.best_trial}: {outcome.best_value:.6g}"
    print(
        f"tune {state}: {outcome.complete} of {outcome.budget} trials complete ({outcome.told} now, {outcome.runs} "
        f"runs){best}; {outcome.wall_s:.1f} s; directory {outcome.directory}",
        flush=True,
    )
    if outcome.stopped is not None:
        print(f"tune stopped: {outcome.stopped.what}; run the same command to go on", file=sys.stderr, flush=True)
        return outcome.exit_code
    if outcome.interrupted:
        print("run the same command to go on (complete trials and stored runs are kept)", flush=True)
        return outcome.exit_code
    if outcome.running_elsewhere:
        print(f"tune: {outcome.running_elsewhere} trial(s) still running in another process", flush=True)
    if outcome.fragment is not None:
        print(f"best: {outcome.fragment}", flush=True)
        if args.publish is not None:
            args.publish.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(outcome.fragment, args.publish)
            print(f"published: {args.publish}", flush=True)
    if not args.no_report and outcome.finished:
        path, warnings = write_report(spec, out, load_study(spec, out))
        _warn(warnings)
        print(f"report: {path}", flush=True)
    return 0


def _warn(warnings: Sequence[str]) -> None:
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
