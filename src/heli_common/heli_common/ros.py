"""ROS 2 shell helpers shared by the heli-sil nodes: QoS profiles, message <-> record conversion, parameter
declaration with descriptors, the readiness gate, executors and the node ``main`` wrapper.

Only node modules import this (it imports rclpy); cores never do.
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, NoReturn, Protocol, cast

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.event_handler import EventHandler, QoSPublisherEventType, QoSSubscriptionEventType
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from std_srvs.srv import Trigger

from heli_common import topics
from heli_common.command_line import exit_command
from heli_common.execution import EXECUTOR_CHOICES, PARENT_PID_ENV
from heli_common.faults import InjectedFaults, injected_faults
from heli_common.faults import kill_self_at as kill_self_at  # for the nodes
from heli_common.paramspec import ParameterValidationError, ParamSpec, validate_value
from heli_common.realtime import GcDelta, RealtimeConfig, apply_realtime, realtime_from_argv
from heli_common.signals import Estimate, Measurement, PlantTruth, attribute_getter
from heli_common.timing import NS_PER_S

if TYPE_CHECKING:
    from _typeshed import DataclassInstance
    from builtin_interfaces.msg import Time

# Per-step data topics: reliable and keep-all, so that neither the loop nor the recorder can lose a sample
# (a slow reader applies back-pressure instead of being overwritten). Compatible with `ros2 topic echo`.
STEP_DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# The live viewer's subscriptions (heli_bringup.viewer): best effort and keep-last, so a reader that falls
# behind loses samples of its own instead of applying back-pressure: a reliable writer never waits for a
# best-effort reader (no acknowledgements; wait_for_all_acked ignores it), so the lockstep chain and the
# recorder never see the viewer. Lockstep runs keep the newest sample of each topic (the viewer forwards it
# at its own pace); realtime runs keep up to 10 s at 100 Hz for the viewer to forward every step.
VIEWER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
VIEWER_EVERY_STEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
# /clock: one sample per step, recorded like the data topics (ClockQoS subscribers are compatible).
CLOCK_QOS = STEP_DATA_QOS

EXIT_OK = 0
EXIT_RUNTIME_FAULT = 1
EXIT_BAD_PARAMETER = 2
EXIT_DISK_FULL = 4  # the recorder's disk is full: the bag holds what reached it (readable); the run stops
ACK_TIMEOUT_S = 2.0
INTERRUPT_ACK_BUDGET_S = 0.25  # total, over every publisher, when told to stop (live readers ack within ms)
ACK_SLICE_S = 0.05  # the ack wait checks for a stop signal this often
TEARDOWN_DEADLINE_S = 2.0  # destroying the node and shutting rclpy down; past it the process exits
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
SPIN_SLICE_S = 0.1


class RunFault(RuntimeError):
    """A fault that must stop the run with a non-zero exit (the message names the cause); ``exit_code``
    :data:`EXIT_RUNTIME_FAULT` unless given (the recorder: :data:`EXIT_DISK_FULL`)."""

    def __init__(self, message: str, exit_code: int = EXIT_RUNTIME_FAULT):
        super().__init__(message)
        self.exit_code = exit_code


# ---------------------------------------------------------------------------------------------- time
def set_stamp(stamp: Time, t_s: float) -> Time:
    """Write t_s [s] into a ``builtin_interfaces/Time`` (whole ns, rounded) in place; returns it."""
    stamp.sec, stamp.nanosec = divmod(int(round(t_s * NS_PER_S)), NS_PER_S)
    return stamp


# ---------------------------------------------------------------------------------------- conversion
# Records (heli_common.signals) and heli_msgs share their field names; ``t_s`` becomes ``header.stamp``.
# Going back, time is k·Ts exactly as the core computes it, not the rounded stamp.
class _Record(Protocol):
    """What :meth:`RecordMessage.fill` reads besides the fields: the sample time (records are frozen)."""

    @property
    def t_s(self) -> float: ...


class RecordMessage:
    """One reusable outgoing message for a record type: :meth:`fill` writes a record's fields into it and
    returns it, ready to publish (rclpy serialises on publish, so the next fill cannot affect what was sent).
    Building a fresh message with its Header and Time every step cost more than the rest of a node's step."""

    def __init__(self, record_cls: type[DataclassInstance], msg_cls: type, **constants: object) -> None:
        self.msg = msg_cls()
        self._stamp = self.msg.header.stamp
        self._names = tuple(name for name in record_cls.__dataclass_fields__ if name != "t_s")
        self._values = attribute_getter(self._names)
        for name, value in constants.items():
            setattr(self.msg, name, value)

    def fill(self, record: _Record) -> Any:  # the message: generated heli_msgs classes are untyped
        set_stamp(self._stamp, record.t_s)
        msg = self.msg
        for name, value in zip(self._names, self._values(record), strict=True):
            setattr(msg, name, value)
        return msg


_FROM_MSG: dict[type, tuple[int, Callable[[Any], tuple[Any, ...]]]] = {}


def record_from_msg(record_cls: Any, msg: Any, ts_s: float) -> Any:
    """The record of a message (``t_s`` = step · Ts), built positionally with one fetch of the message's
    fields (the getter is made once per record type)."""
    found = _FROM_MSG.get(record_cls)
    if found is None:
        names = tuple(record_cls.__dataclass_fields__)
        t_index = names.index("t_s")
        found = _FROM_MSG.setdefault(record_cls, (t_index, attribute_getter(tuple(n for n in names if n != "t_s"))))
    t_index, values = found
    fields = list(values(msg))
    fields.insert(t_index, msg.step * ts_s)
    return record_cls(*fields)


def measurement_from_msg(msg: Any, ts_s: float) -> Measurement:
    return record_from_msg(Measurement, msg, ts_s)


def truth_from_msg(msg: Any, ts_s: float) -> PlantTruth:
    return record_from_msg(PlantTruth, msg, ts_s)


def estimate_from_msg(msg: Any, ts_s: float) -> Estimate:
    return record_from_msg(Estimate, msg, ts_s)


# ---------------------------------------------------------------------------------------- parameters
def declare_parameters(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare parameters with descriptors (ranges shown by `ros2 param describe`) and validate them.

    rclpy checks numeric ranges when a value is declared or set; types, finiteness and choices are checked
    here too. A bad value raises :class:`ParameterValidationError` naming the parameter. Parameters that are
    not ``live`` are ``read_only`` (a parameters file or ``-p`` sets them at start-up; ``ros2 param set``
    is refused with rclpy's reason).
    """
    values: dict[str, Any] = {}
    for spec in specs:
        descriptor = ParameterDescriptor(description=spec.description, read_only=not spec.live)
        if spec.choices:
            descriptor.additional_constraints = f"one of {list(spec.choices)}"
        if isinstance(spec.default, bool):
            pass
        elif isinstance(spec.default, int) and (spec.min_value is not None or spec.max_value is not None):
            descriptor.integer_range = [
                IntegerRange(
                    from_value=int(spec.min_value if spec.min_value is not None else -(2**63)),
                    to_value=int(spec.max_value if spec.max_value is not None else 2**63 - 1),
                    step=1,
                )
            ]
        elif isinstance(spec.default, float) and (spec.min_value is not None or spec.max_value is not None):
            descriptor.floating_point_range = [
                FloatingPointRange(
                    from_value=float(spec.min_value if spec.min_value is not None else -sys.float_info.max),
                    to_value=float(spec.max_value if spec.max_value is not None else sys.float_info.max),
                    step=0.0,
                )
            ]
        try:
            param = node.declare_parameter(spec.name, spec.default, descriptor)
        except (rclpy.exceptions.InvalidParameterTypeException, rclpy.exceptions.InvalidParameterValueException) as exc:
            raise ParameterValidationError(f"parameter '{spec.name}': {exc}") from exc
        value = param.value
        validate_value(spec, value)
        values[spec.name] = value
    return values


# ------------------------------------------------------------------------------------ readiness gate
# The gates' announcements (topics.READY): each gated node publishes its fully qualified name once, when its gate
# opens; reliable and transient local, so the bringup has every announcement made before it subscribed too. The
# reader keeps all: the topic is keyless, so a reader keeping the last one would keep one writer's announcement
# of several arriving together (in the composed layout they do).
READY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
READY_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Safety topics (docs/plant.md#stale-command-and-e-stop). /heli/estop and /heli/safety are written latched
# (reliable, transient local): a reader that joins late still gets the e-stop or the plant's action while its
# writer lives. Readers of /heli/estop are volatile (ESTOP_READER_QOS), so that they match any reliable writer
# - `ros2 topic pub /heli/estop std_msgs/msg/String` too, whose default is volatile: an e-stop must never be
# lost to a QoS mismatch. The recorder reads both as event topics (reliable, volatile).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
ESTOP_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


class ReadinessGate:
    """Answers ``~/ready`` (std_srvs/Trigger): success once every listed publisher has at least its
    required number of *matched* subscriptions (and every listed subscription its publishers). The bringup
    starts the plant only when every node's gate is open, so no per-step message can be published before its
    readers (recorder included) are matched.

    The gate also says so by itself, the moment it opens: it watches the matched events of its publishers and
    subscriptions and, once open, publishes the node's name on :data:`heli_common.topics.READY` (once). The
    bringup waits for those announcements — no polling of ``~/ready`` (docs/decisions.md#start-up); the
    service stays for a look by hand and for the reasons a gate that never opened gives.
    """

    def __init__(
        self,
        node: Node,
        requirements: Mapping[str, tuple[Publisher, int]],
        sources: Mapping[str, tuple[Subscription, int]] | None = None,
    ):
        from std_msgs.msg import String

        self._node = node
        self._requirements = requirements  # label -> (publisher, min matched subscriptions)
        self._sources = sources or {}  # label -> (subscription, min matched publishers), e.g. an external node
        self._announcement = String(data=node.get_fully_qualified_name())
        self._announcer = node.create_publisher(String, topics.READY, READY_QOS)
        self.announced = False
        for publisher, _ in self._requirements.values():
            self._watch(publisher, QoSPublisherEventType.RCL_PUBLISHER_MATCHED)
        for subscription, _ in self._sources.values():
            self._watch(subscription, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MATCHED)
        self._service = node.create_service(Trigger, "~/ready", self._on_ready)
        self.check()  # matched before the watch began

    def _watch(self, entity: Publisher | Subscription, event_type: Any) -> None:
        """A matched-event handler added to an existing publisher / subscription, as ``create_publisher(...,
        event_callbacks=...)`` adds one: kept with the entity's own handlers, so it goes when the entity goes."""
        handler = EventHandler(
            callback_group=self._node.default_callback_group,
            callback=lambda _status: self.check(),
            event_type=event_type,
            parent_impl=entity.handle,
        )
        cast("list[EventHandler]", entity.event_handlers).append(handler)  # a list, whatever rclpy's hint says
        self._node.add_waitable(handler)

    def status(self) -> tuple[bool, str]:
        missing = []
        for label, (publisher, needed) in self._requirements.items():
            have = publisher.get_subscription_count()
            if have < needed:
                missing.append(f"{label}: {have}/{needed} subscribers matched")
        for label, (subscription, needed) in self._sources.items():
            have = subscription.get_publisher_count()
            if have < needed:
                missing.append(f"{label}: {have}/{needed} publishers matched")
        return (not missing, "ready" if not missing else "; ".join(missing))

    def check(self) -> bool:
        """Announce the node on :data:`heli_common.topics.READY` if the gate is open and has not yet; True once
        announced."""
        if not self.announced and self.status()[0]:
            self._announcer.publish(self._announcement)
            self.announced = True
            self._node.get_logger().info(f"ready: announced on {topics.READY}")
        return self.announced

    def _on_ready(self, request: Any, response: Any):
        response.success, response.message = self.status()
        return response


# -------------------------------------------------------------------------------------- step timing
class LoopStepTiming:
    """Real-time runs: a loop node's ``heli_msgs/NodeTiming`` for each of its steps, on its timing topic
    (``/heli/timing/estimator``, ``/heli/timing/controller``): when the step began and published, how long the
    core's step and the output's publish took, and the gc pause of its process since its step before — what
    :mod:`heli_common.step_timing` attributes the plant's deadline misses with. One reusable message."""

    def __init__(self, node: Node, topic: str) -> None:
        from heli_msgs.msg import NodeTiming

        self.publisher = node.create_publisher(NodeTiming, topic, STEP_DATA_QOS)
        self._msg = NodeTiming()
        self._stamp = self._msg.header.stamp
        self._gc = GcDelta()

    def publish(
        self, step: int, t_s: float, received_s: float, computed_s: float, publish_started_s: float, published_s: float
    ) -> None:
        """Times on the steady clock (``time.monotonic()``): the step began, the core's step ended, the output's
        publish began and returned."""
        msg = self._msg
        set_stamp(self._stamp, t_s)
        msg.step = step
        msg.received_s = received_s
        msg.published_s = published_s
        msg.compute_s = computed_s - received_s
        msg.publish_s = published_s - publish_started_s
        msg.gc_s, msg.gc_collections = self._gc.take(first_since_s=received_s)
        self.publisher.publish(msg)


def apply_process_realtime(config: RealtimeConfig, who: str) -> None:
    """A loop process's real-time settings (:mod:`heli_common.realtime`), applied once its nodes are built and
    warmed up and before its executor exists, from the thread that will spin it; ONE line in its log says what
    was applied and what was refused and why (the run summary repeats it)."""
    if config.enabled:
        print(f"[INFO] {apply_realtime(config, who).line(who)}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------- executors


def make_executor(kind: str = "events") -> Executor:
    """EventsExecutor (rclpy.experimental, ~2x lower latency here) or the SingleThreadedExecutor."""
    if kind == "events":
        import rclpy.experimental

        return rclpy.experimental.EventsExecutor()
    if kind == "single_threaded":
        return SingleThreadedExecutor()
    raise ValueError(f"executor must be one of {EXECUTOR_CHOICES}, got {kind!r}")


def node_faults(node: Node) -> InjectedFaults:
    """The test-only faults the harness asked this node to inject (:mod:`heli_common.faults`; none in a real
    run). A malformed ``HELI_SIL_TEST_FAULTS`` stops the node at start-up with one line."""
    try:
        return injected_faults(node.get_name())
    except ValueError as exc:
        raise RunFault(str(exc)) from None


class FinishableNode(Node):
    """A node that can end its own run: :meth:`finish` records an exit code and reason and stops spinning."""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.exit_code: int | None = None
        self.exit_reason = ""
        self._finish_future = rclpy.task.Future()
        # Set by a node that ends its run because a reader died (a plant whose watchdog applied zero PWM): it
        # waits the short interrupt budget for acknowledgements, not the full bound a dead reader never meets.
        self.prompt_exit = False

    def finish(self, exit_code: int, reason: str) -> None:
        if self.exit_code is not None:
            return
        self.exit_code = exit_code
        self.exit_reason = reason
        if exit_code == EXIT_OK:
            self.get_logger().info(f"finished: {reason}")
        else:
            self.get_logger().error(f"stopping the run: {reason}")
        self._finish_future.set_result(exit_code)

    @property
    def finish_future(self) -> rclpy.task.Future:
        return self._finish_future


def executor_kind_from_argv(argv: list[str]) -> str:
    """The executor is chosen before the node exists: ``--executor=single_threaded`` (before --ros-args)."""
    for arg in argv:
        if arg.startswith("--executor="):
            return arg.split("=", 1)[1]
    return "events"


def run_node(
    node_factory: Callable[[], FinishableNode],
    argv: list[str] | None = None,
    drain_on_interrupt: Callable[[object, FinishableNode], None] | None = None,
) -> int:
    """The standard node ``main``: init, build, spin until the node finishes or Ctrl-C, clean up.

    SIGINT/SIGTERM are handled here, not by rclpy's default handler, so that no node dies with samples in
    flight: the node stops processing callbacks (the plant stops stepping), ``drain_on_interrupt`` (if
    given: the recorder's drain) runs, and every node waits (bounded) until its reliable readers have
    acknowledged everything it published — as it also does when it finishes by itself. So neither a fault
    nor Ctrl-C costs the recorder the last samples.

    Returns the process exit code: 0 on success or Ctrl-C, 1 on a run fault, 2 on bad parameters.
    """
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if argv is None else argv
    interrupted: list[int] = []
    watch_parent(interrupted)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    previous = {
        signum: signal.signal(signum, _on_stop_signal(interrupted)) for signum in (signal.SIGINT, signal.SIGTERM)
    }
    node = None
    code = EXIT_OK
    trace = StopTrace(interrupted)
    try:
        try:
            node = node_factory()
        except ParameterValidationError as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        except RunFault as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return exc.exit_code
        apply_process_realtime(realtime_from_argv(argv), node.get_name())
        executor = make_executor(executor_kind_from_argv(argv))
        executor.add_node(node)
        # Bounded slices: the EventsExecutor never returns from an unbounded spin_until_future_complete,
        # and the interrupt flag is checked between slices.
        slice_started = time.monotonic()
        while rclpy.ok() and not node.finish_future.done() and not interrupted:
            slice_started = time.monotonic()
            executor.spin_until_future_complete(node.finish_future, timeout_sec=SPIN_SLICE_S)
        trace.mark("spin")
        trace.slice_s = time.monotonic() - slice_started  # the last slice: past SPIN_SLICE_S, the executor overran
        if interrupted and not node.finish_future.done() and drain_on_interrupt is not None:
            drain_on_interrupt(executor, node)
            trace.mark("drain")
        # A node told to stop (or orphaned) waits a short total budget: a reader that died never acknowledges,
        # and the run must stop within a second; a node that finished by itself waits the full bound.
        prompt = bool(interrupted) or node.prompt_exit
        wait_for_acks(node.publishers, INTERRUPT_ACK_BUDGET_S if prompt else ACK_TIMEOUT_S, interrupted)
        trace.mark("acks")
        code = node.exit_code if node.exit_code is not None else EXIT_OK
        if code != EXIT_OK:
            print(f"[ERROR] {node.get_name()}: {node.exit_reason}", file=sys.stderr, flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_OK if node is None or node.exit_code is None else node.exit_code
    finally:
        # Teardown (node, DDS participant) is bounded too: a peer that died can make it hang, and a stopped run
        # must not wait on it. The bag, if any, is closed by destroy_node well within the bound.
        guard = threading.Timer(TEARDOWN_DEADLINE_S, _exit_now, (code,))
        guard.daemon = True
        guard.start()
        if node is not None:
            node.destroy_node()
        trace.mark("destroy")
        rclpy.try_shutdown()
        trace.mark("shutdown")
        guard.cancel()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        trace.report()
    return code


class StopTrace:
    """Where a stopped node's time goes, from the signal (SIGINT/SIGTERM) to the end of its ``main``: one
    line in its log (``stop trace: spin 0.05 s, drain 0.26 s, acks 0.25 s, ...``), read by the fault
    trials (:mod:`heli_bringup.fault_trials`) to find a slow stop."""

    def __init__(self, interrupted: list[int]):
        self._interrupted = interrupted
        self._since = 0.0
        self._phases: list[tuple[str, float]] = []
        self.slice_s = 0.0  # how long the executor's last spin slice took (SPIN_SLICE_S at most, but for overruns)

    def mark(self, phase: str) -> None:
        if not self._interrupted:
            return
        now = time.monotonic()
        if not self._since:
            self._since = SIGNAL_TIMES[0] if SIGNAL_TIMES else now
        self._phases.append((phase, now - self._since))
        self._since = now

    def report(self) -> None:
        if self._phases:
            text = ", ".join(f"{name} {seconds:.3f} s" for name, seconds in self._phases)
            # the signal's handling time on CLOCK_MONOTONIC (shared by every process): the sender's own send
            # time against it is how long the signal waited for the interpreter (fault_trials.slowest_stop)
            handled = f", handled at {SIGNAL_TIMES[0]:.3f}" if SIGNAL_TIMES else ""
            text += f", last spin slice {self.slice_s:.3f} s{handled}"
            print(f"[INFO] stop trace: {text}", file=sys.stderr, flush=True)


SIGNAL_TIMES: list[float] = []  # when this process was first told to stop (monotonic), for StopTrace


def _on_stop_signal(interrupted: list[int]) -> Callable[[int, Any], None]:
    def handler(signum: int, _frame: Any) -> None:
        if not SIGNAL_TIMES:
            SIGNAL_TIMES.append(time.monotonic())
        interrupted.append(signum)

    return handler


def _exit_now(code: int) -> None:
    print(f"[WARN] teardown took over {TEARDOWN_DEADLINE_S} s; exiting", file=sys.stderr, flush=True)
    exit_process(code)


def exit_process(code: int) -> NoReturn:
    """End a node process once its ``main`` has shut down cleanly (the bag closed, the status written, rclpy
    shut down): flush Python's and C's output streams, then leave without the interpreter's finalisation.
    That finalisation holds nothing of ours and costs 0.2–0.7 s per process (torch's teardown alone ~0.3 s,
    measured), which every run paid once per process at its end. For ``python -m <node module>`` only; a
    ``main()`` called as a function returns normally."""
    started = time.monotonic()
    try:  # the DDS participant goes too (announced to peers), not only the nodes' endpoints
        rclpy.utilities.get_default_context().destroy()
    except RuntimeError:  # rclpy's InvalidHandle: already gone
        pass
    if SIGNAL_TIMES:
        print(f"[INFO] stop trace: context {time.monotonic() - started:.3f} s", file=sys.stderr)
    exit_command(code)


def wait_for_acks(
    publishers: Iterable[Publisher], timeout_s: float = ACK_TIMEOUT_S, interrupted: Sequence[int] = ()
) -> bool:
    """Before a node exits: wait until reliable readers acknowledged everything published, at most
    ``timeout_s`` in total over all publishers. ``interrupted`` (the stop signals received, filled by the
    signal handler): a signal that arrives during the wait cuts what is left of it to
    :data:`INTERRUPT_ACK_BUDGET_S` — a node that finished by itself waits the full bound for a reader that may
    have died, and the run's stop must not wait that out (measured: one stop of 2.17 s, 2.02 s of it here)."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    cut = bool(interrupted)
    ok = True
    # The latched event topics first (/heli/safety: why the run stopped): a per-step publisher with a dead
    # reader (a SIGKILLed controller) never gets its acknowledgement and would spend the whole budget before
    # the event's turn, and the process would exit before the recorder has the event.
    ordered = sorted(publishers, key=lambda pub: pub.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL)
    for publisher in ordered:
        while True:
            if not cut and interrupted:
                cut = True
                deadline = min(deadline, time.monotonic() + INTERRUPT_ACK_BUDGET_S)
            left = max(0.0, deadline - time.monotonic())
            acked = publisher.wait_for_all_acked(Duration(seconds=min(left, ACK_SLICE_S)))
            if acked or left <= ACK_SLICE_S:
                ok = acked and ok
                break
    return ok


def watch_parent(interrupted: list[int]) -> None:
    """No node outlives the bringup that started it (``HELI_SIL_PARENT_PID`` in its environment).

    Two mechanisms, because each has a gap: ``PR_SET_PDEATHSIG`` (SIGTERM) fires when the *thread* that
    spawned us exits, and not at all if the parent died before we set it — hence the ``getppid()`` check
    right after; and a daemon thread blocked on the parent's pidfd (no polling) covers a parent whose
    spawning thread ended early. Either way the node stops as on SIGTERM (bounded drain, exit).
    """
    expected = os.environ.get(PARENT_PID_ENV)
    if not expected:
        return
    parent = int(expected)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        print(f"[ERROR] parent process {parent} is gone; not starting", file=sys.stderr, flush=True)
        os._exit(EXIT_RUNTIME_FAULT)

    try:
        parent_fd = os.pidfd_open(parent)
    except OSError:  # the parent is already gone
        os._exit(EXIT_RUNTIME_FAULT)

    def wait_for_parent_exit() -> None:
        select.select([parent_fd], [], [])  # readable when the parent process exits
        interrupted.append(signal.SIGTERM)

    threading.Thread(target=wait_for_parent_exit, name="parent-watch", daemon=True).start()


__all__ = [name for name in dir() if not name.startswith("_")] + ["Parameter"]
