"""``make bench``: how long a short run takes from the command to the shell prompt, and where the time goes.

    python -m heli_bringup.bench_startup [--runs 3] [--duration 1] [--layouts separate composed] [--out runs/]

Each run is ``heli-sil run <case 2, CNN> --duration 1`` as a user types it (a fresh interpreter, ``python -m
heli_sil``), timed from outside by the moments its lines reach the pipe:

* **import**: from the process start to the bringup's first line (interpreter, imports, the scenario, the plan
  with its checkpoint choices, the disk-space check);
* **to connected**: to ``graph connected`` (every node process started, its kernels loaded, every gate
  announced, the plant started);
* **stepping**: to the summary's first line (the steps, the stop, the bag closed and counted);
* **summary to exit**: to the process's exit;

and the CPU time of the run and every process it started (user + system, ``RUSAGE_CHILDREN``): on a loaded
machine the wall times stretch, the CPU seconds much less.

Medians over ``--runs`` runs per layout beside the targets of issue 27 (a 1 s run ≤ 3 s composed, ≤ 4 s
separate, the exit ≤ 0.2 s after the summary); the rows go into the bench JSON (:mod:`heli_bringup.bench`) or,
run alone, ``runs/bench-startup-<time>.json``. Timings belong here, never in tests.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

from heli_common.command_line import parse_args, prog

SCENARIO = "case2_feedforward_cnn"
TARGET_TOTAL_S = {"composed": 3.0, "separate": 4.0}  # issue 27, a 1 s run on an idle machine
TARGET_EXIT_S = 0.2
PHASES = ("import_s", "to_connected_s", "stepping_s", "summary_to_exit_s", "total_s", "cpu_s")
FIRST_LINE = "[bringup] scenario"
CONNECTED_LINE = "[bringup] graph connected"
SUMMARY_LINE = "run directory :"
RUN_TIMEOUT_S = 300.0


def timed_run(layout: str, duration_s: float, out: Path, env: Mapping[str, str] | None = None) -> dict[str, float]:
    """One ``heli-sil run`` of :data:`SCENARIO` in a fresh interpreter: the phases of the module docstring [s]."""
    from heli_sim.shipped import shipped_scenario

    command = [sys.executable, "-m", "heli_sil", "run", str(shipped_scenario(SCENARIO))]
    command += ["--duration", str(duration_s), "--layout", layout, "--out", str(out)]
    marks: dict[str, float] = {}
    lines: list[str] = []
    cpu0 = _children_cpu_s()
    t0 = time.monotonic()
    with subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=None if env is None else dict(env)
    ) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:  # each line as the bringup flushes it
            now = time.monotonic() - t0
            lines.append(line)
            for key, start in (("first", FIRST_LINE), ("connected", CONNECTED_LINE), ("summary", SUMMARY_LINE)):
                if key not in marks and line.startswith(start):
                    marks[key] = now
        code = proc.wait(timeout=RUN_TIMEOUT_S)
    end = time.monotonic() - t0
    if code != 0 or len(marks) != 3:
        raise RuntimeError(f"run exited with {code}; its output:\n{''.join(lines[-30:])}")
    return {
        "import_s": marks["first"],
        "to_connected_s": marks["connected"] - marks["first"],
        "stepping_s": marks["summary"] - marks["connected"],
        "summary_to_exit_s": end - marks["summary"],
        "total_s": end,
        "cpu_s": _children_cpu_s() - cpu0,
    }


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)  # every reaped descendant: the bringup reaps its nodes
    return usage.ru_utime + usage.ru_stime


def startup_rows(
    layouts: list[str], runs: int, duration_s: float, env: Mapping[str, str] | None = None
) -> list[dict[str, Any]]:
    """Per layout: the median of every phase over ``runs`` runs (the runs alternate between the layouts, so a
    change of the machine's load falls on both), the target, every run's figures."""
    samples: dict[str, list[dict[str, float]]] = {layout: [] for layout in layouts}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            for layout in layouts:
                samples[layout].append(timed_run(layout, duration_s, Path(tmp) / f"{layout}-{i}", env))
                print(f"  start-up {layout} #{i + 1}: {samples[layout][-1]['total_s']:.2f} s", flush=True)
    rows = []
    for layout, runs_of in samples.items():
        row: dict[str, Any] = {"name": f"start-up, {layout}, {duration_s:g} s run", "layout": layout, "runs": runs}
        row |= {phase: statistics.median(r[phase] for r in runs_of) for phase in PHASES}
        row |= {"target_total_s": TARGET_TOTAL_S.get(layout), "target_exit_s": TARGET_EXIT_S, "samples": runs_of}
        rows.append(row)
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    out = [
        "| start-up (median) | import | to connected | stepping | summary to exit | total | target | CPU |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        target = f"≤ {r['target_total_s']:g} s" if r["target_total_s"] else ""
        out.append(
            f"| {r['name']} ({r['runs']} runs) | {r['import_s']:.2f} s | {r['to_connected_s']:.2f} s | "
            f"{r['stepping_s']:.2f} s | {r['summary_to_exit_s']:.2f} s | {r['total_s']:.2f} s | {target} | "
            f"{r['cpu_s']:.2f} s |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_bringup.bench_startup"), description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--runs", type=int, default=3, help="runs per layout (the medians are printed)")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated seconds of each run")
    ap.add_argument("--layouts", nargs="+", default=["composed", "separate"], choices=["composed", "separate"])
    ap.add_argument("--out", type=Path, default=Path("runs"), help="directory of the JSON table")
    args = parse_args(ap, argv)
    print(f"bench start-up: {args.runs} runs per layout, {args.duration:g} s each, load {os.getloadavg()[0]:.1f}")
    rows = startup_rows(args.layouts, args.runs, args.duration)
    print(table(rows))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-startup-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(json.dumps({"startup": rows, "load_average_1min": os.getloadavg()[0]}, indent=2), encoding="utf-8")
    print(f"table written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
