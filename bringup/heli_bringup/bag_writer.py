"""A crash-safe rosbag2 writer (metadata.yaml version 9 + one MCAP file) for the recorder.

What a finished bag holds is what the ``rosbags`` writer wrote before (and what the analysis reads): a rosbag2
directory ``<dir>/metadata.yaml`` (version 9, storage ``mcap``, per-topic message counts, ``custom_data``) and
``<dir>/<dir.name>.mcap`` (profile ``ros2``, uncompressed chunks, ``ros2msg`` schemas holding the full
concatenated message definitions, CDR messages, ``offered_qos_profiles`` channel metadata, the serialized
metadata as an MCAP ``rosbag2`` metadata record, chunk and message indexes, statistics, summary).

What changes is how much a SIGKILL can cost. The ``rosbags`` writer keeps 1 MiB of messages in memory and
writes the indexes, the summary and ``metadata.yaml`` only at ``close()``: a killed recorder leaves nothing
readable. This writer uses the ``mcap`` library's :class:`mcap.writer.Writer` with

* a small chunk (``chunk_size`` bytes, default :data:`DEFAULT_CHUNK_SIZE`) that is handed to the kernel
  (``os.write``, no user-space buffer) as soon as it is full — the kernel keeps it when the process dies;
* a time bound: a chunk is never older than ``flush_period_s`` of wall time (checked on every write; the
  recorder also calls :meth:`BagWriter.flush` from a wall timer for when no message arrives);
* a provisional ``metadata.yaml`` written at :meth:`BagWriter.open` and after each connection (message
  counts 0, ``custom_data`` marked with :data:`PROVISIONAL_KEY`), so a killed recorder leaves a directory
  that :mod:`heli_bringup.bag_recover` recognises and rebuilds into a complete bag (the recorder adds its
  connections with ``update_metadata=False`` and calls :meth:`BagWriter.update_provisional_metadata` once
  after the last, before its first message: each write is ~20 ms of YAML).

So a SIGKILL loses at most the open chunk: ``min(chunk_size, max_pending_messages, flush_period_s of
traffic)``.

A full disk loses nothing that reached it and leaves a readable bag: :meth:`BagWriter.open` reserves
``reserve_bytes`` (a file in the bag directory, :data:`RESERVE_NAME`) that is released before the summary is
written at :meth:`BagWriter.close` and when a write fails with ``ENOSPC``. Then the MCAP is finished in place
(:func:`heli_bringup.bag_recover.recover_in_place`: cut after the last complete record, data end and footer
appended, final metadata.yaml with what is on disk; no copy, so no extra space) and :class:`DiskFullError`
tells the caller what was kept.
"""

from __future__ import annotations

import errno
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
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
# Room kept on the bag's filesystem for the end of the bag (last chunk, summary, metadata.yaml, the nodes'
# last log lines) when the disk fills: a summary is ~40 B per chunk and channel plus the schemas; metadata.yaml
# holds the scenario text (a few KiB).
DEFAULT_RESERVE_BYTES = 256 * 1024
RESERVE_NAME = ".heli-sil-reserve"
PROVISIONAL_KEY = "heli_sil.bag_state"
PROVISIONAL_VALUE = "recording; if the recorder died, run: python -m heli_bringup.bag_recover <bag dir>"
MCAP_METADATA_NAME = "rosbag2"
MCAP_METADATA_KEY = "serialized_metadata"
NO_QOS_YAML = "[]"  # offered_qos_profiles of a connection without QoS, as rosbags writes it
LIBRARY = f"heli-sil bag_writer; {LIBRARY_IDENTIFIER}"
_MAX_TIME = 2**63 - 1


class BagWriterError(RuntimeError):
    """The bag cannot be written (exists already, not open, unknown connection, ...)."""


class DiskFullError(BagWriterError):
    """A write failed with ENOSPC; the bag was finished in place with what reached the disk.

    ``messages_by_topic``: what the bag holds now (readable as it stands); ``free_bytes``: free space on the
    bag's filesystem after the bag was finished."""

    def __init__(self, bag_dir: Path, free_bytes: int, messages_by_topic: dict[str, int], detail: str = ""):
        self.bag_dir, self.free_bytes, self.messages_by_topic = bag_dir, free_bytes, messages_by_topic
        kept = sum(messages_by_topic.values())
        super().__init__(
            f"disk full: {bag_dir} ({free_bytes} bytes free); the bag holds the {kept} messages that reached "
            f"the disk and is readable as it stands" + (f" ({detail})" if detail else "")
        )


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


def free_bytes(path: Path) -> int:
    """Free space for this user on the filesystem holding ``path`` (its nearest existing ancestor)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


def reserve_space(path: Path, size: int) -> None:
    """Create ``path`` holding ``size`` bytes of the filesystem (fallocate; zeros where unsupported)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            os.posix_fallocate(fd, 0, size)
        except OSError as exc:
            if is_disk_full(exc):
                raise
            block = bytes(min(size, 1 << 16))
            left = size
            while left > 0:
                left -= os.write(fd, block[: min(left, len(block))])
    finally:
        os.close(fd)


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


@dataclass(frozen=True)
class BagConnection:
    """A topic of the bag: MCAP channel ``id`` (1, 2, ... in the order added, as rosbags numbers them)."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    digest: str
    topic_metadata: dict[str, Any] = field(hash=False, compare=False)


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


# ------------------------------------------------------------------------------------------ the bag
class BagWriter:
    """A rosbag2 directory with one MCAP file, written crash-safely (see the module docstring).

    The interface the recorder uses mirrors ``rosbags.rosbag2.Writer``: :meth:`open`, :meth:`set_custom_data`,
    :meth:`add_connection` (``typestore=`` or ``msgdef=``/``rihs01=``), :meth:`write`, :meth:`close`."""

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        max_pending_messages: int = DEFAULT_MAX_PENDING_MESSAGES,
        reserve_bytes: int = 0,
    ):
        self.path = Path(path)
        if self.path.exists():
            raise BagWriterError(f"{self.path} exists already, not overwriting")
        self.chunk_size = chunk_size
        self.flush_period_s = flush_period_s
        self.max_pending_messages = max_pending_messages
        self.reserve_bytes = reserve_bytes
        self.disk_full: DiskFullError | None = None
        self.file_name = f"{self.path.name}.mcap"
        self.custom_data: dict[str, str] = {}
        self.connections: list[BagConnection] = []
        self.counts: dict[int, int] = {}
        self.min_timestamp = _MAX_TIME
        self.max_timestamp = 0
        self.storage: McapStorage | None = None

    # ------------------------------------------------------------------------------ set-up
    def set_custom_data(self, key: str, value: str, *, update_metadata: bool = True) -> None:
        """``update_metadata=False``: the provisional metadata.yaml only at :meth:`update_provisional_metadata`."""
        if not isinstance(value, str):
            raise BagWriterError(f"cannot set non-string value {value!r} in custom_data")
        self.custom_data[key] = value
        if self.storage is not None and update_metadata:
            self._write_provisional_metadata()

    def update_provisional_metadata(self) -> None:
        """Rewrite the provisional metadata.yaml with every connection and custom data added so far."""
        self._storage()
        self._write_provisional_metadata()

    def open(self) -> None:
        """Create the directory and the MCAP file (magic + header on disk), then the provisional metadata."""
        try:
            self.path.mkdir(mode=0o755, parents=True)
        except FileExistsError:
            raise BagWriterError(f"{self.path} exists already, not overwriting") from None
        # Created under a temporary name and renamed once its header is written: whenever metadata.yaml
        # exists, the .mcap it names starts with a valid magic and header.
        if self.reserve_bytes > 0:
            reserve_space(self.path / RESERVE_NAME, self.reserve_bytes)
        tmp = self.path / f"{self.file_name}.starting"
        storage = McapStorage(tmp, self.chunk_size, self.flush_period_s, self.max_pending_messages)
        os.replace(tmp, self.path / self.file_name)
        storage.path = self.path / self.file_name
        self.storage = storage
        self._write_provisional_metadata()

    def release_reserve(self) -> None:
        (self.path / RESERVE_NAME).unlink(missing_ok=True)

    def add_connection(
        self,
        topic: str,
        msgtype: str,
        *,
        typestore: Any = None,
        msgdef: str | None = None,
        rihs01: str | None = None,
        serialization_format: str = "cdr",
        update_metadata: bool = True,
    ) -> BagConnection:
        """A new topic; its full message definition (dependencies included) goes into its ros2msg schema.
        ``update_metadata=False``: the provisional metadata.yaml only at :meth:`update_provisional_metadata` (a
        recorder killed before lists the topic from the MCAP's channel when its bag is recovered)."""
        storage = self._storage()
        if msgdef is None or rihs01 is None:
            if typestore is None:
                raise BagWriterError("cannot determine the message definition: give typestore or msgdef+rihs01")
            msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            rihs01 = typestore.hash_rihs01(msgtype)
        assert msgdef is not None and rihs01 is not None
        if any(c.topic == topic and c.msgtype == msgtype for c in self.connections):
            raise BagWriterError(f"connection {topic!r} ({msgtype}) can only be added once")
        if msgdef.startswith("=" * 80 + "\nIDL: "):
            raise BagWriterError(f"{msgtype}: IDL message definitions are not supported")
        schema_id = storage.add_schema(msgtype, msgdef)
        channel_id = storage.add_channel(topic, schema_id)
        conn = BagConnection(
            channel_id,
            topic,
            msgtype,
            msgdef,
            rihs01,
            topic_metadata(topic, msgtype, rihs01, serialization_format=serialization_format),
        )
        self.connections.append(conn)
        self.counts[conn.id] = 0
        if update_metadata:
            self._write_provisional_metadata()
        return conn

    # ------------------------------------------------------------------------------ writing
    def write(self, connection: BagConnection, timestamp: int, data: bytes | memoryview) -> None:
        """One serialized (CDR) message with its log time [ns]."""
        storage = self.storage
        if storage is None:
            raise BagWriterError("bag was not opened")
        counts = self.counts
        if connection.id not in counts:
            raise BagWriterError(f"tried to write to unknown connection {connection!r}")
        try:
            storage.write(connection.id, timestamp, data)
        except OSError as exc:
            if is_disk_full(exc):
                raise self._finish_after_disk_full() from None
            raise
        counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp

    def flush(self) -> bool:
        """Hand the open chunk to the kernel now (the recorder's wall timer calls this)."""
        try:
            return self.storage.flush() if self.storage is not None else False
        except OSError as exc:
            if is_disk_full(exc):
                raise self._finish_after_disk_full() from None
            raise

    def flush_if_due(self) -> bool:
        try:
            return self.storage.flush_if_due() if self.storage is not None else False
        except OSError as exc:
            if is_disk_full(exc):
                raise self._finish_after_disk_full() from None
            raise

    @property
    def pending_messages(self) -> int:
        return self.storage.pending_messages if self.storage is not None else 0

    # ------------------------------------------------------------------------------ closing
    def information(self, custom_data: dict[str, str] | None = None) -> dict[str, Any]:
        return bag_information(
            self.file_name,
            [(c.topic_metadata, self.counts[c.id]) for c in self.connections],
            self.min_timestamp,
            self.max_timestamp,
            self.custom_data if custom_data is None else custom_data,
        )

    def close(self) -> None:
        """Last chunk, MCAP summary and footer, then the final metadata.yaml (atomically replacing the
        provisional one). The reserved space is released first; if the disk is full even so, the bag is
        finished in place (:class:`DiskFullError`)."""
        storage = self._storage()
        info = self.information()
        self.release_reserve()
        try:
            storage.finish(dump_yaml(info).strip())
            self.storage = None
            write_metadata_file(self.path, info)
        except OSError as exc:
            if is_disk_full(exc):
                raise self._finish_after_disk_full() from None
            raise

    def _finish_after_disk_full(self) -> DiskFullError:
        """ENOSPC: cut the MCAP after its last whole chunk, release the reserve, finish the bag in place (no
        copy: nothing more than a footer and metadata.yaml is written) and describe it."""
        from heli_bringup.bag_recover import BagRecoveryError, recover_in_place

        if self.disk_full is not None:
            return self.disk_full
        storage, self.storage = self.storage, None
        if storage is not None:
            storage.abort_at_last_chunk()
        self.release_reserve()
        try:
            result = recover_in_place(self.path)
            kept, detail = result.messages_by_topic, ""
        except (BagRecoveryError, OSError) as exc:  # no whole chunk yet, or not even room for the footer
            kept, detail = {c.topic: 0 for c in self.connections}, f"not finished: {exc}"
        self.disk_full = DiskFullError(self.path, free_bytes(self.path), kept, detail)
        return self.disk_full

    def abort(self) -> None:
        """Stop without summary or final metadata (the provisional metadata stays: recoverable)."""
        storage, self.storage = self.storage, None
        if storage is not None:
            storage.abort()
        self.release_reserve()

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # ------------------------------------------------------------------------------ helpers
    def _storage(self) -> McapStorage:
        if self.storage is None:
            raise BagWriterError("bag was not opened")
        return self.storage

    def _write_provisional_metadata(self) -> None:
        write_metadata_file(self.path, self.information(self.custom_data | {PROVISIONAL_KEY: PROVISIONAL_VALUE}))
