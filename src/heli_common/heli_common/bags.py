"""Reading and typing heli-sil bags (rosbag2 directories, MCAP storage) with rosbags — no ROS graph needed.

The heli_msgs definitions are registered in a rosbags typestore from the ``.msg`` files (installed share
directory when the workspace is sourced, else the source tree). Bags written by our recorder embed those
definitions, so :func:`read_bag` works on a machine that has only the bag.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from heli_common.resources import share_or_source
from heli_common.topics import HELI_MSG_NAMES, MEASUREMENT, PARAMETER_EVENTS

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

SOURCE_MSG_DIR = Path(__file__).resolve().parents[2] / "heli_msgs" / "msg"


def heli_msg_dir() -> Path:
    """Directory holding heli_msgs' ``.msg`` files (installed share dir first, then the source tree)."""
    directory = share_or_source("heli_msgs", "msg", SOURCE_MSG_DIR)
    if directory.is_dir():
        return directory
    raise FileNotFoundError("heli_msgs .msg files not found (neither installed nor in the source tree)")


def heli_typestore() -> Typestore:
    """A Jazzy typestore with heli_msgs registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = heli_msg_dir()
    types = {}
    for name in HELI_MSG_NAMES:
        text = (msg_dir / f"{name}.msg").read_text(encoding="utf-8")
        types.update(get_types_from_msg(text, f"heli_msgs/msg/{name}"))
    store.register(types)
    return store


def _flatten(msg: Any, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for field in msg.__dataclass_fields__:
        if field == "__msgtype__":
            continue
        value = getattr(msg, field)
        if hasattr(value, "sec") and hasattr(value, "nanosec"):
            out[f"{prefix}{field}_s"] = value.sec + value.nanosec * 1e-9
        elif hasattr(value, "__dataclass_fields__"):
            out.update(_flatten(value, f"{prefix}{field}."))
        else:
            out[f"{prefix}{field}"] = value
    return out


# CDR (little endian, XCDR1 as rosbag2 stores it): 4-byte encapsulation header, then fields aligned to their size
# relative to the data start; a string is a uint32 length (NUL included), its bytes and the NUL.
_CDR_HEADER = 4
_PRIMITIVES = {
    "bool": ("u1", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "int8": ("i1", 1),
    "uint8": ("u1", 1),
    "int16": ("<i2", 2),
    "uint16": ("<u2", 2),
    "int32": ("<i4", 4),
    "uint32": ("<u4", 4),
    "int64": ("<i8", 8),
    "uint64": ("<u8", 8),
    "float32": ("<f4", 4),
    "float64": ("<f8", 8),
}
_TIME_TYPES = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")


class _NotFlat(ValueError):
    """A message the columnar decoder does not handle (arrays, nested sequences): use rosbags."""


def _layout(store: Any, msgtype: str, raw: bytes, pos: int, prefix: str, out: list) -> int:
    """Walk one message's fields at their CDR offsets, appending (key, kind, offset/value, format)."""
    from rosbags.typesys.store import Nodetype

    for name, (nodetype, spec) in store.fielddefs[msgtype][1]:
        if nodetype == Nodetype.NAME and spec in _TIME_TYPES:
            pos = _CDR_HEADER + -(-(pos - _CDR_HEADER) // 4) * 4
            out.append((f"{prefix}{name}_s", "time", pos, None))
            pos += 8
        elif nodetype == Nodetype.NAME:
            pos = _layout(store, spec, raw, pos, f"{prefix}{name}.", out)
        elif nodetype == Nodetype.BASE and spec[0] == "string":
            pos = _CDR_HEADER + -(-(pos - _CDR_HEADER) // 4) * 4
            n = int.from_bytes(raw[pos : pos + 4], "little")
            out.append((f"{prefix}{name}", "string", (pos, pos + 4 + n), raw[pos + 4 : pos + 3 + n].decode()))
            pos += 4 + n
        elif nodetype == Nodetype.BASE and spec[0] in _PRIMITIVES:
            fmt, size = _PRIMITIVES[spec[0]]
            pos = _CDR_HEADER + -(-(pos - _CDR_HEADER) // size) * size
            out.append((f"{prefix}{name}", spec[0], pos, fmt))
            pos += size
        else:
            raise _NotFlat(f"{msgtype}.{name}")
    return pos


def _columns(store: Any, msgtype: str, raws: list[bytes]) -> dict[str, np.ndarray] | None:
    """Every message of a topic decoded at once with numpy, when they all have one layout (fixed-size
    fields, and strings equal in every message); None otherwise (the caller decodes one by one)."""
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    fields: list = []
    try:
        end = _layout(store, msgtype, raws[0], _CDR_HEADER, "", fields)
    except _NotFlat:
        return None
    if end > size:
        return None
    rows = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    out: dict[str, np.ndarray] = {}
    for key, kind, where, fmt in fields:
        if kind == "string":
            a, b = where
            if not np.array_equal(rows[:, a:b], np.broadcast_to(rows[0, a:b], (len(raws), b - a))):
                return None
            out[key] = np.full(len(raws), fmt)
        elif kind == "time":
            sec = rows[:, where : where + 4].copy().view("<i4")[:, 0].astype(np.float64)
            nanosec = rows[:, where + 4 : where + 8].copy().view("<u4")[:, 0].astype(np.float64)
            out[key] = sec + nanosec * 1e-9
        else:
            width = np.dtype(fmt).itemsize
            values = rows[:, where : where + width].copy().view(fmt)[:, 0]
            if kind == "bool":
                out[key] = values.astype(bool)
            elif kind.startswith(("int", "uint")) or kind in ("byte", "char"):
                out[key] = values.astype(np.int64)
            else:
                out[key] = values.astype(np.float64)
    return out


def read_bag(bag_dir: str | os.PathLike, topics: Iterable[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Read a bag into ``{topic: {field: array}}`` (header stamps become ``header.stamp_s``; the bag's
    receive time is ``log_time_ns``). Message definitions come from the bag itself. A topic whose messages
    share one flat layout (all of ours) is decoded column-wise with numpy, 5–10× faster than one message at
    a time and equal to it (tested); anything else falls back to rosbags' deserializer. Without ``topics``
    every topic but ``/parameter_events`` is read (:func:`read_parameter_changes` reads that one)."""
    from rosbags.highlevel import AnyReader

    wanted = set(topics) if topics is not None else None
    raws: dict[str, list[bytes]] = {}
    stamps: dict[str, list[int]] = {}
    types: dict[str, str] = {}
    out: dict[str, dict[str, np.ndarray]] = {}
    with AnyReader([Path(bag_dir)], default_typestore=heli_typestore()) as reader:
        conns = [
            c for c in reader.connections if (c.topic in wanted if wanted is not None else c.topic != PARAMETER_EVENTS)
        ]
        for conn, timestamp, raw in reader.messages(connections=conns):
            raws.setdefault(conn.topic, []).append(raw)
            stamps.setdefault(conn.topic, []).append(timestamp)
            types[conn.topic] = conn.msgtype
        for topic in dict.fromkeys(c.topic for c in conns):  # the bag's connection order, not arrival order
            items = raws.get(topic)
            if not items:
                continue
            columns = _columns(reader.typestore, types[topic], items)
            if columns is None:  # not one flat layout: decode message by message
                rows = [_flatten(reader.deserialize(raw, types[topic])) for raw in items]
                columns = {k: np.asarray([r[k] for r in rows]) for k in rows[0]}
            columns["log_time_ns"] = np.asarray(stamps[topic])
            out[topic] = columns
    return out


@dataclass(frozen=True)
class ParameterChange:
    """One accepted parameter change recorded on ``/parameter_events``: which node and parameter, the new
    value, when the recorder received it (wall clock, as every log time) and where that falls in the run:
    the step of the last measurement recorded before it (-1: before the first), so the change applies from
    about ``after_step + 1`` (the node applies it at its next step; the recorder and the node see the steps
    at slightly different moments), at simulated time ``t_s`` of that measurement."""

    node: str
    name: str
    value: object
    log_time_ns: int
    after_step: int
    t_s: float


def read_parameter_changes(bag_dir: str | os.PathLike) -> list[ParameterChange]:
    """The changed parameters of every ``/parameter_events`` message in a bag (declarations at start-up,
    ``new_parameters``, are not changes), in order, placed against ``/heli/measurement``."""
    from rosbags.highlevel import AnyReader

    events: list[tuple[int, Any]] = []
    meas_log: list[int] = []
    meas_step: list[int] = []
    meas_t: list[float] = []
    with AnyReader([Path(bag_dir)], default_typestore=heli_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in (PARAMETER_EVENTS, MEASUREMENT)]
        for conn, timestamp, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == PARAMETER_EVENTS:
                if msg.changed_parameters:
                    events.append((timestamp, msg))
            else:
                meas_log.append(timestamp)
                meas_step.append(int(msg.step))
                meas_t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    order = np.argsort(np.asarray(meas_log, dtype=np.int64), kind="stable")
    logs = np.asarray(meas_log, dtype=np.int64)[order]
    changes = []
    for timestamp, msg in sorted(events, key=lambda e: e[0]):
        i = int(np.searchsorted(logs, timestamp, side="right")) - 1
        step = meas_step[order[i]] if i >= 0 else -1
        t_s = meas_t[order[i]] if i >= 0 else float("nan")
        for param in msg.changed_parameters:
            changes.append(
                ParameterChange(msg.node, param.name, _parameter_value(param.value), int(timestamp), step, t_s)
            )
    return changes


# rcl_interfaces/ParameterValue.type -> the field holding the value
_PARAMETER_FIELDS = {
    1: "bool_value",
    2: "integer_value",
    3: "double_value",
    4: "string_value",
    5: "byte_array_value",
    6: "bool_array_value",
    7: "integer_array_value",
    8: "double_array_value",
    9: "string_array_value",
}


def _parameter_value(value: Any) -> object:
    field = _PARAMETER_FIELDS.get(int(value.type))
    if field is None:
        return None
    out = getattr(value, field)
    return out.tolist() if isinstance(out, np.ndarray) else out
