"""A small Foxglove WebSocket client for tests (subprotocol ``foxglove.sdk.v1``, the ``websockets`` package):
what Foxglove or PlotJuggler does when they connect — read ``serverInfo`` and ``advertise``, ``subscribe``,
receive binary message data (opcode 1: subscription id, log time, payload) and time (opcode 2), get and set
parameters. Decoding uses the advertised ``ros2msg`` schema with rosbags' CDR deserializer."""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 1
OP_TIME = 2


def wait_for_endpoint(path: Path, timeout_s: float, alive: Any = None) -> str:
    """The viewer's ``ws://`` URL once it has written its endpoint file (the run is starting)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > 0:
            return json.loads(path.read_text(encoding="utf-8"))["url"]
        if alive is not None and not alive():
            break
        time.sleep(0.05)
    raise TimeoutError(f"{path} not written within {timeout_s} s")


@dataclass
class FoxgloveClient:
    url: str
    ws: ClientConnection | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> advertised channel
    subscriptions: dict[int, str] = field(default_factory=dict)  # subscription id -> topic
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # topic -> (log time, payload)
    times: list[int] = field(default_factory=list)
    replies: list[dict[str, Any]] = field(default_factory=list)  # parameterValues, status, ...

    def open(self, timeout_s: float = 10.0) -> FoxgloveClient:
        self.ws = connect(self.url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=timeout_s, max_size=None)
        assert self.ws.subprotocol == SUBPROTOCOL
        assert self.until(lambda: bool(self.server_info), timeout_s), "no serverInfo"
        return self

    def close(self) -> None:
        if self.ws is not None:
            self.ws.close()

    def pump(self, duration_s: float) -> bool:
        """Read for ``duration_s``; False once the server has closed the connection."""
        assert self.ws is not None
        deadline = time.monotonic() + duration_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return True
            except ConnectionClosed:
                return False
            self._handle(frame)
        return True

    def until(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline or not self.pump(0.05):
                return bool(predicate())
        return True

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):
            if frame[0] == OP_MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(self.subscriptions[sub_id], []).append((log_time, frame[13:]))
            elif frame[0] == OP_TIME:
                self.times.append(struct.unpack_from("<Q", frame, 1)[0])
            return
        msg = json.loads(frame)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for channel in msg["channels"]:
                self.channels[channel["topic"]] = channel
        else:
            self.replies.append(msg)

    def send(self, msg: dict[str, Any]) -> None:
        assert self.ws is not None
        self.ws.send(json.dumps(msg))

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.send({"op": "subscribe", "subscriptions": subs})

    def request(self, msg: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
        """Send a request with an id and wait for the reply carrying it."""
        self.send(msg)
        found: list[dict[str, Any]] = []

        def answered() -> bool:
            found[:] = [r for r in self.replies if r.get("id") == msg["id"]]
            return bool(found)

        assert self.until(answered, timeout_s), f"no reply to {msg}"
        return found[0]

    def decoded(self, topic: str) -> list[Any]:
        """Every message received on ``topic`` decoded with the schema the server advertised."""
        channel = self.channels[topic]
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg", channel
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
        return [store.deserialize_cdr(raw, channel["schemaName"]) for _, raw in self.messages.get(topic, [])]
