"""Where a sweep's tasks run: what a worker runs (:func:`run_task`, a task by its kind), and the executors that
run it — a local pool (:class:`LocalExecutor`: processes for in-process work, threads driving subprocesses for
graph runs), this process (:class:`SerialExecutor`) or Dask distributed (:class:`DaskExecutor`;
``scheduler='local'``: a LocalCluster sized to the machine; ``'tcp://host:8786'``: an existing cluster). Each
yields every task with its results (or the exception it raised) as they finish; what the machinery loses beyond
its retries is an :class:`~heli_sweep.failures.InfrastructureError`.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
from asyncio import CancelledError
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures import CancelledError as FutureCancelledError
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any

from heli_sweep.failures import InfrastructureError, no_space
from heli_sweep.graph_tasks import run_graph_task, stop_active_runs
from heli_sweep.planning import Task
from heli_sweep.tasks import THREAD_VARIABLES, run_batch_task, run_inprocess_task

DASK_RETRIES = 2  # a task whose worker died is rescheduled; this many more on an exception
DASK_ALLOWED_FAILURES = 3  # distributed.scheduler.allowed-failures: worker deaths a task survives
LOCAL_ALLOWED_FAILURES = DASK_ALLOWED_FAILURES  # local pool: worker processes lost before the sweep stops
LOST_WORKER_WAIT_S = 5.0  # at most this long for a broken local pool's processes' exit codes
LOST_WORKER_POLL_S = 0.05  # each wait on one of them
WORKERS_GONE_S = 60.0  # Dask: no worker at all for this long is an infrastructure failure
DASK_POLL_S = 2.0  # Dask: how often the runner looks at the cluster while it waits for a task
DASK_CLOSE_S = 10.0  # Dask: bounded wait for the client to close after a failure

TASKS = {"batch": run_batch_task, "inprocess": run_inprocess_task, "graph": run_graph_task}

# Fault injection (tests): the first task that finds this file missing creates it and SIGKILLs its own worker
# process, as a lost machine or the OOM killer would; the task must run again elsewhere. With
# FAULT_KILL_WORKER_ENV = "always", every task does so.
FAULT_KILL_WORKER_ONCE_ENV = "HELI_SWEEP_FAULT_KILL_WORKER_ONCE"

FAULT_KILL_WORKER_ENV = "HELI_SWEEP_FAULT_KILL_WORKER"


def _injected_kill() -> None:
    marker = os.environ.get(FAULT_KILL_WORKER_ONCE_ENV)
    if os.environ.get(FAULT_KILL_WORKER_ENV) == "always":
        os.kill(os.getpid(), signal.SIGKILL)
    if marker:
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return
        os.kill(os.getpid(), signal.SIGKILL)


def run_task(payload: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Any task by its ``kind`` (what the executors submit)."""
    if payload["kind"] != "graph":  # graph tasks of the local pool are threads of the runner itself
        _injected_kill()
    return TASKS[payload["kind"]](payload)


TaskOutcome = tuple[Task, "list[dict[str, Any]] | BaseException"]


class LocalExecutor:
    """Processes (spawned, one BLAS thread each) for in-process work, threads for graph runs. A worker process
    that dies (killed by the OS, e.g. out of memory) breaks the pool: every task it held is submitted again to
    a new pool, up to :data:`LOCAL_ALLOWED_FAILURES` times, then the sweep stops (:class:`InfrastructureError`)."""

    def __init__(self, jobs: int) -> None:
        for name in THREAD_VARIABLES:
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
            return self._threads.submit(run_task, task.payload)
        if self._procs is None:
            self._procs = ProcessPoolExecutor(max_workers=self.jobs, mp_context=get_context("spawn"))
            self._generation += 1
            self._known = []
        future = self._procs.submit(run_task, task.payload)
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
            stop_active_runs()
        for pool in (self._threads, self._procs):
            if pool is None:
                continue
            if cancel and isinstance(pool, ProcessPoolExecutor):
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=not cancel, cancel_futures=cancel)


def _exit_text(code: int) -> str:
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

        for name in THREAD_VARIABLES:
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
        return self.client.submit(run_task, task.payload, key=task.key, pure=False, retries=DASK_RETRIES)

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


class SerialExecutor:
    """Every task in this process, one after the other (``heli-sil tune --jobs 1``: no worker processes to
    start, which dominates a tiny tuning; a plug-in found on this process' path is found by its tasks). A
    task's exception is its result, as with the pools; nothing survives this process' own death."""

    workers = 1

    def run(self, task_list: Sequence[Task]) -> Iterator[TaskOutcome]:
        for task in task_list:
            try:
                results = TASKS[task.payload["kind"]](task.payload)
            except Exception as exc:  # a task's failure is its result (its runs become failed rows)
                yield task, exc
                continue
            yield task, results

    def shutdown(self, cancel: bool = False) -> None:
        if cancel:
            stop_active_runs()


Executor = LocalExecutor | DaskExecutor | SerialExecutor


def make_executor(scheduler: str | None, jobs: int, serial: bool = False) -> Executor:
    """Dask at ``scheduler`` ('local' or 'tcp://…'), else the local pool; ``jobs`` workers; ``serial`` (without
    a scheduler): this process (:class:`SerialExecutor`)."""
    if scheduler:
        return DaskExecutor(scheduler, jobs)
    return SerialExecutor() if serial else LocalExecutor(jobs)
