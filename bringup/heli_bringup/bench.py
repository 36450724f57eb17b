"""``make bench`` / ``heli-sil bench``: every speed figure of the graph beside its floor, in ONE invocation
(these machines are shared and noisy: only ratios measured together mean something).

    python -m heli_bringup.bench [--steps 3000] [--out runs/]

Rows (µs per step, real-time factor, ratio to the row's floor). A graph row's µs per step is the lockstep
loop's own time — the plant's first sample to its last, as the plant node logs it — which is how the bare
chains are timed; the table also gives the whole run (plant start to the recorder's close and every
process' exit) divided by the steps, which adds the fixed cost of closing the bag and stopping:

* the bare lockstep chain of the graph's shape (:mod:`heli_bringup.bench_chain`), 4 processes and 1 process
  — the floors of the ``separate`` and ``composed`` layouts;
* the real graph, CNN scheme with the recorder, at Ts = 10 ms and 1 ms, in both layouts;
* the in-process loop (no ROS), CNN scheme;
* the CNN estimator's ``update()`` (both axes, batch 1) and reading a bag into columns (messages/s);
* the start-up: a 1 s run end to end in both layouts, split into import / to connected / stepping / summary to
  exit (:mod:`heli_bringup.bench_startup`, medians of ``--startup-runs`` runs), in the JSON as ``startup``.

The table is printed and written as JSON (``runs/bench-<time>.json``) so a later run can be compared.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from heli_common.command_line import parse_args, prog

CNN_SCENARIO = "case2_feedforward_cnn"
UPDATE_CALLS = 5000


def bare_chain_us(layout: str, steps: int) -> float:
    from heli_bringup.dds import dds_environment
    from heli_common.domains import DomainLease

    lease = DomainLease()
    try:
        env = dds_environment(  # the DDS settings of a real run's processes, so that the floor is like for like
            dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        )
        out = subprocess.run(
            [sys.executable, "-m", "heli_bringup.bench_chain", layout, "--steps", str(steps)],
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
            check=True,
        )
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        lease.release()


PLANT_STEPPING = re.compile(r"\[plant\]: finished: (\d+) steps simulated in ([0-9.]+) s wall")


def plant_stepping_s(run_dir: Path) -> tuple[int, float] | None:
    """(steps, seconds) the plant node logs when it has simulated its last step: the lockstep loop's own
    time from its first sample to its last, measured as the bare chain's plant measures it."""
    for log in sorted((run_dir / "logs").glob("*.log")):
        found = PLANT_STEPPING.search(log.read_text(encoding="utf-8", errors="replace"))
        if found:
            return int(found.group(1)), float(found.group(2))
    return None


def graph_us(layout: str, ts_s: float, steps: int, tmp: Path) -> tuple[float, float, str]:
    """(µs per step of the lockstep loop, µs per step of the whole run, note) of the real graph (CNN scheme,
    recorder on). The first is the plant's stepping time (first sample to last), defined as the bare
    chains' figure; the second divides the supervisor's run time (plant start to the recorder's close and
    every process' exit) by the steps. Falls back to the truth oracle where no CNN checkpoint exists for
    that Ts (said in the row's note)."""
    from heli_bringup.supervisor import run_scenario
    from heli_sim.scenario import ScenarioError, load_scenario
    from heli_sim.shipped import shipped_scenario

    overrides: dict[str, Any] = {"ts_s": ts_s, "duration_s": steps * ts_s, "layout": layout}
    note = "cnn"
    try:
        s = load_scenario(shipped_scenario(CNN_SCENARIO), overrides)
    except ScenarioError:
        s = load_scenario(shipped_scenario(CNN_SCENARIO), overrides | {"estimator": "truth"})
        note = "truth (no CNN checkpoint at this Ts)"
    result = run_scenario(s, tmp / f"{layout}-{ts_s}", echo=False)
    if result.exit_code != 0:
        if note == "cnn":  # e.g. the checkpoint check happens in the node: retry with the oracle
            s = load_scenario(shipped_scenario(CNN_SCENARIO), overrides | {"estimator": "truth"})
            result = run_scenario(s, tmp / f"{layout}-{ts_s}-truth", echo=False)
            note = "truth (the CNN failed at this Ts)"
        if result.exit_code != 0:
            raise RuntimeError(result.summary())
    stepping = plant_stepping_s(result.run_dir)
    if stepping is None:
        raise RuntimeError(f"no plant stepping time in the logs of {result.run_dir}")
    return stepping[1] / stepping[0] * 1e6, result.wall_s / result.steps_run * 1e6, note


def inprocess_us(steps: int) -> float:
    from heli_sim.scenario import load_scenario
    from heli_sim.scenario_run import run_inprocess
    from heli_sim.shipped import shipped_scenario

    run_inprocess(load_scenario(shipped_scenario(CNN_SCENARIO), {"duration_s": 0.5}).config)  # load, compile
    s = load_scenario(shipped_scenario(CNN_SCENARIO), {"duration_s": steps * 0.01})
    t = time.perf_counter()
    run_inprocess(s.config)
    return (time.perf_counter() - t) / s.n_steps * 1e6


def cnn_update_us() -> float:
    import numpy as np

    from heli_common.params import HeliParams
    from heli_common.signals import Measurement
    from heli_estimator.core.registry import make_estimator

    est = make_estimator("cnn", ts_s=0.01, params=HeliParams())
    rng = np.random.default_rng(0)
    ms = [Measurement(k, k * 0.01, *map(float, rng.normal(size=6))) for k in range(UPDATE_CALLS)]
    for m in ms[:200]:
        est.update(m)
    est.reset()
    t = time.perf_counter()
    for m in ms:
        est.update(m)
    return (time.perf_counter() - t) / len(ms) * 1e6


def read_bag_rate(bag: Path) -> float:
    from heli_common.bags import read_bag
    from heli_common.record import RunRecord

    t = time.perf_counter()
    data = read_bag(bag)
    elapsed = time.perf_counter() - t
    RunRecord.from_topics(data)
    return sum(len(next(iter(cols.values()))) for cols in data.values()) / elapsed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_bringup.bench"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="steps of each graph run and bare chain")
    ap.add_argument("--out", type=Path, default=Path("runs"), help="directory of the JSON table")
    ap.add_argument("--startup-runs", type=int, default=3, help="1 s runs per layout for the start-up rows (0: none)")
    args = parse_args(ap, argv)
    rows: list[dict[str, Any]] = []

    def row(
        name: str, us: float, ts_s: float | None, floor: str | None, note: str = "", run_us: float | None = None
    ) -> None:
        floor_us = next((r["us_per_step"] for r in rows if r["name"] == floor), None) if floor else None
        rows.append(
            {
                "name": name,
                "us_per_step": us,
                "run_us_per_step": run_us,
                "real_time_x": (ts_s * 1e6 / us) if ts_s else None,
                "floor": floor,
                "ratio_to_floor": (us / floor_us) if floor_us else None,
                "note": note,
            }
        )
        print(f"  measured {name}: {us:.1f} us", flush=True)

    print(f"bench: {args.steps} steps per run", flush=True)
    row("bare chain, 4 processes", bare_chain_us("separate", args.steps), None, None)
    row("bare chain, 1 process", bare_chain_us("composed", args.steps), None, None)
    with tempfile.TemporaryDirectory() as tmp:
        for ts in (0.01, 0.001):
            for layout, floor in (("separate", "bare chain, 4 processes"), ("composed", "bare chain, 1 process")):
                us, run_us, note = graph_us(layout, ts, args.steps, Path(tmp))
                row(f"graph {layout}, Ts = {ts * 1000:g} ms", us, ts, floor, note, run_us)
        # read_bag on a paper-length bag (120 s at 10 ms, 72 k messages): fixed costs do not dominate
        from heli_bringup.supervisor import run_scenario
        from heli_sim.scenario import load_scenario
        from heli_sim.shipped import shipped_scenario

        long_run = run_scenario(
            load_scenario(shipped_scenario(CNN_SCENARIO), {"layout": "composed"}), Path(tmp) / "read-bag", echo=False
        )
        bag_rate = read_bag_rate(long_run.bag_path)
    row("in-process loop, CNN scheme, Ts = 10 ms", inprocess_us(args.steps), 0.01, None)
    row("CNN update(), both axes, batch 1", cnn_update_us(), None, None)
    from heli_bringup.bench_startup import startup_rows
    from heli_bringup.bench_startup import table as startup_table

    startup = startup_rows(["composed", "separate"], args.startup_runs, 1.0) if args.startup_runs > 0 else []
    print()
    print("| what | µs per step | real time × | ratio to floor | floor | whole run, µs per step | note |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        rt = f"{r['real_time_x']:.1f}" if r["real_time_x"] else ""
        ratio = f"{r['ratio_to_floor']:.2f}" if r["ratio_to_floor"] else ""
        run = f"{r['run_us_per_step']:.1f}" if r["run_us_per_step"] else ""
        print(f"| {r['name']} | {r['us_per_step']:.1f} | {rt} | {ratio} | {r['floor'] or ''} | {run} | {r['note']} |")
    print(f"\nread_bag (a 120 s run at 10 ms, 72 k messages, into columns): {bag_rate:,.0f} messages/s")
    if startup:
        print(f"\n{startup_table(startup)}")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(
        json.dumps(
            {
                "steps": args.steps,
                "rows": rows,
                "read_bag_messages_per_s": bag_rate,
                "cnn_update_calls": UPDATE_CALLS,
                "startup": startup,
                "load_average_1min": os.getloadavg()[0],
            },
            indent=2,
        ),
        encoding="utf-8",
    )
    print(f"table written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
