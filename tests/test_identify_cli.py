"""``heli-sil identify`` on bags (issue 24): bags of a perturbed rig recorded from in-process runs
(heli_bringup.record_bag: /heli/measurement and /heli/command only, as a rig records them) give a model file
whose 95 % intervals contain the rig's true parameters, a report (fit % on the fitting and the held-out bag,
the correlation matrix, the residual tests, the figures), and the "not identified by this data" line when m_h
and L_cm are both freed. Each mistake of "Done when" — a bag missing a topic, a bag of another Ts, a fit that
diverges, a parameter fixed outside its bounds — is one line on stderr, exit 3, and nothing written."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from heli_bringup.record_bag import write_record_bag
from heli_common.model_file import read_model
from heli_common.record import Table
from heli_common.topics import COMMAND, MEASUREMENT
from heli_sil.cli import main as heli_sil
from heli_sim.identify_experiment import SHIPPED_SEED, identification_steps
from heli_sim.identify_rigs import experiment_scenario, hidden_rig, rig_record

RIG_SEED = 2
RUN_S = 30.0
TOPICS = (MEASUREMENT, COMMAND)


@pytest.fixture(scope="module")
def rig():
    return hidden_rig(RIG_SEED)


@pytest.fixture(scope="module")
def records(rig):
    return [rig_record(rig, experiment_scenario(RUN_S, identification_steps(seed=SHIPPED_SEED + i))) for i in range(2)]


@pytest.fixture(scope="module")
def bags(records, tmp_path_factory):
    root = tmp_path_factory.mktemp("identify_bags")
    return [write_record_bag(r, root / f"run{i}", TOPICS) for i, r in enumerate(records)]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def _nothing_written(out_dir) -> bool:
    return not out_dir.exists() or not any(out_dir.iterdir())


@pytest.mark.slow
def test_identify_writes_a_model_whose_intervals_contain_the_rig(rig, bags, tmp_path, capsys):
    out = tmp_path / "rig_model.yaml"
    code = heli_sil(["identify", str(bags[0]), "--out", str(out), "--validate", str(bags[1]), "--quiet"])
    assert code == 0, capsys.readouterr().err
    model = read_model(out)
    truth = rig.truth()
    values = model.values()
    assert set(model.intervals95) == set(truth)
    for name, (lo, hi) in model.intervals95.items():
        assert lo <= truth[name] <= hi, (name, values[name], truth[name], (lo, hi))
    assert set(model.fixed) == {"m_h_kg", "l_cm_m"}
    assert model.source["bags"] == [str(bags[0])] and model.source["validation_bags"] == [str(bags[1])]
    held = model.source["validation_fit_percent"]["run1"]
    assert held["theta"] >= 95.0 and held["psi"] >= 95.0
    report = out.with_suffix(".report")
    results = json.loads((report / "results.json").read_text())
    assert results["not_identified"] == []
    assert len(results["correlation"]["matrix"]) == 10
    assert set(results["fit_percent"]["held_out"]) == {"run1"}
    text = (report / "report.md").read_text()
    assert "## Correlation matrix" in text and "99 % band" in text and "held out" in text
    assert {p.name for p in report.glob("*.png")} == {
        "fit_run0.png",
        "validation_run1.png",
        "residuals_fit.png",
        "residuals_validation.png",
    }
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


@pytest.mark.slow
def test_freeing_m_h_and_l_cm_is_one_line_naming_what_is_not_identified(bags, tmp_path, capsys):
    out = tmp_path / "m.yaml"
    args = ["identify", str(bags[0]), "--out", str(out), "--quiet", "--free"]
    code = heli_sil(
        [
            *args,
            "j_eq_p_kgm2,j_eq_y_kgm2,k_pp,k_yp,k_yy,k_py,b_theta_nms_rad,b_psi_nms_rad,tau_theta_s,tau_psi_s,m_h_kg,l_cm_m",
        ]
    )
    assert code == 0
    line = _one_error_line(capsys)
    assert "not identified by this data: " in line and "m_h_kg" in line and "k_pp" in line
    results = json.loads((out.with_suffix(".report") / "results.json").read_text())
    assert "m_h_kg" in results["not_identified"] and "tau_theta_s" not in results["not_identified"]
    names = results["correlation"]["names"]
    matrix = np.array(results["correlation"]["matrix"], dtype=float)
    assert abs(matrix[names.index("m_h_kg"), names.index("j_eq_p_kgm2")]) > 0.99
    assert "m_h_kg" not in read_model(out).intervals95


def test_a_bag_missing_a_topic_is_one_line_exit_3(records, tmp_path, capsys):
    bag = write_record_bag(records[0], tmp_path / "only_measurement", (MEASUREMENT,))
    out = tmp_path / "out"
    code = heli_sil(["identify", str(bag), "--out", str(out / "m.yaml")])
    assert code == 3
    line = _one_error_line(capsys)
    assert "/heli/command" in line and "missing" in line
    assert _nothing_written(out)


def test_a_bag_of_another_ts_is_one_line_exit_3(records, bags, tmp_path, capsys):
    m = records[1].measurement.columns
    slow = dataclasses.replace(
        records[1],
        measurement=Table(dict(m) | {"t_s": 2.0 * np.asarray(m["t_s"])}),
        command=Table(dict(records[1].command.columns) | {"t_s": 2.0 * np.asarray(records[1].command["t_s"])}),
    )
    bag = write_record_bag(slow, tmp_path / "ts20ms", TOPICS)
    out = tmp_path / "out"
    code = heli_sil(["identify", str(bags[0]), str(bag), "--out", str(out / "m.yaml")])
    assert code == 3
    line = _one_error_line(capsys)
    assert "Ts = 0.02 s" in line and "0.01 s" in line
    assert _nothing_written(out)


def test_a_parameter_fixed_outside_its_bounds_is_one_line_exit_3(bags, tmp_path, capsys):
    out = tmp_path / "out"
    code = heli_sil(["identify", str(bags[0]), "--out", str(out / "m.yaml"), "--fix", "k_py=0.9"])
    assert code == 3
    assert "--fix k_py=0.9 is outside its bounds [0.00329, 0.329]" in _one_error_line(capsys)
    assert _nothing_written(out)
    code = heli_sil(["identify", str(bags[0]), "--out", str(out / "m.yaml"), "--fix", "k_pq=1"])
    assert code == 3 and "not a parameter" in _one_error_line(capsys)


def test_a_fit_that_diverges_is_one_line_exit_3(records, tmp_path, capsys):
    m = records[0].measurement.columns
    rng = np.random.default_rng(1)
    n = len(m["step"])
    garbage = dataclasses.replace(
        records[0],
        measurement=Table(
            dict(m) | {"theta_rad": 0.3 * rng.standard_normal(n), "psi_rad": 0.3 * rng.standard_normal(n)}
        ),
    )
    bag = write_record_bag(garbage, tmp_path / "garbage", TOPICS)
    out = tmp_path / "out"
    code = heli_sil(["identify", str(bag), "--out", str(out / "m.yaml"), "--quiet"])
    assert code == 3
    assert "the fit diverged" in _one_error_line(capsys)
    assert _nothing_written(out)


def test_an_existing_model_is_replaced_only_by_a_complete_one(bags, tmp_path, capsys):
    out = tmp_path / "m.yaml"
    out.write_text("old\n")
    code = heli_sil(["identify", str(bags[0]), "--out", str(out), "--fix", "tau_psi_s=7"])
    assert code == 3
    _one_error_line(capsys)
    assert out.read_text() == "old\n" and not out.with_suffix(".report").exists()
