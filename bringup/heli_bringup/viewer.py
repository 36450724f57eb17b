"""ROS 2 node ``viewer``: the run, live, in Foxglove (or PlotJuggler) over a Foxglove WebSocket server.

* Every recorded topic is subscribed raw and its CDR bytes go to a Foxglove channel unchanged, with the
  ``ros2msg`` definition the bag embeds (:mod:`heli_bringup.view_server`); a message's log time and the
  server's time are the simulated time of its stamp.
* Never in the way of the loop: the subscriptions are best effort and keep-last (``VIEWER_QOS``), so no
  writer waits for the viewer; each client has a bounded backlog (``backlog``, the SDK drops the oldest for
  that client only). The viewer subscribes only once every gated node has announced that its gate is open
  (``/heli/ready``, :class:`heli_common.ros.ReadinessGate`), so the readiness gate (which counts matched
  subscriptions) never counts the viewer and never waits for it.
* What is shown: in ``realtime`` runs every step; in ``lockstep`` runs (many times faster than real time)
  the newest sample of every topic, ``rate_hz`` times per second of wall time
  (docs/decisions.md#live-viewer-and-live-tuning).
* Parameters: the server's Parameters capability is the nodes' real parameter services
  (``/<node>.<parameter>``, e.g. ``/controller.theta_gains.k3``); a set goes to ``/<node>/set_parameters``
  (only with ``parameter_writes``), a refusal is shown to the client with the node's reason, and every
  change on ``/parameter_events`` is pushed to the clients.
* The e-stop: a parameter of the viewer's own, ``/viewer.estop`` (false), in the same panel; a client that sets
  it to true (only with ``parameter_writes``) sends the e-stop on ``/heli/estop``, as ``heli-sil estop`` does
  (docs/plant.md#stale-command-and-e-stop).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events
from std_msgs.msg import String

from heli_bringup.recorder import _python_type
from heli_bringup.view_server import (
    cdr_channel,
    message_definition,
    stamp_ns,
    start_view_server,
    write_endpoint,
)
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.ros import (
    LATCHED_QOS,
    READY_READER_QOS,
    VIEWER_EVERY_STEP_QOS,
    VIEWER_QOS,
    FinishableNode,
    ParameterValidationError,
    ParamSpec,
    RunFault,
    declare_parameters,
    exit_process,
    run_node,
)
from heli_common.view_config import DEFAULT_VIEW_PORT, LOCAL_HOST

SERVICE_TIMEOUT_S = 2.0
ESTOP_PARAMETER = "/viewer.estop"  # the panel's e-stop: set it to true

VIEWER_PARAMS = [
    ParamSpec("topics", [""], "topics to forward"),
    ParamSpec("types", [""], "message type of each topic"),
    ParamSpec("event_topics", [""], "topics forwarded without decimation (e.g. /parameter_events)"),
    ParamSpec("event_types", [""], "message type of each event topic"),
    ParamSpec("host", LOCAL_HOST, "interface to listen on"),
    ParamSpec("port", DEFAULT_VIEW_PORT, "TCP port (0: any free port)", 0, 65535),
    ParamSpec("endpoint_file", "", "where to write the bound host/port as JSON (empty: nowhere)"),
    ParamSpec("rate_hz", 50.0, "forwarding ticks per second of wall time [Hz]", 1.0, 1000.0),
    ParamSpec("every_step", True, "forward every sample (realtime runs); else the newest of each topic per tick"),
    ParamSpec("backlog", 1024, "messages queued per client before the oldest is dropped", 16, 1_000_000),
    ParamSpec("gated_nodes", [""], "nodes whose ~/ready must say yes before the viewer subscribes"),
    ParamSpec("parameter_nodes", [""], "nodes whose parameters the viewer serves"),
    ParamSpec("parameter_writes", False, "let clients set parameters"),
]


def _never_called(_raw: bytes) -> None:  # the taps' subscriptions are read by the viewer's timer
    raise AssertionError("a viewer tap was spun by an executor")


def _event_forwarder(channel: Any):
    def forward(raw: bytes) -> None:
        channel.log(raw, log_time=stamp_ns(raw))

    return forward


def split_name(full: str) -> tuple[str, str]:
    """``/controller.theta_gains.k3`` -> (``/controller``, ``theta_gains.k3``): node names have no dots."""
    node, dot, name = full.partition(".")
    if not dot or not node.startswith("/") or not name:
        raise ValueError(f"parameter {full!r} is not of the form /<node>.<parameter>")
    return node, name


class ParameterBridge:
    """Foxglove's ``getParameters`` / ``setParameters`` on the nodes' own parameter services. Called on the
    server's threads; the node's executor (another thread) answers the service calls."""

    def __init__(self, node: FinishableNode, nodes: Sequence[str], writes: bool):
        self.node = node
        self.writes = writes
        self.nodes = [n if n.startswith("/") else f"/{n}" for n in nodes if n]
        self._list = {n: node.create_client(ListParameters, f"{n}/list_parameters") for n in self.nodes}
        self._get = {n: node.create_client(GetParameters, f"{n}/get_parameters") for n in self.nodes}
        self._set = {n: node.create_client(SetParameters, f"{n}/set_parameters") for n in self.nodes}
        self.server: Any = None
        self.pub_estop = node.create_publisher(String, topics.ESTOP, LATCHED_QOS)
        self.estop_sent = False

    def _call(self, client: Any, request: Any) -> Any:
        if not client.wait_for_service(timeout_sec=SERVICE_TIMEOUT_S):
            return None
        return client.call(request, timeout_sec=SERVICE_TIMEOUT_S)

    def values(self, full_names: Sequence[str]) -> list[Any]:
        """Foxglove parameters for ``full_names`` (empty: every parameter of every node)."""
        from foxglove.websocket import Parameter

        wanted: dict[str, list[str]] = {}
        if full_names:
            for full in full_names:
                try:
                    node, name = split_name(full)
                except ValueError:
                    continue
                if node in self._get:
                    wanted.setdefault(node, []).append(name)
        else:
            for node, client in self._list.items():
                listed = self._call(client, ListParameters.Request())
                if listed is not None:
                    wanted[node] = list(listed.result.names)
        out = []
        if not full_names or ESTOP_PARAMETER in full_names:
            out.append(Parameter(ESTOP_PARAMETER, value=self.estop_sent))
        for node, names in wanted.items():
            got = self._call(self._get[node], GetParameters.Request(names=names))
            if got is None:
                continue
            for name, value in zip(names, got.values, strict=False):
                native = parameter_value_to_python(value)
                if isinstance(native, bytes | bytearray) or native is None:
                    continue
                out.append(Parameter(f"{node}.{name}", value=list(native) if isinstance(native, tuple) else native))
        return out

    def set(self, parameters: Sequence[Any]) -> list[Any]:
        """Forward a client's set to each node; refusals go back to the client as a status with the reason.
        Returns the parameters' values afterwards (what the node holds)."""
        from foxglove import StatusLevel

        names = [p.name for p in parameters]
        if not self.writes:
            self._status("parameter writes are off for this viewer (scenario view.parameter_writes / --view-writable)")
            return self.values(names)
        current = {p.name: p.get_value() for p in self.values(names)}
        by_node: dict[str, list[RosParameter]] = {}
        for p in parameters:
            if p.name == ESTOP_PARAMETER:
                self._estop(p.get_value())
                continue
            try:
                node, name = split_name(p.name)
            except ValueError as exc:
                self._status(str(exc))
                continue
            value = p.get_value()
            if isinstance(current.get(p.name), float) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)  # JSON may carry 10.0 as 10
            by_node.setdefault(node, []).append(RosParameter(name, value=value))
        for node, params in by_node.items():
            if node not in self._set:
                self._status(f"{node}: not a node of this run")
                continue
            response = self._call(
                self._set[node], SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
            )
            if response is None:
                self._status(f"{node}: set_parameters did not answer within {SERVICE_TIMEOUT_S} s")
                continue
            for param, result in zip(params, response.results, strict=False):
                if result.successful:
                    self.node.get_logger().info(f"viewer client set {node}.{param.name} = {param.value}")
                else:
                    self._status(f"{node}.{param.name} = {param.value} refused: {result.reason}", StatusLevel.Warning)
        return self.values(names)

    def _estop(self, value: Any) -> None:
        """``/viewer.estop`` set: true sends the e-stop (once; the plant latches it), false does nothing (an
        e-stop is not undone: the run stops)."""
        from foxglove import StatusLevel

        if value is not True:
            return
        if not self.estop_sent:
            self.pub_estop.publish(String(data="viewer: a Foxglove client set /viewer.estop"))
            self.estop_sent = True
            self.node.get_logger().warning("e-stop sent on /heli/estop by a viewer client")
        self._status("e-stop sent: the plant applies zero PWM and the run stops", StatusLevel.Error)

    def _status(self, text: str, level: Any = None) -> None:
        from foxglove import StatusLevel

        self.node.get_logger().warning(text)
        if self.server is not None:
            self.server.publish_status(text, level if level is not None else StatusLevel.Warning)


def _listener(bridge: ParameterBridge) -> Any:
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
            return bridge.values(param_names)

        def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
            return bridge.set(parameters)

    return Listener()


class Viewer(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("viewer", **node_kwargs)
        from foxglove.websocket import Capability

        self.p = declare_parameters(self, VIEWER_PARAMS)
        pairs = [(t, m) for t, m in zip(self.p["topics"], self.p["types"], strict=True) if t]
        events = [(t, m) for t, m in zip(self.p["event_topics"], self.p["event_types"], strict=True) if t]
        if not pairs:
            raise ParameterValidationError("parameters 'topics' and 'types' must name at least one topic")
        typestore = heli_typestore()
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.forwarded = 0
        self._taps: list[tuple[Any, Any, bool]] = []
        self._taps_node: Any = None
        self.bridge = ParameterBridge(self, self.p["parameter_nodes"], self.p["parameter_writes"])
        try:
            self.server = start_view_server(
                "heli-sil",
                self.p["host"],
                self.p["port"],
                self.p["backlog"],
                listener=_listener(self.bridge),
                capabilities=[Capability.Time, Capability.Parameters],
            )
        except RuntimeError as exc:  # foxglove's FoxgloveError, e.g. the port is taken by another run
            raise RunFault(
                f"viewer: cannot listen on {self.p['host']}:{self.p['port']}: {exc} (--view-port 0 picks a free one)"
            ) from exc
        self.bridge.server = self.server
        if self.p["endpoint_file"]:
            write_endpoint(
                Path(self.p["endpoint_file"]),
                self.p["host"],
                self.server.port,
                ros_domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")),
            )
        self._channels = {
            topic: (cdr_channel(topic, msgtype, message_definition(msgtype, typestore)), msgtype, topic in dict(events))
            for topic, msgtype in pairs + events
        }
        self._subs: list[Any] = []
        # The gated nodes announce themselves on topics.READY when their gates open (heli_common.ros.ReadinessGate).
        self._pending_gates = {f"/{n}" for n in self.p["gated_nodes"] if n}
        self._ready_sub = self.create_subscription(String, topics.READY, self._on_announcement, READY_READER_QOS)
        self.get_logger().info(
            f"viewer on ws://{self.p['host']}:{self.server.port} (subprotocol foxglove.sdk.v1), "
            f"{len(self._channels)} topics, "
            + ("every step" if self.p["every_step"] else f"the newest sample {self.p['rate_hz']:g} times per second")
        )
        if not self._pending_gates:
            self._attach()

    # ---------------------------------------------------------------------------------- attaching
    def _on_announcement(self, msg: Any) -> None:
        self._pending_gates.discard(msg.data)
        if not self._pending_gates and not self._subs:
            self._attach()

    def _attach(self) -> None:
        """Subscribe, once the graph is connected. The data subscriptions live on a node of their own that no
        executor spins (``viewer_taps``): nothing runs per message, in this process or in the loop's (in the
        composed layout the loop's thread would pay for every callback); the viewer's timer takes what they
        hold — every sample queued (realtime) or the newest of each topic (lockstep) — and forwards it."""
        from rclpy.node import Node

        self._taps_node = Node(
            "viewer_taps", context=self.context, use_global_arguments=False, start_parameter_services=False
        )
        qos = VIEWER_EVERY_STEP_QOS if self.p["every_step"] else VIEWER_QOS
        for topic, (channel, msgtype, is_event) in self._channels.items():
            if is_event:  # rare: a callback each, never paced
                self._subs.append(
                    self.create_subscription(
                        _python_type(msgtype),
                        topic,
                        _event_forwarder(channel),
                        qos_profile_parameter_events,
                        raw=True,
                    )
                )
            else:
                sub = self._taps_node.create_subscription(_python_type(msgtype), topic, _never_called, qos, raw=True)
                self._taps.append((sub, channel, topic == topics.CLOCK))
        self._subs.append(
            self.create_subscription(
                ParameterEvent, topics.PARAMETER_EVENTS, self._on_parameter_event, qos_profile_parameter_events
            )
        )
        self._tick_timer = self.create_timer(1.0 / self.p["rate_hz"], self._tick, clock=self._wall)
        self.get_logger().info("graph ready: viewer subscribed")

    def _tick(self) -> None:
        for sub, channel, is_clock in self._taps:
            raws = []
            while True:
                with sub.handle:
                    item = sub.handle.take_message(sub.msg_type, True)
                if item is None:
                    break
                raws.append(item[0])
            for raw in raws:
                channel.log(raw, log_time=stamp_ns(raw))
            self.forwarded += len(raws)
            if is_clock and raws:
                self.server.broadcast_time(stamp_ns(raws[-1]))

    def _on_parameter_event(self, msg: Any) -> None:
        """Push every change of a run node's parameter to the clients (``ros2 param set`` included)."""
        from foxglove.websocket import Parameter

        if not msg.changed_parameters or msg.node not in self.bridge.nodes:
            return
        params = []
        for p in msg.changed_parameters:
            native = parameter_value_to_python(p.value)
            if native is not None and not isinstance(native, bytes | bytearray):
                params.append(
                    Parameter(f"{msg.node}.{p.name}", value=list(native) if isinstance(native, tuple) else native)
                )
        if params:
            self.server.publish_parameter_values(params)

    def destroy_node(self) -> None:
        self.get_logger().info(f"viewer: {self.forwarded} messages forwarded")
        self.server.stop()
        if self._taps_node is not None:
            self._taps_node.destroy_node()
        return super().destroy_node()


NODE_CLASS = Viewer  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(Viewer, argv)


if __name__ == "__main__":
    exit_process(main())
