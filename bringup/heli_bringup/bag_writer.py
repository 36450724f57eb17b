"""A crash-safe rosbag2 writer (metadata.yaml version 9 + one MCAP file) for the recorder.

What a finished bag holds is what the ``rosbags`` writer wrote before (and what the analysis reads): a rosbag2
directory ``<dir>/metadata.yaml`` and ``<dir>/<dir.name>.mcap``, the format of :mod:`heli_bringup.bag_storage`.

What changes is how much a SIGKILL can cost. The ``rosbags`` writer keeps 1 MiB of messages in memory and
writes the indexes, the summary and ``metadata.yaml`` only at ``close()``: a killed recorder leaves nothing
readable. This writer stores the MCAP with :class:`heli_bringup.bag_storage.McapStorage` (the ``mcap`` library's
:class:`mcap.writer.Writer`) with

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_bringup.bag_recover import BagRecoveryError, recover_in_place
from heli_bringup.bag_storage import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_PERIOD_S,
    DEFAULT_MAX_PENDING_MESSAGES,
    PROVISIONAL_KEY,
    PROVISIONAL_VALUE,
    RESERVE_NAME,
    BagWriterError,
    McapStorage,
    bag_information,
    dump_yaml,
    free_bytes,
    topic_metadata,
    write_metadata_file,
)

# Room kept on the bag's filesystem for the end of the bag (last chunk, summary, metadata.yaml, the nodes'
# last log lines) when the disk fills: a summary is ~40 B per chunk and channel plus the schemas; metadata.yaml
# holds the scenario text (a few KiB).
DEFAULT_RESERVE_BYTES = 256 * 1024
_MAX_TIME = 2**63 - 1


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


@dataclass(frozen=True)
class BagConnection:
    """A topic of the bag: MCAP channel ``id`` (1, 2, ... in the order added, as rosbags numbers them)."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    digest: str
    topic_metadata: dict[str, Any] = field(hash=False, compare=False)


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
