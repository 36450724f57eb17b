"""Recover a bag whose recorder died (SIGKILL, crash, power cut of the process): rebuild a complete rosbag2
directory (metadata.yaml version 9 + one MCAP with chunk/message indexes and summary) from what reached disk.

``python -m heli_bringup.bag_recover DIR`` — exit 0 and ``recovered N messages (per topic ...) from DIR``
(or ``bag is complete, nothing to do``); exit 1 with one line if nothing is recoverable.
From code: :func:`recover_bag` returns a :class:`RecoveryResult` (raises :class:`BagRecoveryError`).

How (the approach of the MCAP CLI's ``recover``): the MCAP is read linearly with the ``mcap`` library's
:class:`~mcap.stream_reader.StreamReader`, record by record, until the cut (a record that does not fit in the
file, a bad CRC, garbage). Every record before the cut is valid: the schemas and channels, every message of
every complete chunk (CRC-checked; the partial chunk at the cut is dropped whole), in file order and
unchanged. They are written into a new MCAP with the recorder's own storage (:mod:`heli_bringup.bag_storage`),
which writes fresh indexes, statistics and summary. metadata.yaml is rebuilt from the provisional one the
recorder wrote at start (topics, types, type hashes, QoS, custom_data with the scenario) with the recovered
counts and times; without one, from the MCAP channels and schemas.

Safe to repeat and safe on a complete bag: the new MCAP is written as ``<name>.mcap.recovering`` and renamed
into place only when finished; the original is kept as ``<name>.mcap.truncated``; a run on a complete bag (or
a second run) changes nothing.

**In place** (:func:`recover_in_place`, ``--in-place``; chosen by itself when the bag's filesystem has no room
for a copy, e.g. a full disk): the MCAP is cut after its last valid record and finished there — the rosbag2
metadata record, data end and a footer without summary section (valid MCAP: readers scan the data section,
as rosbags and the mcap library do) — and metadata.yaml is rewritten with the counts. Nothing is copied, so
it needs a few KiB; a later copying recovery (on a disk with room) adds the indexes and summary.
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from heli_bringup.bag_storage import (
    DEFAULT_CHUNK_SIZE,
    MCAP_METADATA_KEY,
    MCAP_METADATA_NAME,
    PROVISIONAL_KEY,
    RESERVE_NAME,
    McapStorage,
    bag_information,
    dump_yaml,
    free_bytes,
    is_provisional,
    load_yaml,
    topic_metadata,
    write_metadata_file,
)
from heli_common.command_line import parse_args, prog

MCAP_MAGIC = b"\x89MCAP0\r\n"
TRUNCATED_SUFFIX = ".truncated"
RECOVERING_SUFFIX = ".recovering"
EXIT_NOTHING_RECOVERABLE = 1

STATUS_COMPLETE = "complete"  # nothing to do
STATUS_RECOVERED = "recovered"  # MCAP rebuilt from a truncated one (+ metadata.yaml)
STATUS_METADATA = "metadata_rewritten"  # MCAP was complete, only metadata.yaml was provisional/wrong
STATUS_IN_PLACE = "finished_in_place"  # MCAP cut after its last valid record and given a footer (no copy)
COPY_MARGIN_BYTES = 1 << 20  # a copying recovery needs the MCAP's size plus this much free space


class BagRecoveryError(RuntimeError):
    """Nothing is recoverable (no directory, no MCAP, no complete chunk) or the directory is ambiguous."""


@dataclass
class RecoveryResult:
    bag_dir: Path
    status: str
    messages_by_topic: dict[str, int]
    bytes_dropped: int = 0  # bytes after the last valid record of the original MCAP
    source_bytes: int = 0  # size of the original MCAP
    chunks_recovered: int = 0
    stop_reason: str = ""  # why reading the original stopped ("" when it was complete)
    mcap_path: Path | None = None
    truncated_path: Path | None = None
    unknown_channel_messages: int = 0
    first_log_time_ns: int = 0
    last_log_time_ns: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return sum(self.messages_by_topic.values())

    @property
    def changed(self) -> bool:
        return self.status != STATUS_COMPLETE

    def per_topic(self) -> str:
        return ", ".join(f"{t}={n}" for t, n in self.messages_by_topic.items())

    def describe(self) -> str:
        """One line for a log or a run summary."""
        if self.status == STATUS_COMPLETE:
            return f"bag is complete, nothing to do: {self.bag_dir} ({self.messages} messages)"
        line = f"recovered {self.messages} messages (per topic {self.per_topic()}) from {self.bag_dir}"
        if self.status == STATUS_METADATA:
            return line + "; the MCAP was complete, metadata.yaml rewritten"
        if self.status == STATUS_IN_PLACE:
            return line + (
                f"; finished in place after {self.chunks_recovered} complete chunks, {self.bytes_dropped} bytes"
                f" of a partial record cut ({self.stop_reason}); no summary (readers scan the file)"
            )
        line += (
            f"; {self.chunks_recovered} complete chunks kept, {self.bytes_dropped} bytes of a partial record"
            f" dropped ({self.stop_reason})"
        )
        if self.truncated_path is not None:
            line += f"; original kept as {self.truncated_path.name}"
        return line


# ------------------------------------------------------------------------------------------ inspection
def _load_information(bag_dir: Path) -> dict[str, Any] | None:
    path = bag_dir / "metadata.yaml"
    if not path.exists():
        return None
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
        info = data["rosbag2_bagfile_information"]
        return info if isinstance(info, dict) else None
    except Exception:  # unreadable metadata is rebuilt from the MCAP
        return None


def _mcap_name(bag_dir: Path, info: dict[str, Any] | None) -> str:
    if info is not None:
        files = info.get("relative_file_paths") or []
        if len(files) == 1 and str(files[0]).endswith(".mcap"):
            return Path(str(files[0])).name
        if len(files) > 1:
            raise BagRecoveryError(f"{bag_dir}: bags split into several files are not supported ({files})")
    names = sorted(
        {p.name for p in bag_dir.glob("*.mcap")}
        | {p.name[: -len(TRUNCATED_SUFFIX)] for p in bag_dir.glob("*.mcap" + TRUNCATED_SUFFIX)}
    )
    if len(names) == 1:
        return names[0]
    if not names:
        raise BagRecoveryError(f"nothing recoverable in {bag_dir}: no .mcap file")
    raise BagRecoveryError(f"{bag_dir}: several .mcap files ({names}); cannot tell which one is the bag")


def complete_counts(mcap_path: Path) -> dict[str, int] | None:
    """Per-topic message counts from a complete MCAP's summary (end magic, footer, statistics), else None."""
    from mcap.reader import make_reader

    try:
        with open(mcap_path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < 2 * len(MCAP_MAGIC) + 29:
                return None
            f.seek(size - len(MCAP_MAGIC))
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return None
            f.seek(0)
            summary = make_reader(f).get_summary()
    except Exception:  # any failure means "not complete"
        return None
    if summary is None:  # a footer without summary section (finished in place): count by reading it
        scan = _scan(mcap_path, _Rewriter(None))
        if not scan.complete:
            return None
        return {ch.topic: scan.counts.get(cid, 0) for cid, ch in scan.channels.items()}
    if summary.statistics is None:
        return None
    counts = summary.statistics.channel_message_counts
    return {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}


def _metadata_counts(info: dict[str, Any]) -> dict[str, int]:
    return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info.get("topics_with_message_count") or []}


def _rosbags_opens(bag_dir: Path) -> bool:
    from rosbags.rosbag2 import Reader

    try:
        with Reader(bag_dir):
            return True
    except Exception:
        return False


def bag_is_complete(bag_dir: str | os.PathLike) -> bool:
    """A finished bag: final (not provisional) metadata.yaml whose counts match a complete MCAP."""
    bag_dir = Path(bag_dir)
    info = _load_information(bag_dir)
    if info is None or is_provisional(info):
        return False
    try:
        name = _mcap_name(bag_dir, info)
    except BagRecoveryError:
        return False
    counts = complete_counts(bag_dir / name)
    if counts is None:
        return False
    try:
        wanted = _metadata_counts(info)
    except (KeyError, TypeError, ValueError):
        return False
    return (
        all(counts.get(t, 0) == n for t, n in wanted.items())
        and sum(counts.values()) == sum(wanted.values())
        and _rosbags_opens(bag_dir)
    )


# ------------------------------------------------------------------------------------------ scanning
@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first_ns: int = 2**63 - 1
    last_ns: int = 0
    chunks: int = 0
    good_end: int = 0
    size: int = 0
    complete: bool = False
    data_end: bool = False
    stop_reason: str = ""
    unknown_channel: int = 0
    header: Header | None = None


class _Rewriter:
    """Copies schemas, channels, messages (and foreign metadata/attachments) into a new MCAP, keeping ids."""

    def __init__(self, storage: McapStorage | None):
        self.storage = storage
        self.schema_map: dict[int, int] = {0: 0}
        self.channel_map: dict[int, int] = {}
        self.extra_metadata: list[tuple[str, dict[str, str]]] = []

    def schema(self, rec: Schema) -> None:
        if rec.id not in self.schema_map and self.storage is not None:
            self.schema_map[rec.id] = self.storage.add_schema(rec.name, rec.data.decode(), rec.encoding)

    def channel(self, rec: Channel) -> None:
        if rec.id not in self.channel_map and self.storage is not None:
            self.channel_map[rec.id] = self.storage.add_channel(
                rec.topic, self.schema_map.get(rec.schema_id, 0), dict(rec.metadata), rec.message_encoding
            )

    def message(self, rec: Message) -> None:
        if self.storage is not None:
            self.storage.write(self.channel_map[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)


def _stop_reason(exc: Exception, good_end: int, size: int) -> str:
    from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
    from mcap.stream_reader import CRCValidationError

    where = f"after byte {good_end} of {size}"
    if isinstance(exc, EndOfFile) and good_end == size:
        return "the file ends after a complete record, without summary and footer"
    if isinstance(exc, (EndOfFile, struct.error)):
        return f"record cut {where}"
    if isinstance(exc, RecordLengthLimitExceeded):
        return f"record {where} claims more bytes than the file holds"
    if isinstance(exc, CRCValidationError):
        return f"bad CRC in the record {where}"
    return f"invalid record {where}: {type(exc).__name__}: {exc}"[:300]


def _scan(source: Path, rewriter: _Rewriter) -> _Scan:
    """Read ``source`` record by record until the cut; feed every valid record to ``rewriter``."""
    scan = _Scan()
    with open(source, "rb") as f:
        scan.size = os.fstat(f.fileno()).st_size
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=max(scan.size, 1))

        def take(rec: object) -> None:
            if isinstance(rec, Schema):
                if rec.id not in scan.schemas:
                    scan.schemas[rec.id] = rec
                rewriter.schema(rec)
            elif isinstance(rec, Channel):
                if rec.id not in scan.channels:
                    scan.channels[rec.id] = rec
                rewriter.channel(rec)
            elif isinstance(rec, Message):
                if rec.channel_id not in scan.channels:
                    scan.unknown_channel += 1
                    return
                scan.counts[rec.channel_id] = scan.counts.get(rec.channel_id, 0) + 1
                scan.first_ns = min(scan.first_ns, rec.log_time)
                scan.last_ns = max(scan.last_ns, rec.log_time)
                rewriter.message(rec)

        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    inner = breakup_chunk(rec, validate_crc=True)  # the whole chunk or nothing
                    for sub in inner:
                        take(sub)
                    scan.chunks += 1
                elif isinstance(rec, Header):
                    scan.header = rec
                elif isinstance(rec, DataEnd):
                    scan.data_end = True
                elif isinstance(rec, Metadata):
                    if rec.name != MCAP_METADATA_NAME:
                        rewriter.extra_metadata.append((rec.name, dict(rec.metadata)))
                elif isinstance(rec, Attachment):
                    if rewriter.storage is not None and not scan.data_end:
                        rewriter.storage.add_attachment(
                            rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data
                        )
                elif not isinstance(rec, Footer):
                    take(rec)
                scan.good_end = f.tell()
            scan.complete = True
            scan.good_end = f.tell()
        except Exception as exc:  # the cut: a truncated record, a bad CRC, garbage
            scan.stop_reason = _stop_reason(exc, scan.good_end, scan.size)
    return scan


# ------------------------------------------------------------------------------------------ metadata
def _type_hash(schema: Schema | None, msgtype: str) -> str:
    """RIHS01 type hash from an embedded ros2msg definition (for a bag without metadata.yaml)."""
    if schema is None or schema.encoding != "ros2msg":
        return ""
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(schema.data.decode(), msgtype))
        return store.hash_rihs01(msgtype)
    except Exception:
        return ""


def _recovered_information(file_name: str, scan: _Scan, previous: dict[str, Any] | None) -> dict[str, Any]:
    by_topic: dict[str, int] = {}
    for cid, ch in scan.channels.items():
        by_topic[ch.topic] = by_topic.get(ch.topic, 0) + scan.counts.get(cid, 0)
    topics: list[tuple[dict[str, Any], int]] = []
    seen: set[str] = set()
    custom: dict[str, str] | None = None
    if previous is not None:
        for entry in previous.get("topics_with_message_count") or []:
            meta = dict(entry["topic_metadata"])
            topics.append((meta, by_topic.get(meta["name"], 0)))
            seen.add(meta["name"])
        raw_custom = previous.get("custom_data") or {}
        custom = {k: v for k, v in raw_custom.items() if k != PROVISIONAL_KEY} if isinstance(raw_custom, dict) else None
    for ch in scan.channels.values():
        if ch.topic in seen:
            continue
        schema = scan.schemas.get(ch.schema_id)
        msgtype = schema.name if schema is not None else ""
        digest = ch.metadata.get("topic_type_hash", "") or _type_hash(schema, msgtype)
        meta = topic_metadata(ch.topic, msgtype, digest, serialization_format=ch.message_encoding)
        qos_text = ch.metadata.get("offered_qos_profiles", "")
        if qos_text:
            try:
                qos = load_yaml(qos_text)
                meta["offered_qos_profiles"] = qos if isinstance(qos, list) else []
            except Exception:
                pass
        topics.append((meta, by_topic.get(ch.topic, 0)))
        seen.add(ch.topic)
    return bag_information(file_name, topics, scan.first_ns, scan.last_ns, custom or None)


# ------------------------------------------------------------------------------------------ recovery
def _result(
    bag_dir: Path, status: str, info: dict[str, Any], scan: _Scan | None, mcap_path: Path, truncated: Path | None
) -> RecoveryResult:
    result = RecoveryResult(bag_dir, status, _metadata_counts(info), mcap_path=mcap_path, truncated_path=truncated)
    if info.get("message_count"):
        result.first_log_time_ns = int(info["starting_time"]["nanoseconds_since_epoch"])
        result.last_log_time_ns = result.first_log_time_ns + int(info["duration"]["nanoseconds"])
    if scan is not None:
        result.bytes_dropped = scan.size - scan.good_end
        result.source_bytes = scan.size
        result.chunks_recovered = scan.chunks
        result.stop_reason = scan.stop_reason
        result.unknown_channel_messages = scan.unknown_channel
    return result


def recover_bag(
    bag_dir: str | os.PathLike, chunk_size: int = DEFAULT_CHUNK_SIZE, in_place: bool | None = None
) -> RecoveryResult:
    """Make ``bag_dir`` a complete, readable rosbag2 bag from whatever its recorder left.

    Returns what was done (``status``: complete / recovered / metadata_rewritten / finished_in_place) with the
    message count per topic of the resulting bag. Raises :class:`BagRecoveryError` when no message is
    recoverable (no MCAP, cut inside the header or the first chunk) — then the directory is left as it was.
    ``in_place``: True finishes the MCAP where it is (:func:`recover_in_place`), False always copies, None
    (default) copies when the filesystem has room for the copy and finishes in place otherwise."""
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagRecoveryError(f"nothing recoverable: {bag_dir} is not a directory")
    (bag_dir / RESERVE_NAME).unlink(missing_ok=True)  # a killed recorder's reserved space
    previous = _load_information(bag_dir)
    name = _mcap_name(bag_dir, previous)
    mcap_path = bag_dir / name
    truncated = bag_dir / (name + TRUNCATED_SUFFIX)
    recovering = bag_dir / (name + RECOVERING_SUFFIX)

    # 1. Complete already (a normally closed bag, or one recovered before): nothing to do.
    if mcap_path.exists() and bag_is_complete(bag_dir):
        assert previous is not None
        return _result(bag_dir, STATUS_COMPLETE, previous, None, mcap_path, truncated if truncated.exists() else None)

    # 2. The MCAP is complete but metadata.yaml is provisional, missing or stale: rewrite metadata.yaml only.
    if mcap_path.exists() and complete_counts(mcap_path) is not None:
        scan = _scan(mcap_path, _Rewriter(None))
        if scan.complete:
            info = _recovered_information(name, scan, previous)
            write_metadata_file(bag_dir, info)
            return _result(bag_dir, STATUS_METADATA, info, scan, mcap_path, truncated if truncated.exists() else None)

    # 3. Truncated: rebuild the MCAP from its valid prefix.
    if mcap_path.exists():
        if truncated.exists():
            raise BagRecoveryError(
                f"{bag_dir}: both {name} (incomplete) and {truncated.name} exist; move one away first"
            )
        source = mcap_path
    elif truncated.exists():
        source = truncated  # an earlier recovery stopped between its two renames
    else:
        raise BagRecoveryError(f"nothing recoverable in {bag_dir}: {name} does not exist")
    if in_place is None:
        in_place = source == mcap_path and free_bytes(bag_dir) < source.stat().st_size + COPY_MARGIN_BYTES
    if in_place and source == mcap_path:
        return recover_in_place(bag_dir)

    recovering.unlink(missing_ok=True)
    storage = McapStorage(recovering, chunk_size=chunk_size, flush_period_s=float("inf"))
    rewriter = _Rewriter(storage)
    try:
        scan = _scan(source, rewriter)
    except BaseException:
        storage.abort()
        recovering.unlink(missing_ok=True)
        raise
    total = sum(scan.counts.values())
    if total == 0:
        storage.abort()
        recovering.unlink(missing_ok=True)
        why = scan.stop_reason or "the file holds no message"
        raise BagRecoveryError(
            f"nothing recoverable in {bag_dir}: no complete chunk in {source.name} ({scan.size} bytes; {why})"
        )
    info = _recovered_information(name, scan, previous)
    storage.finish(dump_yaml(info).strip(), rewriter.extra_metadata)
    if source == mcap_path:
        os.replace(mcap_path, truncated)
    os.replace(recovering, mcap_path)
    write_metadata_file(bag_dir, info)
    return _result(bag_dir, STATUS_RECOVERED, info, scan, mcap_path, truncated)


def recover_in_place(bag_dir: str | os.PathLike) -> RecoveryResult:
    """Finish a truncated MCAP where it lies, without a copy (a full disk): cut it after its last valid record,
    append the rosbag2 metadata record, data end, a footer without summary and the magic, and write the final
    metadata.yaml. A few KiB of free space suffice. Raises :class:`BagRecoveryError` when it holds no message."""
    bag_dir = Path(bag_dir)
    previous = _load_information(bag_dir)
    name = _mcap_name(bag_dir, previous)
    mcap_path = bag_dir / name
    if not mcap_path.exists():
        raise BagRecoveryError(f"nothing recoverable in {bag_dir}: {name} does not exist")
    (bag_dir / RESERVE_NAME).unlink(missing_ok=True)
    scan = _scan(mcap_path, _Rewriter(None))
    if scan.complete:
        raise BagRecoveryError(f"{mcap_path} is complete already; nothing to finish in place")
    if sum(scan.counts.values()) == 0:
        why = scan.stop_reason or "the file holds no message"
        raise BagRecoveryError(
            f"nothing recoverable in {bag_dir}: no complete chunk in {name} ({scan.size} bytes; {why})"
        )
    info = _recovered_information(name, scan, previous)
    tail = RecordBuilder()
    Metadata(name=MCAP_METADATA_NAME, metadata={MCAP_METADATA_KEY: dump_yaml(info).strip()}).write(tail)
    DataEnd(data_section_crc=0).write(tail)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(tail)
    data = tail.end() + MCAP_MAGIC
    fd = os.open(mcap_path, os.O_WRONLY)
    try:
        os.ftruncate(fd, scan.good_end)
        os.lseek(fd, scan.good_end, os.SEEK_SET)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
    finally:
        os.close(fd)
    write_metadata_file(bag_dir, info)
    return _result(bag_dir, STATUS_IN_PLACE, info, scan, mcap_path, None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=prog("python -m heli_bringup.bag_recover"),
        description="Rebuild a complete rosbag2 (MCAP) bag whose recorder died.",
    )
    parser.add_argument("bag_dir", nargs="+", type=Path, help="rosbag2 directory (holds metadata.yaml and .mcap)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--in-place",
        dest="in_place",
        action="store_true",
        default=None,
        help="finish the MCAP where it is, without a copy (default: only when the disk has no room for one)",
    )
    mode.add_argument("--copy", dest="in_place", action="store_false", help="always rebuild a full copy")
    parser.set_defaults(in_place=None)
    args = parse_args(parser, argv)
    code = 0
    for bag_dir in args.bag_dir:
        try:
            print(recover_bag(bag_dir, in_place=args.in_place).describe(), flush=True)
        except OSError as exc:
            print(f"bag_recover: {bag_dir}: {exc}", file=sys.stderr, flush=True)
            code = EXIT_NOTHING_RECOVERABLE
        except BagRecoveryError as exc:
            print(f"bag_recover: {exc}", file=sys.stderr, flush=True)
            code = EXIT_NOTHING_RECOVERABLE
    return code


if __name__ == "__main__":
    sys.exit(main())
