"""``python -m heli_bringup.bench_realtime``: how well real time holds — case 2 CNN, ``mode: realtime``, in the
layouts, at the Ts, with or without the real-time settings (``--rt``) and idle or beside ``tools/cpu_load.py`` (one
busy process per core) that the options choose.

    python -m heli_bringup.bench_realtime [--layout separate|composed|both] [--ts 0.01 [--ts 0.002 ...]]
        [--duration 60] [--runs 3] [--load [on|off|both]] [--rt [on|off|both|threads|all]] [--out runs/] [--keep DIR]

The runs are every combination of the options, ``--runs`` times, alternated (repeat, then Ts, layout, load,
settings), so that what is compared ran side by side on a shared machine. ``--load both`` / ``--rt both``
alternate the two; ``--rt threads`` compares ``--rt`` with ``--rt`` on every thread of the process (the DDS
threads that deliver the messages too: ``realtime.threads=all``); ``--rt all`` runs every setting, the
garbage-collector settings alone included (what they change apart from the scheduler). The default: both
layouts, Ts = 10 ms, 3 runs of 60 s, idle, without and with ``--rt``.

Each row is one run through ``heli-sil run`` (a process of its own, as a user starts it): the step lateness
p50 / p99 / p99.9 / max, the deadline misses and their causes (:mod:`heli_common.step_timing`), the loop nodes'
compute p99 and the delivery p99 of their inputs (DDS and the executor's wake-up; the JSON has every part of the
loop, :func:`heli_common.step_timing.loop_parts`), the gc collections and the longest pause in the loop's
processes, the 1-minute load average before
and after the run (these machines are shared: a figure without its load means little) and the CPU time the
hypervisor stole during it (``/proc/stat``). The issue's target: at Ts = 10 ms idle, 0 misses in each of 3 runs
of 60 s and p99.9 <= 2 ms. At a Ts other than 10 ms there is no CNN checkpoint: those rows use the truth oracle
(said in the row), whose step costs less than the CNN's 0.1 ms.

The table is printed (markdown, as docs/performance.md has it) and written as JSON
(``runs/bench-realtime-<time>.json``). ``--short``: 10 s runs, one of each. ``--keep DIR``: the run directories
(bags, logs) are kept there, for ``heli-sil report`` (its real-time section: the lateness histogram).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from heli_common.command_line import parse_args, prog
from heli_common.execution import LAYOUTS

SCENARIO = "case2_feedforward_cnn"
CPU_LOAD = Path(__file__).resolve().parents[2] / "tools" / "cpu_load.py"
STARTUP_MARGIN_S = 180.0  # the load's own bound beyond the run's duration


# What a row sets (heli_common.realtime): nothing, the --rt profile (the executor's thread real time, or every
# thread: the DDS threads that deliver the messages too), or the garbage-collector settings alone (what they
# change, apart from the scheduler).
SETTINGS = {
    "no --rt": [],
    "--rt": ["--rt"],
    "--rt, all threads": ["--rt", "--set", "realtime.threads=all"],  # DDS's threads real time too
    "gc frozen only": ["--set", "realtime.gc_freeze=true"],
    "gc frozen + safe points only": ["--set", "realtime.gc_freeze=true", "--set", "realtime.gc_safe_points=true"],
}


@dataclass(frozen=True)
class Case:
    layout: str
    ts_s: float
    settings: str
    loaded: bool
    repeat: int = 0

    @property
    def rt(self) -> bool:
        return self.settings == "--rt"

    @property
    def label(self) -> str:
        where = "beside cpu_load" if self.loaded else "idle"
        return f"{self.layout}, Ts = {self.ts_s * 1e3:g} ms, {self.settings}, {where}"

    @property
    def slug(self) -> str:
        """The run directory's name."""
        settings = "".join(c if c.isalnum() else "-" for c in self.settings).strip("-")
        where = "load" if self.loaded else "idle"
        return f"{self.layout}-ts{self.ts_s * 1e3:g}ms-{settings}-{where}-{self.repeat}"


# --load / --rt: what each value runs
LOAD_CHOICES: dict[str, tuple[bool, ...]] = {"off": (False,), "on": (True,), "both": (False, True)}
RT_CHOICES: dict[str, tuple[str, ...]] = {
    "off": ("no --rt",),
    "on": ("--rt",),
    "both": ("no --rt", "--rt"),
    "threads": ("--rt", "--rt, all threads"),
    "all": tuple(SETTINGS),
}


def cases(
    runs: int,
    layouts: Sequence[str] = LAYOUTS,
    ts_values: Sequence[float] = (0.01,),
    load: str = "off",
    rt: str = "both",
) -> list[Case]:
    """Every combination, ``runs`` times, alternated: repeat, then Ts, layout, load, settings (innermost), so
    that the rows compared ran side by side."""
    return [
        Case(layout, ts_s, settings, loaded, i)
        for i in range(runs)
        for ts_s in ts_values
        for layout in layouts
        for loaded in LOAD_CHOICES[load]
        for settings in RT_CHOICES[rt]
    ]


def steal_s() -> float:
    """CPU time the hypervisor took from this virtual machine so far, summed over its CPUs [s] (/proc/stat;
    0 on bare metal): a vCPU the host did not run stalls whatever runs on it, real-time priority or not."""
    try:
        fields = Path("/proc/stat").read_text(encoding="ascii").splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def command(case: Case, duration_s: float, run_dir: Path, cpu_load: Path) -> list[str]:
    run = [
        sys.executable,
        "-m",
        "heli_bringup.run",
        SCENARIO,
        "--mode",
        "realtime",
        "--layout",
        case.layout,
        "--ts",
        str(case.ts_s),
        "--duration",
        str(duration_s),
        "--out",
        str(run_dir),
    ]
    if case.ts_s != 0.01:
        run += ["--estimator", "truth"]  # no CNN checkpoint at this Ts
    run += SETTINGS[case.settings]
    if case.loaded:
        return [sys.executable, str(cpu_load), "--limit-s", str(duration_s + STARTUP_MARGIN_S), "--", *run]
    return run


def measure(case: Case, duration_s: float, tmp: Path, cpu_load: Path) -> dict[str, Any]:
    """One run of ``case``: its timing summary and the load around it."""
    run_dir = tmp / case.slug
    load_before, steal_before = os.getloadavg()[0], steal_s()
    done = subprocess.run(
        command(case, duration_s, run_dir, cpu_load),
        capture_output=True,
        text=True,
        timeout=duration_s + 2 * STARTUP_MARGIN_S,
        check=False,
    )
    load_after, steal_after = os.getloadavg()[0], steal_s()
    row: dict[str, Any] = {
        "case": case.label,
        "layout": case.layout,
        "ts_s": case.ts_s,
        "settings": case.settings,
        "loaded": case.loaded,
        "repeat": case.repeat,
        "estimator": "cnn" if case.ts_s == 0.01 else "truth",
        "exit_code": done.returncode,
        "run_dir": str(run_dir),  # kept with --keep
        "load_before": load_before,
        "load_after": load_after,
        "steal_s": steal_after - steal_before,
        "refused": [
            line for line in done.stdout.splitlines() if "realtime (" in line and "refused nothing" not in line
        ],
    }
    bag = run_dir / "bag"
    if done.returncode != 0 or not (bag / "metadata.yaml").exists():
        row["failure"] = (done.stdout + done.stderr).strip().splitlines()[-3:]
        return row
    return row | bag_figures(bag, case.ts_s)


def bag_figures(bag: Path, ts_s: float) -> dict[str, Any]:
    """A realtime bag's row figures: the lateness statistics, the misses by cause, the gc collections and the
    longest pause per loop process, the loop nodes' compute p99 and where the loop's time went (p50 / p99 of
    each part, and p1: the slack's tail; :func:`heli_common.step_timing.loop_parts`)."""
    import numpy as np

    from heli_common import topics
    from heli_common.bags import read_bag
    from heli_common.step_timing import PlantTiming, loop_parts, summarise

    data = read_bag(bag, [topics.TIMING, *topics.NODE_TIMING_TOPICS.values()])
    nodes = {name: data[t] for name, t in topics.NODE_TIMING_TOPICS.items() if t in data}
    summary = summarise(data[topics.TIMING], ts_s, nodes)
    s = summary.stats
    parts = loop_parts(PlantTiming.from_columns(data[topics.TIMING]), summary.nodes)
    return {
        "steps": s.steps,
        "p50_ms": s.p50_s * 1e3,
        "p99_ms": s.p99_s * 1e3,
        "p999_ms": s.p999_s * 1e3,
        "max_ms": s.max_s * 1e3,
        "misses": s.misses,
        "later_than_half": s.later_than_half,
        "by_cause": {k: v for k, v in summary.by_cause.items() if v},
        "gc": {  # per process of the loop: collections during the run, their total and longest pause
            name: {
                "collections": int(np.sum(cols["gc_collections"])),
                "total_ms": float(np.sum(cols["gc_s"]) * 1e3),
                "max_ms": float(np.max(cols["gc_s"]) * 1e3),
            }
            for name, cols in ({"plant": data[topics.TIMING]} | nodes).items()
            if "gc_s" in cols
        },
        "compute_p99_ms": {
            n.name: float(np.percentile(n.compute_s, 99) * 1e3) for n in summary.nodes if n.compute_s.size
        },
        "parts_ms": {  # part: [p1, p50, p99] over the steps (the slack's tail is its p1)
            name: [float(v) * 1e3 for v in np.nanpercentile(values, [1, 50, 99])]
            for name, values in parts.items()
            if np.isfinite(values).any()
        },
    }


def _gc_cell(gc: dict[str, dict[str, Any]]) -> str:
    collections = sum(g["collections"] for g in gc.values())
    return f"{collections}, {max((g['max_ms'] for g in gc.values()), default=0.0):.1f}"


def table(rows: list[dict[str, Any]]) -> str:
    nan = float("nan")
    lines = [
        "| case | runs | p50 ms | p99 ms | p99.9 ms | max ms | misses | causes | compute p99 ms (est / ctl) "
        "| delivery p99 ms (est / ctl) | gc: collections, longest ms | load (1 min) | steal s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r["case"], []).append(r)
    for label, rs in groups.items():
        ok = [r for r in rs if "p50_ms" in r]
        if not ok:
            lines.append(f"| {label} | {len(rs)} | failed: {rs[0].get('failure')} | | | | | | | | | | |")
            continue

        def each(key: str, fmt: str = "{:.2f}", runs: list[dict[str, Any]] = ok) -> str:
            return " / ".join(fmt.format(r[key]) for r in runs)

        causes = "; ".join(", ".join(f"{k} {v}" for k, v in r["by_cause"].items()) or "-" for r in ok)
        compute = " ; ".join(
            " / ".join(f"{r['compute_p99_ms'].get(n, float('nan')):.2f}" for n in ("estimator", "controller"))
            for r in ok
        )
        load = " / ".join(f"{r['load_before']:.1f}-{r['load_after']:.1f}" for r in ok)
        steal = " / ".join(f"{r['steal_s']:.2f}" for r in ok)
        gcs = " / ".join(_gc_cell(r["gc"]) for r in ok)
        delivery = " ; ".join(
            " / ".join(f"{r['parts_ms'].get(f'{n} delivery', [nan] * 3)[2]:.2f}" for n in ("estimator", "controller"))
            for r in ok
        )
        est = "" if ok[0]["estimator"] == "cnn" else " (truth)"
        lines.append(
            f"| {label}{est} | {len(ok)} | {each('p50_ms')} | {each('p99_ms')} | {each('p999_ms')} | {each('max_ms')} "
            f"| {each('misses', '{:d}')} of {ok[0]['steps']} | {causes} | {compute} | {delivery} | {gcs} | {load} "
            f"| {steal} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_bringup.bench_realtime"), description=(__doc__ or "").split("\n\n")[0]
    )
    ap.add_argument("--layout", choices=(*LAYOUTS, "both"), default="both", help="the layouts run (default: both)")
    ap.add_argument(
        "--ts", type=float, action="append", help="sample time [s], repeatable (default: 0.01); not 0.01: truth oracle"
    )
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of each run (--short: 10)")
    ap.add_argument("--runs", type=int, default=3, help="runs of each case (--short: 1)")
    ap.add_argument(
        "--load",
        nargs="?",
        const="on",
        default="off",
        choices=tuple(LOAD_CHOICES),
        help="beside tools/cpu_load.py, one busy process per core (--load = on; both: alternated with idle)",
    )
    ap.add_argument(
        "--rt",
        nargs="?",
        const="on",
        default="both",
        choices=tuple(RT_CHOICES),
        help="with heli-sil run --rt (--rt = on; default both, alternated; threads: --rt against --rt with every "
        "thread real time; all: also the gc settings alone)",
    )
    ap.add_argument("--short", action="store_true", help="10 s runs, one of each case")
    ap.add_argument("--only", default="", help="only the cases whose label contains this text (e.g. 'composed')")
    ap.add_argument("--cpu-load", type=Path, default=CPU_LOAD, help="the load generator (tools/cpu_load.py)")
    ap.add_argument("--out", type=Path, default=Path("runs"), help="directory of the JSON table")
    ap.add_argument("--keep", type=Path, help="keep the run directories (bags, logs) under this directory")
    args = parse_args(ap, argv)
    duration = 10.0 if args.short else args.duration
    runs = 1 if args.short else args.runs
    ts_values = args.ts or [0.01]
    if not duration > 0 or runs < 1 or not all(ts > 0 for ts in ts_values):
        ap.error("--duration and --ts must be > 0 and --runs >= 1")
    layouts = LAYOUTS if args.layout == "both" else (args.layout,)
    todo = [c for c in cases(runs, layouts, ts_values, args.load, args.rt) if args.only in c.label]
    if any(c.loaded for c in todo) and not args.cpu_load.is_file():
        ap.error(f"the load generator {args.cpu_load} is not there (--cpu-load PATH)")
    rows = []
    print(
        f"bench_realtime: {len(todo)} runs of {duration:g} s, {SCENARIO}, realtime, {os.cpu_count()} CPUs", flush=True
    )
    with tempfile.TemporaryDirectory() as tmp:
        where = args.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        for case in todo:
            row = measure(case, duration, where, args.cpu_load)
            rows.append(row)
            got = f"p99.9 {row['p999_ms']:.2f} ms, {row['misses']} misses" if "p50_ms" in row else "FAILED"
            print(
                f"  {case.label} #{case.repeat}: {got} (load {row['load_before']:.1f}-{row['load_after']:.1f})",
                flush=True,
            )
    print()
    print(table(rows))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-realtime-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(json.dumps({"duration_s": duration, "rows": rows}, indent=2), encoding="utf-8")
    print(f"table written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
