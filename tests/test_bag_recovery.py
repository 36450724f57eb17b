"""Crash-safe bags without a ROS graph: the recorder's writer (heli_bringup.bag_writer) writes the same bag
as the rosbags writer did, and heli_bringup.bag_recover rebuilds a complete bag from any prefix of its MCAP
(what a SIGKILL leaves), losing at most the chunk that was being written."""

from __future__ import annotations

import math
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer

from heli_bringup.bag_recover import (
    STATUS_COMPLETE,
    STATUS_IN_PLACE,
    STATUS_METADATA,
    STATUS_RECOVERED,
    BagRecoveryError,
    bag_is_complete,
    recover_bag,
)
from heli_bringup.bag_recover import main as recover_main
from heli_bringup.bag_storage import DEFAULT_CHUNK_SIZE, PROVISIONAL_KEY, is_provisional
from heli_bringup.bag_writer import BagWriter
from heli_common import topics
from heli_common.bags import heli_typestore, read_bag

TOPICS = (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.CLOCK, topics.COMMAND)
N_STEPS = 1000  # 4000 messages, ~400 KB: ~12 chunks of 32 KiB
T0_NS = 1_760_000_000_000_000_000
SCENARIO = "name: recovery_test\nduration_s: 1.0\nts_s: 0.001\n"
N_RANDOM_CUTS = 40


@pytest.fixture(scope="module")
def typestore():
    return heli_typestore()


def step_messages(typestore, n_steps: int) -> list[tuple[str, int, bytes]]:
    """(topic, log time, CDR bytes) of n_steps steps, in publishing order; every message distinct."""
    t = typestore.types
    out = []
    for k in range(n_steps):
        stamp = t["builtin_interfaces/msg/Time"](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
        header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="")
        s, c = math.sin(0.01 * k), math.cos(0.01 * k)
        msgs = {
            topics.MEASUREMENT: t["heli_msgs/msg/Measurement"](header, k, s, c, 10 * s, 10 * c, 0.1 * s, 0.1 * c),
            topics.PLANT_TRUTH: t["heli_msgs/msg/PlantTruth"](header, k, s, c, c, -s, 0.8 * c, -0.3 * s, 0.0, s, c),
            topics.CLOCK: t["rosgraph_msgs/msg/Clock"](stamp),
            topics.COMMAND: t["heli_msgs/msg/Command"](header, k, 10 * s, 10 * c, s, c, 10 * s, 10 * c, "scripted"),
        }
        for topic, msg in msgs.items():
            out.append((topic, T0_NS + len(out) * 1000, bytes(typestore.serialize_cdr(msg, topics.MSG_TYPES[topic]))))
    return out


def write_bag(writer, typestore, messages) -> Path:
    writer.open()
    writer.set_custom_data("heli_sil.scenario", SCENARIO)
    conns = {t: writer.add_connection(t, topics.MSG_TYPES[t], typestore=typestore) for t in TOPICS}
    for topic, log_time, data in messages:
        writer.write(conns[topic], log_time, data)
    writer.close()
    return Path(writer.path)


def bag_messages(bag: Path, deserialize: bool = True) -> list[tuple[str, int, bytes]]:
    """Every message as rosbags reads it (definitions from the bag itself), deserialized to check."""
    with AnyReader([bag]) as reader:
        out = []
        for conn, log_time, raw in reader.messages():
            if deserialize:
                reader.deserialize(raw, conn.msgtype)
            out.append((conn.topic, log_time, bytes(raw)))
    return out


def metadata(bag: Path) -> dict:
    text = (bag / "metadata.yaml").read_text()
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))["rosbag2_bagfile_information"]


def metadata_counts(bag: Path) -> dict[str, int]:
    return {t["topic_metadata"]["name"]: t["message_count"] for t in metadata(bag)["topics_with_message_count"]}


def chunk_layout(mcap_path: Path) -> list[tuple[int, int, int]]:
    """(start offset, end offset, message count) of every chunk record of a complete MCAP."""
    out = []
    with open(mcap_path, "rb") as f:
        start = 0
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                n = sum(1 for r in breakup_chunk(rec) if type(r).__name__ == "Message")
                out.append((start, f.tell(), n))
            start = f.tell()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory, typestore):
    """A complete bag written by the new writer, its provisional metadata.yaml, messages and chunk layout."""
    root = tmp_path_factory.mktemp("reference")
    messages = step_messages(typestore, N_STEPS)
    writer = BagWriter(root / "bag")
    writer.open()
    writer.set_custom_data("heli_sil.scenario", SCENARIO)
    conns = {t: writer.add_connection(t, topics.MSG_TYPES[t], typestore=typestore) for t in TOPICS}
    provisional = (root / "bag" / "metadata.yaml").read_text()
    for topic, log_time, data in messages:
        writer.write(conns[topic], log_time, data)
    writer.close()
    bag = root / "bag"
    layout = chunk_layout(bag / "bag.mcap")
    assert len(layout) >= 8, layout
    assert sum(n for _, _, n in layout) == len(messages)
    return {
        "bag": bag,
        "messages": messages,
        "provisional": provisional,
        "layout": layout,
        "size": (bag / "bag.mcap").stat().st_size,
    }


def killed_copy(reference, dst: Path, cut: int) -> Path:
    """The directory a recorder killed after ``cut`` bytes of MCAP leaves: provisional metadata + prefix."""
    dst.mkdir(parents=True)
    (dst / "metadata.yaml").write_text(reference["provisional"])
    with open(reference["bag"] / "bag.mcap", "rb") as src, open(dst / f"{dst.name}.mcap", "wb") as out:
        out.write(src.read(cut))
    return dst


def expected_prefix(reference, cut: int) -> int:
    """Messages in the chunks that lie wholly before ``cut``: what recovery must give back."""
    return sum(n for _, end, n in reference["layout"] if end <= cut)


def cut_offsets(reference) -> list[int]:
    size, layout = reference["size"], reference["layout"]
    first_start, first_end, _ = layout[0]
    special = {0, 1, 4, 8, 9, 20, first_start, first_start + 1, first_end - 1, first_end, size - 1, size - 30}
    for start, end, _ in layout:
        special |= {end - 1, end, end + 1, end + 20, start + 10}
    rng = random.Random(20240607)
    return sorted(special | {rng.randrange(0, size) for _ in range(N_RANDOM_CUTS)})


# ------------------------------------------------------------------------------------------ complete bags
def test_complete_bag_reads_as_the_rosbags_writer_bag(tmp_path, typestore):
    messages = step_messages(typestore, 500)
    old = write_bag(Writer(tmp_path / "old" / "bag", version=9, storage_plugin=StoragePlugin.MCAP), typestore, messages)
    new = write_bag(BagWriter(tmp_path / "new" / "bag"), typestore, messages)

    # the same metadata, except the distribution: rosbag2 on Jazzy says jazzy, the rosbags writer rosbags
    rosbags_text = (old / "metadata.yaml").read_text()
    assert "  ros_distro: rosbags\n" in rosbags_text
    assert (
        rosbags_text.replace("  ros_distro: rosbags\n", "  ros_distro: jazzy\n") == (new / "metadata.yaml").read_text()
    )
    assert sorted(p.name for p in new.iterdir()) == ["bag.mcap", "metadata.yaml"]
    meta = metadata(new)
    assert meta["ros_distro"] == "jazzy"
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["relative_file_paths"] == ["bag.mcap"]
    assert meta["custom_data"] == {"heli_sil.scenario": SCENARIO}
    assert metadata_counts(new) == dict.fromkeys(TOPICS, 500)

    def connections(bag):
        with AnyReader([bag]) as reader:
            return [
                (c.topic, c.msgtype, c.msgdef.format, c.msgdef.data, c.digest, c.msgcount) for c in reader.connections
            ]

    assert connections(new) == connections(old)
    msgdef = connections(new)[0][3]
    assert "MSG: std_msgs/Header" in msgdef and "MSG: builtin_interfaces/Time" in msgdef  # dependencies embedded
    assert bag_messages(new) == bag_messages(old) == messages
    a, b = read_bag(old), read_bag(new)
    assert list(a) == list(b) == list(TOPICS)
    for topic in a:
        assert a[topic].keys() == b[topic].keys()
        for name in a[topic]:
            assert np.array_equal(a[topic][name], b[topic][name]), (topic, name)
    assert list(b[topics.MEASUREMENT]["step"]) == list(range(500))
    assert bag_is_complete(new)


def test_recovery_of_a_complete_bag_does_nothing(reference, tmp_path):
    bag = tmp_path / "bag"
    shutil.copytree(reference["bag"], bag)
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    result = recover_bag(bag)
    assert result.status == STATUS_COMPLETE and not result.changed
    assert result.messages_by_topic == dict.fromkeys(TOPICS, N_STEPS)
    assert result.describe().startswith("bag is complete, nothing to do")
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


def test_provisional_metadata_marks_an_unfinished_bag(reference, tmp_path):
    info = yaml.safe_load(reference["provisional"])["rosbag2_bagfile_information"]
    assert is_provisional(info) and info["message_count"] == 0
    assert [t["topic_metadata"]["name"] for t in info["topics_with_message_count"]] == list(TOPICS)
    assert info["custom_data"]["heli_sil.scenario"] == SCENARIO
    bag = killed_copy(reference, tmp_path / "bag", reference["size"] // 2)
    with pytest.raises(ReaderError):  # not silently an empty bag
        with Reader(bag):
            pass
    assert not bag_is_complete(bag)


# ------------------------------------------------------------------------------------------ truncation
@pytest.mark.slow  # ~100 recoveries: ~10 s of CPU, minutes on a loaded machine
def test_recovery_at_every_kind_of_cut(reference, tmp_path):
    messages, size = reference["messages"], reference["size"]
    max_chunk_messages = max(n for _, _, n in reference["layout"])
    checked_recovered = 0
    for i, cut in enumerate(cut_offsets(reference)):
        bag = killed_copy(reference, tmp_path / f"cut{cut}" / "bag", cut)
        n_expected = expected_prefix(reference, cut)
        if n_expected == 0:
            with pytest.raises(BagRecoveryError, match="nothing recoverable"):
                recover_bag(bag)
            assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"], cut  # left as it was
            continue
        result = recover_bag(bag)
        complete = cut == size
        # A complete MCAP under the provisional metadata only needs its metadata.yaml.
        assert result.status == (STATUS_METADATA if complete else STATUS_RECOVERED), cut
        got = bag_messages(bag, deserialize=i % 10 == 0)
        assert got == messages[:n_expected], cut  # in order, unchanged, nothing invented
        written_before_cut = sum(n for start, _, n in reference["layout"] if start < cut)
        assert written_before_cut - n_expected <= max_chunk_messages  # lost: at most the chunk being cut
        per_topic = {t: sum(1 for m in got if m[0] == t) for t in TOPICS}
        assert metadata_counts(bag) == per_topic == result.messages_by_topic, cut
        meta = metadata(bag)
        assert meta["message_count"] == n_expected and not is_provisional(meta)
        assert meta["custom_data"] == {"heli_sil.scenario": SCENARIO}
        assert meta["starting_time"]["nanoseconds_since_epoch"] == messages[0][1]
        assert meta["duration"]["nanoseconds"] == messages[n_expected - 1][1] - messages[0][1]
        if not complete:
            last_chunk_end = max(end for _, end, _ in reference["layout"] if end <= cut)
            assert 0 < result.bytes_dropped <= cut - last_chunk_end or cut == last_chunk_end, cut
            assert (bag / "bag.mcap.truncated").stat().st_size == cut  # the original, kept
            assert not (bag / "bag.mcap.recovering").exists()
        if i % 10 == 0:
            steps = read_bag(bag)
            for topic in (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.COMMAND):
                if topic in steps:
                    assert list(steps[topic]["step"]) == list(range(len(steps[topic]["step"]))), (cut, topic)
        again = recover_bag(bag)  # idempotent
        assert again.status == STATUS_COMPLETE and again.messages_by_topic == result.messages_by_topic
        checked_recovered += 1
    assert checked_recovered >= 60


def test_recovered_bag_decodes_with_mcap_ros2_too(reference, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    layout = reference["layout"]
    bag = killed_copy(reference, tmp_path / "bag", layout[5][1] + 7)
    result = recover_bag(bag)
    assert result.messages == sum(n for _, _, n in layout[:6])
    assert result.chunks_recovered == 6 and result.bytes_dropped == 7
    with open(bag / "bag.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        steps = [msg.step for _, _, _, msg in reader.iter_decoded_messages(topics=[topics.MEASUREMENT])]
    assert steps == list(range(len(steps)))


def test_recovery_without_metadata_yaml_rebuilds_it_from_the_mcap(reference, tmp_path, typestore):
    cut = reference["layout"][3][1]
    bag = killed_copy(reference, tmp_path / "bag", cut)
    (bag / "metadata.yaml").unlink()
    result = recover_bag(bag)
    assert result.status == STATUS_RECOVERED and result.messages == expected_prefix(reference, cut)
    meta = metadata(bag)
    hashes = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
        for t in meta["topics_with_message_count"]
    }
    assert hashes == {t: typestore.hash_rihs01(topics.MSG_TYPES[t]) for t in TOPICS}
    assert bag_messages(bag) == reference["messages"][: result.messages]


def test_recovery_interrupted_between_its_renames_resumes(reference, tmp_path):
    cut = reference["layout"][4][1] + 100
    bag = killed_copy(reference, tmp_path / "bag", cut)
    os.replace(bag / "bag.mcap", bag / "bag.mcap.truncated")  # as if killed after the first rename
    (bag / "bag.mcap.recovering").write_bytes(b"\x89MCAP0\r\n partial")
    result = recover_bag(bag)
    assert result.status == STATUS_RECOVERED and result.messages == expected_prefix(reference, cut)
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "bag.mcap.truncated", "metadata.yaml"]
    assert bag_messages(bag) == reference["messages"][: result.messages]


def test_complete_mcap_with_provisional_metadata_gets_its_metadata(reference, tmp_path):
    bag = tmp_path / "bag"
    shutil.copytree(reference["bag"], bag)
    final = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(reference["provisional"])  # killed between MCAP footer and metadata.yaml
    result = recover_bag(bag)
    assert result.status == STATUS_METADATA and result.messages == len(reference["messages"])
    assert (bag / "metadata.yaml").read_text() == final
    assert not (bag / "bag.mcap.truncated").exists()


# ------------------------------------------------------------------------------------------ the live writer
def test_a_snapshot_of_a_live_writer_loses_only_the_open_chunk(tmp_path, typestore):
    """Copy the bag directory while the writer is writing (what SIGKILL leaves at that moment): recovery gives
    back exactly the messages written minus those in the open chunk, which stays below the chunk size."""
    messages = step_messages(typestore, 800)
    writer = BagWriter(tmp_path / "live" / "bag", flush_period_s=3600.0)
    writer.open()
    writer.set_custom_data("heli_sil.scenario", SCENARIO)
    conns = {t: writer.add_connection(t, topics.MSG_TYPES[t], typestore=typestore) for t in TOPICS}
    rng = random.Random(7)
    snapshots = sorted(rng.sample(range(300, len(messages)), 12))
    for i, (topic, log_time, data) in enumerate(messages, start=1):
        writer.write(conns[topic], log_time, data)
        if snapshots and i == snapshots[0]:
            snapshots.pop(0)
            copy = tmp_path / f"snap{i}" / "bag"
            shutil.copytree(writer.path, copy)
            pending = writer.pending_messages
            assert 0 <= pending and sum(len(m[2]) + 31 for m in messages[i - pending : i]) <= DEFAULT_CHUNK_SIZE
            assert is_provisional(metadata(copy))
            result = recover_bag(copy)
            assert result.messages == i - pending
            assert bag_messages(copy) == messages[: i - pending]
    writer.close()
    assert not is_provisional(metadata(writer.path)) and PROVISIONAL_KEY not in (metadata(writer.path)["custom_data"])


class ManualClock:
    """The writer's monotonic clock, moved by the test: the time bound without real waits, so neither a
    loaded machine (slow writes) nor a fast one changes what is due."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now


def test_time_bound_flushes_a_chunk_that_is_not_full(tmp_path, typestore, monkeypatch):
    from heli_bringup import bag_storage

    clock = ManualClock()
    monkeypatch.setattr(bag_storage, "time", clock)
    period_s = 0.05
    messages = step_messages(typestore, 3)
    writer = BagWriter(tmp_path / "bag", flush_period_s=period_s)
    writer.open()
    conns = {t: writer.add_connection(t, topics.MSG_TYPES[t], typestore=typestore) for t in TOPICS}
    mcap = writer.path / "bag.mcap"
    size0 = mcap.stat().st_size
    for topic, log_time, data in messages[:4]:
        writer.write(conns[topic], log_time, data)
    assert writer.pending_messages == 4 and mcap.stat().st_size == size0
    clock.now += 0.9 * period_s
    assert not writer.flush_if_due()  # younger than the period
    clock.now += 0.2 * period_s
    assert writer.flush_if_due()  # what the recorder's wall timer calls
    assert writer.pending_messages == 0 and mcap.stat().st_size > size0
    topic, log_time, data = messages[4]
    writer.write(conns[topic], log_time, data)
    clock.now += 1.1 * period_s
    topic, log_time, data = messages[5]
    writer.write(conns[topic], log_time, data)  # a write after the period flushes by itself
    assert writer.pending_messages == 0
    copy = tmp_path / "copy"
    shutil.copytree(writer.path, copy)
    assert recover_bag(copy).messages == 6
    writer.close()


# ------------------------------------------------------------------------------------------ the command
def test_command_line(reference, tmp_path, capsys):
    cut = reference["layout"][2][1] + 50
    bag = killed_copy(reference, tmp_path / "bag", cut)
    assert recover_main([str(bag)]) == 0
    out = capsys.readouterr().out.strip()
    n = expected_prefix(reference, cut)
    assert out.startswith(f"recovered {n} messages (per topic {topics.MEASUREMENT}=") and f"from {bag}" in out
    assert recover_main([str(bag)]) == 0
    assert capsys.readouterr().out.startswith("bag is complete, nothing to do")

    empty = killed_copy(reference, tmp_path / "empty" / "bag", reference["layout"][0][1] - 1)
    proc = subprocess.run(
        [sys.executable, "-m", "heli_bringup.bag_recover", str(empty)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 1 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "nothing recoverable" in proc.stderr


def test_recovery_in_place_needs_no_copy(reference, tmp_path):
    """What a full disk needs: the MCAP cut after its last valid record and finished where it lies (a footer,
    no summary), nothing copied; readers scan it; a second recovery finds it complete."""
    messages, layout = reference["messages"], reference["layout"]
    cuts = [layout[1][1], layout[3][1] + 1, layout[5][0] + 10, reference["size"] - 30]
    for cut in cuts:
        bag = killed_copy(reference, tmp_path / f"inplace{cut}" / "bag", cut)
        n_expected = expected_prefix(reference, cut)
        result = recover_bag(bag, in_place=True)
        assert result.status == STATUS_IN_PLACE, cut
        assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"], cut  # no copy kept
        assert (bag / "bag.mcap").stat().st_size <= cut + 16 * 1024  # grew by its footer and metadata record
        assert bag_messages(bag, deserialize=True) == messages[:n_expected], cut
        assert metadata_counts(bag) == result.messages_by_topic and not is_provisional(metadata(bag))
        assert result.messages == n_expected and "finished in place" in result.describe()
        again = recover_bag(bag)
        assert again.status == STATUS_COMPLETE and again.messages_by_topic == result.messages_by_topic
