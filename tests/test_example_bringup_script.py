"""The public Python API (`heli_sil`) and its example: the README's API table names exactly `heli_sil.__all__`
with the real signatures, and `examples/bringup_script.py` (a scenario built in code, three graph runs,
compared from the bags, a figure) runs and prints what the bags hold."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

import heli_sil
from heli_analysis.run_metrics import compute_run_metrics
from heli_analysis.runs import load_run
from heli_common.record import read_scenario
from heli_sweep.table import ResultsTable

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "examples" / "bringup_script.py"


def api_rows() -> dict[str, str]:
    """First cell -> second cell of the README's "Python API" table."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Python API") :]
    section = section[: section.index("\n## ", 1)]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) == 2 and cells[0].startswith("`"):
            rows[cells[0]] = cells[1]
    return rows


def rendered(fn) -> str:
    """A signature as the README writes it: names and defaults, ``/`` and ``*`` markers, no annotations."""
    parts, star_done = [], False
    params = list(inspect.signature(fn).parameters.values())
    for i, p in enumerate(params):
        if p.kind is p.KEYWORD_ONLY and not star_done:
            parts.append("*")
            star_done = True
        if p.kind is p.VAR_KEYWORD:
            parts.append(f"**{p.name}")
        else:
            parts.append(p.name if p.default is p.empty else f"{p.name}={p.default!r}")
        if p.kind is p.POSITIONAL_ONLY and (i + 1 == len(params) or params[i + 1].kind is not p.POSITIONAL_ONLY):
            parts.append("/")
    return f"{fn.__name__}({', '.join(parts)})"


def test_the_readme_documents_exactly_the_public_api_with_its_signatures():
    documented: set[str] = set()
    for cell in api_rows():
        for item in re.findall(r"`([^`]+)`", cell):
            name = re.match(r"\w+", item).group(0)
            documented.add(name)
            if "(" in item:
                assert item.split(" -> ")[0] == rendered(getattr(heli_sil, name)), item
    assert documented == set(heli_sil.__all__)


def test_the_readme_names_only_attributes_a_run_has():
    run_row = api_rows()["`Run`"]
    names = re.findall(r"`\.(\w+)", run_row)
    assert {"record", "metrics", "summary", "bag_path", "graph"} <= set(names)
    fields = set(heli_sil.Run.__dataclass_fields__)
    assert all(hasattr(heli_sil.Run, n) or n in fields for n in names), names


def test_a_scenario_built_in_code_is_validated_like_a_file():
    s = heli_sil.build_scenario(name="x", duration_s=2, plant={"disturbance_case": 3}, estimator="kalman")
    assert s.plant_node["disturbance_case"] == 3 and s.n_steps == 200 and s.estimator.name == "kalman"
    assert heli_sil.with_overrides(s, {"plant.disturbance_case": 1}).plant_node["disturbance_case"] == 1
    with pytest.raises(heli_sil.ScenarioError, match=r"scenario <code>: field 'plant.disturbance_case' = 4"):
        heli_sil.build_scenario(name="x", plant={"disturbance_case": 4})
    shipped = heli_sil.load_scenario("case2_feedforward_cnn", {"duration_s": 1})
    assert shipped.name == "case2_feedforward_cnn" and shipped.n_steps == 100


def test_an_inprocess_run_gives_record_metrics_and_summary():
    result = heli_sil.run_inprocess("case2_feedforward_truth", overrides={"duration_s": 3})
    assert result.ok and result.bag_path is None and len(result.record().steps) == 300
    assert result.metrics().whole["theta"].iae_rad_s > 0
    assert "IAE theta" in result.summary()


@pytest.mark.graph
def test_the_example_script_runs_three_schemes_and_compares_them_from_the_bags(tmp_path):
    source = SCRIPT.read_text(encoding="utf-8")
    assert ".yaml" not in source and "load_scenario" not in source and "import yaml" not in source  # built in code
    assert re.findall(r"^(?:from|import) (heli_\w+)", source, flags=re.M) == ["heli_sil"]
    out = tmp_path / "script"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(out), "--duration", "6", "--layout", "composed"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    printed = {
        line.split()[0]: (float(line.split()[1]), float(line.split()[2]))
        for line in proc.stdout.splitlines()
        if re.match(r"^\w+\s+-?\d+\.\d+\s+-?\d+\.\d+$", line)
    }
    assert set(printed) == {"cnn", "kalman", "integral_reconstructor"}
    expected = {
        "cnn": ("feedforward_estimates", "cnn"),
        "kalman": ("feedforward_estimates", "kalman"),
        "integral_reconstructor": ("integral_reconstructor", None),
    }
    for label, (scheme, estimator) in expected.items():
        bag = out / label / "bag"
        scenario = read_scenario(bag)
        assert scenario["controller"]["name"] == scheme and scenario.get("estimator") == estimator
        record = load_run(bag)
        assert len(record.steps) == 600
        metrics = compute_run_metrics(record)  # independently of the script: the bag's own numbers
        assert printed[label][0] == pytest.approx(metrics.whole["theta"].iae_rad_s, abs=6e-5)
        assert printed[label][1] == pytest.approx(metrics.whole["psi"].iae_rad_s, abs=6e-5)
    figure = out / "tracking_errors.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000


def test_run_sweep_with_base_overrides_runs_and_resumes(tmp_path):
    sweep = tmp_path / "tiny.yaml"
    base = ROOT / "bringup" / "scenarios" / "case2_feedforward_truth.yaml"
    sweep.write_text(
        f"name: tiny\nbase: {base}\nset: {{duration_s: 2.0}}\ngrid:\n  plant.disturbance_case: [1, 3]\nrepeats: 1\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    first = heli_sil.run_sweep(sweep, out, backend="batched", jobs=1, report=False, overrides={"plant.theta0_rad": 0.9})
    assert (first.planned, first.ran, first.failed) == (2, 2, 0)
    rows = ResultsTable(out).rows()
    assert sorted(r["case"] for r in rows) == [1, 3] and all(r["status"] == "ok" for r in rows)
    again = heli_sil.run_sweep(sweep, out, backend="batched", jobs=1, report=False, overrides={"plant.theta0_rad": 0.9})
    assert (again.ran, again.skipped) == (0, 2)  # resumable: the finished runs are kept
    with pytest.raises(heli_sil.SweepError, match="with overrides: base scenario: unknown field 'plant.nope'"):
        heli_sil.run_sweep(sweep, tmp_path / "bad", overrides={"plant.nope": 1})
