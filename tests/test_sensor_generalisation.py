"""The sensor generalisation study (sweeps/sensor_generalisation.yaml): its held-out sensor settings lie off
the randomised training distribution's support and are no preset, every method runs on the batched engine,
the ratio-to-oracle statistics are right on hand-made rows, and the headline block of docs/studies.md is exactly
what the committed results give (``python -m heli_sweep.readme --check``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from heli_common.sensing import PRESET_CUSTOM, SENSOR_PRESETS, sensor_config
from heli_sim.batched import unsupported_reason
from heli_sim.sensor_distribution import DEFAULT_SENSOR_DISTRIBUTION
from heli_sweep import stats
from heli_sweep.readme import STUDIES_PAGE, read_block, render_block, replace_block
from heli_sweep.report_markdown import ratio_headline
from heli_sweep.report_numbers import analyse_ratios
from heli_sweep.spec import expand, load_sweep

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "sweeps/sensor_generalisation.yaml"
RESULTS = REPO / "sweeps/results/sensor_generalisation.json"
NAME = "sensor_generalisation"
METHODS = {
    "cnn_preset",
    "mlp_preset",
    "dnn_preset",
    "mlp_randomised",
    "dnn_randomised",
    "kalman",
    "levant",
    "backward_difference",
    "truth",
}


@pytest.fixture(scope="module")
def points():
    return expand(load_sweep(SWEEP), validate=False)


def test_held_out_settings_are_off_the_training_support(points):
    spec = load_sweep(SWEEP)
    assert len(spec.seeds) >= 20 and {2, 3} == {p.scenario["plant"]["disturbance_case"] for p in points}
    settings = {json.dumps(p.scenario["sensors"], sort_keys=True) for p in points}
    assert len(settings) >= 4
    for text in settings:
        sensors = sensor_config(json.loads(text))
        assert sensors.preset == PRESET_CUSTOM and sensors not in SENSOR_PRESETS.values()
        for axis in ("theta", "psi"):
            assert not DEFAULT_SENSOR_DISTRIBUTION.on_support(axis, getattr(sensors, axis)), (axis, text)


def test_every_method_runs_on_the_batched_engine(points):
    from heli_sim.scenario import parse_scenario

    first = {}
    for p in points:
        first.setdefault(p.labels["method"], p)
    assert set(first) == METHODS
    for method, p in first.items():
        config = parse_scenario(p.scenario, f"point {p.index}").config
        assert unsupported_reason(config) is None, method


def _row(method: str, pair: int, iae: float, case: int = 2) -> dict:
    return {
        "status": "ok",
        "pair_id": f"p{case}-{pair}",
        "axis.method": method,
        "method": method.split("_")[0],
        "axis.noise": "0",
        "axis.plant.disturbance_case": case,
        "iae_theta_window": iae,
        "iae_psi_window": 2.0 * iae,
        "vel_rmse_theta": 0.1,
        "vel_rmse_psi": 0.01,
    }


def test_ratios_to_the_oracle_on_the_same_seed():
    rows = []
    for i in range(20):
        oracle = 1.0 + i  # the seeds differ a lot; the ratios do not
        rows += [_row("truth", i, oracle), _row("cnn_randomised", i, oracle * (1.05 + 0.001 * i))]
        rows += [_row("backward_difference", i, oracle * 1.0)]  # as good as the oracle here
    settings = {
        "group_by": ["axis.method", "axis.noise", "axis.plant.disturbance_case"],
        "ratio": {
            "reference": "truth",
            "baseline": "backward_difference",
            "metrics": ["iae_theta_window", "iae_psi_window"],
            "target": {"reference": 1.10, "baseline": 1.05},
        },
    }
    groups = [
        {
            "group": {"method": m, "noise": "0", "plant.disturbance_case": 2},
            "metrics": {"vel_rmse_theta": {"median": 0.1}},
        }
        for m in ("truth", "cnn_randomised", "backward_difference")
    ]
    ratio = analyse_ratios(rows, settings, groups)
    cell = next(c for c in ratio["cells"] if c["method"] == "cnn_randomised")
    r = cell["to_reference"]["iae_theta_window"]
    assert r["pairs"] == 20 and math.isclose(r["median"], 1.05 + 0.001 * 9.5)
    assert math.isclose(r["ci95"][0], 1.055) and math.isclose(r["ci95"][1], 1.064)  # x(6), x(15) of 20
    assert math.isclose(cell["to_baseline"]["iae_psi_window"]["median"], 1.05 + 0.001 * 9.5)
    assert cell["target_met"] == {"reference": True, "baseline": False}  # within 10 % of truth, > 5 % of BD
    table = ratio_headline(ratio)
    assert "| cnn_randomised | 1.06 / 1.06 |" in table and "0 / 1" in table


def test_median_interval_covers_like_the_binomial_says():
    assert stats.median_interval(list(range(1, 21))) == (6.0, 15.0)
    assert all(math.isnan(v) for v in stats.median_interval([1.0, 2.0, 3.0]))


def test_studies_block_is_generated_from_the_committed_results():
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    readme = (REPO / STUDIES_PAGE).read_text(encoding="utf-8")
    assert read_block(readme, NAME) == render_block(results).strip()
    assert read_block(replace_block(readme, NAME, "x"), NAME) == "x"
    methods = {c["method"] for c in results["ratio"]["cells"]}
    # Every method of the sweep but the reference; the CNN and DNN randomised families were not trained in
    # time for the committed run (docs/studies.md, "Sensor generalisation").
    assert {"mlp_randomised", "cnn_preset", "backward_difference", "kalman", "levant"} <= methods <= METHODS - {"truth"}
