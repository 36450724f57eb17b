"""What the live viewer (:mod:`heli_bringup.viewer`, a ROS node) and the bag server (:mod:`heli_bringup.view`,
no ROS) share: the Foxglove WebSocket server (``foxglove-sdk``, subprotocol ``foxglove.sdk.v1``), one channel
per topic carrying the CDR bytes unchanged with the topic's ``ros2msg`` definition (the text the bag embeds,
from the same typestore the recorder uses), and the simulated time of a message.

No rclpy here: the bag server uses it without a graph.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path
from typing import Any

from heli_common.view_config import LOCAL_HOST

CDR_HEADER_BYTES = 4
NS_PER_S = 1_000_000_000


def message_definition(msgtype: str, typestore: Any = None) -> str:
    """The ``ros2msg`` text of a type with its dependencies, as the recorder embeds it in the bag."""
    if typestore is None:
        from heli_common.bags import heli_typestore

        typestore = heli_typestore()
    text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
    return text


def cdr_channel(topic: str, msgtype: str, msgdef: str, context: Any = None) -> Any:
    """A Foxglove channel logging CDR bytes of ``msgtype`` (schema name ``pkg/msg/Name``, as in the bag)."""
    import foxglove

    schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=msgdef.encode("utf-8"))
    return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=context)


def stamp_ns(raw: bytes) -> int:
    """Simulated time [ns] of a message: every heli_msgs type starts with its Header, /clock with its Time and
    /parameter_events with its stamp, so sec (int32) and nanosec (uint32) are the first 8 bytes after the
    4-byte CDR encapsulation header (its second byte says the byte order)."""
    order = "<" if raw[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(order + "iI", raw, CDR_HEADER_BYTES)
    return sec * NS_PER_S + nanosec


def start_view_server(
    name: str,
    host: str,
    port: int,
    backlog: int,
    listener: Any = None,
    capabilities: list[Any] | None = None,
    playback_time_range: tuple[int, int] | None = None,
    context: Any = None,
) -> Any:
    """The Foxglove WebSocket server. Anything but 127.0.0.1 prints a warning: every client that reaches the
    port sees the run (and may set parameters when the viewer allows writes)."""
    import foxglove

    if host != LOCAL_HOST:
        print(
            f"[WARN] viewer listening on {host}:{port}: any client that reaches it sees the run"
            " (and can set parameters if parameter writes are on)",
            file=sys.stderr,
            flush=True,
        )
    return foxglove.start_server(
        name=name,
        host=host,
        port=port,
        capabilities=capabilities,
        server_listener=listener,
        message_backlog_size=backlog,
        playback_time_range=playback_time_range,
        context=context,
    )


def write_endpoint(path: Path, host: str, port: int, **extra: object) -> None:
    """Where the server listens (``port`` 0 in the settings means: whichever was free), for users and tests."""
    info = {"host": host, "port": port, "url": f"ws://{host}:{port}", **extra}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(info), encoding="utf-8")
    tmp.replace(path)  # readers never see a half-written file
