#!/usr/bin/env python3
"""A comparison of estimators under sensor and actuator conditions, through the ROS graph: ``sweeps/compare.yaml``
(what ``make compare`` runs whole) narrowed by the command line, run by heli_sweep's graph backend, with the
comparison report (``report/compare.md``, ``compare.json``, heat maps; :mod:`heli_sweep.compare_study`).

Per disturbance case and condition (`noise_free`, `realistic_sensors`, `realistic_sensors_actuators`): one
shadow run (the truth oracle in the loop, every other estimator in shadow on the same measurements), one loop
run per estimator and one run of the integral-reconstructor scheme. The sweep directory is the study's one
resume mechanism: running again with the same ``--out`` skips every run that has a row (``--retry-failed``
runs the failed ones again); Ctrl-C or a lost machine leaves the unfinished runs pending. An estimator that
cannot start (e.g. a learned one without a checkpoint for the run's sensors) is found before the graph starts:
its loop run is a failed row with the message, and it is left out of the shadow run (the row names it).

    python bringup/compare.py [--out runs/compare-<time>] [--duration S] [--cases 2,3]
        [--conditions noise_free,realistic_sensors,realistic_sensors_actuators] [--estimators all | a,b,...]
        [--window-start 45] [--warmup 1] [--option NAME.KEY=VALUE ...] [--jobs N] [--retry-failed] [--strict]
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
SWEEP_FILE = ROOT / "sweeps" / "compare.yaml"
ALL_CASES = (1, 2, 3)
EXIT_BAD_ARGUMENTS = 2


def _split(values: list[str]) -> list[str]:
    return [v.strip() for item in values for v in item.split(",") if v.strip()]


def _first_line(text: str) -> str:
    lines = [line for line in (text or "").strip().splitlines() if line.strip()]
    return lines[0][:160] if lines else ""


def parse_options(items: list[str]) -> dict[str, dict[str, Any]]:
    """``NAME.KEY=VALUE`` (VALUE read as YAML) → {NAME: {KEY: VALUE}}."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        name, dot, option = key.partition(".")
        if not (sep and dot and name and option):
            raise ValueError(f"--option {item!r}: expected NAME.KEY=VALUE, e.g. cnn.model_dir=/tmp/models")
        out.setdefault(name.strip(), {})[option.strip()] = yaml.safe_load(value) if value else ""
    return out


def _choice(name: str, options: dict[str, dict[str, Any]]) -> Any:
    return {"name": name, "options": dict(options[name])} if name in options else name


def comparison_document(
    cases: list[int] | None = None,
    conditions: list[str] | None = None,
    estimators: list[str] | None = None,
    duration_s: float | None = None,
    window_start_s: float | None = None,
    warmup_s: float | None = None,
    options: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """``sweeps/compare.yaml`` narrowed: the cases, conditions and estimators asked for (None: the file's),
    the run length, the metric windows and estimator options (in every run that has the estimator)."""
    doc = yaml.safe_load(SWEEP_FILE.read_text(encoding="utf-8"))
    options = options or {}
    grid = doc["grid"]
    if cases is not None:
        grid["plant.disturbance_case"] = list(cases)
    if conditions is not None:
        unknown = [c for c in conditions if c not in grid["condition"]]
        if unknown or not conditions:
            raise ValueError(f"--conditions: unknown {unknown}; known: {list(grid['condition'])}")
        grid["condition"] = {c: grid["condition"][c] for c in conditions}
    runs = grid["run"]
    shadows = runs["shadows"]
    oracle = shadows["estimator"]
    in_file = [oracle, *shadows["shadow_estimators"]]
    wanted = in_file if estimators is None else list(dict.fromkeys(estimators))
    new_runs: dict[str, Any] = {}
    others = [e for e in wanted if e != oracle]
    if others or oracle in wanted:
        new_runs["shadows"] = {
            "estimator": _choice(oracle, options),
            "shadow_estimators": [_choice(e, options) for e in others],
        }
    new_runs["integral_reconstructor"] = copy.deepcopy(runs["integral_reconstructor"])
    for est in others:
        new_runs[f"loop_{est}"] = {"estimator": _choice(est, options), "shadow_estimators": []}
    grid["run"] = new_runs
    if duration_s is not None:
        doc["set"]["duration_s"] = float(duration_s)
    metrics = doc.setdefault("metrics", {})
    if window_start_s is not None:
        metrics["window_start_s"] = float(window_start_s)
    if warmup_s is not None:
        metrics["velocity_warmup_s"] = float(warmup_s)
    doc["base"] = str((SWEEP_FILE.parent / doc["base"]).resolve())
    return doc


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "runs" / f"compare-{datetime.now():%Y%m%d-%H%M%S}",
        help="sweep directory of the runs and the report (an existing one is resumed)",
    )
    ap.add_argument("--duration", type=float, default=None, help="override the runs' 120 s")
    ap.add_argument("--cases", nargs="+", default=None, help="e.g. 2,3 (default: the sweep file's)")
    ap.add_argument("--conditions", nargs="+", default=None, help="comma-separated (default: all three)")
    ap.add_argument("--estimators", nargs="+", default=["all"], help="comma-separated names, or all")
    ap.add_argument("--window-start", type=float, default=None, help="closed-loop window start [s] (45)")
    ap.add_argument("--warmup", type=float, default=None, help="velocity-error warm-up [s] (1)")
    ap.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="NAME.KEY=VALUE",
        help="an estimator option, e.g. cnn.model_dir=/tmp/models (repeatable)",
    )
    ap.add_argument("--jobs", type=int, default=None, help="graph runs at once (default: one per core)")
    ap.add_argument("--retry-failed", action="store_true", help="run the failed runs again")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--strict", action="store_true", help="exit 1 when any cell failed")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from heli_estimator.core.registry import estimator_entry
    from heli_sim.scenario import ScenarioError
    from heli_sweep.runner import SweepOptions, run_sweep
    from heli_sweep.spec import SweepError, parse_sweep

    args = parse_args(argv)
    try:
        cases = [int(c) for c in _split(args.cases)] if args.cases else None
        if cases is not None and (not cases or any(c not in ALL_CASES for c in cases)):
            raise ValueError(f"--cases: each case must be one of {list(ALL_CASES)}, got {cases}")
        names = _split(args.estimators)
        estimators = None if names == ["all"] else names
        for name in estimators or []:
            estimator_entry(name)
        options = parse_options(args.option)
        for name, values in options.items():
            estimator_entry(name).resolve_options(values, where="--option")
        doc = comparison_document(
            cases,
            _split(args.conditions) if args.conditions else None,
            estimators,
            args.duration,
            args.window_start,
            args.warmup,
            options,
        )
        spec = parse_sweep(doc, str(SWEEP_FILE), SWEEP_FILE.parent)
    except (ValueError, SweepError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS
    t0 = time.monotonic()
    opts = SweepOptions(out=args.out, backend="graph", retry_failed=args.retry_failed, progress=not args.no_progress)
    if args.jobs:
        opts.jobs = max(1, args.jobs)
    print(f"compare: {len(spec.grid[-1].labels)} run kinds per case and condition; {args.out}", flush=True)
    outcome = run_sweep(spec, opts)
    if outcome.stopped is not None or outcome.interrupted:
        what = outcome.stopped.what if outcome.stopped is not None else "interrupted"
        print(
            f"compare stopped: {what}; {outcome.pending} run(s) pending; resume with: "
            f"python bringup/compare.py ... --out {args.out} (the same options)",
            file=sys.stderr,
        )
        return outcome.exit_code
    from heli_sweep.compare_study import compare_entries, failed_runs

    _, entries = compare_entries(args.out)
    for entry in entries:
        for est, message in (entry.status.get("excluded") or {}).items():
            print(f"  {entry.name}: {est} left out of the shadow run: {_first_line(message)}")
    failed = failed_runs(entries)
    print(
        f"runs: {outcome.planned} ({outcome.ran} now, {outcome.skipped} done earlier, kept), failed: {len(failed)}"
        f"{' (' + ', '.join(failed) + ')' if failed else ''}"
    )
    print(f"report: {outcome.report}")
    print(f"compare wall time: {time.monotonic() - t0:.1f} s")
    return 1 if args.strict and failed else 0


if __name__ == "__main__":
    sys.exit(main())
