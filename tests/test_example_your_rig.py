"""``examples/your_rig/your_rig.py`` (issue 24, the whole loop): on a hidden rig, ``--short`` (10 s bags, a
40-step CNN, 12 s loops of case 2), the script writes the hidden truth apart, bags without plant truth whose
scenario names no model, a model file from ``heli-sil identify`` whose values the truth lies within reach of
their intervals, rig checkpoints that record that model file (not the truth), and a summary whose every IAE
and ratio is finite and consistent; the study's table is built from the rigs' summaries. Not bitwise figures:
sanity only (the numbers of so short a loop mean nothing)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from heli_common.model_file import read_model
from heli_estimator.core.checkpoint_format import checkpoint_file_name, read_checkpoint_file

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "examples" / "your_rig" / "your_rig.py"
LABELS = {"gpi_truth", "gpi_cnn", "lqr", "pid"}

pytestmark = pytest.mark.slow


def example_module():
    spec = importlib.util.spec_from_file_location("your_rig_example", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("your_rig") / "out"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(out), "--seed", "3", "--short"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, proc.stdout


def test_the_truth_is_kept_apart_and_the_bags_hold_what_a_rig_records(run):
    out, _ = run
    truth_file = out / "hidden" / "true_model.yaml"
    truth = read_model(truth_file)
    assert truth.params.j_eq_p_kgm2 != read_model(out / "start_model.yaml").params.j_eq_p_kgm2  # not Table 4
    bags = sorted(p for p in (out / "bags").glob("ident_*") if p.is_dir())
    assert len(bags) == 3
    for bag in bags:
        metadata = (bag / "metadata.yaml").read_text(encoding="utf-8")
        assert "/heli/measurement" in metadata and "/heli/command" in metadata
        assert "plant_truth" not in metadata and "/heli/estimate" not in metadata
        scenario = yaml.safe_load((bag / "scenario.yaml").read_text(encoding="utf-8"))
        assert set(scenario) == {"name", "ts_s", "duration_s", "sensors"}  # Ts and the encoders, no model
        assert scenario["sensors"]["theta"]["counts_per_rev"] > 0
    for path in [*out.rglob("*.yaml"), *out.rglob("*.json")]:
        if path != truth_file and "hidden" not in path.parts:
            assert "true_model" not in path.read_text(encoding="utf-8"), path  # no later step was given it


def test_identify_wrote_a_model_whose_intervals_reach_the_truth(run):
    out, _ = run
    model, truth = read_model(out / "rig_model.yaml"), read_model(out / "hidden" / "true_model.yaml")
    assert (out / "rig_model.report" / "report.md").is_file()
    assert model.source["tool"] == "heli-sil identify" and len(model.source["validation_bags"]) == 1
    assert len(model.intervals95) >= 8
    for name, (lo, hi) in model.intervals95.items():
        value, true = model.values()[name], truth.values()[name]
        assert lo <= value <= hi, name
        reach = max(3.0 * (hi - lo), 0.02 * abs(true))  # short bags: within a few widths (or 2 %)
        assert abs(value - true) <= reach, (name, value, true, lo, hi)
    held = model.source["validation_fit_percent"]
    assert held and all(90.0 < f <= 100.0 for fits in held.values() for f in fits.values()), held


def test_the_rig_checkpoints_record_the_identified_model_not_the_truth(run):
    out, _ = run
    model = read_model(out / "rig_model.yaml")
    digest = hashlib.sha256((out / "rig_model.yaml").read_bytes()).hexdigest()
    bag = yaml.safe_load((out / "bags" / "ident_24" / "scenario.yaml").read_text(encoding="utf-8"))
    for axis in ("theta", "psi"):
        ck = read_checkpoint_file(out / "models" / checkpoint_file_name("cnn", axis, "custom"), tensors=False)
        assert ck["model_file"]["sha256"] == digest and ck["model_file"]["values"] == model.values()
        assert ck["sensor_preset"] == "custom"
        assert ck["sensors"][f"{axis}.counts_per_rev"] == bag["sensors"][axis]["counts_per_rev"]


def test_the_summary_compares_twin_and_rig_for_every_controller(run):
    out, stdout = run
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert set(s["twin_vs_rig"]) == LABELS and s["sizes"]["short"] and s["sizes"]["window_start_s"] == 6.0
    for label, cases in s["twin_vs_rig"].items():
        assert set(cases) == {"2"}
        for axes in cases.values():
            for v in axes.values():
                assert 0.0 < v["twin"] < 10.0 and 0.0 < v["rig"] < 10.0, (label, v)  # finite: every loop held
                assert v["relative"] == pytest.approx(v["twin"] / v["rig"] - 1.0)
    for axes in s["cnn_vs_oracle"].values():
        for a, v in axes.items():
            assert v["oracle"] == s["twin_vs_rig"]["gpi_truth"]["2"][a]["rig"]
            assert v["cnn"] == s["twin_vs_rig"]["gpi_cnn"]["2"][a]["rig"]
            assert math.isfinite(v["relative"])
    for v in s["identified"].values():
        assert math.isfinite(v["relative_error"]) and v["covered"] in (True, False)
    assert all(math.isfinite(w) for w in s["worst"].values()) and set(s["pass"]) == {
        "paper_scheme_within_5_percent",
        "lqr_within_5_percent",
        "cnn_within_10_percent_of_oracle",
    }
    assert "rig CNN vs oracle case 2" in stdout and "$ heli-sil identify" in stdout and "$ heli-sil train" in stdout


def test_the_study_table_is_built_from_the_rigs_summaries(run, tmp_path):
    out, _ = run
    for seed in (3, 11):
        (tmp_path / f"rig_{seed}").mkdir()
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        summary["rig"]["seed"] = seed
        (tmp_path / f"rig_{seed}" / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    result = example_module().study(tmp_path)
    assert result["rigs"] == 2 and [r["seed"] for r in result["rows"]] == [3, 11]
    n = len(summary["identified"])
    assert result["covered"] == [2 * sum(p["covered"] for p in summary["identified"].values()), 2 * n]
    assert set(result["by_case"]) == LABELS | {"cnn_vs_oracle"}
    lqr = summary["twin_vs_rig"]["lqr"]["2"]["psi"]["relative"]
    assert result["by_case"]["lqr"]["2/psi"] == {"median": pytest.approx(abs(lqr)), "worst": pytest.approx(abs(lqr))}
    table = (tmp_path / "study.md").read_text(encoding="utf-8")
    assert table.count("\n| 3 |") == 1 and table.count("\n| 11 |") == 1 and "2 rigs:" in table
    assert "| lqr |" in table and f"in {result['covered'][0]} of {2 * n}" in table


def test_a_verb_that_refuses_is_one_line_and_a_refused_rig_a_row_of_the_study(tmp_path):
    example = example_module()
    with pytest.raises(example.StepFailed) as refused:
        example.heli_sil_verb(["identify", str(tmp_path / "no_bag"), "--out", str(tmp_path / "m.yaml"), "--quiet"])
    assert refused.value.code == 3 and refused.value.verb == "identify" and "no_bag" in refused.value.line
    assert not (tmp_path / "m.yaml").exists()
    rig_dir = tmp_path / "study" / "rig_4"
    (rig_dir / "bags").mkdir(parents=True)
    reach = {"max_abs_theta_rad": 1.7, "max_abs_psi_rad": 9.2, "u_theta_at_limit": 0.0, "u_psi_at_limit": 0.36}
    (rig_dir / "bags" / "experiment.json").write_text(json.dumps({"ident_24": reach}), encoding="utf-8")
    example.failed_rig(4, rig_dir, example.StepFailed("identify", 3, "heli-sil identify: error: the fit diverged"))
    result = example.study(tmp_path / "study")
    assert result["rigs"] == 0 and [f["seed"] for f in result["failed"]] == [4]
    table = (tmp_path / "study" / "study.md").read_text(encoding="utf-8")
    assert "| 4 | " in table and "refused: the fit diverged" in table and "|ψ| up to 9.2 rad" in table
