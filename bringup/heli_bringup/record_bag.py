"""A run record (:class:`heli_common.record.RunRecord`, e.g. from the in-process engine) written as a bag:
what the recorder would have written for those topics (rosbag2 directory + MCAP, :class:`BagWriter`), the
header stamps the simulated times t_k, the log times t_k after a fixed epoch.

For the identification tests and the ``identify`` benchmark, which need bags of perturbed rigs without a
ROS graph: ``write_record_bag(record, dir, RIG_TOPICS)`` is what a rig's recording holds. ``scenario`` (a mapping)
goes beside it as ``scenario.yaml``, as the supervisor stores a run's (Ts and the sensors for ``train --data``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from heli_bringup.bag_writer import BagWriter
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.record import SCENARIO_FILE, RunRecord, shadow_name

EPOCH_NS = 1_760_000_000_000_000_000
RIG_TOPICS = (topics.MEASUREMENT, topics.COMMAND)  # what a rig records: no plant truth


def _value(kind: str, value: Any) -> Any:
    if kind in ("float32", "float64"):
        return float(value)
    if kind == "string":
        return str(value)
    if kind == "bool":
        return bool(value)
    return int(value)


def _default(kind: str) -> Any:
    return "" if kind == "string" else 0


def write_record_bag(
    record: RunRecord,
    bag_dir: str | os.PathLike[str],
    topic_names: Iterable[str] | None = None,
    ts_s: float | None = None,
    *,
    scenario: Mapping[str, Any] | None = None,
) -> Path:
    """Write the record's tables (``topic_names``: those of :data:`RECORD_TOPICS` and the shadow estimate topics
    to write, default all it has) as a bag in ``bag_dir`` (must not exist); stamps are the ``t_s`` column, else
    step·``ts_s``."""
    from rosbags.typesys.store import Nodetype

    store = heli_typestore()
    present = record.tables()  # topic -> table, the shadows' included
    wanted = list(topic_names) if topic_names is not None else list(present)
    writer = BagWriter(bag_dir)
    with writer:
        tables = []
        for topic in wanted:
            table = present.get(topic)
            if table is None:
                raise ValueError(f"the record has no table for {topic}")
            msgtype = topics.MSG_TYPES[topics.ESTIMATE if shadow_name(topic) else topic]
            conn = writer.add_connection(topic, msgtype, typestore=store)
            tables.append((topic, msgtype, conn, table))
        n = max((len(t[3]) for t in tables), default=0)
        time_t = store.types["builtin_interfaces/msg/Time"]
        header_t = store.types["std_msgs/msg/Header"]
        for k in range(n):
            for topic, msgtype, conn, table in tables:
                if k >= len(table):
                    continue
                if "t_s" in table:
                    t = float(table["t_s"][k])
                else:
                    if ts_s is None:
                        raise ValueError(f"{topic}: no t_s column; give ts_s")
                    t = int(table["step"][k]) * ts_s
                ns = int(round(t * 1e9))
                stamp = time_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                fields: dict[str, Any] = {}
                for name, (nodetype, spec) in store.fielddefs[msgtype][1]:
                    if name == "header":
                        fields[name] = header_t(stamp=stamp, frame_id="")
                    elif nodetype == Nodetype.BASE:
                        kind = str(spec[0])
                        column = table.get(name)
                        fields[name] = _value(kind, column[k] if column is not None else _default(kind))
                    else:
                        raise ValueError(f"{msgtype}.{name}: nested fields are not written")
                msg = store.types[msgtype](**fields)
                writer.write(conn, EPOCH_NS + ns, bytes(store.serialize_cdr(msg, msgtype)))
    if scenario is not None:
        import yaml

        (Path(bag_dir) / SCENARIO_FILE).write_text(yaml.safe_dump(dict(scenario), sort_keys=False), encoding="utf-8")
    return Path(bag_dir)
