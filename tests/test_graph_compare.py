"""`make compare`'s comparison (sweeps/compare.yaml, narrowed by bringup/compare.py, run by heli_sweep's graph
backend) end to end through the ROS graph, short: one case, two conditions, the oracle, one classical
estimator and a CNN that cannot start (its loop runs are failed rows with the message, it is left out of the
shadow runs, the rest runs); then the same command again resumes from the sweep directory (every run has a
row: nothing runs) and rewrites the same report."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from heli_sweep.directory import read_plan
from heli_sweep.table import ResultsTable

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = ("noise_free", "realistic_sensors")


@pytest.fixture(scope="module")
def compare_script():
    spec = importlib.util.spec_from_file_location("compare_script_graph", ROOT / "bringup" / "compare.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def test_compare_end_to_end_and_resume(compare_script, tmp_path, capsys):
    out = tmp_path / "compare"
    argv = [
        "--duration",
        "3",
        "--cases",
        "2",
        "--conditions",
        ",".join(CONDITIONS),
        "--estimators",
        "truth,kalman,cnn",
        "--option",
        "cnn.model_dir=/nonexistent/models",
        "--window-start",
        "1",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert compare_script.main(argv) == 0
    printed = capsys.readouterr().out
    assert "cnn left out of the shadow run" in printed, printed
    assert "runs: 8 (8 now, 0 done earlier, kept), failed: 2" in printed, printed  # only the cnn loop runs fail

    md = (out / "report" / "compare.md").read_text(encoding="utf-8")
    numbers = json.loads((out / "report" / "compare.json").read_text(encoding="utf-8"))
    cells = {(c["condition"], c["name"]): c for c in numbers["cells"]}
    rows = {r["run_id"]: r for r in ResultsTable(out).rows()}
    by_label = {(p["labels"]["condition"], p["labels"]["run"]): rows[p["run_id"]] for p in read_plan(out)}
    for condition in CONDITIONS:
        section = md.split(f"## Condition `{condition}`")[1].split("\n## ")[0]
        for row in ("| 2 | truth |", "| 2 | kalman |", "| 2 | **cnn** |", "| 2 | **integral-reconstructor scheme** |"):
            assert row in section, (condition, row)
        for name in ("truth", "kalman"):
            assert cells[(condition, name)]["velocity"]["theta"]["rmse_rad_s"] is not None
            assert cells[(condition, name)]["loop"]["psi"]["iae_rad_s"] > 0.0
        assert cells[(condition, "integral_reconstructor")]["loop"]["theta"]["mse_rad2"] > 0.0
        assert cells[(condition, "truth")]["velocity"]["psi"]["rmse_rad_s"] == 0.0  # the oracle, in the shadow run
        assert "model_dir '/nonexistent/models' is not a directory" in cells[(condition, "cnn")]["loop_failure"]
        assert "model_dir '/nonexistent/models' is not a directory" in cells[(condition, "cnn")]["velocity_failure"]
        shadows = by_label[(condition, "shadows")]
        assert shadows["status"] == "ok" and shadows["backend"] == "graph"
        assert list(json.loads(shadows["excluded"])) == ["cnn"]
        assert by_label[(condition, "loop_cnn")]["status"] == "failed"
        assert (Path(by_label[(condition, "loop_kalman")]["artifact"]) / "metadata.yaml").is_file()
    assert "**not measured** — CNN scheme: estimator 'cnn' cannot start" in md
    assert (out / "report" / "compare_iae.png").is_file() and (out / "report" / "compare_velocity_rmse.png").is_file()

    # resumed: every run has a row, nothing runs again (the failed ones only with --retry-failed); same numbers
    assert compare_script.main(argv) == 0
    printed = capsys.readouterr().out
    assert "runs: 8 (0 now, 8 done earlier, kept), failed: 2" in printed, printed
    again = json.loads((out / "report" / "compare.json").read_text(encoding="utf-8"))
    assert again["cells"] == numbers["cells"]
