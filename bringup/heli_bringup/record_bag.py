"""A run record written as a bag (rosbag2 + MCAP, the recorder's writer), for runs made without the graph: an
in-process or core-level run of a plant that no scenario describes yet, saved as a rig would record it.

    write_record_bag(record, "runs/rig-1/bag", truth=False, scenario={"ts_s": 0.01, "sensors": {...}})

Writes ``/heli/measurement`` and ``/heli/command`` (and ``/heli/plant_truth`` with ``truth=True``; a rig has
none), one message per row, stamped k·Ts, in the graph's per-step order, with :class:`~heli_bringup.bag_writer.
BagWriter`; ``scenario`` (a mapping, optional) goes beside it as ``scenario.yaml``, as the supervisor stores a
run's. :meth:`heli_common.record.RunRecord.from_bag` reads it back.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from heli_bringup.bag_writer import BagWriter
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.record import SCENARIO_FILE, RunRecord, Table
from heli_common.signals import Command, Measurement, PlantTruth

NS_PER_S = 1_000_000_000
COMMAND_SOURCE = "recorded"


def _messages(store: Any, topic: str, table: Table, record_type: type, ts_s: float) -> list[tuple[int, int, bytes]]:
    """(step, stamp [ns], CDR) of every row of ``table``."""
    msgtype = topics.MSG_TYPES[topic]
    cls = store.types[msgtype]
    names = [f.name for f in dataclasses.fields(record_type) if f.name not in ("step", "t_s")]
    columns = {n: np.asarray(table[n], dtype=np.float64) for n in names}
    extra = {"source": COMMAND_SOURCE} if topic == topics.COMMAND else {}
    out = []
    for i, step in enumerate(np.asarray(table["step"], dtype=np.int64)):
        stamp_ns = int(round(int(step) * ts_s * NS_PER_S))
        header = store.types["std_msgs/msg/Header"](
            stamp=store.types["builtin_interfaces/msg/Time"](sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S),
            frame_id="",
        )
        msg = cls(header=header, step=int(step), **{n: float(columns[n][i]) for n in names}, **extra)
        out.append((int(step), stamp_ns, bytes(store.serialize_cdr(msg, msgtype))))
    return out


def write_record_bag(
    record: RunRecord,
    bag_dir: str | os.PathLike,
    *,
    ts_s: float,
    truth: bool = False,
    scenario: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``record`` as a bag at ``bag_dir`` (module docstring); returns its path."""
    store = heli_typestore()
    tables: list[tuple[str, Table, type]] = [(topics.MEASUREMENT, record.measurement, Measurement)]
    if truth:
        if record.truth is None:
            raise ValueError("write_record_bag: truth=True but the record has no truth table")
        tables.append((topics.PLANT_TRUTH, record.truth, PlantTruth))
    if record.command is not None:
        tables.append((topics.COMMAND, record.command, Command))
    messages = []
    for order, (topic, table, record_type) in enumerate(tables):
        messages += [
            (step, order, stamp, topic, raw) for step, stamp, raw in _messages(store, topic, table, record_type, ts_s)
        ]
    messages.sort(key=lambda m: (m[0], m[1]))
    writer = BagWriter(bag_dir)
    writer.open()
    connections = {
        topic: writer.add_connection(topic, topics.MSG_TYPES[topic], typestore=store) for topic, _, _ in tables
    }
    for _, _, stamp, topic, raw in messages:
        writer.write(connections[topic], stamp, raw)
    writer.close()
    path = Path(bag_dir)
    if scenario is not None:
        (path / SCENARIO_FILE).write_text(yaml.safe_dump(dict(scenario), sort_keys=False), encoding="utf-8")
    return path
