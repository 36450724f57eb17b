"""``python -m heli_sweep``: run a sweep file, report a sweep directory.

    python -m heli_sweep run sweeps/paper_robustness.yaml [--out runs/sweep-paper_robustness]
        [--set KEY=VALUE ...] [--backend batched|inprocess|graph] [--scheduler local|tcp://host:8786] [--jobs N]
        [--batch-size 250] [--retry-failed] [--run-timeout S] [--env KEY=VALUE ...] [--worker-dir DIR]
        [--no-report] [--no-progress] [--max-runs N] [--dry-run]
    python -m heli_sweep report DIR [--out DIR/report]        (also: python -m heli_sweep sweep-report DIR)

``run`` validates the sweep file and every one of its runs before anything starts (a mistake is one line
naming the file and the field, exit 3), writes the directory (:mod:`heli_sweep.directory`), skips every run that
already has a row (re-run the same command after Ctrl-C or a crash to resume; ``--retry-failed`` re-runs the
failed ones), shows a progress bar (runs done, failed, ETA) and ends with the report. ``--set KEY=VALUE``
overrides a field of the base scenario, under the file's ``set`` and axes (a field the sweep sets or sweeps
keeps the sweep's values). Exit code 0 when the sweep finished (failed runs are rows, not a failure of the
sweep), 130 when interrupted, 3 for a bad file, 75 when the infrastructure failed (the Dask scheduler or the
connection to it lost, every worker gone, a worker killed more than allowed-failures times, the local pool's
worker processes killed by the OS) and 74 when the sweep directory's filesystem is full: then one line says
what was lost, how many runs are pending (they have no row) and the command that resumes.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_BAD_INPUT = 3
DEFAULT_RUNS_DIR = Path("runs")


def _env_pair(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key, value


def run_main(argv: Sequence[str] | None = None) -> int:
    from heli_common.command_line import add_set_option, parse_args, prog
    from heli_sim.scenario import ScenarioError, parse_set
    from heli_sweep.planning import DEFAULT_BATCH
    from heli_sweep.runner import SweepOptions, run_sweep
    from heli_sweep.spec import BACKENDS, SweepError, expand, load_sweep, with_base_overrides

    ap = argparse.ArgumentParser(prog=prog("python -m heli_sweep run"), description="Run a sweep file.")
    ap.add_argument("sweep", type=Path, help="sweep YAML file")
    ap.add_argument("--out", type=Path, help="sweep directory (default runs/sweep-<name>[-<backend>])")
    ap.add_argument("--backend", choices=BACKENDS, help="batched (default), inprocess or graph")
    ap.add_argument("--scheduler", help="Dask: 'local' (a LocalCluster sized to this machine) or tcp://host:8786")
    ap.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (local pool, LocalCluster) or parallel graph runs",
    )
    ap.add_argument("--batch-size", type=int, default=DEFAULT_BATCH, help="largest batch of the batched engine")
    ap.add_argument("--retry-failed", action="store_true", help="re-run the runs whose row is a failure")
    ap.add_argument(
        "--run-timeout", type=float, help="wall-time limit of one graph run [s] (default 3 x duration + 120)"
    )
    ap.add_argument(
        "--env",
        type=_env_pair,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="environment variable of every graph run (e.g. RMW_IMPLEMENTATION=rmw_fastrtps_cpp)",
    )
    ap.add_argument("--worker-dir", type=Path, help="graph runs on Dask workers write here (default: --out)")
    ap.add_argument("--max-runs", type=int, help="run at most this many of the pending runs now")
    ap.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--dry-run", action="store_true", help="validate and print the plan, run nothing")
    add_set_option(ap, "the base scenario's")
    args = parse_args(ap, argv)
    try:
        spec = with_base_overrides(load_sweep(args.sweep), parse_set(args.set))
        backend = args.backend or spec.backend or "batched"
        if args.dry_run:
            points = expand(spec)
            print(
                f"sweep {spec.name}: {len(points)} runs, axes {spec.axis_names or 'none'}, "
                f"{len(spec.seeds)} seed(s) each, backend {backend}"
            )
            return 0
        out = args.out or DEFAULT_RUNS_DIR / (f"sweep-{spec.name}" + ("" if backend == "batched" else f"-{backend}"))
        opts = SweepOptions(
            out=out,
            backend=backend,
            scheduler=args.scheduler,
            jobs=max(1, args.jobs),
            batch_size=max(1, args.batch_size),
            retry_failed=args.retry_failed,
            run_timeout_s=args.run_timeout,
            progress=not args.no_progress,
            report=not args.no_report,
            env=dict(args.env),
            worker_dir=args.worker_dir,
            max_runs=args.max_runs,
        )
        outcome = run_sweep(spec, opts)
    except (SweepError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if outcome.stopped is not None:
        again = shlex.join(["heli-sil", "sweep", "run", *(sys.argv[1:] if argv is None else argv)])
        if args.out is None:
            again += f" --out {shlex.quote(str(out))}"
        print(
            f"sweep stopped: {outcome.stopped.what}; {outcome.pending} of {outcome.planned} run(s) pending "
            f"(no row; {outcome.ran} finished now); resume with: {again}",
            file=sys.stderr,
            flush=True,
        )
        return outcome.exit_code
    state = "interrupted" if outcome.interrupted else "done"
    print(
        f"sweep {state}: {outcome.ran} run(s) now ({outcome.failed} failed), {outcome.skipped} already finished, "
        f"{outcome.planned} planned; {outcome.wall_s:.1f} s; directory {outcome.directory}",
        flush=True,
    )
    if outcome.interrupted:
        print("re-run the same command to resume (finished runs are kept and skipped)", flush=True)
    if outcome.report is not None:
        print(f"report: {outcome.report}", flush=True)
    return outcome.exit_code


def report_main(argv: Sequence[str] | None = None) -> int:
    from heli_sweep.report import main

    return main(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    verbs = {"run": run_main, "sweep": run_main, "report": report_main, "sweep-report": report_main}
    if not args or args[0] in ("-h", "--help") or args[0] not in verbs:
        print("usage: heli-sil sweep run SWEEP.yaml [options] | heli-sil sweep report DIR   (VERB --help)\n")
        print(__doc__.strip())
        return 0 if args and args[0] in ("-h", "--help") else 2
    return verbs[args[0]](args[1:])


if __name__ == "__main__":
    sys.exit(main())
