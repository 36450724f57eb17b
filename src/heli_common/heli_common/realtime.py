"""Real-time settings of a loop process (scenario field ``realtime``, ``heli-sil run --rt``) and applying them:
a real-time scheduling policy at a stated priority, ``mlockall``, CPU affinity, and the garbage collector frozen
after warm-up and kept out of the loop (docs/decisions.md#real-time-scheduling).

Pure Python (``os``, ``ctypes``, ``gc``; no rclpy), so the scenario parser validates the field with the same
specs the node processes apply. Each setting is attempted where the process may, and :func:`apply_realtime`
returns ONE line saying what was applied and what was refused and why (EPERM without CAP_SYS_NICE above
RLIMIT_RTPRIO, ENOMEM above RLIMIT_MEMLOCK, a CPU that is not there, ...): a refusal never stops the run.

What each setting reaches (Linux):

* ``scheduler``/``priority``: ``sched_setscheduler(0, ...)`` changes the *calling thread* only. It is applied
  after the node (and its DDS participant with its threads) exists and before the executor is built, so the
  executor's thread — which runs every callback, the plant's tick included — and the threads it starts later
  (the EventsExecutor's timer thread) are real time, while the DDS threads keep SCHED_OTHER (``threads:
  executor``, the default). A spinning DDS thread therefore cannot starve a core; the kernel's real-time
  throttling (``sched_rt_runtime_us``, 95 % by default) bounds the executor thread itself. But a message
  reaches the executor through a DDS receive thread, and beside a busy core that thread waits its turn
  (measured: 4-9 ms). ``threads: all`` gives every thread of the process the policy too, one priority below
  the executor's: delivery is real time as well, and a DDS thread that spins can then take a core up to the
  throttling's 95 %: the machine's other work is left 5 % of it.
* ``cpus``: the affinity of every thread of the process (those started later inherit it).
* ``mlockall``: current and future pages, locked as they are touched (``MCL_ONFAULT``): what the loop touched
  stays resident without faulting in every mapped library up front.
* ``gc_freeze``: ``gc.collect()`` then ``gc.freeze()`` once the nodes are built and warmed up: every object
  alive then (modules, weights, rclpy) moves to the permanent generation, so no later collection walks it.
* ``gc_safe_points``: the automatic collector is disabled; each loop node calls :func:`gc_safe_point` once
  its step's output is published (the plant after its tick, the estimator after its estimate, the controller
  after its command: the node is idle until its next input, Ts later), and the collection the automatic
  collector would have made by then (generation by its own thresholds) is made there. In the composed layout
  one process hosts the whole loop: there only the node that closes it (the controller) collects.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import json
import os
import resource
import threading
import time
from collections import deque
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from heli_common.paramspec import ParameterValidationError, ParamSpec, validate_section

SCHEDULER_OTHER = "other"  # the process's policy is left as it is
SCHEDULERS = (SCHEDULER_OTHER, "fifo", "rr")
_POLICIES = {"fifo": "SCHED_FIFO", "rr": "SCHED_RR"}
DEFAULT_PRIORITY = 50  # what ros2_control's controller manager asks for
MAX_CPU = 1023
CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
REALTIME_ARGUMENT = "--realtime="  # a node process's command line: the settings as JSON (before --ros-args)
LINE_PREFIX = "realtime"  # every process's one line starts "realtime (<who>): "
THREADS_EXECUTOR = "executor"
THREADS_ALL = "all"


@dataclass(frozen=True)
class RealtimeConfig:
    """``realtime: {scheduler, priority, mlockall, gc_freeze, gc_safe_points, cpus}``; all off by default."""

    scheduler: str = SCHEDULER_OTHER
    priority: int = DEFAULT_PRIORITY  # 1..99, for fifo / rr
    mlockall: bool = False
    gc_freeze: bool = False
    gc_safe_points: bool = False
    cpus: tuple[int, ...] = ()
    threads: str = THREADS_EXECUTOR  # the executor's thread only, or every thread of the process (see above)
    safe_point_node: str = field(default="", compare=False)  # set by the bringup (composed layout), not a field

    @property
    def enabled(self) -> bool:
        return (
            self.scheduler != SCHEDULER_OTHER
            or self.mlockall
            or self.gc_freeze
            or self.gc_safe_points
            or bool(self.cpus)
        )

    def mapping(self) -> dict[str, Any]:
        """The scenario field's form (what ``--rt`` merges into the scenario)."""
        out = asdict(self)
        out.pop("safe_point_node")
        out["cpus"] = list(self.cpus)
        return out

    def to_argument(self) -> str:
        """The node process's ``--realtime=JSON`` argument."""
        return REALTIME_ARGUMENT + json.dumps(self.mapping() | {"safe_point_node": self.safe_point_node})

    def describe(self) -> str:
        if not self.enabled:
            return "off"
        parts = []
        if self.scheduler != SCHEDULER_OTHER:
            parts.append(
                f"{_POLICIES[self.scheduler]} {self.priority}"
                + (" (all threads)" if self.threads == THREADS_ALL else "")
            )
        if self.mlockall:
            parts.append("mlockall")
        if self.gc_freeze:
            parts.append("gc frozen after warm-up")
        if self.gc_safe_points:
            parts.append("gc at safe points")
        if self.cpus:
            parts.append(f"CPUs {list(self.cpus)}")
        return ", ".join(parts)


RT_PROFILE = RealtimeConfig("fifo", DEFAULT_PRIORITY, mlockall=True, gc_freeze=True, gc_safe_points=True)  # --rt

REALTIME_SPECS = {
    "scheduler": ParamSpec(
        "scheduler", SCHEDULER_OTHER, "scheduling policy of the loop processes' executor thread", choices=SCHEDULERS
    ),
    "priority": ParamSpec("priority", DEFAULT_PRIORITY, "real-time priority (fifo / rr)", 1, 99),
    "mlockall": ParamSpec("mlockall", False, "lock the loop processes' memory (mlockall, pages as touched)"),
    "gc_freeze": ParamSpec("gc_freeze", False, "gc.freeze() once the nodes are built and warmed up"),
    "gc_safe_points": ParamSpec(
        "gc_safe_points", False, "automatic gc off; collections only once a step's output is published"
    ),
    "cpus": ParamSpec("cpus", [], "CPUs the loop processes may run on (empty: any)"),
    "threads": ParamSpec(
        "threads",
        THREADS_EXECUTOR,
        "which threads get the policy: the executor's (and those it starts), or all (DDS's one priority lower)",
        choices=(THREADS_EXECUTOR, THREADS_ALL),
    ),
}
assert set(REALTIME_SPECS) == {f.name for f in fields(RealtimeConfig)} - {"safe_point_node"}


def realtime_config(value: Any) -> RealtimeConfig:
    """Validate the ``realtime`` field: ``true`` (the ``--rt`` profile: SCHED_FIFO 50, mlockall, gc frozen and at
    safe points), ``false`` / null (off), or a mapping of the fields (each unset one off). A mistake raises
    :class:`ParameterValidationError` naming the field (``realtime.priority``)."""
    if value is None or value is False:
        return RealtimeConfig()
    if value is True:
        return RT_PROFILE
    if not isinstance(value, Mapping):
        raise ParameterValidationError(f"field 'realtime' must be true, false or a mapping, got {value!r}")
    checked = validate_section("realtime", value, REALTIME_SPECS)
    cpus = checked.get("cpus", [])
    for cpu in cpus:
        if isinstance(cpu, bool) or not isinstance(cpu, int) or not 0 <= cpu <= MAX_CPU:
            raise ParameterValidationError(f"field 'realtime.cpus' must list CPU numbers 0..{MAX_CPU}, got {cpu!r}")
    if len(set(cpus)) != len(cpus):
        raise ParameterValidationError(f"field 'realtime.cpus' lists a CPU twice: {cpus}")
    checked["cpus"] = tuple(cpus)
    return RealtimeConfig(**checked)


def realtime_from_argv(argv: list[str]) -> RealtimeConfig:
    """The settings a node process was started with (``--realtime=JSON``; none: off)."""
    for arg in argv:
        if arg.startswith(REALTIME_ARGUMENT):
            data = json.loads(arg[len(REALTIME_ARGUMENT) :])
            owner = str(data.pop("safe_point_node", ""))
            config = realtime_config(data)
            return RealtimeConfig(**(asdict(config) | {"cpus": config.cpus, "safe_point_node": owner}))
    return RealtimeConfig()


# ------------------------------------------------------------------------------------------- applying
@dataclass
class RealtimeReport:
    """What :func:`apply_realtime` did: each setting applied, or refused with the reason."""

    applied: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def line(self, who: str) -> str:
        applied = "; ".join(self.applied) or "nothing"
        refused = "; ".join(self.refused) or "nothing"
        return f"{LINE_PREFIX} ({who}): applied {applied} | refused {refused}"


def _capability(bit: int) -> bool:
    """Whether this process holds a capability in its effective set (/proc/self/status CapEff)."""
    try:
        for line in Path("/proc/self/status").read_text(encoding="utf-8").splitlines():
            if line.startswith("CapEff:"):
                return bool(int(line.split()[1], 16) >> bit & 1)
    except (OSError, ValueError):
        pass
    return False


def _limit(which: int) -> str:
    soft = resource.getrlimit(which)[0]
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)


def _errno_name(code: int) -> str:
    return errno.errorcode.get(code, str(code))


def _thread_ids() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [threading.get_native_id()]


def _apply_cpus(cpus: tuple[int, ...], report: RealtimeReport) -> None:
    wanted = set(cpus)
    threads = _thread_ids()
    failures: dict[str, int] = {}
    for tid in threads:
        try:
            os.sched_setaffinity(tid, wanted)
        except OSError as exc:
            failures[_errno_name(exc.errno or 0)] = failures.get(_errno_name(exc.errno or 0), 0) + 1
        except ValueError as exc:  # a CPU number beyond what the platform's cpu set holds
            failures[str(exc)] = failures.get(str(exc), 0) + 1
    if not failures:
        report.applied.append(f"CPUs {sorted(wanted)} (all {len(threads)} threads)")
        return
    available = sorted(os.sched_getaffinity(0))
    why = ", ".join(f"{name} on {n} threads" for name, n in failures.items())
    missing = sorted(wanted - set(range(os.cpu_count() or 1)))
    hint = f"CPU(s) {missing} not on this machine (it has {available})" if missing else f"allowed {available}"
    report.refused.append(f"CPUs {sorted(wanted)}: {why} ({hint})")


def _apply_mlockall(report: RealtimeReport) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    flags = MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT
    code = 0 if libc.mlockall(flags) == 0 else ctypes.get_errno()
    if code == errno.EINVAL:  # a kernel before 4.4: no MCL_ONFAULT
        flags = MCL_CURRENT | MCL_FUTURE
        code = 0 if libc.mlockall(flags) == 0 else ctypes.get_errno()
    if code == 0:
        report.applied.append("mlockall (current and future pages" + (", as touched)" if flags & MCL_ONFAULT else ")"))
        return
    cap = "CAP_IPC_LOCK held" if _capability(CAP_IPC_LOCK) else "no CAP_IPC_LOCK"
    report.refused.append(
        f"mlockall: {_errno_name(code)} ({cap}, RLIMIT_MEMLOCK {_limit(resource.RLIMIT_MEMLOCK)} bytes)"
    )


def _apply_scheduler(config: RealtimeConfig, report: RealtimeReport) -> None:
    name = _POLICIES[config.scheduler]
    policy = getattr(os, name)
    try:
        os.sched_setscheduler(0, policy, os.sched_param(config.priority))
    except OSError as exc:
        code = exc.errno or 0
        if code == errno.EINVAL:
            low, high = os.sched_get_priority_min(policy), os.sched_get_priority_max(policy)
            why = f"EINVAL (priority {config.priority} outside {low}..{high})"
        elif code == errno.EPERM:
            cap = "CAP_SYS_NICE held" if _capability(CAP_SYS_NICE) else "no CAP_SYS_NICE"
            why = f"EPERM ({cap}, RLIMIT_RTPRIO {_limit(resource.RLIMIT_RTPRIO)})"
        else:
            why = _errno_name(code)
        report.refused.append(f"{name} {config.priority}: {why}")
        return
    me = threading.get_native_id()
    others = [tid for tid in _thread_ids() if tid != me]
    if config.threads != THREADS_ALL:
        report.applied.append(
            f"{name} {config.priority} (the executor thread and the threads it starts; {len(others)} threads "
            "started before keep their policy)"
        )
        return
    lower = max(config.priority - 1, os.sched_get_priority_min(policy))
    failed = []
    for tid in others:
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(lower))
        except OSError as exc:  # a thread that ended meanwhile (ESRCH), or a refusal
            failed.append(_errno_name(exc.errno or 0))
    report.applied.append(
        f"{name} {config.priority} (the executor thread) and {lower} ({len(others) - len(failed)} other threads)"
    )
    if failed:
        report.refused.append(f"{name} {lower} for {len(failed)} threads: {', '.join(sorted(set(failed)))}")


def apply_realtime(config: RealtimeConfig, who: str = "") -> RealtimeReport:
    """Apply ``config`` to this process, each setting where the process may (see the module docstring for
    what each reaches). Call it from the thread that will run the executor, once the nodes exist and have
    warmed up and before the executor is built. Nothing here raises: a refusal is reported."""
    report = RealtimeReport()
    if config.cpus:
        _apply_cpus(config.cpus, report)
    if config.mlockall:
        _apply_mlockall(report)
    if config.gc_freeze:
        with GC_WATCH.ignored():  # before the run: no step's pause
            gc.collect()
        gc.freeze()
        report.applied.append(f"gc frozen ({gc.get_freeze_count()} objects)")
    if config.gc_safe_points:
        SAFE_POINTS.start(config.safe_point_node or who)
        report.applied.append(
            "automatic gc off, collections at the safe point of "
            + (f"'{SAFE_POINTS.owner}'" if SAFE_POINTS.owner else "each node")
        )
    if config.scheduler != SCHEDULER_OTHER:
        _apply_scheduler(config, report)
    return report


# --------------------------------------------------------------------------------- garbage collection
RECENT_COLLECTIONS = 256  # collections whose end time is kept (GcDelta's first step)


class GcWatch:
    """Times every collection of this process (``gc.callbacks``): the total pause and the count, and when each
    recent one ended, which the loop nodes report per step (:class:`GcDelta`). Process-wide: one per process,
    installed once."""

    def __init__(self) -> None:
        self.pause_s = 0.0
        self.collections = 0
        self.recent: deque[tuple[float, float]] = deque(maxlen=RECENT_COLLECTIONS)  # (ended, pause) [s]
        self._started = 0.0
        self.installed = False
        self._ignoring = False

    @contextmanager
    def ignored(self) -> Iterator[None]:
        """Collections made within the block are not counted."""
        self._ignoring = True
        try:
            yield
        finally:
            self._ignoring = False

    def install(self) -> None:
        if not self.installed:
            gc.callbacks.append(self._on_gc)
            self.installed = True

    def _on_gc(self, phase: str, _info: dict[str, int]) -> None:
        if self._ignoring:
            return
        if phase == "start":
            self._started = time.perf_counter()
        else:
            pause = time.perf_counter() - self._started
            self.pause_s += pause
            self.collections += 1
            self.recent.append((time.monotonic(), pause))


GC_WATCH = GcWatch()


class GcDelta:
    """The collections of this process since the previous :meth:`take` (one per node: in the composed layout
    every node sees the same process-wide collections)."""

    def __init__(self, watch: GcWatch = GC_WATCH) -> None:
        watch.install()
        self._watch = watch
        self._pause_s = watch.pause_s
        self._collections = watch.collections
        self._first = True

    def take(self, first_since_s: float | None = None) -> tuple[float, int]:
        """(pause [s], collections) since the previous call; at the first call with ``first_since_s`` (steady
        clock), only those that ended after it: what came before a node's first step (the other nodes being
        built, the start-up) is no step's."""
        watch = self._watch
        pause, count = watch.pause_s, watch.collections
        out = (pause - self._pause_s, count - self._collections)
        if self._first and first_since_s is not None and out[1] <= len(watch.recent):
            after = [p for ended, p in list(watch.recent)[len(watch.recent) - out[1] :] if ended >= first_since_s]
            out = (float(sum(after, 0.0)), len(after))  # a float even when none: a message's float64 field
        self._first = False
        self._pause_s, self._collections = pause, count
        return out


FORCE_FACTOR = 50  # a safe point of another node collects anyway once the young generation is this many times due


class SafePoints:
    """``gc_safe_points``: the automatic collector off; :meth:`collect` at a node's safe point makes the
    collection the automatic collector would have made by now — the oldest generation whose count is above its
    threshold (``gc.get_threshold()``), which collects the younger ones too — or nothing."""

    def __init__(self) -> None:
        self.active = False
        self.owner = ""  # only this node's safe points collect ('' : every node's)
        self.thresholds = gc.get_threshold()
        self.collections = 0

    def start(self, owner: str = "") -> None:
        self.thresholds = gc.get_threshold()
        self.owner = owner
        gc.disable()
        self.active = True

    def collect(self, node: str) -> int:
        """At ``node``'s safe point: the generation collected, or -1 for none."""
        if not self.active:
            return -1
        counts = gc.get_count()
        due = [g for g in (2, 1, 0) if self.thresholds[g] > 0 and counts[g] > self.thresholds[g]]
        if not due:
            return -1
        if self.owner and node != self.owner and counts[0] < FORCE_FACTOR * max(self.thresholds[0], 1):
            return -1
        gc.collect(due[0])
        self.collections += 1
        return due[0]


SAFE_POINTS = SafePoints()


def gc_safe_point(node: str) -> None:
    """A loop node's safe point: its step's output is published and it is idle until its next input."""
    if SAFE_POINTS.active:
        SAFE_POINTS.collect(node)
