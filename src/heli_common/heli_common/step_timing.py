"""Real-time runs: how well the plant kept its schedule, and why each deadline miss happened.

Read from what a realtime run records per step: the plant's ``/heli/timing`` (``heli_msgs/StepTiming``: lateness,
the miss, when sample k was published and how long that took, the gc pause of its process) and each loop node's
``/heli/timing/<node>`` (``heli_msgs/NodeTiming``: when its step began and published, compute, publish, gc). Every
time is on the steady clock (CLOCK_MONOTONIC), which all processes of a machine share. Pure numpy: the run
summary (:mod:`heli_bringup.supervisor`), the report (:mod:`heli_analysis.report`) and the real-time bench call
these functions. Bags from before these fields existed still give the lateness statistics, and the attribution
that needs only the lateness (start-up, a late plant tick, a late command).

A miss at step k means the plant advanced k → k+1 without Command(k). Its cause, the first that applies
(docs/decisions.md#real-time-scheduling):

1. **start-up** — within the first :data:`STARTUP_S` of the run (first sends over each new connection);
2. **garbage collection** — a collection of at least ``SIGNIFICANT_FRACTION · Ts`` in the plant's process before
   it published sample k, or in a loop node's process during its step k;
3. **publish blocked** — a publish call of at least that long: the plant's of sample k, or a loop node's output;
4. **plant tick late** — sample k went out so late that the loop had less than Ts/2 before the tick (the tick
   before was late and this one caught up);
5. **late command** — none of these: the loop took longer than its budget (the detail names the largest part:
   a node's wait for its input — the delivery of a message, which waits for a DDS thread — or its compute, or,
   when the command went out before the tick and still was not in at it, the plant's delivery of it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

STARTUP_S = 1.0
SIGNIFICANT_FRACTION = 0.1  # a gc pause or a publish this fraction of Ts or longer can explain a miss
PERCENTILES = (50.0, 99.0, 99.9)

CAUSE_STARTUP = "start-up"
CAUSE_GC = "garbage collection"
CAUSE_PUBLISH = "publish blocked"
CAUSE_PLANT_LATE = "plant tick late"
CAUSE_LATE_COMMAND = "late command"
CAUSES = (CAUSE_STARTUP, CAUSE_GC, CAUSE_PUBLISH, CAUSE_PLANT_LATE, CAUSE_LATE_COMMAND)
LOOP_NODES = ("estimator", "controller")  # in the loop's order: each waits for the one before


def _column(cols: Mapping[str, np.ndarray], name: str, dtype: type = float) -> np.ndarray | None:
    return np.asarray(cols[name], dtype=dtype) if name in cols else None


@dataclass(frozen=True)
class PlantTiming:
    """The plant's ``/heli/timing``, one row per step advanced (optional columns: ``None`` in older bags)."""

    step: np.ndarray
    lateness_s: np.ndarray
    missed: np.ndarray
    tick_s: np.ndarray | None = None  # when the tick that advanced the step began (steady clock)
    sample_published_s: np.ndarray | None = None  # when publishing sample k ended
    publish_s: np.ndarray | None = None  # how long publishing sample k took
    gc_s: np.ndarray | None = None  # gc pause in the plant's process since the step before advanced

    @classmethod
    def from_columns(cls, cols: Mapping[str, np.ndarray]) -> PlantTiming:
        return cls(
            np.asarray(cols["step"], dtype=np.int64),
            np.asarray(cols["lateness_s"], dtype=float),
            np.asarray(cols["deadline_missed"], dtype=bool),
            _column(cols, "tick_s"),
            _column(cols, "sample_published_s"),
            _column(cols, "publish_s"),
            _column(cols, "gc_s"),
        )


@dataclass(frozen=True)
class NodeTiming:
    """A loop node's ``/heli/timing/<node>``, one row per step."""

    name: str
    step: np.ndarray
    received_s: np.ndarray
    published_s: np.ndarray
    compute_s: np.ndarray
    publish_s: np.ndarray
    gc_s: np.ndarray

    @classmethod
    def from_columns(cls, name: str, cols: Mapping[str, np.ndarray]) -> NodeTiming:
        return cls(
            name,
            np.asarray(cols["step"], dtype=np.int64),
            *(
                np.asarray(cols[c], dtype=float)
                for c in ("received_s", "published_s", "compute_s", "publish_s", "gc_s")
            ),
        )

    def rows(self, steps: np.ndarray) -> np.ndarray:
        """Row index of each of ``steps`` (-1 where this node has no row for it)."""
        steps = np.asarray(steps, dtype=np.int64)
        if self.step.size == 0:
            return np.full(steps.shape, -1, dtype=np.int64)
        order = np.argsort(self.step, kind="stable")
        sorted_steps = self.step[order]
        pos = np.clip(np.searchsorted(sorted_steps, steps), 0, order.size - 1)
        return np.where(sorted_steps[pos] == steps, order[pos], -1)


@dataclass(frozen=True)
class LatenessStats:
    steps: int
    p50_s: float
    p99_s: float
    p999_s: float
    max_s: float
    misses: int
    later_than_half: int

    def describe(self) -> str:
        ms = [v * 1e3 for v in (self.p50_s, self.p99_s, self.p999_s, self.max_s)]
        return f"p50 {ms[0]:.3f} ms, p99 {ms[1]:.3f} ms, p99.9 {ms[2]:.3f} ms, max {ms[3]:.3f} ms"


def lateness_stats(plant: PlantTiming, ts_s: float) -> LatenessStats:
    late = plant.lateness_s
    if late.size == 0:
        return LatenessStats(0, 0.0, 0.0, 0.0, 0.0, 0, 0)
    p50, p99, p999 = (float(v) for v in np.percentile(late, PERCENTILES))
    return LatenessStats(
        int(late.size), p50, p99, p999, float(late.max()), int(plant.missed.sum()), int(np.sum(late > 0.5 * ts_s))
    )


@dataclass(frozen=True)
class Miss:
    """One deadline miss: the step advanced without its command, when in the run, how late the tick was, why."""

    step: int
    t_s: float
    lateness_s: float
    cause: str
    detail: str = ""


def _largest_part(k: int, tick_s: float, published_s: float, rows: Sequence[tuple[NodeTiming, int]]) -> str:
    """For a late command: which part of the loop's step k took longest (a wait, a compute, the delivery)."""
    parts: list[tuple[float, str]] = []
    upstream = published_s
    for node, row in rows:
        if row < 0:
            return f"no {node.name} timing for step {k}"
        if np.isfinite(upstream):
            parts.append((node.received_s[row] - upstream, f"{node.name} waited for its input"))
        parts.append((node.compute_s[row], f"{node.name} computed"))
        upstream = node.published_s[row]
    if not parts:
        return ""
    early = tick_s - upstream if np.isfinite(upstream) and np.isfinite(tick_s) else float("nan")
    if early > 0:  # out before the tick, not in at it: the plant's delivery of the command took longer than that
        parts.append((early, "the plant's delivery of the command took over"))
    seconds, what = max(parts)
    detail = f"{what} {seconds * 1e3:.2f} ms"
    if early > 0 and seconds > early:
        detail += f"; the command went out {1e3 * early:.2f} ms before the tick"
    return detail


def attribute_misses(plant: PlantTiming, ts_s: float, nodes: Sequence[NodeTiming] = ()) -> list[Miss]:
    """Every miss of ``plant`` with its cause (the module docstring's order) and a detail."""
    significant = SIGNIFICANT_FRACTION * ts_s
    by_node = {n.name: n for n in nodes}
    ordered = [by_node[n] for n in LOOP_NODES if n in by_node] + [n for n in nodes if n.name not in LOOP_NODES]
    out: list[Miss] = []
    missed = np.flatnonzero(plant.missed)
    node_rows = [(node, node.rows(plant.step[missed])) for node in ordered]
    for j, i in enumerate(missed):
        k = int(plant.step[i])
        t_s = k * ts_s
        late = float(plant.lateness_s[i])
        all_rows = [(node, int(found[j])) for node, found in node_rows]
        rows = [(node, row) for node, row in all_rows if row >= 0]
        if t_s < STARTUP_S:
            out.append(Miss(k, t_s, late, CAUSE_STARTUP, f"in the first {STARTUP_S:g} s"))
            continue
        gcs = [(float(node.gc_s[row]), f"{node.name}'s process") for node, row in rows]
        if plant.gc_s is not None and i > 0:
            gcs.append((float(plant.gc_s[i - 1]), "the plant's process"))
        pause, where = max(gcs, default=(0.0, ""))
        if pause >= significant:
            out.append(Miss(k, t_s, late, CAUSE_GC, f"{pause * 1e3:.2f} ms in {where}"))
            continue
        publishes = [(float(node.publish_s[row]), f"{node.name}'s output") for node, row in rows]
        if plant.publish_s is not None:
            publishes.append((float(plant.publish_s[i]), f"the plant's sample {k}"))
        took, what = max(publishes, default=(0.0, ""))
        if took >= significant:
            out.append(Miss(k, t_s, late, CAUSE_PUBLISH, f"{what}: {took * 1e3:.2f} ms"))
            continue
        tick = float(plant.tick_s[i]) if plant.tick_s is not None else float("nan")
        published = float(plant.sample_published_s[i]) if plant.sample_published_s is not None else float("nan")
        if np.isfinite(tick) and np.isfinite(published):
            budget = tick - published
        else:
            budget = ts_s + late - (float(plant.lateness_s[i - 1]) if i > 0 else 0.0)
        if budget < 0.5 * ts_s:
            out.append(Miss(k, t_s, late, CAUSE_PLANT_LATE, f"the loop had {budget * 1e3:.2f} ms"))
            continue
        out.append(Miss(k, t_s, late, CAUSE_LATE_COMMAND, _largest_part(k, tick, published, all_rows)))
    return out


def loop_parts(plant: PlantTiming, nodes: Sequence[NodeTiming]) -> dict[str, np.ndarray]:
    """Where each step's time in the loop went, per step the plant advanced [s]: the plant's publish of sample
    k, each loop node's wait for its input (from the upstream publish's end to its step's start: the delivery
    through DDS and the executor's wake-up) and its compute, and the slack from the command's publish to the
    plant's tick (negative: the command came too late). Parts that a bag cannot give are left out; a step a
    node has no row for is NaN. What limits a real-time run: the largest of these at its tail."""
    out: dict[str, np.ndarray] = {}
    if plant.publish_s is not None:
        out["plant publish"] = plant.publish_s
    by_node = {n.name: n for n in nodes}
    upstream = plant.sample_published_s
    for name in LOOP_NODES:
        node = by_node.get(name)
        if node is None:
            continue
        rows = node.rows(plant.step)
        have = rows >= 0

        def column(values: np.ndarray, rows: np.ndarray = rows, have: np.ndarray = have) -> np.ndarray:
            return np.where(have, values[np.maximum(rows, 0)], np.nan) if values.size else np.full(rows.shape, np.nan)

        received = column(node.received_s)
        if upstream is not None:
            out[f"{name} delivery"] = received - upstream
        out[f"{name} compute"] = column(node.compute_s)
        out[f"{name} publish"] = column(node.publish_s)
        upstream = column(node.published_s)
    if upstream is not None and plant.tick_s is not None and by_node:
        out["slack to the tick"] = plant.tick_s - upstream
    return out


def misses_by_cause(misses: Sequence[Miss]) -> dict[str, int]:
    """Counts per cause, every cause listed (in :data:`CAUSES` order)."""
    counts = dict.fromkeys(CAUSES, 0)
    for m in misses:
        counts[m.cause] = counts.get(m.cause, 0) + 1
    return counts


def histogram(lateness_s: np.ndarray, ts_s: float, bins: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """(edges [s], counts) of the lateness on a log axis from half the smallest (positive) to the largest; the
    report draws it with Ts/2 and Ts marked."""
    late = np.asarray(lateness_s, dtype=float)
    positive = late[late > 0]
    low = 0.5 * float(positive.min()) if positive.size else 1e-6
    high = max(float(late.max()) if late.size else ts_s, ts_s) * 1.05
    edges = np.geomspace(low, high, bins + 1)
    counts, _ = np.histogram(np.clip(late, low, None), bins=edges)
    return edges, counts


@dataclass(frozen=True)
class StepTimingSummary:
    """Everything the run summary and the report say about a realtime run's timing."""

    ts_s: float
    stats: LatenessStats
    misses: list[Miss]
    nodes: list[NodeTiming] = field(default_factory=list)
    lateness_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # every step's, for the histogram

    @property
    def by_cause(self) -> dict[str, int]:
        return misses_by_cause(self.misses)

    def lines(self) -> list[str]:
        s = self.stats
        share = 100.0 * s.misses / s.steps if s.steps else 0.0
        out = [
            f"real time: step lateness {s.describe()}; {s.misses} deadline misses of {s.steps} steps "
            f"({share:.2f} %, last command held); {s.later_than_half} steps later than Ts/2"
        ]
        if s.misses:
            causes = ", ".join(f"{cause} {n}" for cause, n in self.by_cause.items() if n)
            where = ", ".join(f"{m.t_s:.2f} s" for m in self.misses[:5]) + (" ..." if len(self.misses) > 5 else "")
            out.append(f"real time: misses by cause: {causes}; at t = {where}")
        loop = self.loop_line()
        if loop:
            out.append(loop)
        return out

    def loop_line(self) -> str:
        """The loop nodes' compute and the sample-to-command time (p50 / p99): what limits the step."""
        parts = []
        for node in self.nodes:
            if node.compute_s.size:
                p50, p99 = np.percentile(node.compute_s, [50, 99]) * 1e3
                parts.append(f"{node.name} compute {p50:.2f} / {p99:.2f} ms")
        return f"real time: loop per step (p50 / p99): {', '.join(parts)}" if parts else ""


def summarise(
    plant_cols: Mapping[str, np.ndarray], ts_s: float, node_cols: Mapping[str, Mapping[str, np.ndarray]] | None = None
) -> StepTimingSummary:
    """The summary from bag columns (:func:`heli_common.bags.read_bag`): the plant's ``/heli/timing`` and
    ``{node name: its /heli/timing/<node> columns}``."""
    plant = PlantTiming.from_columns(plant_cols)
    nodes = [
        NodeTiming.from_columns(name, cols) for name, cols in (node_cols or {}).items() if len(cols.get("step", []))
    ]
    return StepTimingSummary(
        ts_s, lateness_stats(plant, ts_s), attribute_misses(plant, ts_s, nodes), nodes, plant.lateness_s
    )
