"""Dask distributed and the local pool: the same sweep on a real LocalCluster with 2 workers gives the batched
backend's table (every metric bitwise: the tasks are planned the same way), streamed into the same resumable
directory; a worker killed mid-sweep changes nothing; a lost scheduler or a pool whose workers keep dying is
an infrastructure failure — the sweep stops with one line and its own exit code, the interrupted runs keep no
row, and re-running the command completes the table. Every kill lands after an observed event (a row
written), not after a sleep."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from heli_sweep.failures import EXIT_INFRASTRUCTURE
from heli_sweep.runner import SweepOptions, run_sweep
from heli_sweep.table import ResultsTable

ROOT = Path(__file__).resolve().parents[1]
BASE = str(ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml")
VOLATILE = {"wall_s", "finished_at", "host", "artifact", "batch_size"}


def write_sweep(tmp_path: Path, name: str = "dask", repeats: int = 2, duration_s: float = 1.0) -> Path:
    doc = {
        "name": name,
        "base": BASE,
        "set": {"duration_s": duration_s},
        "grid": {
            "plant.disturbance_case": [2, 3],
            "method": {
                "cnn": {"estimator": "cnn"},
                "integral_reconstructor": {"controller.name": "integral_reconstructor", "estimator": None},
            },
            "friction_scale": [0.7, 1.3],
        },
        "repeats": repeats,
        "seed": 1,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def assert_same_tables(a_dir: Path, b_dir: Path) -> None:
    a = {r["run_id"]: r for r in ResultsTable(a_dir).rows()}
    b = {r["run_id"]: r for r in ResultsTable(b_dir).rows()}
    assert set(a) == set(b)
    for key, row in a.items():
        for name, value in row.items():
            if name in VOLATILE:
                continue
            other = b[key][name]
            if isinstance(value, float) and math.isnan(value):
                assert isinstance(other, float) and math.isnan(other), name
            else:
                assert other == value, (name, value, other)


def opts(out: Path, **kw) -> SweepOptions:
    return SweepOptions(out=out, jobs=2, progress=False, report=False, **kw)


@pytest.fixture
def cluster():
    from dask.distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    yield c
    c.close()


@pytest.mark.slow
def test_local_cluster_equals_the_batched_backend(tmp_path):
    path = write_sweep(tmp_path)
    local = run_sweep(path, opts(tmp_path / "local"))
    dask = run_sweep(path, opts(tmp_path / "dask", scheduler="local"))
    assert local.ran == dask.ran == 16 and dask.failed == 0
    assert_same_tables(tmp_path / "local", tmp_path / "dask")
    again = run_sweep(path, opts(tmp_path / "dask", scheduler="local"))
    assert (again.ran, again.skipped) == (0, 16)


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_changes_nothing(tmp_path, cluster):
    """SIGKILL of one worker process once the first row is written: its task is rescheduled, every row is
    ok and the table equals a local run's."""
    from dask.distributed import Client

    path = write_sweep(tmp_path, name="lost", duration_s=0.5)
    with Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
    killed: list[int] = []

    def kill_one(rows):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    out = run_sweep(path, opts(tmp_path / "dask", scheduler=cluster.scheduler_address, batch_size=1), on_rows=kill_one)
    assert killed and out.stopped is None
    rows = ResultsTable(tmp_path / "dask").rows()
    assert (out.ran, out.failed, len(rows)) == (16, 0, 16) and all(r["status"] == "ok" for r in rows)
    run_sweep(path, opts(tmp_path / "local", batch_size=1))
    assert_same_tables(tmp_path / "local", tmp_path / "dask")


def _cli(path: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "heli_sweep", "run", str(path), "--out", str(out), "--batch-size", "1"] + [
        "--no-progress",
        "--no-report",
        *extra,
    ]


@pytest.mark.slow
def test_a_lost_scheduler_stops_the_sweep_and_a_rerun_completes_it(tmp_path):
    from dask.distributed import LocalCluster

    path = write_sweep(tmp_path, name="sched", repeats=3, duration_s=0.5)  # 24 tasks of one run
    out = tmp_path / "dask"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    first = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        cmd = _cli(path, out, "--scheduler", first.scheduler_address)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        deadline = time.monotonic() + 240
        while not list((out / "results").glob("part-*.parquet")):  # the first row is written: close now
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no row within 240 s"
            time.sleep(0.02)
    finally:
        first.close()
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == EXIT_INFRASTRUCTURE, stdout + stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert lines[0].startswith("sweep stopped: the connection to the Dask scheduler") and "resume with: " in lines[0]
    rows = ResultsTable(out).rows()
    assert 1 <= len(rows) < 24 and all(r["status"] == "ok" for r in rows)  # no row for an interrupted run
    assert f"{24 - len(rows)} of 24 run(s) pending" in lines[0]

    second = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        done = subprocess.run(
            _cli(path, out, "--scheduler", second.scheduler_address), capture_output=True, text=True, env=env
        )
    finally:
        second.close()
    assert done.returncode == 0, done.stderr
    assert f"{len(rows)} already finished" in done.stdout
    run_sweep(path, opts(tmp_path / "local", batch_size=1))
    assert_same_tables(tmp_path / "local", out)


def test_a_local_pool_worker_killed_once_is_retried(tmp_path, monkeypatch):
    """A worker process of the local pool SIGKILLed (as by the OOM killer) in its first task: the pool is
    rebuilt, the tasks it held run again, every row is ok."""
    from heli_sweep.executors import FAULT_KILL_WORKER_ONCE_ENV

    path = write_sweep(tmp_path, name="pool", repeats=1, duration_s=0.5)
    marker = tmp_path / "killed-once"
    monkeypatch.setenv(FAULT_KILL_WORKER_ONCE_ENV, str(marker))
    out = run_sweep(path, opts(tmp_path / "pool", batch_size=1))
    assert marker.exists() and out.stopped is None
    rows = ResultsTable(tmp_path / "pool").rows()
    assert (out.ran, out.failed, len(rows)) == (8, 0, 8) and all(r["status"] == "ok" for r in rows)


def test_a_local_pool_whose_workers_keep_dying_stops_the_sweep(tmp_path, monkeypatch, capsys):
    """Every task kills its worker process: after LOCAL_ALLOWED_FAILURES rebuilt pools the sweep stops with
    one line and exit 75, no run has a row, and the same command (the fault gone) completes the sweep."""
    from heli_sweep.cli import main as cli_main
    from heli_sweep.executors import FAULT_KILL_WORKER_ENV, LOCAL_ALLOWED_FAILURES

    path = write_sweep(tmp_path, name="oom", repeats=1, duration_s=0.5)
    out = tmp_path / "oom"
    argv = ["run", str(path), "--out", str(out), "--jobs", "1", "--no-progress", "--no-report"]
    monkeypatch.setenv(FAULT_KILL_WORKER_ENV, "always")
    assert cli_main(argv) == EXIT_INFRASTRUCTURE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == LOCAL_ALLOWED_FAILURES + 1 and "Traceback" not in "\n".join(err)
    assert all("its tasks run again" in line for line in err[:-1])
    lost = LOCAL_ALLOWED_FAILURES + 1
    assert err[-1].startswith(f"sweep stopped: a worker process of the local pool was lost {lost} times (killed by")
    assert "8 of 8 run(s) pending" in err[-1] and f"resume with: heli-sil sweep run {path}" in err[-1]
    assert ResultsTable(out).rows() == []
    monkeypatch.delenv(FAULT_KILL_WORKER_ENV)
    assert cli_main(argv) == 0
    assert len(ResultsTable(out).rows()) == 8


@pytest.mark.slow
def test_a_task_whose_workers_keep_dying_stops_the_sweep(tmp_path, monkeypatch):
    """Every task kills its Dask worker: once a task has killed more than allowed-failures workers
    (KilledWorker) the sweep stops as an infrastructure failure, with no row for any run."""
    from heli_sweep.executors import FAULT_KILL_WORKER_ENV

    monkeypatch.setenv(FAULT_KILL_WORKER_ENV, "always")  # before the LocalCluster's workers start
    path = write_sweep(tmp_path, name="killed", repeats=1, duration_s=0.5)
    out = run_sweep(path, opts(tmp_path / "killed", scheduler="local"))
    assert out.stopped is not None and out.exit_code == EXIT_INFRASTRUCTURE
    assert "died more than 3 times (allowed-failures)" in out.stopped.what
    assert (out.ran, out.pending) == (0, 8) and ResultsTable(tmp_path / "killed").rows() == []


def test_batches_are_split_across_workers_only_while_they_stay_large():
    from heli_sweep.planning import MIN_BATCH, batch_count

    assert batch_count(56, 250, 2) == 1  # fewer than 2 x 32 runs: one batch, the engine's per-step cost shared
    assert batch_count(2 * MIN_BATCH, 250, 2) == 2
    assert batch_count(100, 250, 100) == 3  # a big cluster does not cut 100 runs into 100 batches of one
    assert batch_count(1400, 250, 2) == 6  # never more than batch_size runs in one batch
    assert batch_count(10, 1, 4) == 10 and batch_count(10, 4, 4) == 3  # --batch-size still caps
    assert batch_count(0, 250, 4) == 0
