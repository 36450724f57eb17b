"""A full disk loses nothing and says so, on a real small filesystem (a tmpfs mounted for the test; CI runs
as root; elsewhere the tests skip, naming why): the writer finishes the bag in place on ENOSPC, a run whose
bag cannot fit does not start, and a run that fills its disk stops with exit code 4 and one line, no
traceback anywhere, the bag readable as it stands."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from graph_util import SCENARIO_DIR, assert_readable
from heli_bringup.bag_recover import STATUS_COMPLETE, recover_bag
from heli_bringup.bag_storage import RESERVE_NAME, free_bytes
from heli_bringup.bag_writer import BagWriter, DiskFullError
from heli_common import topics
from heli_common.bags import heli_typestore, read_bag
from heli_common.ros import EXIT_DISK_FULL


def mount_tmpfs(path: Path, size: str) -> None:
    path.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, text=True
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs for the full-disk tests: {proc.stderr.strip() or proc.returncode}")


@pytest.fixture
def small_disk(tmp_path) -> Iterator[Path]:
    """A 1 MiB filesystem."""
    disk = tmp_path / "disk"
    mount_tmpfs(disk, "1m")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=False)


def test_the_writer_finishes_the_bag_in_place_when_the_disk_fills(small_disk):
    typestore = heli_typestore()
    msg = typestore.types["rosgraph_msgs/msg/Clock"](typestore.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0))
    writer = BagWriter(small_disk / "bag", chunk_size=4096, reserve_bytes=128 * 1024)
    writer.open()
    writer.set_custom_data("heli_sil.scenario", "name: full\n")
    conn = writer.add_connection(topics.CLOCK, topics.MSG_TYPES[topics.CLOCK], typestore=typestore)
    assert (small_disk / "bag" / RESERVE_NAME).stat().st_size == 128 * 1024
    written = 0
    with pytest.raises(DiskFullError) as caught:
        for k in range(10_000_000):
            msg.clock.sec, msg.clock.nanosec = k // 1000, (k % 1000) * 1_000_000
            writer.write(conn, 1_000_000 + k, bytes(typestore.serialize_cdr(msg, topics.MSG_TYPES[topics.CLOCK])))
            written += 1
    exc = caught.value
    assert "disk full" in str(exc) and str(small_disk / "bag") in str(exc)
    assert exc.free_bytes >= 64 * 1024 and exc.free_bytes == free_bytes(small_disk)  # the reserve, given back
    assert not (small_disk / "bag" / RESERVE_NAME).exists()
    kept = exc.messages_by_topic[topics.CLOCK]
    assert 0 < kept <= written and written - kept < 4096 // 20  # lost: at most the open chunk
    assert assert_readable(small_disk / "bag") == {topics.CLOCK: kept}  # readable as it stands
    clock = read_bag(small_disk / "bag")[topics.CLOCK]["clock_s"]
    assert [round(float(t) * 1000) for t in clock] == list(range(kept))  # a prefix, in order
    assert recover_bag(small_disk / "bag").status == STATUS_COMPLETE  # nothing left to do


def run_cli(out: Path, *extra: str, duration_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "heli_bringup.run", str(SCENARIO_DIR / "openloop_excitation.yaml")]
        + ["--duration", str(duration_s), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_a_run_whose_bag_cannot_fit_does_not_start(small_disk):
    proc = run_cli(small_disk / "run")
    assert proc.returncode == EXIT_DISK_FULL, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: not enough space for the run:"), proc.stderr
    assert "MiB free" in lines[0] and "--no-space-check" in lines[0]
    assert proc.stdout == "" and not (small_disk / "run").exists()  # nothing started, nothing written


@pytest.mark.graph
@pytest.mark.parametrize("layout", ["separate", "composed"])
def test_a_run_that_fills_its_disk_stops_with_one_line_and_a_readable_bag(tmp_path, layout):
    disk = tmp_path / "disk"
    mount_tmpfs(disk, "2m")
    try:
        proc = run_cli(disk / "run", "--no-space-check", "--layout", layout)
        assert proc.returncode == EXIT_DISK_FULL, proc.stdout + proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: disk full: {disk / 'run'} ("), proc.stderr
        assert "bytes free); the run stopped, last step recorded" in lines[0], lines[0]
        logs = "".join(p.read_text(errors="replace") for p in (disk / "run" / "logs").iterdir())
        assert "Traceback" not in proc.stdout + proc.stderr + logs, proc.stdout + logs
        bag = disk / "run" / "bag"
        counts = assert_readable(bag)
        data = read_bag(bag)
        k = len(data[topics.MEASUREMENT]["step"]) - 1
        assert f"last step recorded {k} of 12000;" in lines[0] and k > 1000
        for topic in (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.COMMAND):
            assert list(data[topic]["step"]) == list(range(counts[topic])), topic
        # Command(k) follows Measurement(k); what the recorder had received of each when the disk filled
        # depends on delivery order (under load commands arrive later), so only the order is asserted.
        assert 0 < counts[topics.COMMAND] <= k + 1 and not (bag / RESERVE_NAME).exists()
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


@pytest.mark.graph
def test_a_disk_too_full_for_the_recorders_reserve_stops_the_start_with_exit_4(small_disk):
    (small_disk / "filler").write_bytes(bytes(free_bytes(small_disk) - 64 * 1024))  # less than the reserve left
    proc = run_cli(small_disk / "run", "--no-space-check", duration_s=5.0)
    assert proc.returncode == EXIT_DISK_FULL, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith("the run stopped before any step was recorded"), proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
