"""The live viewer's settings (scenario field ``view``, ``heli-sil run --view``): pure, shared by the scenario
parser and the viewer node (:mod:`heli_bringup.viewer`).

The viewer is a Foxglove WebSocket server (subprotocol ``foxglove.sdk.v1``) that forwards the run's topics as
CDR with their ``ros2msg`` definitions. It listens on 127.0.0.1 unless ``host`` says otherwise (a warning is
printed then: anyone who reaches the port sees the run, and with ``parameter_writes`` can change it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from heli_common.paramspec import ParamSpec, validate_section

DEFAULT_VIEW_PORT = 8765
LOCAL_HOST = "127.0.0.1"


@dataclass(frozen=True)
class ViewConfig:
    """``view: {enabled, port, host, parameter_writes, lockstep_rate_hz, backlog}``."""

    enabled: bool = False
    port: int = DEFAULT_VIEW_PORT  # 0: a free port (the viewer writes the one it bound to logs/viewer.json)
    host: str = LOCAL_HOST
    parameter_writes: bool = False  # Foxglove's parameter panel may set parameters (else: read only)
    lockstep_rate_hz: float = 50.0  # lockstep: newest samples forwarded per second of wall time (realtime: all)
    backlog: int = 1024  # messages queued per client; when full the oldest is dropped, for that client only


VIEW_SPECS = {
    "enabled": ParamSpec("enabled", False, "start the live viewer (Foxglove WebSocket server)"),
    "port": ParamSpec("port", DEFAULT_VIEW_PORT, "TCP port of the viewer (0: any free port)", 0, 65535),
    "host": ParamSpec("host", LOCAL_HOST, "interface to listen on (anything but 127.0.0.1 exposes the run)"),
    "parameter_writes": ParamSpec(
        "parameter_writes", False, "let viewer clients set the nodes' parameters (live tuning)"
    ),
    "lockstep_rate_hz": ParamSpec(
        "lockstep_rate_hz", 50.0, "lockstep runs: newest samples forwarded per second of wall time [Hz]", 1.0, 1000.0
    ),
    "backlog": ParamSpec("backlog", 1024, "messages queued per client before the oldest is dropped", 16, 1_000_000),
}
assert set(VIEW_SPECS) == {f.name for f in fields(ViewConfig)}


def view_config(values: Mapping[str, Any] | None) -> ViewConfig:
    """Validate a ``view`` mapping (unknown keys, types, ranges); raises ParameterValidationError naming the
    field as ``view.<name>``."""
    values = dict(values or {})
    return ViewConfig(**validate_section("view", values, VIEW_SPECS))
