"""A sweep on a full disk (issue: "a full disk loses nothing and says so"): on a small tmpfs whose free space
runs out in the middle of the sweep, the sweep stops with one line and exit 74, the results table written so
far is intact (every row readable, no half-written file left behind), and the same command, once space is
freed, completes the table — equal to a sweep that never ran out of space.

Needs a tmpfs mount (CI runs as root); where mounting is refused the test is skipped and says why."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from heli_sweep.cli import main as cli_main
from heli_sweep.directory import PLAN_FILE, SWEEP_FILE
from heli_sweep.failures import EXIT_NO_SPACE
from heli_sweep.table import ResultsTable

ROOT = Path(__file__).resolve().parents[1]
BASE = str(ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml")
PAGE = 4096
DISK_BYTES = 4 * 2**20
VOLATILE = {"wall_s", "finished_at", "host", "artifact"}


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: cannot make a small filesystem")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={DISK_BYTES}", "tmpfs", str(mount)], capture_output=True, text=True
    )
    if done.returncode != 0:
        pytest.skip(f"mounting a tmpfs is refused here ({done.stderr.strip() or done.returncode}); CI runs as root")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _pages(directory: Path) -> int:
    return sum(-(-f.stat().st_size // PAGE) * PAGE for f in directory.rglob("*") if f.is_file())


@pytest.mark.slow
def test_a_sweep_on_a_full_disk_stops_with_one_line_and_resumes(tmp_path, small_disk, capsys):
    doc = {
        "name": "disk",
        "base": BASE,
        "set": {"duration_s": 2.0},
        "grid": {"plant.disturbance_case": [2, 3]},
        "repeats": 6,
        "seed": 4,
        "keep": {"trajectories": "all"},
    }
    path = tmp_path / "disk.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    common = ["--jobs", "1", "--batch-size", "1", "--no-progress", "--no-report"]
    reference = tmp_path / "reference"
    assert cli_main(["run", str(path), "--out", str(reference), *common]) == 0
    capsys.readouterr()
    plan = sum(-(-(reference / name).stat().st_size // PAGE) * PAGE for name in (SWEEP_FILE, PLAN_FILE))
    per_run = _pages(reference / "trajectories") // 12 + 2 * PAGE  # its trajectory and its part of the table
    free = plan + 4 * per_run + per_run // 2  # room for the plan and four or five runs of twelve
    filler = small_disk / "filler"
    with open(filler, "wb") as fh:
        fh.write(b"\0" * (shutil.disk_usage(small_disk).free - free))

    out = small_disk / "sweep"
    argv = ["run", str(path), "--out", str(out), *common]
    assert cli_main(argv) == EXIT_NO_SPACE
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("sweep stopped: no space left on the device of "), err
    assert "pending" in err[0] and f"resume with: heli-sil sweep run {path} --out {out}" in err[0]
    rows = ResultsTable(out).rows()  # every part readable
    assert 1 <= len(rows) < 12 and all(r["status"] == "ok" for r in rows)
    assert f"{12 - len(rows)} of 12 run(s) pending" in err[0]
    assert not list(out.rglob("*.tmp"))  # nothing half-written left behind

    filler.unlink()
    assert cli_main(argv) == 0
    assert f"{len(rows)} already finished" in capsys.readouterr().out
    a = {r["run_id"]: r for r in ResultsTable(reference).rows()}
    b = {r["run_id"]: r for r in ResultsTable(out).rows()}
    assert set(a) == set(b) and len(b) == 12
    for key, row in a.items():
        for name, value in row.items():
            if name in VOLATILE:
                continue
            other = b[key][name]
            assert (isinstance(value, float) and math.isnan(value) and math.isnan(other)) or other == value, name
