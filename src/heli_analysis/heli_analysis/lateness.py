"""The report's real-time section: for every run recorded in ``mode: realtime`` (its bag holds ``/heli/timing``),
the step lateness (p50 / p99 / p99.9 / max), a histogram of it and the deadline misses by cause
(:mod:`heli_common.step_timing`, the run summary's numbers)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from heli_common import topics
from heli_common.bags import read_bag
from heli_common.record import read_scenario
from heli_common.step_timing import CAUSES, STARTUP_S, StepTimingSummary, histogram, summarise

FIGURE_FILE = "realtime_lateness.png"
FIGSIZE_IN = (7.0, 4.5)
DPI = 150


def load_timing(bag_dir: str | Path, ts_s: float | None = None) -> StepTimingSummary | None:
    """A realtime run's timing summary from its bag (None for a lockstep bag: no ``/heli/timing``); Ts from the
    bag's scenario unless given."""
    wanted = [topics.TIMING, *topics.NODE_TIMING_TOPICS.values()]
    data = read_bag(bag_dir, wanted)
    if not len(data.get(topics.TIMING, {}).get("step", [])):
        return None
    if ts_s is None:
        ts_s = float(read_scenario(bag_dir).get("ts_s", 0.01))
    nodes = {name: data[t] for name, t in topics.NODE_TIMING_TOPICS.items() if t in data}
    return summarise(data[topics.TIMING], ts_s, nodes)


def plot_lateness(summaries: Mapping[str, StepTimingSummary], out_dir: Path) -> Path:
    """One histogram per run (log axes), Ts/2 and Ts marked."""
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ts_values = set()
    for label, summary in summaries.items():
        edges, counts = histogram(summary.lateness_s, summary.ts_s)
        s = summary.stats
        ax.stairs(
            np.maximum(counts, 0.5),
            edges * 1e3,
            label=f"{label}: p99.9 {s.p999_s * 1e3:.2f} ms, {s.misses} misses",
            baseline=0.5,
        )
        ts_values.add(summary.ts_s)
    for ts in sorted(ts_values):
        ax.axvline(0.5 * ts * 1e3, color="0.5", linestyle="--", linewidth=0.8)
        ax.axvline(ts * 1e3, color="0.3", linestyle="-", linewidth=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("step lateness [ms] (dashed: Ts/2, solid: Ts)")
    ax.set_ylabel("steps")
    ax.set_title("Real time: how late each step advanced")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    path = out_dir / FIGURE_FILE
    fig.savefig(path)
    return path


def lateness_table(summaries: Mapping[str, StepTimingSummary]) -> str:
    rows = [
        "| run | Ts [ms] | steps | p50 [ms] | p99 [ms] | p99.9 [ms] | max [ms] | misses | later than Ts/2 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, summary in summaries.items():
        s = summary.stats
        rows.append(
            f"| {label} | {summary.ts_s * 1e3:g} | {s.steps} | {s.p50_s * 1e3:.3f} | {s.p99_s * 1e3:.3f} | "
            f"{s.p999_s * 1e3:.3f} | {s.max_s * 1e3:.3f} | {s.misses} ({100.0 * s.misses / max(s.steps, 1):.2f} %) | "
            f"{s.later_than_half} |"
        )
    return "\n".join(rows)


def misses_table(summaries: Mapping[str, StepTimingSummary]) -> str:
    """Misses by cause per run: how many, when the first and the last fell, the latest tick among them, and an
    example's detail."""
    rows = [
        "| run | cause | misses | first at [s] | last at [s] | example |",
        "|---|---|---|---|---|---|",
    ]
    for label, summary in summaries.items():
        if not summary.misses:
            rows.append(f"| {label} | — | 0 | | | |")
            continue
        for cause in CAUSES:
            these = [m for m in summary.misses if m.cause == cause]
            if these:
                example = f"step {these[0].step}: {these[0].detail}" if these[0].detail else f"step {these[0].step}"
                rows.append(
                    f"| {label} | {cause} | {len(these)} | {these[0].t_s:.2f} | {these[-1].t_s:.2f} | {example} |"
                )
    return "\n".join(rows)


def realtime_section(bag_dirs: Mapping[str, Path], out_dir: Path) -> tuple[list[str], list[Path]]:
    """The report's "Real time" section (markdown lines) and its figure, for the realtime bags among
    ``bag_dirs`` ({label: bag}); nothing when there is none."""
    summaries = {label: s for label, bag in bag_dirs.items() if (s := load_timing(bag)) is not None}
    if not summaries:
        return [], []
    figure = plot_lateness(summaries, out_dir)
    lines = [
        "",
        "## Real time: step lateness and deadline misses",
        "",
        "Runs in `mode: realtime`: sample k+1 is due at t0 + (k+1)·Ts of the steady clock; the lateness is how long "
        "after that the plant advanced, and a miss a step advanced before its Command(k) arrived (the last command "
        f"held). Causes, the first that applies: start-up (the first {STARTUP_S:g} s), garbage collection, a "
        "publish that blocked, a late plant tick (the loop had less than Ts/2), a late command "
        "(`heli_common.step_timing`).",
        "",
        lateness_table(summaries),
        "",
        misses_table(summaries),
        "",
        f"![{figure.stem}]({figure.name})",
    ]
    return lines, [figure]
