"""Running sweeps (heli_sweep.runner, heli_sweep.table, the CLI): a directory with the resolved file, the plan,
one row per run (Parquet and CSV) and the report; re-running skips finished runs, and a sweep killed in the
middle resumes with every run in the table exactly once; a failure is a row."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from heli_sweep import executors, tasks
from heli_sweep.cli import main as cli_main
from heli_sweep.directory import PLAN_FILE, SWEEP_FILE, read_plan
from heli_sweep.runner import SweepOptions, run_sweep
from heli_sweep.spec import SweepError
from heli_sweep.table import ResultsTable

ROOT = Path(__file__).resolve().parents[1]
BASE = str(ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml")


def write_sweep(tmp_path: Path, **extra) -> Path:
    doc = {
        "name": "small",
        "base": BASE,
        "set": {"duration_s": 0.5},
        "grid": {
            "plant.disturbance_case": [2, 3],
            "method": {
                "truth": {"estimator": "truth"},
                "integral_reconstructor": {"controller.name": "integral_reconstructor", "estimator": None},
            },
        },
        "repeats": 2,
        "seed": 3,
    } | extra
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def opts(out: Path, **kw) -> SweepOptions:
    return SweepOptions(out=out, jobs=1, progress=False, **kw)


def test_a_sweep_directory_and_resume(tmp_path):
    path = write_sweep(tmp_path, keep={"trajectories": 1})
    out = tmp_path / "out"
    first = run_sweep(path, opts(out))
    assert (first.planned, first.ran, first.skipped, first.failed) == (8, 8, 0, 0)
    for name in (
        SWEEP_FILE,
        PLAN_FILE,
        "results.parquet",
        "results.csv",
        "report/report.md",
        "report/summary.json",
        "report/boxplots.png",
    ):
        assert (out / name).is_file(), name
    rows = ResultsTable(out).rows()
    assert sorted(r["run_id"] for r in rows) == sorted(p["run_id"] for p in read_plan(out))
    assert all(r["status"] == "ok" and r["backend"] == "batched" for r in rows)
    kept = [r for r in rows if r["artifact"]]
    assert len(kept) == 1 and pq.read_table(kept[0]["artifact"]).num_rows == 50
    assert (out / "results.csv").read_text(encoding="utf-8").count("\n") == 9
    second = run_sweep(path, opts(out))
    assert (second.ran, second.skipped) == (0, 8)
    resolved = yaml.safe_load((out / SWEEP_FILE).read_text(encoding="utf-8"))
    assert resolved["_resolved"]["backend"] == "batched" and len(resolved["seeds"]) == 2
    with pytest.raises(SweepError, match="holds a 'batched' sweep"):
        run_sweep(path, opts(out, backend="inprocess"))


def test_inprocess_backend_gives_the_batched_numbers(tmp_path):
    path = write_sweep(tmp_path, set={"duration_s": 1.5})
    run_sweep(path, opts(tmp_path / "b", report=False))
    run_sweep(path, opts(tmp_path / "i", backend="inprocess", report=False))
    b = {r["run_id"]: r for r in ResultsTable(tmp_path / "b").rows()}
    i = {r["run_id"]: r for r in ResultsTable(tmp_path / "i").rows()}
    assert set(b) == set(i)
    for key, row in b.items():
        for m in ("iae_theta_whole", "mse_psi_whole", "vel_rmse_theta", "u_psi_maxabs"):
            assert i[key][m] == pytest.approx(row[m], rel=1e-9, abs=1e-15, nan_ok=True)


def test_a_failed_run_is_a_row_and_can_be_retried(tmp_path, monkeypatch):
    path = write_sweep(tmp_path)
    out = tmp_path / "out"
    real = tasks.run_batch_task

    def flaky(payload):
        results = real(payload)
        results[0] = results[0] | {"status": "failed", "error": "RuntimeError: injected", "metrics": {}}
        return results

    monkeypatch.setattr(executors, "TASKS", executors.TASKS | {"batch": flaky})
    monkeypatch.setattr(
        "heli_sweep.executors.LocalExecutor.submit", lambda self, task: _immediate(executors.run_task, task.payload)
    )
    outcome = run_sweep(path, opts(out, report=False))
    assert outcome.failed >= 1
    failed = [r for r in ResultsTable(out).rows() if r["status"] == "failed"]
    assert failed and failed[0]["error"] == "RuntimeError: injected"
    monkeypatch.setattr(executors, "TASKS", executors.TASKS | {"batch": real})
    assert run_sweep(path, opts(out, report=False)).ran == 0  # failed rows are finished runs
    again = run_sweep(path, opts(out, report=False, retry_failed=True))
    assert again.ran == len(failed)
    rows = ResultsTable(out).rows()
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)


def _immediate(fn, payload):
    from concurrent.futures import Future

    fut = Future()
    fut.set_result(fn(payload))
    return fut


def _sweep_cmd(path, out):
    """The sweep command line, one run per batch, so that a kill lands between finished rows."""
    return [
        sys.executable,
        "-m",
        "heli_sweep",
        "run",
        str(path),
        "--out",
        str(out),
        "--jobs",
        "1",
        "--batch-size",
        "1",
        "--no-progress",
        "--no-report",
    ]


def _env():
    return dict(os.environ, PYTHONUNBUFFERED="1")


N_KILL_RUNS = 24  # 4 grid points × 6 repeats: after the first row, 23 runs are still to come


def _wait_for_first_row(proc: subprocess.Popen, out: Path) -> None:
    """Block until the running sweep has written its first result row (a part file), whatever a run takes on
    this machine; the sweep must still be running then (it has 23 runs to go)."""
    parts = out / "results"
    deadline = time.monotonic() + 120  # a bound for a sweep that never writes a row, not a speed assumption
    while not list(parts.glob("part-*.parquet")):
        assert proc.poll() is None, "the sweep ended before it wrote a row"
        assert time.monotonic() < deadline, "no result row within 120 s"
        time.sleep(0.01)


@pytest.mark.slow  # two sweeps of 24 runs in subprocesses: tens of seconds, minutes when loaded
@pytest.mark.timeout(600)  # above its own bounds: 120 s to the first row, 300 s for the resumed sweep
def test_killed_mid_sweep_then_resumed_has_every_run_once(tmp_path):
    path = write_sweep(tmp_path, repeats=6, set={"duration_s": 5.0})
    out = tmp_path / "out"
    cmd = _sweep_cmd(path, out)
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env(), start_new_session=True
    )
    _wait_for_first_row(proc, out)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL  # the kill landed while the sweep ran, not after it ended
    before = {r["run_id"]: r["finished_at"] for r in ResultsTable(out).rows()}
    assert 1 <= len(before) < N_KILL_RUNS
    done = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{len(before)} already finished" in done.stdout
    table = pq.read_table(out / "results.parquet").to_pylist()
    ids = [r["run_id"] for r in table]
    assert len(ids) == len(set(ids)) == N_KILL_RUNS
    assert sorted(ids) == sorted(p["run_id"] for p in read_plan(out))
    for r in table:  # the runs finished before the kill were not run again
        if r["run_id"] in before:
            assert r["finished_at"] == before[r["run_id"]]
    assert not list((out / "results").glob("part-*.parquet"))  # compacted


@pytest.mark.slow  # two sweeps of 24 runs in subprocesses: tens of seconds, minutes when loaded
@pytest.mark.timeout(600)  # above its own bounds: 120 s to the first row, 300 s for the resumed sweep
def test_ctrl_c_stops_and_resumes(tmp_path):
    path = write_sweep(tmp_path, repeats=6, set={"duration_s": 5.0})
    out = tmp_path / "out"
    cmd = _sweep_cmd(path, out)
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), start_new_session=True
    )
    _wait_for_first_row(proc, out)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, stdout  # interrupted mid-sweep (a finished sweep exits 0)
    assert "re-run the same command to resume" in stdout
    interrupted = {r["run_id"] for r in ResultsTable(out).rows()}
    assert 1 <= len(interrupted) < N_KILL_RUNS
    assert subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300).returncode == 0
    ids = [r["run_id"] for r in pq.read_table(out / "results.parquet").to_pylist()]
    assert len(ids) == len(set(ids)) == N_KILL_RUNS and interrupted <= set(ids)


def test_cli_bad_file_and_dry_run(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        yaml.safe_dump({"name": "x", "base": BASE, "grid": {"plant.disturbance_case": [9]}}), encoding="utf-8"
    )
    assert cli_main(["run", str(bad), "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: sweep ") and "plant.disturbance_case" in err and err.count("\n") == 1
    assert cli_main(["run", str(write_sweep(tmp_path)), "--dry-run"]) == 0
    assert "8 runs" in capsys.readouterr().out
    assert cli_main(["report", str(tmp_path / "nothing")]) == 3


def test_the_sweep_package_loads_no_rclpy():
    code = (
        "import sys, heli_sweep.cli, heli_sweep.runner, heli_sweep.report, heli_sweep.executors, heli_sim.batched; "
        "bad = [m for m in sys.modules if m.split('.')[0] == 'rclpy']; print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_graph_backend_is_the_entry_point_the_bringup_declares():
    """The sweep finds its graph runs' command through the entry point heli_sil.sweep_backends: graph (the
    bringup's heli_bringup.sweep_backend, loaded without rclpy), not by importing the bringup."""
    code = (
        "import sys; from heli_sweep.graph_tasks import graph_runner; r = graph_runner(); "
        "print(type(r).__module__, r.command('s.yaml', 'd', 7), r.bag_dir('d')); "
        "sys.exit(1 if [m for m in sys.modules if m.split('.')[0] == 'rclpy'] else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.split(" ", 1)[0] == "heli_bringup.sweep_backend", done.stdout
    assert "'-m', 'heli_bringup.run', 's.yaml', '--out', 'd', '--domain-id', '7']" in done.stdout, done.stdout
    assert done.stdout.rstrip().endswith(" d/bag"), done.stdout


def test_a_graph_sweep_without_a_graph_backend_is_one_line(tmp_path, monkeypatch, capsys):
    """No entry point heli_sil.sweep_backends: graph installed: the sweep stops before it writes anything, one
    line naming the entry point, exit 3; a worker without it makes the run a failed row with that line."""
    from heli_sweep import graph_tasks

    monkeypatch.setattr(graph_tasks.metadata, "entry_points", lambda **_: [])
    graph_tasks.graph_runner.cache_clear()
    try:
        out = tmp_path / "out"
        assert cli_main(["run", str(write_sweep(tmp_path)), "--backend", "graph", "--out", str(out)]) == 3
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "backend 'graph'" in err, err
        assert "entry point 'graph' of group 'heli_sil.sweep_backends'" in err, err
        assert not out.exists()
        payload = {"point": {"run_id": "x", "scenario": {}}, "run_dir": str(tmp_path / "r"), "timeout_s": 1.0}
        [row] = graph_tasks.run_graph_task(payload)
        assert row["status"] == "failed" and "heli_sil.sweep_backends" in row["error"], row
    finally:
        graph_tasks.graph_runner.cache_clear()


def test_a_sweep_varies_the_disturbance_shape(tmp_path):
    """Disturbance amplitude and frequency are sweep axes (plant fields); batched = in-process for them."""
    doc = {
        "name": "shape",
        "base": str(ROOT / "bringup" / "scenarios" / "case3_feedforward_truth.yaml"),
        "set": {"duration_s": 2.0},
        "grid": {"plant.disturbance_sine_frequency_hz": [0.2, 1.5], "plant.disturbance_sine_amplitude_rad": [0.1, 0.4]},
        "repeats": 1,
        "seed": 5,
    }
    path = tmp_path / "shape.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    run_sweep(path, opts(tmp_path / "b", report=False))
    run_sweep(path, opts(tmp_path / "i", backend="inprocess", report=False))
    b = {r["run_id"]: r for r in ResultsTable(tmp_path / "b").rows()}
    i = {r["run_id"]: r for r in ResultsTable(tmp_path / "i").rows()}
    assert set(b) == set(i) and len(b) == 4
    for key, row in b.items():
        assert i[key]["iae_psi_whole"] == pytest.approx(row["iae_psi_whole"], rel=1e-9)
    assert len({round(r["iae_psi_whole"], 12) for r in b.values()}) == 4  # every shape changes the run


def test_a_partial_sweep_whose_ratio_figure_cannot_be_drawn_still_gets_its_report(tmp_path):
    """A sweep stopped before its reference method ran (``--max-runs``) has no ratio to plot: the report is
    written, and says in one line why ``ratio_vs_axes.png`` is missing; once the reference has run on a
    resolution (a log axis), the figure is drawn."""
    doc = {
        "name": "ratio",
        "base": BASE,
        "set": {"duration_s": 0.5},
        "grid": {
            "resolution": {
                "3000": {"sensors.theta.counts_per_rev": 3000},
                "12000": {"sensors.theta.counts_per_rev": 12000},
            },
            "method": {"backward_difference": {"estimator": "backward_difference"}, "truth": {"estimator": "truth"}},
        },
        "repeats": 2,
        "seed": 3,
        "report": {
            "group_by": ["method", "resolution"],
            "ratio": {"reference": "truth", "metrics": ["iae_theta_whole"], "against": ["resolution"]},
        },
    }
    path = tmp_path / "ratio.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")  # plan order: the grid's order
    out = tmp_path / "out"
    first = run_sweep(path, opts(out, max_runs=2))
    assert first.ran == 2 and {r["method"] for r in ResultsTable(out).rows()} == {"backward_difference"}
    report = (out / "report" / "report.md").read_text(encoding="utf-8")
    assert not (out / "report" / "ratio_vs_axes.png").exists()
    assert "- `ratio_vs_axes.png` not drawn: no pair of runs (a method's and the reference truth's" in report
    run_sweep(path, opts(out, max_runs=2))  # the reference on the first resolution: one point per line
    assert (out / "report" / "ratio_vs_axes.png").is_file()
    assert "not drawn" not in (out / "report" / "report.md").read_text(encoding="utf-8")
