"""The work of a sweep, as plain functions of plain payloads (picklable; what a local process pool or a Dask
worker runs): a batch of runs on the batched engine, one run in-process, one run through a real ROS graph.
Each returns result dicts (metrics, status, error, …); the runner turns them into table rows.

Graph runs are subprocesses ``python -m heli_bringup.run SCENARIO --out DIR --domain-id D`` in a process
group of their own, so a run that exceeds its time-out is stopped as a whole (SIGINT first, which closes the
bag, then SIGKILL; the bringup's nodes die with it). Their environment is explicit: the worker's own
environment with ROS discovery confined to the host, the ROS variables the sweep passes
(:func:`graph_environment`) and one BLAS thread. The ``ROS_DOMAIN_ID`` is allocated per worker: a worker
holds one of :data:`DOMAIN_SLOTS` slots of the host (an ``flock`` on ``sweep-slot-<i>.lock`` in the machine-wide
lock directory of the domain leases, ``heli_common.domains``, shared by every user, held for
the worker's life, released by the kernel when it dies) and uses only the ids of its slot, each checked free
against the bringup's own leases (``/tmp/heli-sil-domains``) — so workers on one host never collide, with
each other or with runs outside the sweep.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
DOMAIN_SLOTS = 10
DOMAINS_PER_SLOT = 10  # slot i: ROS_DOMAIN_ID 1 + 10 i … 10 + 10 i
STOP_GRACE_S = 20.0
LOG_TAIL_LINES = 12
NO_FREE_DOMAIN = "no free ROS_DOMAIN_ID"
SCENARIO_INPUT = "scenario-input.yaml"
RUN_SUBDIR = "run"
LOG_FILE = "bringup.log"
# A result with this key set: the run stopped because its filesystem is full — not the run's failure, the
# sweep stops (runner.InfrastructureError) and the run stays pending.
NO_SPACE_KEY = "no_space"
NO_SPACE_TEXTS = ("No space left on device", "[Errno 28]", "Disk quota exceeded")


def limit_threads() -> None:
    """One BLAS thread per worker process (set before numpy is imported in a fresh process)."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


def _host() -> str:
    return socket.gethostname()


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


# ------------------------------------------------------------------------------------------------ in-process
def _parse(scenario: Mapping[str, Any]) -> Any:
    import copy

    from heli_sim.scenario import parse_scenario
    from heli_sweep.spec import canonical

    return parse_scenario(
        copy.deepcopy(dict(scenario)), where=str(scenario.get("name", "point")), source_text=canonical(scenario)
    )


def record_metrics(record: Any, config: Any, settings: Any) -> dict[str, float]:
    """The metrics of a whole run record (in-process or from a bag), by the batched engine's accumulator. The
    loop's velocities: the estimate (paper's scheme) or the integral reconstructor's, replayed on the
    measurements exactly as the controller computed them (comparison scheme)."""
    from heli_common.params import HeliParams
    from heli_common.schemes import SCHEME_INTEGRAL_RECONSTRUCTOR
    from heli_estimator.core.registry import make_estimator
    from heli_sim.batched_metrics import LOOP_SOURCE, metrics_from_arrays
    from heli_sim.closed_loop import replay_estimator

    loop: Mapping[str, Any] | None = record.estimate
    if config.controller is not None and config.controller.scheme == SCHEME_INTEGRAL_RECONSTRUCTOR:
        rec = make_estimator(
            "reconstructor",
            ts_s=config.ts_s,
            params=HeliParams(),
            options={
                "theta_dot0_rad_s": config.controller.theta_dot0_rad_s,
                "psi_dot0_rad_s": config.controller.psi_dot0_rad_s,
            },
        )
        table = replay_estimator(rec, record, config.ts_s)
        loop = {k: table[k] for k in ("theta_dot_rad_s", "psi_dot_rad_s")}
    estimates: dict[str, Any] = {LOOP_SOURCE: loop}
    estimates.update(dict(record.shadows))
    return metrics_from_arrays(config.ts_s, record.tracking, record.command, record.truth, estimates, settings)


def trajectory_columns(record: Any) -> dict[str, Any]:
    """A run record as one wide table: ``<table>.<field>`` columns (``shadow.<name>.<field>`` for shadows)."""
    out: dict[str, Any] = {}
    for name in ("measurement", "truth", "estimate", "command", "tracking"):
        table = getattr(record, name)
        if table is not None:
            out.update({f"{name}.{k}": v for k, v in table.items()})
    for shadow, table in record.shadows.items():
        out.update({f"shadow.{shadow}.{k}": v for k, v in table.items()})
    return out


def run_batch_task(payload: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A batch of runs on the batched engine (one :func:`heli_sim.batched.run_batch`); a batch that cannot be
    built (or crashes) gives every run an error result."""
    limit_threads()
    from heli_sim.batched import run_batch
    from heli_sim.batched_metrics import MetricSettings

    points = payload["points"]
    settings = MetricSettings(**payload.get("metrics", {}))
    t0 = time.perf_counter()
    try:
        configs = [_parse(p["scenario"]).config for p in points]
        results = run_batch(
            configs,
            trajectories=[bool(p.get("trajectory")) for p in points],
            settings=settings,
            exact_learned=bool(payload.get("exact_learned", False)),
        )
    except Exception as exc:  # a task reports every failure as rows, never crashes the sweep
        message = _error_text(exc)
        wall = time.perf_counter() - t0
        return [
            {
                "run_id": p["run_id"],
                "status": "failed",
                "error": message,
                "wall_s": wall / len(points),
                "batch_size": len(points),
                "host": _host(),
                "traceback": traceback.format_exc(limit=6),
            }
            for p in points
        ]
    out = []
    for p, r in zip(points, results, strict=True):
        out.append(
            {
                "run_id": p["run_id"],
                "status": "ok" if r.ok else "failed",
                "error": r.error or "",
                "failed_step": r.failed_step,
                "steps_run": r.steps_run,
                "metrics": r.metrics,
                "wall_s": r.batch_wall_s / r.batch_size,
                "batch_size": r.batch_size,
                "host": _host(),
                "trajectory": trajectory_columns(r.record) if r.record is not None else None,
            }
        )
    return out


def run_inprocess_task(payload: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One run with the scalar in-process loop (what the batched engine does not support)."""
    limit_threads()
    from heli_sim.batched_metrics import MetricSettings
    from heli_sim.scenario_run import run_inprocess

    point = payload["point"]
    t0 = time.perf_counter()
    try:
        scenario = _parse(point["scenario"])
        record = run_inprocess(scenario.config, scenario.mapping())
        metrics = record_metrics(record, scenario.config, MetricSettings(**payload.get("metrics", {})))
    except Exception as exc:
        return [
            {
                "run_id": point["run_id"],
                "status": "failed",
                "error": _error_text(exc),
                "wall_s": time.perf_counter() - t0,
                "batch_size": 1,
                "host": _host(),
            }
        ]
    return [
        {
            "run_id": point["run_id"],
            "status": "ok",
            "error": "",
            "steps_run": len(record.measurement),
            "metrics": metrics,
            "wall_s": time.perf_counter() - t0,
            "batch_size": 1,
            "host": _host(),
            "trajectory": trajectory_columns(record) if point.get("trajectory") else None,
        }
    ]


# ------------------------------------------------------------------------------------------------ graph
class DomainSlot:
    """One slot of ROS domain ids of this host, held (flock) by this thread for its life."""

    _local = threading.local()

    def __init__(self) -> None:
        from heli_common.domains import lease_first, lock_directory

        directory, _ = lock_directory()
        held = lease_first(directory, [f"sweep-slot-{slot}" for slot in range(DOMAIN_SLOTS)])
        if held is None:
            raise RuntimeError(f"all {DOMAIN_SLOTS} ROS domain slots of this host are taken by other sweep workers")
        self.slot, self._fd = held  # the descriptor holds the slot for the thread's life

    @classmethod
    def mine(cls) -> DomainSlot:
        slot = getattr(cls._local, "slot", None)
        if slot is None:
            slot = cls._local.slot = cls()
        return slot

    def domains(self) -> list[int]:
        first = 1 + self.slot * DOMAINS_PER_SLOT
        return list(range(first, first + DOMAINS_PER_SLOT))

    def free_domains(self) -> list[int]:
        """This slot's ids not leased by a running bringup right now (checked against its lock files, shared
        by every user of the host: heli_common.domains)."""
        from heli_common.domains import domain_is_free

        return [domain for domain in self.domains() if domain_is_free(domain)]


def _choice_name(item: Any) -> str:
    return str(item.get("name") if isinstance(item, Mapping) else item)


def preflight(scenario: Mapping[str, Any]) -> tuple[dict[str, Any], str, dict[str, str]]:
    """A graph run's estimators built in-process exactly as their nodes build them at start-up (factory, Ts,
    options, the run's sensor model), before any graph starts: ``(scenario, cannot_start, excluded)`` — the
    estimator in the loop that cannot start fails the run with its message; a shadow estimator that cannot
    start is left out of the run's scenario (``excluded``: name → message), so the other shadows still run."""
    from heli_common.params import HeliParams
    from heli_estimator.core.registry import estimator_entry

    parsed = _parse(scenario)
    config = parsed.config
    sensors = config.plant.config.sensors

    def problem(choice: Any) -> str:
        if choice.external:
            return ""
        try:
            estimator_entry(choice.name).build(
                ts_s=config.ts_s, params=HeliParams(), options=dict(choice.options), sensors=sensors
            )
        except (ValueError, RuntimeError, OSError, KeyError, TypeError) as exc:
            return (
                f"estimator {choice.name!r} cannot start (sensors {sensors.preset!r}, Ts {config.ts_s:g} s): "
                f"{_error_text(exc)}"
            )
        return ""

    out = dict(scenario)
    if config.estimator is not None and (message := problem(config.estimator)):
        return out, message, {}
    excluded = {c.name: message for c in config.shadows if (message := problem(c))}
    if excluded:
        out["shadow_estimators"] = [s for s in out.get("shadow_estimators") or [] if _choice_name(s) not in excluded]
    return out, "", excluded


def graph_environment(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a graph run: this worker's (the venv and ROS prefixes it was started with), ROS
    discovery confined to this host, the variables the sweep passes (``extra``: RMW_IMPLEMENTATION, …), one
    BLAS thread, unbuffered output. ROS_DOMAIN_ID is set per run by the bringup (``--domain-id``)."""
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"})
    env.update(dict.fromkeys(THREAD_VARIABLES, "1"))
    env.update({str(k): str(v) for k, v in (extra or {}).items()})
    return env


def _stop_group(proc: subprocess.Popen, grace_s: float) -> None:
    """SIGINT to the run's process group (the bringup closes the bag), SIGKILL after ``grace_s``."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def _tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(text[-lines:])


_ACTIVE: set[subprocess.Popen] = set()
_ACTIVE_LOCK = threading.Lock()


def stop_active_runs(grace_s: float = 5.0) -> None:
    """Stop every graph run this process started (the runner's Ctrl-C)."""
    with _ACTIVE_LOCK:
        procs = list(_ACTIVE)
    for proc in procs:
        _stop_group(proc, grace_s)


def run_graph_task(payload: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One run through the ROS graph (module docstring). The run directory keeps the scenario, the
    bringup's log and — when asked (``keep_bag``) — the bag."""
    import yaml

    point = payload["point"]
    run_dir = Path(payload["run_dir"])
    timeout_s = float(payload["timeout_s"])
    keep_bag = bool(payload.get("keep_bag"))
    base: dict[str, Any] = {"run_id": point["run_id"], "batch_size": 1, "host": _host()}
    if run_dir.exists():  # a run killed with its sweep: start it afresh
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    scenario, cannot_start, excluded = preflight(point["scenario"])
    if cannot_start:
        return [base | {"status": "failed", "error": cannot_start, "wall_s": 0.0}]
    if excluded:
        base["excluded"] = excluded
    scenario_file = run_dir / SCENARIO_INPUT
    scenario_file.write_text(yaml.safe_dump(scenario, sort_keys=False), encoding="utf-8")
    log_path = run_dir / LOG_FILE
    out_dir = run_dir / RUN_SUBDIR
    env = graph_environment(payload.get("env"))
    t0 = time.perf_counter()
    try:
        slot = DomainSlot.mine()
    except RuntimeError as exc:
        return [base | {"status": "failed", "error": str(exc), "wall_s": 0.0}]
    code: int | None = None
    domain = None
    timed_out = False
    for domain in slot.free_domains() or slot.domains():
        if out_dir.exists():
            shutil.rmtree(out_dir)
        cmd = [
            sys.executable,
            "-m",
            "heli_bringup.run",
            str(scenario_file),
            "--out",
            str(out_dir),
            "--domain-id",
            str(domain),
        ]
        with open(log_path, "w", encoding="utf-8") as log:
            proc = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True
            )
        with _ACTIVE_LOCK:
            _ACTIVE.add(proc)
        try:
            code = proc.wait(timeout=max(0.1, timeout_s - (time.perf_counter() - t0)))
        except subprocess.TimeoutExpired:
            timed_out = True
            _stop_group(proc, STOP_GRACE_S)
            code = proc.returncode
        finally:
            with _ACTIVE_LOCK:
                _ACTIVE.discard(proc)
        if timed_out or code == 0 or NO_FREE_DOMAIN not in _tail(log_path, 60):
            break
    wall = time.perf_counter() - t0
    base |= {"wall_s": wall, "domain_id": domain, "artifact": str(out_dir / "bag") if keep_bag else ""}
    if timed_out:
        result = base | {
            "status": "failed",
            "error": f"timeout: the graph run exceeded {timeout_s:g} s and was "
            f"stopped (process group SIGINT, then SIGKILL)",
            "exit_code": code,
        }
    elif code != 0 and _out_of_space(code, log_path, run_dir):
        result = base | {
            "status": "failed",
            NO_SPACE_KEY: True,
            "error": f"no space left on the device of {run_dir} (graph run exited with code {code}; "
            f"{_free_text(run_dir)})",
            "exit_code": code,
        }
    elif code != 0:
        result = base | {
            "status": "failed",
            "error": f"bringup exited with code {code}: {_tail(log_path)}",
            "exit_code": code,
        }
    else:
        try:
            result = base | _graph_metrics(point, out_dir, payload)
        except Exception as exc:
            result = base | {"status": "failed", "error": f"reading the bag: {_error_text(exc)}", "exit_code": code}
    if not keep_bag and out_dir.exists():
        shutil.rmtree(out_dir / "bag", ignore_errors=True)
    return [result]


def _out_of_space(code: int | None, log_path: Path, run_dir: Path) -> bool:
    """A graph run that failed because its filesystem is full: the bringup's exit code for it
    (``heli_common.ros.EXIT_DISK_FULL``: too little space to start, or the recorder's disk filled), ENOSPC in
    its last log lines, or a log that could not even be written."""
    from heli_common.ros import EXIT_DISK_FULL  # imports rclpy: only once a graph run has failed

    if code == EXIT_DISK_FULL:
        return True
    tail = _tail(log_path, 60)
    if any(text in tail for text in NO_SPACE_TEXTS):
        return True
    try:
        return not tail and shutil.disk_usage(run_dir).free == 0
    except OSError:
        return False


def _free_text(path: Path) -> str:
    try:
        return f"{shutil.disk_usage(path).free / 2**20:.1f} MiB free"
    except OSError:
        return "free space unknown"


def _graph_metrics(point: Mapping[str, Any], out_dir: Path, payload: Mapping[str, Any]) -> dict[str, Any]:
    from heli_common.record import RunRecord
    from heli_sim.batched_metrics import MetricSettings

    scenario = _parse(point["scenario"])
    record = RunRecord.from_bag(out_dir / "bag").aligned()
    metrics = record_metrics(record, scenario.config, MetricSettings(**payload.get("metrics", {})))
    return {"status": "ok", "error": "", "steps_run": len(record.measurement), "metrics": metrics, "exit_code": 0}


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
