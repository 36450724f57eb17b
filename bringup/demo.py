#!/usr/bin/env python3
"""`make demo`: the paper's comparison (Section V) through the ROS graph, recorded and reported.

Runs disturbance cases 1–3 with the CNN scheme (feedforward-GPI fed by the CNN), the integral-reconstructor
scheme of the paper's [15], and the truth oracle (upper bound), each 120 s in lockstep, recorded to MCAP
bags; replays the case-2 and case-3 CNN bags into every estimator (CNN, MLP, DNN, reconstructor) to compare
them on the same data; then writes report.md with Tables 2, 5–7 (ours beside the paper's), Figs. 5–10 and
the paper's claims checked against our numbers. It writes under ``runs/`` only (the numbers in
``report/results.json``, what it ran in ``demo.json``); ``make publish-results`` publishes a full demo's numbers
(all cases, the scenarios' duration) to ``docs/results.json`` and the results block of docs/results.md.

    python bringup/demo.py [--out runs/demo-<time>] [--duration 120] [--cases 1 2 3] [--jobs 2]
                           [--layout composed]

Runs go two at a time (one per core) in the ``composed`` layout (every node of a run in one process and one
executor): on this 2-core machine that is the fastest arrangement measured (docs/performance.md, "Process layouts");
the bags are equal to the ``separate`` layout's (tests/test_graph_layouts.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "bringup" / "scenarios"
TABLE2_SUMMARY = ROOT / "src" / "heli_estimator" / "models" / "train_summary.json"
ALL_CASES = (1, 2, 3)
SCHEMES = ("feedforward_cnn", "integral_reconstructor", "feedforward_truth")
REPLAY_CASES = (2, 3)
REPLAY_ESTIMATORS = ("cnn", "mlp", "dnn", "reconstructor")


def scenario_run(name: str, overrides: dict, out: Path) -> object:
    """One scenario run (in a worker process: each run leases its own ROS_DOMAIN_ID)."""
    from heli_bringup.supervisor import run_scenario
    from heli_sim.scenario import load_scenario

    return run_scenario(load_scenario(SCENARIO_DIR / f"{name}.yaml", overrides), out / name, echo=False)


def replay_run(case: int, source: Path, overrides: dict, out: Path) -> object:
    """The replay of a case's CNN bag into every estimator (in a worker process)."""
    from heli_bringup.replay import replay_plan
    from heli_bringup.supervisor import run_scenario
    from heli_sim.scenario import estimator_choice, load_scenario

    label = f"replay_case{case}_estimators"
    ts_s = load_scenario(SCENARIO_DIR / f"case{case}_feedforward_cnn.yaml", overrides).ts_s
    plan = replay_plan(
        source, [estimator_choice(n) for n in REPLAY_ESTIMATORS], out / label / "bag", ts_s, layout=overrides["layout"]
    )
    return run_scenario(plan, out / label, echo=False)


def run_all(jobs: list[tuple[str, object, tuple]], workers: int) -> list[tuple[str, object]] | None:
    """Run the jobs ``workers`` at a time; print each summary; None if one failed (after all finished)."""
    from concurrent.futures import ProcessPoolExecutor

    done, failed = [], False
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [(label, pool.submit(fn, *fn_args)) for label, fn, fn_args in jobs]
        for label, future in futures:
            result = future.result()
            print(result.summary(), flush=True, file=sys.stderr if result.exit_code else sys.stdout)
            failed = failed or result.exit_code != 0
            done.append((label, result))
    return None if failed else done


def main(argv: list[str] | None = None) -> int:
    from heli_analysis.readme_results import DEMO_FILE, RESULTS_FILE
    from heli_analysis.report import ReportOptions, build_report

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / f"demo-{datetime.now():%Y%m%d-%H%M%S}")
    ap.add_argument("--duration", type=float, default=None, help="override the scenarios' 120 s")
    ap.add_argument("--cases", type=int, nargs="+", default=list(ALL_CASES), choices=list(ALL_CASES))
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (default 2: one per core)")
    ap.add_argument("--layout", choices=("composed", "separate"), default="composed", help="process layout")
    args = ap.parse_args(argv)
    overrides = {"layout": args.layout} | ({} if args.duration is None else {"duration_s": args.duration})

    t0 = time.monotonic()
    names = [f"case{case}_{scheme}" for case in args.cases for scheme in SCHEMES]
    rows = run_all([(n, scenario_run, (n, overrides, args.out)) for n in names], args.jobs)
    if rows is None:
        return 1
    bags = {name: r.bag_path for name, r in rows}
    replay_jobs = [
        (f"replay_case{c}_estimators", replay_run, (c, bags[f"case{c}_feedforward_cnn"], overrides, args.out))
        for c in REPLAY_CASES
        if c in args.cases
    ]
    replay_rows = run_all(replay_jobs, args.jobs)
    if replay_rows is None:
        return 1
    rows += replay_rows
    replays = [r.bag_path for _, r in replay_rows]
    options = ReportOptions(table2_summary=TABLE2_SUMMARY, replay_bag_dirs=tuple(replays))
    report = build_report([bags[n] for n in names], args.out / "report", options)
    full = args.duration is None and set(args.cases) == set(ALL_CASES)
    ran = {"full": full, "cases": sorted(args.cases), "duration_s": args.duration, "layout": args.layout}
    (args.out / DEMO_FILE).write_text(json.dumps(ran, indent=2) + "\n", encoding="utf-8")
    wall = time.monotonic() - t0

    print("\n=== heli-sil demo ===")
    print(f"{'run':<40s} {'steps':>7s} {'wall s':>8s} {'x real time':>12s}")
    for name, r in rows:
        print(f"{name:<40s} {r.n_steps:>7d} {r.wall_s:>8.1f} {r.real_time_factor:>12.1f}")
    print(f"report: {report.markdown_path}")
    print(
        f"results: {report.markdown_path.parent / RESULTS_FILE}; `make publish-results DEMO={args.out}` publishes them"
        if full
        else f"results: {report.markdown_path.parent / RESULTS_FILE} (a partial demo: --duration or --cases given)"
    )
    print(f"demo wall time: {wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
