#!/usr/bin/env python3
"""`make compare`: every estimator and both schemes under sensor and actuator conditions, through the ROS graph.

For each disturbance case (default 2, 3) and condition (`noise_free`, `realistic_sensors`,
`realistic_sensors_actuators`: the sensor / actuator presets of README "Sensors and actuators"):

* one shadow run: the paper's scheme with the truth oracle in the loop and every other estimator in shadow, all
  on the same measurements (velocity and friction-torque errors against plant truth);
* one loop run per estimator: the paper's feedforward-GPI scheme fed by it (the oracle's loop is the shadow
  run: shadows are never read by the controller);
* one run of the integral-reconstructor scheme (the paper's comparison scheme).

Then `heli_analysis.compare` writes `report/compare.md`, `compare.json` and heat maps from the bags alone.

Each run has its own directory (`bag/`, `logs/`, `params/`, `scenario.yaml`) and a `status.json` written when it
ends. A run that fails is recorded as failed (its cells say why) and the comparison goes on; an estimator
that cannot start (e.g. a learned one without a checkpoint for the run's sensors) is found before the graph
starts (built in-process exactly as its node builds it) and left out of the shadow run, its cells marked
failed with the message. Running again with the same `--out` resumes: a run that finished with the same
scenario is kept, anything else (failed, interrupted, changed) runs again; older attempts are moved to
`_attempts/`. Ctrl-C stops after closing the current run's bag.

    python bringup/compare.py [--out runs/compare-<time>] [--duration S] [--cases 2,3]
        [--conditions noise_free,realistic_sensors,realistic_sensors_actuators] [--estimators all | a,b,...]
        [--window-start 45] [--warmup 1] [--option NAME.KEY=VALUE ...] [--strict] [--verbose]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "bringup" / "scenarios"
ALL_CASES = (1, 2, 3)
DEFAULT_CASES = (2, 3)
ATTEMPTS_DIR = "_attempts"
REPORT_DIR = "report"
ROLE_SHADOW, ROLE_LOOP, ROLE_SCHEME = "shadow", "loop", "scheme"
EXIT_BAD_ARGUMENTS = 2
EXIT_INTERRUPTED = 130
FAILED_PROCESS = re.compile(r"process '([A-Za-z0-9_]+)' exited")


@dataclass
class PlannedRun:
    """One graph run of the comparison, planned: its scenario (None when it cannot be built) and the cells it
    gives (velocity of these estimators, closed loop of this estimator or scheme)."""

    name: str
    case: int
    condition: str
    role: str
    scenario: Any = None  # heli_sim.scenario.Scenario
    velocity: list[str] = field(default_factory=list)
    loop: str | None = None
    excluded: dict[str, str] = field(default_factory=dict)  # estimators left out of the run, with the reason
    setup_failure: str = ""  # the run cannot start (scenario invalid, estimator fails to build)

    def status(self, status: str, message: str = "", **extra: Any) -> dict[str, Any]:
        return {
            "name": self.name,
            "case": self.case,
            "condition": self.condition,
            "role": self.role,
            "status": status,
            "message": message,
            "cells": {"velocity": list(self.velocity), "loop": self.loop},
            "excluded": dict(self.excluded),
            "scenario_text": self.scenario.source_text if self.scenario is not None else "",
            "finished": datetime.now().isoformat(timespec="seconds"),
        } | extra


def _split(values: list[str]) -> list[str]:
    return [v for item in values for v in item.split(",") if v.strip()]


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


def preflight(name: str, options: dict[str, Any], scenario: Any) -> str:
    """'' when the estimator builds in-process exactly as its node builds it at start-up (same factory, Ts,
    options and the run's sensor model), else the error, for the cell's message."""
    from heli_common.params import HeliParams
    from heli_estimator.core.registry import estimator_entry

    try:
        entry = estimator_entry(name)
        entry.build(
            ts_s=scenario.ts_s, params=HeliParams(), options=options, sensors=scenario.config.plant.config.sensors
        )
    except Exception as exc:  # any start-up error of the estimator is the cell's message
        return (
            f"estimator {name!r} cannot start (sensors {scenario.config.plant.config.sensors.preset!r}, "
            f"Ts {scenario.ts_s:g} s): {type(exc).__name__}: {exc}"
        )
    return ""


def plan_runs(
    cases: list[int],
    conditions: list[str],
    estimators: list[str],
    duration_s: float | None,
    options: dict[str, dict[str, Any]],
) -> list[PlannedRun]:
    """Every run of the comparison, in order (per case and condition: shadow run, IR scheme, loop runs)."""
    from heli_analysis.compare import CONDITIONS, IR_SCHEME, ORACLE
    from heli_sim.scenario import ScenarioError, load_scenario

    runs: list[PlannedRun] = []
    checked: dict[tuple[str, str], str] = {}

    def check(name: str, condition: str, scenario: Any) -> str:
        if (name, condition) not in checked:
            checked[(name, condition)] = preflight(name, options.get(name, {}), scenario)
        return checked[(name, condition)]

    def choice(name: str) -> dict[str, Any]:
        return {"name": name, "options": dict(options.get(name, {}))}

    for case in cases:
        feedforward = SCENARIO_DIR / f"case{case}_feedforward_truth.yaml"
        scheme_file = SCENARIO_DIR / f"case{case}_integral_reconstructor.yaml"
        for condition in conditions:
            base = (
                CONDITIONS[condition].overrides()
                | {"layout": "composed"}
                | ({"duration_s": duration_s} if duration_s else {})
            )
            prefix = f"case{case}_{condition}"

            def load(path: Path, run: PlannedRun, extra: dict[str, Any], base: dict[str, Any] = base) -> None:
                described = {
                    "name": run.name,
                    "description": f"compare: case {run.case}, {run.condition}, {run.role} run",
                }
                try:
                    run.scenario = load_scenario(path, base | extra | described)
                except ScenarioError as exc:
                    run.setup_failure = str(exc)

            # shadow run: the oracle in the loop, every other estimator in shadow (those that can start)
            shadow = PlannedRun(f"{prefix}_shadows", case, condition, ROLE_SHADOW, loop=ORACLE)
            load(feedforward, shadow, {"estimator": choice(ORACLE), "shadow_estimators": []})
            wanted = [e for e in estimators if e != ORACLE]
            if shadow.scenario is not None:
                shadow.excluded = {e: msg for e in wanted if (msg := check(e, condition, shadow.scenario))}
                shadow.velocity = [ORACLE] + [e for e in wanted if e not in shadow.excluded]
                load(
                    feedforward,
                    shadow,
                    {"estimator": choice(ORACLE), "shadow_estimators": [choice(e) for e in shadow.velocity[1:]]},
                )
            else:
                shadow.velocity = [ORACLE, *wanted]
            if wanted or ORACLE in estimators:
                runs.append(shadow)
            scheme = PlannedRun(f"{prefix}_{IR_SCHEME}", case, condition, ROLE_SCHEME, loop=IR_SCHEME)
            load(scheme_file, scheme, {"shadow_estimators": []})
            runs.append(scheme)
            for est in wanted:
                loop = PlannedRun(f"{prefix}_loop_{est}", case, condition, ROLE_LOOP, loop=est)
                load(feedforward, loop, {"estimator": choice(est), "shadow_estimators": []})
                if loop.scenario is not None and not loop.setup_failure:
                    loop.setup_failure = check(est, condition, loop.scenario)
                runs.append(loop)
    return runs


def _write_status(run_dir: Path, status: dict[str, Any]) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "status.json").write_text(json.dumps(status, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def _read_status(run_dir: Path) -> dict[str, Any]:
    try:
        data = json.loads((run_dir / "status.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _move_aside(run_dir: Path, out: Path) -> None:
    """An earlier attempt of a run, kept (logs!) under ``_attempts/<name>.<n>``; one that never started (only
    its status) is removed."""
    if not run_dir.exists():
        return
    if {p.name for p in run_dir.iterdir()} <= {"status.json"}:  # a run that never started: nothing to keep
        shutil.rmtree(run_dir)
        return
    target_root = out / ATTEMPTS_DIR
    target_root.mkdir(parents=True, exist_ok=True)
    n = 1
    while (target_root / f"{run_dir.name}.{n}").exists():
        n += 1
    shutil.move(str(run_dir), str(target_root / f"{run_dir.name}.{n}"))


def done_earlier(run: PlannedRun, run_dir: Path) -> bool:
    """A finished run of exactly this scenario is already there."""
    status = _read_status(run_dir)
    return (
        status.get("status") == "ok"
        and run.scenario is not None
        and status.get("scenario_text") == run.scenario.source_text
        and (run_dir / "bag" / "metadata.yaml").is_file()
    )


def execute(run: PlannedRun, out: Path, verbose: bool) -> dict[str, Any]:
    """Run one planned run (a shadow estimator that dies at start-up is left out and the run repeated); returns
    its status, also written to ``<run>/status.json``. Raises KeyboardInterrupt when the run was interrupted."""
    from heli_bringup.graph import estimator_node_name
    from heli_bringup.supervisor import run_scenario
    from heli_common import topics
    from heli_sim.scenario import ScenarioError, load_scenario

    run_dir = out / run.name
    _move_aside(run_dir, out)
    if run.setup_failure or run.scenario is None:
        status = run.status("failed", run.setup_failure or "scenario could not be built")
        _write_status(run_dir, status)
        return status
    t0 = time.monotonic()
    attempts = 0
    while True:
        attempts += 1
        try:
            result = run_scenario(run.scenario, run_dir, echo=verbose)
        except KeyboardInterrupt:
            _write_status(run_dir, run.status("interrupted", "interrupted (Ctrl-C)"))
            raise
        except Exception as exc:  # a bug of the bringup fails this run, not the comparison
            trace = "".join(traceback.format_exception(exc)[-6:])
            status = run.status(
                "failed",
                f"the bringup raised {type(exc).__name__}: {exc}\n{trace}",
                wall_s=round(time.monotonic() - t0, 2),
                attempts=attempts,
            )
            break
        if result.exit_code == 0:
            status = run.status("ok", "", wall_s=round(time.monotonic() - t0, 2), attempts=attempts)
            break
        if result.exit_code == EXIT_INTERRUPTED:
            _write_status(run_dir, run.status("interrupted", result.failure))
            raise KeyboardInterrupt
        match = FAILED_PROCESS.search(result.failure or "")
        culprit = (
            next((e for e in run.velocity[1:] if match and match.group(1) == estimator_node_name(e, True)), None)
            if run.role == ROLE_SHADOW
            else None
        )
        if culprit is None:
            status = run.status(
                "failed",
                result.failure or f"exit code {result.exit_code}",
                wall_s=round(time.monotonic() - t0, 2),
                attempts=attempts,
                steps_recorded=int((result.counts or {}).get(topics.MEASUREMENT, 0)),  # > 0: failed during the run
            )
            break
        # a shadow estimator died although it built in-process: leave it out, keep the others
        run.excluded[culprit] = f"shadow estimator {culprit!r} failed in the graph: {result.failure}"
        run.velocity.remove(culprit)
        data = dict(run.scenario.mapping())
        data["shadow_estimators"] = [
            s for s in data.get("shadow_estimators") or [] if (s.get("name") if isinstance(s, dict) else s) != culprit
        ]
        try:
            run.scenario = load_scenario(_scenario_file(run), data)
        except ScenarioError as exc:
            status = run.status("failed", str(exc), attempts=attempts)
            break
        _move_aside(run_dir, out)
    _write_status(run_dir, status)
    return status


def _scenario_file(run: PlannedRun) -> Path:
    return SCENARIO_DIR / f"case{run.case}_feedforward_truth.yaml"


def _first_line(text: str) -> str:
    lines = [line for line in (text or "").strip().splitlines() if line.strip()]
    return lines[0][:160] if lines else ""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "runs" / f"compare-{datetime.now():%Y%m%d-%H%M%S}",
        help="directory of the runs and the report (an existing one is resumed)",
    )
    ap.add_argument("--duration", type=float, default=None, help="override the scenarios' 120 s")
    ap.add_argument("--cases", nargs="+", default=[",".join(map(str, DEFAULT_CASES))], help="e.g. 2,3")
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
    ap.add_argument("--strict", action="store_true", help="exit 1 when any cell failed")
    ap.add_argument("--verbose", action="store_true", help="echo the bringup of every run")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from heli_analysis.compare import CONDITIONS, CompareOptions, build_compare_report
    from heli_estimator.core.registry import estimator_entry, known_estimators

    args = parse_args(argv)
    defaults = CompareOptions()
    try:
        cases = [int(c) for c in _split(args.cases)]
        if not cases or any(c not in ALL_CASES for c in cases):
            raise ValueError(f"--cases: each case must be one of {list(ALL_CASES)}, got {cases}")
        conditions = _split(args.conditions) if args.conditions else list(CONDITIONS)
        unknown = [c for c in conditions if c not in CONDITIONS]
        if unknown or not conditions:
            raise ValueError(f"--conditions: unknown {unknown}; known: {list(CONDITIONS)}")
        names = _split(args.estimators)
        estimators = list(known_estimators()) if names == ["all"] else list(dict.fromkeys(names))
        for name in estimators:
            estimator_entry(name)
        options = parse_options(args.option)
        for name, values in options.items():
            estimator_entry(name).resolve_options(values, where="--option")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS
    warmup = args.warmup if args.warmup is not None else defaults.warmup_s
    window = args.window_start if args.window_start is not None else defaults.window_start_s
    out: Path = args.out
    resumed = out.exists()
    out.mkdir(parents=True, exist_ok=True)

    t0 = time.monotonic()
    print(
        f"compare: cases {cases}, conditions {conditions}, estimators {estimators}, "
        f"duration {args.duration or 'of the scenarios'}; {'resuming ' if resumed else ''}{out}",
        flush=True,
    )
    runs = plan_runs(cases, conditions, estimators, args.duration, options)
    plan = {
        "cases": cases,
        "conditions": conditions,
        "estimators": estimators,
        "duration_s": args.duration,
        "warmup_s": warmup,
        "window_start_s": window,
        "options": options,
        "runs": [r.name for r in runs],
        "created": datetime.now().isoformat(timespec="seconds"),
    }
    (out / "plan.json").write_text(json.dumps(plan, indent=2) + "\n", encoding="utf-8")
    for r in runs:
        for est, message in r.excluded.items():
            print(f"  {r.name}: {est} left out of the shadow run: {_first_line(message)}", flush=True)
    failed: list[str] = []
    try:
        for i, run in enumerate(runs, 1):
            head = f"[{i:>2}/{len(runs)}] {run.name:<52s}"
            if done_earlier(run, out / run.name):
                print(f"{head} done earlier, kept", flush=True)
                continue
            print(f"{head} ...", end="", flush=True)
            t_run = time.monotonic()
            status = execute(run, out, args.verbose)
            wall = time.monotonic() - t_run
            if status["status"] == "ok":
                left_out = f" (left out: {', '.join(run.excluded)})" if run.excluded else ""
                print(f" ok {wall:6.1f} s{left_out}", flush=True)
            else:
                failed.append(run.name)
                print(f" FAILED {wall:6.1f} s: {_first_line(status['message'])}", flush=True)
    except KeyboardInterrupt:
        print(f"\ninterrupted: the finished runs are kept; resume with --out {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    report = build_compare_report(out, out / REPORT_DIR, CompareOptions(warmup_s=warmup, window_start_s=window))
    n_failed_cells = sum(1 for m in report.results.failures.values() if m != "not run")
    print(f"report: {report.markdown_path} ({len(report.figure_paths)} figure(s), {report.numbers_path.name})")
    print(
        f"runs: {len(runs)}, failed: {len(failed)}{' (' + ', '.join(failed) + ')' if failed else ''}; "
        f"failed cells: {n_failed_cells}"
    )
    print(f"compare wall time: {time.monotonic() - t0:.1f} s")
    return 1 if args.strict and (failed or n_failed_cells) else 0


if __name__ == "__main__":
    sys.exit(main())
