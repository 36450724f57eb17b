"""Planning a sweep's pending runs into tasks, the same way for every executor (so the same sweep gives the same
table): batches of the batched engine for runs that share a batch key (:func:`batch_count` of them per group),
single in-process runs for what the batched engine does not support, single graph runs. A task's payload is
plain data (picklable): what a local worker process or a Dask worker runs (:mod:`heli_sweep.tasks`,
:mod:`heli_sweep.graph_tasks`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from heli_sweep.directory import GRAPH_RUNS_DIR
from heli_sweep.spec import Point, SweepSpec

DEFAULT_BATCH = 250
# The smallest batch a group of runs is split into to give every worker work: a batch's cost hardly depends
# on its size up to a few hundred runs (docs/sweeps.md#batch-size-and-workers).
MIN_BATCH = 32


@dataclass
class Task:
    """Runs that go to one worker together, and the payload it runs them from."""

    kind: str  # batch | inprocess | graph
    points: list[Point]
    payload: dict[str, Any]

    @property
    def backend(self) -> str:
        return "batched" if self.kind == "batch" else self.kind

    @property
    def key(self) -> str:
        return f"heli-sweep-{self.kind}-{self.points[0].run_id}-{len(self.points)}"


def _point_payload(point: Point, trajectory: bool) -> dict[str, Any]:
    return {"run_id": point.run_id, "scenario": point.scenario, "trajectory": trajectory}


def default_timeout_s(point: Point) -> float:
    """A graph run's wall-time limit without ``--run-timeout``: 3 × its duration + 120 s, at least 180 s."""
    assert point.parsed is not None
    return max(180.0, 3.0 * point.parsed.duration_s + 120.0)


def batch_count(n_runs: int, batch_size: int, workers: int) -> int:
    """How many batches a group of ``n_runs`` runs sharing a batch key is split into: enough that none holds
    more than ``batch_size`` runs, and up to one per worker while each still holds :data:`MIN_BATCH` runs."""
    if n_runs <= 0:
        return 0
    by_size = -(-n_runs // max(1, batch_size))
    spread = min(max(1, workers), max(1, n_runs // min(MIN_BATCH, max(1, batch_size))))
    return max(by_size, spread)


def plan_tasks(
    spec: SweepSpec,
    points: Sequence[Point],
    backend: str,
    *,
    workers: int,
    batch_size: int = DEFAULT_BATCH,
    graph_root: Path | None = None,
    env: Mapping[str, str] | None = None,
    run_timeout_s: float | None = None,
) -> list[Task]:
    """The tasks of the pending runs: batches of at most ``batch_size`` runs sharing a batch key
    (:func:`batch_count`: one per worker of ``workers`` while each holds :data:`MIN_BATCH` runs), single
    in-process runs for what the batched engine does not support, single graph runs (their directories under
    ``graph_root``/runs, ``env`` added to their environment, ``run_timeout_s`` or :func:`default_timeout_s`)."""
    traj = spec.keep_trajectories.pick(points)
    bags = spec.keep_bags.pick(points)
    metrics = dataclasses.asdict(spec.metrics)
    out: list[Task] = []
    if backend == "graph":
        if graph_root is None:
            raise ValueError("plan_tasks: graph runs need graph_root (where their directories go)")
        for p in points:
            out.append(
                Task(
                    "graph",
                    [p],
                    {
                        "kind": "graph",
                        "point": _point_payload(p, False),
                        "metrics": metrics,
                        "keep_bag": p.run_id in bags,
                        "run_dir": str(Path(graph_root) / GRAPH_RUNS_DIR / p.run_id),
                        "env": dict(env or {}),
                        "timeout_s": run_timeout_s or default_timeout_s(p),
                    },
                )
            )
        return out
    if backend == "inprocess":
        return [
            Task(
                "inprocess",
                [p],
                {
                    "kind": "inprocess",
                    "point": _point_payload(p, p.run_id in traj or p.run_id in bags),
                    "metrics": metrics,
                },
            )
            for p in points
        ]
    from heli_sim.batched import batch_key, unsupported_reason

    groups: dict[Any, list[Point]] = {}
    for p in points:
        assert p.parsed is not None
        key = None
        if unsupported_reason(p.parsed.config) is None:
            try:
                key = batch_key(p.parsed.config)
            except (ValueError, RuntimeError, OSError):  # e.g. no checkpoint for its sensors: the run's own error
                key = None
        if key is None:
            payload = {"kind": "inprocess", "point": _point_payload(p, p.run_id in traj), "metrics": metrics}
            out.append(Task("inprocess", [p], payload))
            continue
        groups.setdefault(key, []).append(p)
    for group in groups.values():
        n_batches = batch_count(len(group), batch_size, workers)
        size = -(-len(group) // n_batches)
        for start in range(0, len(group), size):
            chunk = group[start : start + size]
            out.append(
                Task(
                    "batch",
                    chunk,
                    {
                        "kind": "batch",
                        "metrics": metrics,
                        "exact_learned": spec.exact_learned,
                        "points": [_point_payload(p, p.run_id in traj or p.run_id in bags) for p in chunk],
                    },
                )
            )
    return out
