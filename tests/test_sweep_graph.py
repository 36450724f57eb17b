"""The graph backend: every point a real ROS graph (composed layout, private ROS_DOMAIN_IDs from this worker's
slot), its metrics from the bag equal to the batched engine's; a run that fails (non-zero exit) or exceeds its
time-out (process group stopped) is a row with its error, never a crash of the sweep."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from heli_sweep.runner import SweepOptions, run_sweep
from heli_sweep.table import ResultsTable

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, **set_extra) -> Path:
    doc = {
        "name": "g",
        "base": str(ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml"),
        "set": {"duration_s": 2.0, "layout": "composed"} | set_extra,
        "grid": {
            "method": {
                "cnn": {"estimator": "cnn"},
                "integral_reconstructor": {"controller.name": "integral_reconstructor", "estimator": None},
            }
        },
        "repeats": 1,
        "seed": 2,
        "keep": {"bags": 1},
    }
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def test_graph_runs_equal_batched_runs(tmp_path):
    path = write(tmp_path)
    g = run_sweep(path, SweepOptions(out=tmp_path / "graph", backend="graph", jobs=2, progress=False, report=False))
    assert (g.ran, g.failed) == (2, 0)
    run_sweep(path, SweepOptions(out=tmp_path / "batched", jobs=1, progress=False, report=False))
    graph = {r["run_id"]: r for r in ResultsTable(tmp_path / "graph").rows()}
    batched = {r["run_id"]: r for r in ResultsTable(tmp_path / "batched").rows()}
    assert set(graph) == set(batched)
    for key, row in graph.items():
        assert row["backend"] == "graph" and 1 <= row["domain_id"] <= 100
        for m in ("iae_theta_whole", "iae_psi_whole", "mse_theta_whole", "vel_rmse_theta", "vel_rmse_psi"):
            assert row[m] == pytest.approx(batched[key][m], rel=1e-9), m
    bags = [r["artifact"] for r in graph.values() if r["artifact"]]
    assert len(bags) == 1 and (Path(bags[0]) / "metadata.yaml").is_file()


def test_a_failing_graph_run_is_an_error_row(tmp_path):
    path = write(tmp_path, timeouts={"startup_s": 0.1})
    out = tmp_path / "out"
    outcome = run_sweep(path, SweepOptions(out=out, backend="graph", jobs=2, progress=False, report=False))
    assert (outcome.ran, outcome.failed) == (2, 2)
    for row in ResultsTable(out).rows():
        assert row["status"] == "failed" and row["exit_code"] not in (0, None)
        assert "bringup exited with code" in row["error"] and "not connected within 0.1 s" in row["error"]
        assert all(math.isnan(row[m]) for m in ("iae_theta_whole",)) if "iae_theta_whole" in row else True


def test_a_graph_run_over_its_time_out_is_stopped_and_an_error_row(tmp_path):
    path = write(tmp_path, duration_s=3600.0)  # far beyond what 4 s of wall time can simulate on any machine
    out = tmp_path / "out"
    outcome = run_sweep(
        path, SweepOptions(out=out, backend="graph", jobs=2, run_timeout_s=4.0, progress=False, report=False)
    )
    assert (outcome.ran, outcome.failed) == (2, 2)
    for row in ResultsTable(out).rows():
        assert row["error"].startswith("timeout: the graph run exceeded 4 s") and row["wall_s"] < 40.0
