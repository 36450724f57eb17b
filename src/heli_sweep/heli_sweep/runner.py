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
import errno
import json
import logging
import os
import shutil
import sys
import time
from asyncio import CancelledError
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures import CancelledError as FutureCancelledError
from concurrent.futures.process import BrokenProcessPool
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
from heli_sweep.table import ResultsTable, now_utc, write_atomically

SWEEP_FILE = "sweep.yaml"
PLAN_FILE = "plan.jsonl"
TRAJECTORY_DIR = "trajectories"
GRAPH_RUNS_DIR = "runs"
DEFAULT_BATCH = 250
# The smallest batch a group of runs is split into to give every worker work: a batch's cost hardly depends
# on its size up to a few hundred runs (README "Sweeps", batch size and workers).
MIN_BATCH = 32
DASK_RETRIES = 2  # a task whose worker died is rescheduled; this many more on an exception
DASK_ALLOWED_FAILURES = 3  # distributed.scheduler.allowed-failures: worker deaths a task survives
LOCAL_ALLOWED_FAILURES = DASK_ALLOWED_FAILURES  # local pool: worker processes lost before the sweep stops
LOST_WORKER_WAIT_S = 5.0  # at most this long for a broken local pool's processes' exit codes
LOST_WORKER_POLL_S = 0.05  # each wait on one of them
WORKERS_GONE_S = 60.0  # Dask: no worker at all for this long is an infrastructure failure
DASK_POLL_S = 2.0  # Dask: how often the runner looks at the cluster while it waits for a task
DASK_CLOSE_S = 10.0  # Dask: bounded wait for the client to close after a failure
EXIT_INTERRUPTED = 130
EXIT_INFRASTRUCTURE = 75  # sysexits EX_TEMPFAIL: the cluster or the pool failed, re-run to resume
EXIT_NO_SPACE = 74  # sysexits EX_IOERR: the sweep directory's filesystem is full, free space and re-run
NO_SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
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


class InfrastructureError(RuntimeError):
    """The machinery of a sweep failed, not a run: the Dask scheduler or the client's connection lost, every
    worker gone, a task's worker killed more than ``allowed-failures`` times, the local pool's worker
    processes killed (e.g. by the OS, out of memory) more than :data:`LOCAL_ALLOWED_FAILURES` times, or the
    sweep directory's filesystem full. The runs it interrupted stay pending (no row); the sweep stops with
    ``exit_code``."""

    def __init__(self, what: str, exit_code: int = EXIT_INFRASTRUCTURE) -> None:
        super().__init__(what)
        self.what = what
        self.exit_code = exit_code


def no_space(exc: BaseException) -> bool:
    """An error that means a full filesystem (ENOSPC, or a quota)."""
    return isinstance(exc, OSError) and exc.errno in NO_SPACE_ERRNOS


def no_space_error(out: Path, exc: OSError) -> InfrastructureError:
    where = exc.filename or out
    try:
        free = f"{shutil.disk_usage(out).free / 2**20:.1f} MiB free"
    except OSError:
        free = "free space unknown"
    return InfrastructureError(f"no space left on the device of {where} ({free})", EXIT_NO_SPACE)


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


# ------------------------------------------------------------------------------------------------ rows
def method_of(config: Any) -> str:
    """The control method of a run: the estimator in the paper's scheme, 'integral_reconstructor', or
    '<controller>+<estimator>' for any other controller (``pid+kalman``)."""
    control = config.controller_choice
    if control is None:
        return config.loop
    if control.name == SCHEME_FEEDFORWARD_ESTIMATES:
        return config.estimator.name if config.estimator is not None else "?"
    if control.name == METHOD_IR:
        return METHOD_IR
    return control.name + (f"+{config.estimator.name}" if config.estimator is not None else "")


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
        "scheme": c.controller_choice.name if c.controller_choice else "",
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
    if result.get("excluded"):  # shadow estimators left out of a graph run (they could not start)
        row["excluded"] = json.dumps(result["excluded"], sort_keys=True)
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


def batch_count(n_runs: int, batch_size: int, workers: int) -> int:
    """How many batches a group of ``n_runs`` runs sharing a batch key is split into: enough that none holds
    more than ``batch_size`` runs, and up to one per worker while each still holds :data:`MIN_BATCH` runs."""
    if n_runs <= 0:
        return 0
    by_size = -(-n_runs // max(1, batch_size))
    spread = min(max(1, workers), max(1, n_runs // min(MIN_BATCH, max(1, batch_size))))
    return max(by_size, spread)


def plan_tasks(
    spec: SweepSpec, points: Sequence[Point], backend: str, opts: SweepOptions, workers: int | None = None
) -> list[Task]:
    """The tasks of the pending runs: batches of at most ``batch_size`` runs sharing a batch key
    (:func:`batch_count`: one per worker while each holds :data:`MIN_BATCH` runs; ``workers`` defaults to
    ``jobs``), single in-process runs for what the batched engine does not support, single graph runs."""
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
        n_batches = batch_count(len(group), opts.batch_size, workers if workers is not None else opts.jobs)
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
TaskOutcome = tuple[Task, "list[dict[str, Any]] | BaseException"]


class LocalExecutor:
    """Processes (spawned, one BLAS thread each) for in-process work, threads for graph runs. A worker process
    that dies (killed by the OS, e.g. out of memory) breaks the pool: every task it held is submitted again to
    a new pool, up to :data:`LOCAL_ALLOWED_FAILURES` times, then the sweep stops (:class:`InfrastructureError`)."""

    def __init__(self, jobs: int) -> None:
        for name in tasks.THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        self.jobs = jobs
        self._procs: ProcessPoolExecutor | None = None
        self._threads: ThreadPoolExecutor | None = None
        self._generation = 0  # of the process pool, so that one broken pool counts once
        self._handled = 0  # the last generation whose breaking was handled
        self._known: list[Any] = []  # the worker processes of the current pool (their exit codes, once lost)
        self.pool_losses = 0

    @property
    def workers(self) -> int:
        return self.jobs

    def submit(self, task: Task) -> Future:
        if task.kind == "graph":
            if self._threads is None:
                self._threads = ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="heli-sweep-graph")
            return self._threads.submit(tasks.run_task, task.payload)
        if self._procs is None:
            self._procs = ProcessPoolExecutor(max_workers=self.jobs, mp_context=get_context("spawn"))
            self._generation += 1
            self._known = []
        future = self._procs.submit(tasks.run_task, task.payload)
        known = {id(p) for p in self._known}
        self._known += [p for p in (getattr(self._procs, "_processes", None) or {}).values() if id(p) not in known]
        return future

    def _lost_worker_codes(self) -> list[int]:
        """The exit codes of the broken pool's processes that did not end normally. The pool's own manager
        thread reaps them too: a ``join`` that loses that race sees no exit code yet (``waitpid`` fails, the
        other thread has not stored the code), so each is waited for again until it has one, within
        :data:`LOST_WORKER_WAIT_S` in all."""
        deadline = time.monotonic() + LOST_WORKER_WAIT_S
        for p in self._known:
            while p.exitcode is None and time.monotonic() < deadline:
                p.join(timeout=min(LOST_WORKER_POLL_S, max(0.0, deadline - time.monotonic())))
        return [p.exitcode for p in self._known if p.exitcode not in (None, 0)]

    def run(self, task_list: Sequence[Task]) -> Iterator[TaskOutcome]:
        """Each task with its results (or the exception it raised), as they finish."""
        queue: dict[Future, tuple[Task, int]] = {}
        for t in task_list:
            queue[self.submit(t)] = (t, self._generation)
        while queue:
            done, _ = wait(list(queue), return_when=FIRST_COMPLETED)
            again: list[Task] = []
            for fut in done:
                task, generation = queue.pop(fut)
                exc = fut.exception()
                if isinstance(exc, BrokenProcessPool):
                    if generation > self._handled:  # this pool broke: count it once
                        self._handled = generation
                        self._pool_broken()
                    again.append(task)
                    continue
                yield task, exc if exc is not None else fut.result()
            for t in again:
                queue[self.submit(t)] = (t, self._generation)

    def _pool_broken(self) -> None:
        codes = self._lost_worker_codes()
        self.pool_losses += 1
        how = ", ".join(_exit_text(c) for c in codes) or "it ended abruptly"
        if self.pool_losses > LOCAL_ALLOWED_FAILURES:
            raise InfrastructureError(
                f"a worker process of the local pool was lost {self.pool_losses} times ({how}; killed by the OS, "
                f"e.g. out of memory?)"
            )
        print(f"sweep: a worker process of the local pool was lost ({how}); its tasks run again", file=sys.stderr)
        assert self._procs is not None
        self._procs.shutdown(wait=False, cancel_futures=True)
        self._procs = None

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


def _exit_text(code: int) -> str:
    import signal

    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class DaskExecutor:
    """Dask distributed: a LocalCluster (``scheduler='local'``, ``jobs`` single-threaded worker processes)
    or the cluster at ``scheduler`` (``tcp://host:8786``). A task whose worker dies is rescheduled by the
    scheduler (up to :data:`DASK_ALLOWED_FAILURES` deaths), and retried :data:`DASK_RETRIES` times on an
    exception. What the cluster loses beyond that — the scheduler or the connection to it, every worker for
    :data:`WORKERS_GONE_S`, a task's worker too often — is an :class:`InfrastructureError`."""

    def __init__(self, scheduler: str, jobs: int) -> None:
        import dask
        from dask.distributed import Client, LocalCluster

        for name in tasks.THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        dask.config.set({"distributed.scheduler.allowed-failures": DASK_ALLOWED_FAILURES})
        # the client logs its reconnection attempts with tracebacks; a lost scheduler is reported by the runner
        logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
        self.address = scheduler
        self.cluster = None
        try:
            if scheduler == "local":
                self.cluster = LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
                )
                self.client = Client(self.cluster)
            else:
                self.client = Client(scheduler)
        except (OSError, TimeoutError) as exc:
            raise InfrastructureError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from exc

    @property
    def workers(self) -> int:
        """Worker threads of the cluster now (at least 1)."""
        try:
            return max(1, sum(self.client.nthreads().values()))
        except (OSError, TimeoutError):
            return 1

    def submit(self, task: Task) -> Any:
        return self.client.submit(tasks.run_task, task.payload, key=task.key, pure=False, retries=DASK_RETRIES)

    def _lost(self, exc: BaseException) -> InfrastructureError | None:
        """The infrastructure failure an exception of a task's future means (None: the task's own error)."""
        from distributed.comm.core import CommClosedError
        from distributed.scheduler import KilledWorker

        if isinstance(exc, (CancelledError, FutureCancelledError)):
            groups = getattr(exc, "error_groups", None) or [exc]
            reasons = sorted({str(getattr(g, "reason", "") or "cancelled") for g in groups})
            return InfrastructureError(
                f"the connection to the Dask scheduler {self.address} was lost ({', '.join(reasons)})"
            )
        if isinstance(exc, KilledWorker):
            return InfrastructureError(
                f"a task's worker died more than {DASK_ALLOWED_FAILURES} times (allowed-failures): {exc.args[0]}"
            )
        if isinstance(exc, CommClosedError) or (isinstance(exc, (OSError, TimeoutError)) and not no_space(exc)):
            return InfrastructureError(f"the connection to the Dask scheduler {self.address} failed: {exc}")
        return None

    def _check_workers(self, since: float | None) -> float | None:
        """When the cluster has had no worker since (monotonic time), or None while it has workers."""
        info = self.client.scheduler_info() if self.client.status == "running" else {"workers": {1: None}}
        if info.get("workers"):
            return None
        now = time.monotonic()
        if since is not None and now - since > WORKERS_GONE_S:
            raise InfrastructureError(f"every worker of the Dask cluster {self.address} is gone")
        return since if since is not None else now

    def run(self, task_list: Sequence[Task]) -> Iterator[TaskOutcome]:
        """Each task with its results (or the exception it raised), as they finish."""
        from dask.distributed import wait as dask_wait

        futures = {self.submit(t): t for t in task_list}
        pending = set(futures)
        gone_since: float | None = None
        while pending:
            try:
                done, pending = dask_wait(list(pending), timeout=DASK_POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                gone_since = self._check_workers(gone_since)
                continue
            except (Exception, CancelledError) as exc:  # classified: the cluster lost, or not ours to handle
                lost = self._lost(exc)
                if lost is None:
                    raise
                raise lost from None
            for fut in done:
                task = futures[fut]
                try:
                    results = fut.result()
                except (Exception, CancelledError) as exc:  # classified: the cluster's failure or the task's
                    lost = self._lost(exc)
                    if lost is not None:
                        raise lost from None
                    yield task, exc
                    continue
                yield task, results

    def shutdown(self, cancel: bool = False) -> None:
        try:
            self.client.close(timeout=DASK_CLOSE_S)
        except (OSError, TimeoutError):
            pass  # a lost scheduler: nothing left to close
        finally:
            if self.cluster is not None:
                try:
                    self.cluster.close()
                except AssertionError:
                    # distributed's Nanny.kill on a worker process it is still restarting ("can only join a
                    # started process", distributed/process.py): the workers are gone either way
                    pass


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
    _write_text_atomically(out / SWEEP_FILE, yaml.safe_dump(doc, sort_keys=False))
    lines = [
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
        for p in points
    ]
    _write_text_atomically(out / PLAN_FILE, "".join(lines))


def _write_text_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_plan(out: Path) -> list[dict[str, Any]]:
    path = out / PLAN_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _write_trajectory(out: Path, run_id: str, columns: Mapping[str, Any]) -> str:
    import pyarrow as pa

    directory = out / TRAJECTORY_DIR
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{run_id}.parquet"
    write_atomically(
        pa.table(
            {
                k: list(v) if getattr(v, "dtype", None) is not None and v.dtype.kind in "OU" else v
                for k, v in columns.items()
            }
        ),
        path,
    )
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
    _check_directory(out, backend)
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
            from heli_sweep.report import write_report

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
    out = Path(opts.out)
    by_id = {p.run_id: p for p in pending}
    executor = make_executor(opts)
    progress = _Progress(len(pending), opts.progress)
    cancel = True
    try:
        task_list = plan_tasks(spec, pending, backend, opts, workers=executor.workers)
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
            if any(r.get(tasks.NO_SPACE_KEY) for r in results):
                raise InfrastructureError(
                    next(str(r["error"]) for r in results if r.get(tasks.NO_SPACE_KEY)), EXIT_NO_SPACE
                )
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
            outcome.ran += len(rows)
            outcome.failed += n_failed
            progress.update(len(rows), n_failed)
        cancel = False
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        progress.close()
        executor.shutdown(cancel=cancel)
