"""Running a sweep into its directory: plan, skip what is finished, run the rest as tasks, stream the rows.

    DIR/sweep.yaml          the resolved sweep file (base scenario inlined, seeds, backend)
    DIR/plan.jsonl          one line per run of the plan: run id, pair id, labels, repeat, seed, scenario
    DIR/results.parquet     one row per finished run (and DIR/results/part-*.parquet while running)
    DIR/results.csv         the same rows as CSV
    DIR/trajectories/<run_id>.parquet   full trajectories where asked (batched / in-process runs)
    DIR/runs/<run_id>/      graph runs: scenario, bringup log and, where asked, the bag
    DIR/report/             the study report (heli_sweep.report)

Backends: ``batched`` (the batched engine; runs it does not support go to ``inprocess``), ``inprocess``
(the scalar loop, one run a task), ``graph`` (one real ROS graph a task, K at once). Executors: a local pool
(processes for in-process work, threads driving subprocesses for graph runs) or Dask distributed
(``scheduler='local'``: a LocalCluster sized to the machine; ``'tcp://host:8786'``: an existing cluster).
Tasks are planned the same way for both (:func:`plan_tasks`), so the same sweep gives the same table.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import yaml

from heli_common.execution import STATUS_FAILED, STATUS_OK
from heli_common.params import B_PSI_NMS_RAD, B_THETA_NMS_RAD
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_sweep import tasks
from heli_sweep.spec import (
    BACKENDS,
    DEFAULT_BACKEND,
    Point,
    SweepError,
    SweepSpec,
    expand,
    load_sweep,
    resolved_document,
)
from heli_sweep.table import ResultsTable, now_utc

SWEEP_FILE = "sweep.yaml"
PLAN_FILE = "plan.jsonl"
TRAJECTORY_DIR = "trajectories"
GRAPH_RUNS_DIR = "runs"
DEFAULT_BATCH = 250
DASK_RETRIES = 2  # a task whose worker died is rescheduled; this many more on an exception
DASK_ALLOWED_FAILURES = 3  # distributed.scheduler.allowed-failures: worker deaths a task survives
EXIT_INTERRUPTED = 130
AXIS_PREFIX = "axis."
METHOD_IR = SCHEME_INTEGRAL_RECONSTRUCTOR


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

    @property
    def exit_code(self) -> int:
        return EXIT_INTERRUPTED if self.interrupted else 0


# ------------------------------------------------------------------------------------------------ rows
def method_of(config: Any) -> str:
    """The control method of a run: the estimator in the paper's scheme, or 'integral_reconstructor'."""
    if config.controller is None:
        return config.loop
    if config.controller.scheme == SCHEME_FEEDFORWARD_ESTIMATES:
        return config.estimator.name if config.estimator is not None else "?"
    return METHOD_IR


def point_columns(spec: SweepSpec, point: Point) -> dict[str, Any]:
    """The columns a run's row has before it runs: ids, labels, and what its scenario decides."""
    s = point.parsed
    assert s is not None
    c = s.config
    params = c.plant.params
    cols: dict[str, Any] = {
        "run_id": point.run_id,
        "pair_id": point.pair_id,
        "sweep": spec.name,
        "point": point.index,
        "repeat": point.repeat,
        "seed": point.seed,
    }
    cols |= {AXIS_PREFIX + k: v for k, v in point.labels.items()}
    cols |= {
        "case": c.plant.disturbance_case,
        "scheme": c.controller.scheme if c.controller else "",
        "estimator": c.estimator.name if c.estimator else "",
        "method": method_of(c),
        "shadows": ",".join(x.name for x in c.shadows),
        "sensors": c.plant.config.sensors.preset,
        "actuators": c.plant.config.actuators.preset,
        "b_theta_nms_rad": params.b_theta_nms_rad,
        "b_psi_nms_rad": params.b_psi_nms_rad,
        "friction_scale_theta": params.b_theta_nms_rad / B_THETA_NMS_RAD,
        "friction_scale_psi": params.b_psi_nms_rad / B_PSI_NMS_RAD,
        "duration_s": s.duration_s,
        "ts_s": c.ts_s,
        "n_steps": c.n_steps,
    }
    return cols


def make_row(spec: SweepSpec, point: Point, result: Mapping[str, Any], backend: str) -> dict[str, Any]:
    row = point_columns(spec, point)
    row |= {
        "backend": backend,
        "status": result.get("status", STATUS_FAILED),
        "error": result.get("error") or "",
        "failed_step": result.get("failed_step"),
        "steps_run": result.get("steps_run"),
        "wall_s": result.get("wall_s"),
        "batch_size": result.get("batch_size"),
        "host": result.get("host", ""),
        "domain_id": result.get("domain_id"),
        "exit_code": result.get("exit_code"),
        "artifact": result.get("artifact", ""),
        "finished_at": now_utc(),
    }
    row |= dict(result.get("metrics") or {})
    return row


# ------------------------------------------------------------------------------------------------ tasks
@dataclass
class Task:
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
    assert point.parsed is not None
    return max(180.0, 3.0 * point.parsed.duration_s + 120.0)


def plan_tasks(spec: SweepSpec, points: Sequence[Point], backend: str, opts: SweepOptions) -> list[Task]:
    """The tasks of the pending runs: batches of at most ``batch_size`` runs sharing a batch key (as many as
    needed for every worker to have work), single in-process runs for what the batched engine does not
    support, single graph runs."""
    traj = spec.keep_trajectories.pick(points)
    bags = spec.keep_bags.pick(points)
    metrics = dataclasses.asdict(spec.metrics)
    out: list[Task] = []
    if backend == "graph":
        root = opts.worker_dir or opts.out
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
                        "run_dir": str(Path(root) / GRAPH_RUNS_DIR / p.run_id),
                        "env": dict(opts.env),
                        "timeout_s": opts.run_timeout_s or default_timeout_s(p),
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
        n_batches = max(-(-len(group) // max(1, opts.batch_size)), min(opts.jobs, len(group)))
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


# ------------------------------------------------------------------------------------------------ executors
class LocalExecutor:
    """Processes (spawned, one BLAS thread each) for in-process work, threads for graph runs."""

    def __init__(self, jobs: int) -> None:
        for name in tasks.THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        self.jobs = jobs
        self._procs: ProcessPoolExecutor | None = None
        self._threads: ThreadPoolExecutor | None = None

    def submit(self, task: Task) -> Future:
        if task.kind == "graph":
            if self._threads is None:
                self._threads = ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="heli-sweep-graph")
            return self._threads.submit(tasks.run_task, task.payload)
        if self._procs is None:
            self._procs = ProcessPoolExecutor(max_workers=self.jobs, mp_context=get_context("spawn"))
        return self._procs.submit(tasks.run_task, task.payload)

    def completed(self, futures: Sequence[Future]) -> Iterator[Future]:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            yield from done

    def shutdown(self, cancel: bool = False) -> None:
        if cancel:
            tasks.stop_active_runs()
        for pool in (self._threads, self._procs):
            if pool is None:
                continue
            if cancel and isinstance(pool, ProcessPoolExecutor):
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskExecutor:
    """Dask distributed: a LocalCluster (``scheduler='local'``, ``jobs`` single-threaded worker processes)
    or the cluster at ``scheduler`` (``tcp://host:8786``). A task whose worker dies is rescheduled by the
    scheduler (up to :data:`DASK_ALLOWED_FAILURES` deaths), and retried :data:`DASK_RETRIES` times on an
    exception."""

    def __init__(self, scheduler: str, jobs: int) -> None:
        import dask
        from dask.distributed import Client, LocalCluster

        for name in tasks.THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        dask.config.set({"distributed.scheduler.allowed-failures": DASK_ALLOWED_FAILURES})
        self.cluster = None
        if scheduler == "local":
            self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
        else:
            self.client = Client(scheduler)

    def submit(self, task: Task) -> Any:
        return self.client.submit(tasks.run_task, task.payload, key=task.key, pure=False, retries=DASK_RETRIES)

    def completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        from dask.distributed import as_completed

        yield from as_completed(futures)

    def shutdown(self, cancel: bool = False) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def make_executor(opts: SweepOptions) -> LocalExecutor | DaskExecutor:
    return DaskExecutor(opts.scheduler, opts.jobs) if opts.scheduler else LocalExecutor(opts.jobs)


# ------------------------------------------------------------------------------------------------ the run
def _check_directory(out: Path, backend: str) -> None:
    stored = out / SWEEP_FILE
    if not stored.is_file():
        return
    try:
        doc = yaml.safe_load(stored.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError:
        return
    earlier = (doc.get("_resolved") or {}).get("backend")
    if earlier and earlier != backend:
        raise SweepError(
            f"sweep directory {out} holds a {earlier!r} sweep; run the {backend!r} backend into "
            f"another directory (--out), so that the two tables stay apart"
        )


def write_plan(out: Path, spec: SweepSpec, points: Sequence[Point], backend: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    doc = resolved_document(spec, len(points))
    doc["_resolved"]["backend"] = backend
    tmp = out / (SWEEP_FILE + ".tmp")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    os.replace(tmp, out / SWEEP_FILE)
    tmp = out / (PLAN_FILE + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for p in points:
            fh.write(
                json.dumps(
                    {
                        "run_id": p.run_id,
                        "pair_id": p.pair_id,
                        "point": p.index,
                        "labels": p.labels,
                        "repeat": p.repeat,
                        "seed": p.seed,
                        "scenario": p.scenario,
                    },
                    default=str,
                )
                + "\n"
            )
    os.replace(tmp, out / PLAN_FILE)


def read_plan(out: Path) -> list[dict[str, Any]]:
    path = out / PLAN_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _write_trajectory(out: Path, run_id: str, columns: Mapping[str, Any]) -> str:
    import pyarrow as pa
    import pyarrow.parquet as pq

    directory = out / TRAJECTORY_DIR
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{run_id}.parquet"
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(
        pa.table(
            {
                k: list(v) if getattr(v, "dtype", None) is not None and v.dtype.kind in "OU" else v
                for k, v in columns.items()
            }
        ),
        tmp,
    )
    os.replace(tmp, path)
    return str(path)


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
    """Run a sweep file (or a parsed spec) into ``opts.out``; re-running skips every finished run."""
    t0 = time.perf_counter()
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep)
    backend = opts.backend or spec.backend or DEFAULT_BACKEND
    if backend not in BACKENDS:
        raise SweepError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    points = expand(spec)
    out = Path(opts.out)
    _check_directory(out, backend)
    write_plan(out, spec, points, backend)
    table = ResultsTable(out)
    finished = table.finished(retry_failed=opts.retry_failed)
    pending = [p for p in points if p.run_id not in finished]
    skipped = len(points) - len(pending)
    if opts.max_runs is not None:
        pending = pending[: opts.max_runs]
    by_id = {p.run_id: p for p in points}
    task_list = plan_tasks(spec, pending, backend, opts)
    progress = _Progress(len(pending), opts.progress)
    ran = failed = 0
    interrupted = False
    executor = make_executor(opts) if task_list else None
    try:
        if executor is not None:
            futures = {executor.submit(t): t for t in task_list}
            for fut in executor.completed(list(futures)):
                task = futures[fut]
                try:
                    results = fut.result()
                except Exception as exc:  # a lost worker, a crashed task: error rows
                    results = [
                        {
                            "run_id": p.run_id,
                            "status": STATUS_FAILED,
                            "error": f"task failed: {type(exc).__name__}: {exc}",
                        }
                        for p in task.points
                    ]
                rows = []
                for result in results:
                    point = by_id[result["run_id"]]
                    if result.get("trajectory"):
                        result = dict(result) | {"artifact": _write_trajectory(out, point.run_id, result["trajectory"])}
                    rows.append(make_row(spec, point, result, task.backend))
                table.append(rows)
                if on_rows is not None:
                    on_rows(rows)
                n_failed = sum(1 for r in rows if r["status"] != STATUS_OK)
                ran += len(rows)
                failed += n_failed
                progress.update(len(rows), n_failed)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        progress.close()
        if executor is not None:
            executor.shutdown(cancel=interrupted)
    outcome = SweepOutcome(out, len(points), skipped, ran, failed, interrupted, time.perf_counter() - t0)
    if interrupted:
        return outcome
    table.compact()
    rows = [r for r in table.rows() if r["run_id"] in by_id]
    table.export_csv(rows)
    if opts.report and rows:
        from heli_sweep.report import write_report

        outcome.report = write_report(out)
    return outcome
