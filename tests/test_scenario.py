"""Scenario files: every shipped file is valid; malformed ones fail naming the field (no ROS graph)."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from heli_bringup.scenario import ScenarioError, load_scenario, parse_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"
BASE = {"name": "t", "loop": "scripted", "duration_s": 1.0}


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_are_valid(path):
    s = load_scenario(path)
    assert s.n_steps == round(s.duration_s / s.ts_s)
    assert s.plant["n_steps"] == s.n_steps and s.plant["autostart"] is False


@pytest.mark.parametrize("patch, field", [
    ({"plant": {"disturbance_case": 4}}, "plant.disturbance_case"),
    ({"plant": {"disturbanse_case": 2}}, "plant.disturbanse_case"),
    ({"plant": {"theta0_rad": "high"}}, "plant.theta0_rad"),
    ({"plant": {"n_steps": 5}}, "plant.n_steps"),
    ({"ts_s": 0.0105}, "ts_s"),
    ({"ts_s": -1.0}, "ts_s"),
    ({"mode": "fast"}, "mode"),
    ({"loop": "pid"}, "loop"),
    ({"estimator": {"name": "kalman"}}, "estimator.name"),
    ({"estimator": {"name": "truth", "opts": {}}}, "estimator.opts"),
    ({"timeouts": {"startup": 3}}, "timeouts.startup"),
    ({"scripted": {"theta_bias_rad": 9.0}}, "scripted.theta_bias_rad"),
    ({"colour": "red"}, "colour"),
    ({"name": "has space"}, "name"),
    ({"loop": "controller", "controller": {"scheme": "pid"}}, "scheme"),
    ({"loop": "controller", "controller": {"scheme": "feedforward_estimates", "gain": 3}}, "gain"),
    ({"loop": "controller", "controller": {"ts_s": 0.01}}, "controller.ts_s"),
])
def test_malformed_field_is_named(patch, field):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(BASE | patch, where="bad.yaml")
    assert field in str(info.value) and "bad.yaml" in str(info.value)


def test_not_yaml_is_reported_with_the_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="broken.yaml.*not valid YAML"):
        load_scenario(path)


def test_overrides_win_and_are_recorded(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(BASE))
    s = load_scenario(path, {"duration_s": 2.0, "ts_s": 0.001})
    assert s.n_steps == 2000 and s.plant["ts_s"] == 0.001 and s.scripted["ts_s"] == 0.001
    assert yaml.safe_load(s.source_text)["duration_s"] == 2.0
