"""Running a sweep into its directory (:mod:`heli_sweep.directory`): validate every point, write the plan, skip
what is finished, plan the rest into tasks (:mod:`heli_sweep.planning`), run them on an executor
(:mod:`heli_sweep.executors`), stream each task's rows into the results table before the next, and end with
the report (:mod:`heli_sweep.report`).

Backends: ``batched`` (the batched engine; runs it does not support go to ``inprocess``), ``inprocess`` (the
scalar loop, one run a task), ``graph`` (one real ROS graph a task, K at once, through the installed graph
backend, :mod:`heli_sweep.graph_tasks`). Tasks are planned the same way for every executor, so the same sweep
gives the same table.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_common.execution import STATUS_FAILED, STATUS_OK
from heli_sweep.directory import check_directory, make_row, write_plan, write_trajectory
from heli_sweep.executors import Executor, make_executor
from heli_sweep.failures import EXIT_NO_SPACE, NO_SPACE_KEY, InfrastructureError, no_space, no_space_error
from heli_sweep.graph_tasks import GraphBackendError, graph_runner
from heli_sweep.planning import DEFAULT_BATCH, plan_tasks
from heli_sweep.report import write_report
from heli_sweep.spec import BACKENDS, DEFAULT_BACKEND, Point, SweepError, SweepSpec, expand, load_sweep
from heli_sweep.table import ResultsTable

EXIT_INTERRUPTED = 130


@dataclass
class SweepOptions:
    out: Path
    backend: str | None = None
    scheduler: str | None = None  # None: local pool; 'local': Dask LocalCluster; 'tcp://…': a Dask cluster
    jobs: int = os.cpu_count() or 1
    batch_size: int = DEFAULT_BATCH
    retry_failed: bool = False
    run_timeout_s: float | None = None
    progress: bool = True
    report: bool = True
    env: dict[str, str] = field(default_factory=dict)
    worker_dir: Path | None = None  # graph runs on Dask workers: where they write (default: out)
    max_runs: int | None = None  # run at most this many pending runs now (the rest stay pending)


@dataclass
class SweepOutcome:
    directory: Path
    planned: int
    skipped: int
    ran: int
    failed: int
    interrupted: bool = False
    wall_s: float = 0.0
    report: Path | None = None
    stopped: InfrastructureError | None = None  # the infrastructure failure that stopped the sweep
    pending: int = 0  # runs without a row when the sweep ended

    @property
    def exit_code(self) -> int:
        if self.stopped is not None:
            return self.stopped.exit_code
        return EXIT_INTERRUPTED if self.interrupted else 0


class _Progress:
    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        self.done = self.failed = 0
        if enabled and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", dynamic_ncols=True, file=sys.stderr, desc="sweep")

    def update(self, n: int, failed: int) -> None:
        self.done += n
        self.failed += failed
        if self.bar is not None:
            self.bar.set_postfix(done=self.done, failed=self.failed, refresh=False)
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_sweep(
    sweep: str | Path | SweepSpec, opts: SweepOptions, on_rows: Callable[[list[dict[str, Any]]], None] | None = None
) -> SweepOutcome:
    """Run a sweep file (or a parsed spec) into ``opts.out``; re-running skips every finished run. A failure
    of the infrastructure (:class:`InfrastructureError`: the cluster, the pool, a full disk) stops the sweep:
    the runs it interrupted keep no row, the outcome says what was lost and how many runs are pending."""
    t0 = time.perf_counter()
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep)
    backend = opts.backend or spec.backend or DEFAULT_BACKEND
    if backend not in BACKENDS:
        raise SweepError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    points = expand(spec)
    out = Path(opts.out)
    check_directory(out, backend)
    if backend == "graph":
        try:
            graph_runner()
        except GraphBackendError as exc:
            raise SweepError(f"sweep {spec.where}: backend 'graph': {exc}") from exc
    by_id = {p.run_id: p for p in points}
    table = ResultsTable(out)
    outcome = SweepOutcome(out, len(points), 0, 0, 0)
    try:
        write_plan(out, spec, points, backend)
        finished = table.finished(retry_failed=opts.retry_failed)
        pending = [p for p in points if p.run_id not in finished]
        outcome.skipped = len(points) - len(pending)
        if opts.max_runs is not None:
            pending = pending[: opts.max_runs]
        if pending:
            _run_pending(spec, pending, backend, opts, table, outcome, on_rows)
    except OSError as exc:
        if not no_space(exc):
            raise
        outcome.stopped = no_space_error(out, exc)
    except InfrastructureError as exc:
        outcome.stopped = exc
    outcome.wall_s = time.perf_counter() - t0
    if outcome.interrupted or outcome.stopped is not None:
        outcome.pending = _pending_count(table, points, opts.retry_failed)
        return outcome
    try:
        table.compact()
        rows = [r for r in table.rows() if r["run_id"] in by_id]
        table.export_csv(rows)
        if opts.report and rows:
            outcome.report = write_report(out)
    except OSError as exc:  # the rows are safe in their parts; the merge and the report wait for space
        if not no_space(exc):
            raise
        outcome.stopped = no_space_error(out, exc)
        outcome.pending = _pending_count(table, points, opts.retry_failed)
    outcome.wall_s = time.perf_counter() - t0
    return outcome


def _pending_count(table: ResultsTable, points: Sequence[Point], retry_failed: bool) -> int:
    try:
        finished = table.finished(retry_failed=retry_failed)
    except OSError:
        return len(points)
    return sum(1 for p in points if p.run_id not in finished)


def _run_pending(
    spec: SweepSpec,
    pending: Sequence[Point],
    backend: str,
    opts: SweepOptions,
    table: ResultsTable,
    outcome: SweepOutcome,
    on_rows: Callable[[list[dict[str, Any]]], None] | None,
) -> None:
    """Run the pending points and stream their rows into the table (a task's rows are written before the
    next task's); an infrastructure failure propagates after the executor is shut down."""
    executor = make_executor(opts.scheduler, opts.jobs)
    progress = _Progress(len(pending), opts.progress)
    cancel = True
    try:
        for rows in stream_rows(spec, pending, backend, opts, executor, table):
            if on_rows is not None:
                on_rows(rows)
            n_failed = sum(1 for r in rows if r["status"] != STATUS_OK)
            outcome.ran += len(rows)
            outcome.failed += n_failed
            progress.update(len(rows), n_failed)
        cancel = False
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        progress.close()
        executor.shutdown(cancel=cancel)


def stream_rows(
    spec: SweepSpec, points: Sequence[Point], backend: str, opts: SweepOptions, executor: Executor, table: ResultsTable
) -> Iterator[list[dict[str, Any]]]:
    """Plan ``points`` into tasks (:func:`heli_sweep.planning.plan_tasks`, for ``executor``'s workers), run them
    on ``executor`` and yield each task's rows once they are in ``table`` (its trajectories written): the one
    path from points to rows of the sweep runner and of the tuner (:mod:`heli_sweep.tune_study`). A task that
    raised gives failed rows; a full disk or a lost machinery raises :class:`InfrastructureError`."""
    out = Path(opts.out)
    by_id = {p.run_id: p for p in points}
    task_list = plan_tasks(
        spec,
        points,
        backend,
        workers=executor.workers,
        batch_size=opts.batch_size,
        graph_root=opts.worker_dir or opts.out,
        env=opts.env,
        run_timeout_s=opts.run_timeout_s,
    )
    for task, results in executor.run(task_list):
        if isinstance(results, BaseException):
            if no_space(results):
                raise results
            results = [
                {
                    "run_id": p.run_id,
                    "status": STATUS_FAILED,
                    "error": f"task failed: {type(results).__name__}: {results}",
                }
                for p in task.points
            ]
        if any(r.get(NO_SPACE_KEY) for r in results):
            raise InfrastructureError(next(str(r["error"]) for r in results if r.get(NO_SPACE_KEY)), EXIT_NO_SPACE)
        rows = []
        for result in results:
            point = by_id[result["run_id"]]
            if result.get("trajectory"):
                result = dict(result) | {"artifact": write_trajectory(out, point.run_id, result["trajectory"])}
            rows.append(make_row(spec, point, result, task.backend))
        table.append(rows)
        yield rows
