"""Graph runs of a sweep: one point through a real ROS graph, as a subprocess in a process group of its own, so
that a run that exceeds its time-out is stopped as a whole (SIGINT first, which closes the bag, then SIGKILL;
the graph's nodes die with it). Its metrics come from its bag, computed as the in-process runs' are.

**The graph backend is provided to the sweep, not imported:** the command that runs one scenario file
through the graph and where its bag lands come from the entry point ``graph`` of the group
:data:`BACKENDS_GROUP` (``heli_sil.sweep_backends``), a :class:`GraphRunner`. heli_bringup declares it
(``heli_bringup.sweep_backend``: ``python -m heli_bringup.run SCENARIO --out DIR --domain-id D``, the bag in
``DIR/bag``); the sweep and the bringup sit side by side on one layer and neither imports the other
(docs/decisions.md#the-sweeps-graph-backend-is-an-entry-point).

Before the graph starts, its estimators are built in-process as their nodes would build them
(:func:`preflight`). The environment of a run is explicit: the worker's own with ROS discovery confined to the
host, the ROS variables the sweep passes (:func:`graph_environment`) and one BLAS thread. The ``ROS_DOMAIN_ID``
is allocated per worker: a worker holds one of :data:`DOMAIN_SLOTS` slots of the host (an ``flock`` on
``sweep-slot-<i>.lock`` in the machine-wide lock directory of the domain leases, :mod:`heli_common.domains`,
shared by every user, held for the worker's life, released by the kernel when it dies) and uses only the ids
of its slot, each checked free against the bringup's own leases (``/tmp/heli-sil-domains``) — so workers on
one host never collide, with each other or with runs outside the sweep.
"""

from __future__ import annotations

import functools
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from heli_common.domains import NO_FREE_DOMAIN, domain_is_free, lease_first, lock_directory
from heli_sweep.failures import NO_SPACE_KEY, free_space_text
from heli_sweep.tasks import THREAD_VARIABLES, error_text, host, parse_point, record_metrics

BACKENDS_GROUP = "heli_sil.sweep_backends"  # entry points: a backend name -> what runs one point of it
GRAPH_BACKEND = "graph"
DOMAIN_SLOTS = 10
DOMAINS_PER_SLOT = 10  # slot i: ROS_DOMAIN_ID 1 + 10 i … 10 + 10 i
STOP_GRACE_S = 20.0
LOG_TAIL_LINES = 12
SCENARIO_INPUT = "scenario-input.yaml"
RUN_SUBDIR = "run"
LOG_FILE = "bringup.log"
NO_SPACE_TEXTS = ("No space left on device", "[Errno 28]", "Disk quota exceeded")


@runtime_checkable
class GraphRunner(Protocol):
    """What a package that runs ROS graphs provides the sweep under the entry point ``graph`` of
    :data:`BACKENDS_GROUP`: the command that runs one scenario file through the graph into ``run_dir`` on
    ``domain_id`` (exit code 0 when the run completed; 4, ``heli_common.ros.EXIT_DISK_FULL``, for a full disk),
    and where the run's bag is then."""

    def command(self, scenario_file: Path, run_dir: Path, domain_id: int) -> list[str]: ...

    def bag_dir(self, run_dir: Path) -> Path: ...


class GraphBackendError(RuntimeError):
    """No graph backend is installed (or it does not load): one line naming the entry point."""


@functools.cache
def graph_runner() -> GraphRunner:
    """The installed graph backend (entry point ``graph`` of :data:`BACKENDS_GROUP`), loaded once per process."""
    where = f"entry point {GRAPH_BACKEND!r} of group {BACKENDS_GROUP!r}"
    points = list(metadata.entry_points(group=BACKENDS_GROUP, name=GRAPH_BACKEND))
    if not points:
        raise GraphBackendError(
            f"no graph backend installed: no {where} (heli_bringup provides it; is it installed? make setup)"
        )
    if len({p.value for p in points}) > 1:
        raise GraphBackendError(f"more than one {where}: {sorted({p.value for p in points})}")
    try:
        runner = points[0].load()
    except (ImportError, AttributeError) as exc:
        raise GraphBackendError(f"the graph backend ({where}: {points[0].value}) failed to load: {exc}") from exc
    if not isinstance(runner, GraphRunner):
        raise GraphBackendError(
            f"the graph backend ({where}: {points[0].value}) has no command(scenario_file, run_dir, domain_id) "
            f"and bag_dir(run_dir) (got {type(runner).__name__})"
        )
    return runner


class DomainSlot:
    """One slot of ROS domain ids of this host, held (flock) by this thread for its life."""

    _local = threading.local()

    def __init__(self) -> None:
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
        return [domain for domain in self.domains() if domain_is_free(domain)]


def _choice_name(item: Any) -> str:
    return str(item.get("name") if isinstance(item, Mapping) else item)


def preflight(scenario: Mapping[str, Any]) -> tuple[dict[str, Any], str, dict[str, str]]:
    """A graph run's estimators built in-process exactly as their nodes build them at start-up (factory, Ts,
    options, the run's sensor model), before any graph starts: ``(scenario, cannot_start, excluded)`` — the
    estimator in the loop that cannot start fails the run with its message; a shadow estimator that cannot
    start is left out of the run's scenario (``excluded``: name → message), so the other shadows still run."""
    from heli_estimator.core.registry import estimator_entry

    parsed = parse_point(scenario)
    config = parsed.config
    sensors = config.plant.config.sensors

    def problem(choice: Any) -> str:
        if choice.external:
            return ""
        try:
            estimator_entry(choice.name).build(
                ts_s=config.ts_s, params=config.nominal.params, options=dict(choice.options), sensors=sensors
            )
        except (ValueError, RuntimeError, OSError, KeyError, TypeError) as exc:
            return (
                f"estimator {choice.name!r} cannot start (sensors {sensors.preset!r}, Ts {config.ts_s:g} s): "
                f"{error_text(exc)}"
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
    """One run through the ROS graph (module docstring): the graph backend's command in a process group of its
    own, on a free domain id of this worker's slot. The run directory keeps the scenario, the run's log and —
    when asked (``keep_bag``) — the bag."""
    import yaml

    point = payload["point"]
    run_dir = Path(payload["run_dir"])
    timeout_s = float(payload["timeout_s"])
    keep_bag = bool(payload.get("keep_bag"))
    base: dict[str, Any] = {"run_id": point["run_id"], "batch_size": 1, "host": host()}
    try:
        runner = graph_runner()
    except GraphBackendError as exc:
        return [base | {"status": "failed", "error": str(exc), "wall_s": 0.0}]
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
    bag = runner.bag_dir(out_dir)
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
        cmd = runner.command(scenario_file, out_dir, domain)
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
    base |= {"wall_s": wall, "domain_id": domain, "artifact": str(bag) if keep_bag else ""}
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
            f"{free_space_text(run_dir)})",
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
            result = base | _graph_metrics(point, bag, payload)
        except Exception as exc:
            result = base | {"status": "failed", "error": f"reading the bag: {error_text(exc)}", "exit_code": code}
    if not keep_bag and out_dir.exists():
        shutil.rmtree(bag, ignore_errors=True)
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


def _graph_metrics(point: Mapping[str, Any], bag: Path, payload: Mapping[str, Any]) -> dict[str, Any]:
    """The metrics of a graph run's bag; a bag without plant truth has its velocity errors against the offline
    reference with the point's nominal model and sensors, said in ``velocity_against``
    (docs/decisions.md#bags-without-truth)."""
    from heli_common.record import RunRecord
    from heli_sim.batched_metrics import MetricOptions
    from heli_sim.velocity_reference import velocity_reference

    scenario = parse_point(point["scenario"])
    record = RunRecord.from_bag(bag).aligned()
    config = scenario.config
    reference = None
    if record.truth is None:
        reference = velocity_reference(record, nominal=config.nominal, sensors=config.plant.config.sensors)
    truth = reference.table if reference is not None else None
    metrics = record_metrics(record, config, MetricOptions(**payload.get("metrics", {})), truth)
    out = {"status": "ok", "error": "", "steps_run": len(record.measurement), "metrics": metrics, "exit_code": 0}
    if reference is not None:
        out["velocity_against"] = reference.versus
    return out
