"""ROS 2 node ``recorder``: writes every topic of a run to a rosbag2 directory with MCAP storage.

* rosbag2 layout (``metadata.yaml`` version 9 + ``.mcap``), CDR serialization, message definitions embedded
  (heli_msgs registered from their ``.msg`` files), written by :mod:`heli_bringup.bag_writer`: the same bag
  the rosbags writer wrote, but crash-safe. Chunks of ``chunk_size_bytes`` go to the kernel as soon as they
  are full, every ``max_pending_steps`` steps (messages / topics) and at least every ``flush_period_s`` of wall
  time, and a provisional ``metadata.yaml`` exists from the start, so a SIGKILL loses at most the open chunk
  and what the readers hold undispatched, and ``python -m heli_bringup.bag_recover BAG``
  (:func:`heli_bringup.bag_recover.recover_bag`) rebuilds a complete bag from the rest.
* Subscriptions are raw (the CDR bytes go to the bag unchanged), reliable and keep-all: nothing is dropped.
  Log time is the wall-clock receive time, as ``ros2 bag record`` does; simulated time is in the stamps.
* With ``expected_messages`` = N > 0 the recorder finishes by itself once every topic has N messages, and
  keeps at most N of each: a plant that runs on by itself (an external rig's driver, docs/plant.md) may
  publish past the run's last step while its other topics complete.
  ``event_topics`` (``/parameter_events``: every accepted parameter change of every node) are recorded as
  they come, with their publishers' QoS, and not counted: they have no fixed number per run.
  On Ctrl-C/SIGINT (the bringup's stop) or a fault it closes the bag, so what was written stays readable.
* A full disk (ENOSPC): the bag is finished in place with everything that reached the disk (space reserved
  at start, ``reserve_bytes``, is released for its end; :mod:`heli_bringup.bag_writer`) and the recorder
  stops the run with exit code :data:`~heli_common.ros.EXIT_DISK_FULL` and one line naming the directory and
  the free space.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.qos import qos_profile_parameter_events

from heli_bringup.bag_storage import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S
from heli_bringup.bag_writer import (
    DEFAULT_RESERVE_BYTES,
    BagConnection,
    BagWriter,
    DiskFullError,
    is_disk_full,
)
from heli_common.bags import heli_typestore
from heli_common.ros import (
    EXIT_DISK_FULL,
    EXIT_OK,
    EXIT_RUNTIME_FAULT,
    STEP_DATA_QOS,
    FinishableNode,
    ParameterValidationError,
    ParamSpec,
    ReadinessGate,
    RunFault,
    declare_parameters,
    exit_process,
    run_node,
)

PROGRESS_PERIOD_S = 5.0
DRAIN_QUIET_S = 0.25
DRAIN_MAX_S = 20.0
DRAIN_SLICE_S = 0.05
CUSTOM_DATA_SCENARIO_KEY = "heli_sil.scenario"
CUSTOM_DATA_CHECKPOINTS_KEY = "heli_sil.checkpoints"  # the learned estimators' checkpoints and why (YAML)
# The open chunk's count bound, in steps (x the number of topics = messages): a SIGKILL loses at most this
# many steps of the open chunk whatever the message sizes; 25 steps = 0.25 s simulated at Ts = 10 ms.
DEFAULT_MAX_PENDING_STEPS = 25

RECORDER_PARAMS = [
    ParamSpec("bag_path", "", "rosbag2 directory to create (must not exist)"),
    ParamSpec("topics", [""], "topics to record"),
    ParamSpec("types", [""], "message type of each topic, e.g. heli_msgs/msg/Measurement"),
    ParamSpec(
        "expected_messages", 0, "finish once every topic has this many messages (0: until stopped)", 0, 100_000_000
    ),
    ParamSpec(
        "external_topics",
        [""],
        "recorded topics whose publisher is a node the bringup does not start (a user's own node): ~/ready "
        "says yes only once this recorder has matched a publisher on each",
    ),
    ParamSpec("event_topics", [""], "topics recorded as they come, not counted (e.g. /parameter_events)"),
    ParamSpec("event_types", [""], "message type of each event topic"),
    ParamSpec("scenario_yaml", "", "scenario text stored in metadata.yaml custom_data"),
    ParamSpec(
        "checkpoints_yaml", "", "the learned estimators' checkpoint choices (YAML) stored in metadata.yaml custom_data"
    ),
    ParamSpec(
        "chunk_size_bytes",
        DEFAULT_CHUNK_SIZE,
        "MCAP chunk size [bytes]: a full chunk goes to disk at once; a SIGKILL loses at most one chunk",
        1024,
        64 * 1024 * 1024,
    ),
    ParamSpec(
        "flush_period_s",
        DEFAULT_FLUSH_PERIOD_S,
        "wall time [s] after which the open chunk goes to disk even if it is not full",
        0.01,
        60.0,
    ),
    ParamSpec(
        "max_pending_steps",
        DEFAULT_MAX_PENDING_STEPS,
        "the open chunk goes to disk once it holds this many steps (messages / topics; 0: no count bound)",
        0,
        1_000_000,
    ),
    ParamSpec(
        "reserve_bytes",
        DEFAULT_RESERVE_BYTES,
        "space [bytes] reserved at start for the bag's end, released when it closes or the disk is full",
        0,
        1 << 30,
    ),
]


def _python_type(msgtype: str):
    """'heli_msgs/msg/Measurement' -> the rclpy message class."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class Recorder(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("recorder", **node_kwargs)
        self.p = declare_parameters(self, RECORDER_PARAMS)
        topics, types = list(self.p["topics"]), list(self.p["types"])
        if not self.p["bag_path"]:
            raise ParameterValidationError("parameter 'bag_path' must name the bag directory to create")
        if not topics or topics == [""] or len(topics) != len(types):
            raise ParameterValidationError("parameters 'topics' and 'types' must be non-empty and of equal length")
        external = [t for t in self.p["external_topics"] if t]
        unknown = sorted(set(external) - set(topics))
        if unknown:
            raise ParameterValidationError(f"parameter 'external_topics': {unknown} are not among 'topics'")
        bag = Path(self.p["bag_path"])
        if bag.exists():
            raise ParameterValidationError(f"parameter 'bag_path': {bag} exists already; bags are never overwritten")
        typestore = heli_typestore()
        self.writer = BagWriter(
            bag,
            chunk_size=self.p["chunk_size_bytes"],
            flush_period_s=self.p["flush_period_s"],
            max_pending_messages=self.p["max_pending_steps"] * len(topics),
            reserve_bytes=self.p["reserve_bytes"],
        )
        try:
            self.writer.open()
            if self.p["scenario_yaml"]:
                self.writer.set_custom_data(CUSTOM_DATA_SCENARIO_KEY, self.p["scenario_yaml"], update_metadata=False)
            if self.p["checkpoints_yaml"]:
                self.writer.set_custom_data(
                    CUSTOM_DATA_CHECKPOINTS_KEY, self.p["checkpoints_yaml"], update_metadata=False
                )
        except OSError as exc:
            code = EXIT_DISK_FULL if is_disk_full(exc) else EXIT_RUNTIME_FAULT
            raise RunFault(f"recorder: cannot create the bag {bag}: {exc}", code) from None
        self._closed = False
        self._past_end: set[str] = set()
        self.counts: dict[str, int] = {}
        self._subs = []
        try:
            for topic, msgtype in zip(topics, types, strict=True):
                conn = self.writer.add_connection(topic, msgtype, typestore=typestore, update_metadata=False)
                self.counts[topic] = 0
                self._subs.append(
                    self.create_subscription(
                        _python_type(msgtype), topic, self._make_callback(topic, conn), STEP_DATA_QOS, raw=True
                    )
                )
            events = [(t, m) for t, m in zip(self.p["event_topics"], self.p["event_types"], strict=True) if t]
            for topic, msgtype in events:
                conn = self.writer.add_connection(topic, msgtype, typestore=typestore, update_metadata=False)
                self._subs.append(
                    self.create_subscription(
                        _python_type(msgtype),
                        topic,
                        self._make_event_callback(conn),
                        qos_profile_parameter_events,
                        raw=True,
                    )
                )
            self.writer.update_provisional_metadata()  # once for the whole set-up, before any message
        except (KeyError, ValueError, ImportError, AttributeError) as exc:
            self.close_bag()
            raise RunFault(f"recorder: cannot record {topic!r} as {msgtype!r}: {exc}") from exc
        except OSError as exc:  # the provisional metadata.yaml
            self.writer.abort()
            code = EXIT_DISK_FULL if is_disk_full(exc) else EXIT_RUNTIME_FAULT
            raise RunFault(f"recorder: cannot create the bag {bag}: {exc}", code) from None
        # A node the bringup starts waits, before ~/ready, until the recorder is among its matched readers; a
        # user's own node cannot be asked to, so the recorder itself waits for a publisher on each such topic
        # (else the plant could start while the recorder has not yet discovered it, and its messages be lost).
        subscription_of = dict(zip(topics, self._subs, strict=False))
        self.gate = ReadinessGate(
            self,
            {},
            {f"{topic} (external node)": (subscription_of[topic], 1) for topic in external},
        )
        self.expected = self.p["expected_messages"]
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.progress_timer = self.create_timer(PROGRESS_PERIOD_S, self._on_progress, clock=self._wall)
        # The time bound when no message arrives (writes check it themselves while messages flow).
        self.flush_timer = self.create_timer(self.p["flush_period_s"], self._on_flush, clock=self._wall)
        self.get_logger().info(f"recording {len(topics)} topics to {bag}")

    def _make_callback(self, topic: str, conn: BagConnection):  # an rclpy callback
        writer = self.writer
        counts = self.counts

        def on_message(raw: bytes) -> None:
            if self._closed or (self.expected and counts[topic] >= self.expected):
                if self.writer.disk_full is None and topic not in self._past_end:
                    self._past_end.add(topic)  # once per topic: a rig's driver publishes on after the last step
                    self.get_logger().warning(f"messages on {topic} past its {self.expected} steps; not recorded")
                return
            try:
                writer.write(conn, time.time_ns(), raw)
            except DiskFullError as exc:
                self._on_disk_full(exc)
                return
            counts[topic] += 1
            if self.expected and counts[topic] == self.expected and all(c >= self.expected for c in counts.values()):
                self.close_bag()
                self.finish(EXIT_OK, f"all {len(counts)} topics complete with {self.expected} messages each")

        return on_message

    def _make_event_callback(self, conn: BagConnection):
        def on_event(raw: bytes) -> None:
            if not self._closed:
                self.writer.write(conn, time.time_ns(), raw)

        return on_event

    def take_pending(self) -> int:
        """Write whatever is still queued in the readers, bypassing the executor (end of a drain)."""
        taken = 0
        for sub in self._subs:
            while not self._closed:
                with sub.handle:
                    item = sub.handle.take_message(sub.msg_type, sub.raw)
                if item is None:
                    break
                sub.callback(item[0])
                taken += 1
        return taken

    def _on_flush(self) -> None:
        if not self._closed:
            # A safety net: anything a reader holds that the executor has not dispatched (a lost wake-up)
            # is written now, at most one flush period late, instead of waiting for the drain at the stop.
            self.take_pending()
        if not self._closed:
            try:
                self.writer.flush()
            except DiskFullError as exc:
                self._on_disk_full(exc)

    def _on_disk_full(self, exc: DiskFullError) -> None:
        """ENOSPC: the writer finished the bag in place; stop recording and stop the run (one line)."""
        self._closed = True
        for topic, kept in exc.messages_by_topic.items():
            self.counts[topic] = kept
        self.finish(EXIT_DISK_FULL, str(exc))

    def _on_progress(self) -> None:
        self.get_logger().info("recorded: " + ", ".join(f"{t}={c}" for t, c in self.counts.items()))

    def close_bag(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self.writer.close()
            except DiskFullError as exc:
                self._on_disk_full(exc)

    def destroy_node(self) -> None:
        self.close_bag()
        return super().destroy_node()


def drain(executor: Any, node: Any) -> None:  # node: the Recorder (run_node types it as FinishableNode)
    """On SIGINT/SIGTERM: keep writing what the publishers already delivered until the topics have been
    quiet for ``DRAIN_QUIET_S`` (at most ``DRAIN_MAX_S``), then the bag is closed by ``destroy_node``."""
    deadline = time.monotonic() + DRAIN_MAX_S
    last_total, quiet_since = -1, time.monotonic()
    while time.monotonic() < deadline and not node.finish_future.done():
        executor.spin_once(timeout_sec=DRAIN_SLICE_S)
        total = sum(node.counts.values())
        if total != last_total:
            last_total, quiet_since = total, time.monotonic()
        elif time.monotonic() - quiet_since >= DRAIN_QUIET_S:
            break
    taken = node.take_pending()
    if taken:
        node.get_logger().info(f"drain: {taken} queued messages taken directly from the readers")
    node.get_logger().info("stopped; bag closed with " + ", ".join(f"{t}={c}" for t, c in node.counts.items()))


NODE_CLASS = Recorder  # what the composed layout instantiates (heli_bringup.composed)
DRAIN = drain  # run on interrupt, in either layout


def main(argv: list[str] | None = None) -> int:
    return run_node(Recorder, argv, drain_on_interrupt=DRAIN)


if __name__ == "__main__":
    exit_process(main())
