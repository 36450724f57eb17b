"""The bag format heli-sil writes, and its storage: a rosbag2 directory (``metadata.yaml`` version 9, storage
``mcap``, per-topic message counts, ``custom_data``) holding one MCAP file (profile ``ros2``, uncompressed
chunks, ``ros2msg`` schemas, CDR messages, ``offered_qos_profiles`` channel metadata, the serialized metadata as
an MCAP ``rosbag2`` metadata record, chunk and message indexes, statistics, summary) — what the ``rosbags``
writer wrote, and what the analysis reads.

:class:`McapStorage` writes that MCAP chunk by chunk straight to the kernel (``os.write``, no user-space
buffer), each chunk bounded in bytes, messages and wall time; the metadata functions build and write
``metadata.yaml`` (atomically), including the provisional one a recorder leaves while it records. Both users
build on this module: the recorder's crash-safe writer (:mod:`heli_bringup.bag_writer`) and the recovery of a
bag whose recorder died (:mod:`heli_bringup.bag_recover`).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from io import StringIO
from pathlib import Path
from typing import IO, Any, cast

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

BAG_VERSION = 9
STORAGE_IDENTIFIER = "mcap"
ROS_DISTRO = "jazzy"  # as rosbag2 on Jazzy writes it (the rosbags writer put "rosbags"); the analysis does not read it
# 32 KiB bounds what a SIGKILL loses to well under 1 s of simulated time for Ts up to 10 ms. A step is 4-7
# messages of 12-106 bytes of CDR + 31 bytes of MCAP record each: 401 B open loop (measurement, truth, clock,
# command), 638 B closed loop (+ estimate, tracking), more with shadow estimators. So a chunk holds at most
# 32768 / 401 = ~82 steps: 0.08 s simulated at Ts = 1 ms, 0.8 s at Ts = 10 ms (0.05 s / 0.5 s closed loop).
# Small chunks cost little: writing is ~5 % slower than with 1 MiB chunks, reading (rosbags) is unchanged
# (python -m heli_bringup.bench_bag_writer).
DEFAULT_CHUNK_SIZE = 32 * 1024
# ... and the open chunk goes to disk after at most 0.5 s of wall time (real-time runs, pauses, slow runs).
DEFAULT_FLUSH_PERIOD_S = 0.5
# ... and holds at most this many messages (0: no count bound): the count bound in steps, whatever the
# message sizes (the recorder sets it from its topics, see heli_bringup.recorder).
DEFAULT_MAX_PENDING_MESSAGES = 0
RESERVE_NAME = ".heli-sil-reserve"
PROVISIONAL_KEY = "heli_sil.bag_state"
PROVISIONAL_VALUE = "recording; if the recorder died, run: python -m heli_bringup.bag_recover <bag dir>"
MCAP_METADATA_NAME = "rosbag2"
MCAP_METADATA_KEY = "serialized_metadata"
NO_QOS_YAML = "[]"  # offered_qos_profiles of a connection without QoS, as rosbags writes it
LIBRARY = f"heli-sil bag_writer; {LIBRARY_IDENTIFIER}"


class BagWriterError(RuntimeError):
    """The bag cannot be written (exists already, not open, unknown connection, ...)."""


def free_bytes(path: Path) -> int:
    """Free space for this user on the filesystem holding ``path`` (its nearest existing ancestor)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


# ------------------------------------------------------------------------------------------ metadata
def _yaml():  # ruamel has no stubs here
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    return yaml


def dump_yaml(data: Any) -> str:
    """YAML text exactly as the rosbags writer dumps metadata (ruamel safe dumper, block style)."""
    stream = StringIO()
    _yaml().dump(data, stream)
    return stream.getvalue()


def load_yaml(text: str) -> Any:
    """Parse YAML (PyYAML's C loader when available: ruamel's pure-Python one is ~30x slower)."""
    import yaml

    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # a safe loader


def topic_metadata(
    topic: str, msgtype: str, digest: str, qos: list | None = None, serialization_format: str = "cdr"
) -> dict[str, Any]:
    """One ``topic_metadata`` entry of metadata.yaml version 9, in the rosbags writer's key order."""
    return {
        "name": topic,
        "type": msgtype,
        "serialization_format": serialization_format,
        "offered_qos_profiles": [] if qos is None else qos,
        "type_description_hash": digest,
    }


def bag_information(
    file_name: str,
    topics: list[tuple[dict[str, Any], int]],
    start_ns: int,
    end_ns: int,
    custom_data: dict[str, str] | None,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping the rosbags writer produces (same keys, same order).

    ``topics``: (topic_metadata, message count) per connection; ``start_ns``/``end_ns``: first and last log time
    (``2**63 - 1`` and 0 when there is no message, as rosbags has them)."""
    duration = max(0, end_ns - start_ns)
    count = sum(n for _, n in topics)
    return {
        "version": BAG_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": count,
        "topics_with_message_count": [{"topic_metadata": dict(meta), "message_count": n} for meta, n in topics],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start_ns},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_file(bag_dir: Path, info: dict[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (temporary file + rename), so it is never half written."""
    path = bag_dir / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(dump_yaml({"rosbag2_bagfile_information": info}), encoding="utf-8")
    os.replace(tmp, path)


def is_provisional(info: dict[str, Any]) -> bool:
    """True for the metadata.yaml a recorder writes at start (replaced by the final one at close)."""
    custom = info.get("custom_data") or {}
    return isinstance(custom, dict) and PROVISIONAL_KEY in custom


# ------------------------------------------------------------------------------------------ MCAP file
class _KernelFile:
    """Minimal binary output for :class:`mcap.writer.Writer`: every ``write`` goes to the kernel at once
    (``os.write``; no user-space buffer a SIGKILL could lose). The mcap Writer writes a chunk and then its
    message indexes in a few calls, so this costs a few system calls per chunk, not per message."""

    def __init__(self, path: Path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            written = os.write(self.fd, view)
            view = view[written:]
        self.pos += total
        return total

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self.fd)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class McapStorage:
    """One MCAP file written with :class:`mcap.writer.Writer`, chunk by chunk, straight to the kernel.

    Layout as the rosbags writer's: schemas and channels at the start of the first chunk, uncompressed
    chunks each followed by its message indexes, the ``rosbag2`` metadata record after the last chunk, then
    data end, summary (schemas, channels, statistics, chunk/metadata indexes, summary offsets), footer."""

    def __init__(
        self,
        path: Path,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        max_pending_messages: int = DEFAULT_MAX_PENDING_MESSAGES,
    ):
        if chunk_size <= 0:
            raise BagWriterError(f"chunk_size must be positive, got {chunk_size}")
        self.path = path
        self.chunk_size = chunk_size
        self.flush_period_s = flush_period_s
        self.max_pending_messages = max_pending_messages if max_pending_messages > 0 else 2**62
        self._file = _KernelFile(path)
        self._writer = Writer(
            cast(IO[Any], self._file), chunk_size=chunk_size, compression=CompressionType.NONE, enable_crcs=True
        )
        self._writer.start(profile=Profile.ROS2, library=LIBRARY)
        self._schema_ids: dict[str, int] = {}
        self._written_pos = self._file.pos  # bytes handed to the kernel; moves when a chunk is written
        self._pending = 0  # messages in the open chunk (in memory only)
        self._pending_since = 0.0
        self.chunks = 0
        self.finished = False

    def add_schema(self, msgtype: str, msgdef: str, encoding: str = SchemaEncoding.ROS2) -> int:
        if msgtype not in self._schema_ids:
            self._schema_ids[msgtype] = self._writer.register_schema(msgtype, encoding, msgdef.encode())
        return self._schema_ids[msgtype]

    def add_channel(
        self,
        topic: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
        message_encoding: str = MessageEncoding.CDR,
    ) -> int:
        return self._writer.register_channel(
            topic, message_encoding, schema_id, {"offered_qos_profiles": NO_QOS_YAML} if metadata is None else metadata
        )

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        self._writer.add_attachment(create_time, log_time, name, media_type, data)
        self._written_pos = self._file.pos  # not a chunk: keep the open chunk's bookkeeping

    def write(
        self,
        channel_id: int,
        log_time: int,
        data: bytes | memoryview,
        publish_time: int | None = None,
        sequence: int = 0,
    ) -> None:
        publish = log_time if publish_time is None else publish_time
        self._writer.add_message(channel_id, log_time, cast(bytes, data), publish, sequence)
        if self._file.pos != self._written_pos:  # the Writer closed the chunk (size bound), this message in it
            self._chunk_written()
            return
        now = time.monotonic()
        if self._pending == 0:
            self._pending_since = now
        self._pending += 1
        if self._pending >= self.max_pending_messages or now - self._pending_since >= self.flush_period_s:
            self.flush()

    def _chunk_written(self) -> None:
        self._written_pos = self._file.pos
        self._pending = 0
        self.chunks += 1

    @property
    def pending_messages(self) -> int:
        """Messages held in memory (the open chunk): what a SIGKILL now would lose."""
        return self._pending

    def flush(self) -> bool:
        """Close the open chunk and hand it to the kernel; False if there was nothing to write."""
        if self.finished or self._pending == 0:
            return False
        self._writer.flush()
        self._chunk_written()
        return True

    def flush_if_due(self, now: float | None = None) -> bool:
        """Flush when the open chunk is older than ``flush_period_s`` (for a timer; writes check it too)."""
        now = time.monotonic() if now is None else now
        if self._pending and now - self._pending_since >= self.flush_period_s:
            return self.flush()
        return False

    def finish(
        self, serialized_metadata: str | None, extra_metadata: Sequence[tuple[str, dict[str, str]]] = ()
    ) -> None:
        """Last chunk, the ``rosbag2`` metadata record, summary and footer; close the file."""
        if self.finished:
            return
        self._writer.flush()
        for name, data in extra_metadata:
            self._writer.add_metadata(name, data)
        if serialized_metadata is not None:
            self._writer.add_metadata(MCAP_METADATA_NAME, {MCAP_METADATA_KEY: serialized_metadata})
        self._writer.finish()
        self.finished = True
        self._file.close()

    def abort(self) -> None:
        """Close without summary (what a crash leaves; recoverable)."""
        self.finished = True
        self._file.close()

    def abort_at_last_chunk(self) -> None:
        """After a failed write: cut the file after the last chunk written whole (what a failed write left
        beyond it is a partial record), then close it without summary."""
        self.finished = True
        if self._file.fd >= 0:
            os.ftruncate(self._file.fd, self._written_pos)
        self._file.close()
