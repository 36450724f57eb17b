"""Scenario files: every shipped file is valid; malformed ones fail naming the field (no ROS graph)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from heli_bringup.graph import build_graph
from heli_controller.core.controller import ControllerConfig
from heli_controller.core.references import ReferenceSpec
from heli_plant.plant_config import PlantSetup
from heli_sim.scenario import ScenarioError, load_scenario, merge_overrides, parse_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"
BASE = {"name": "t", "loop": "scripted", "duration_s": 1.0}


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_are_valid(path):
    s = load_scenario(path)
    assert s.n_steps == round(s.duration_s / s.ts_s)
    assert s.plant_node["n_steps"] == s.n_steps and s.plant_node["autostart"] is False


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"plant": {"disturbance_case": 4}}, "plant.disturbance_case"),
        ({"plant": {"disturbanse_case": 2}}, "plant.disturbanse_case"),
        ({"plant": {"theta0_rad": "high"}}, "plant.theta0_rad"),
        ({"plant": {"n_steps": 5}}, "plant.n_steps"),
        ({"ts_s": 0.0105}, "ts_s"),
        ({"ts_s": -1.0}, "ts_s"),
        ({"mode": "fast"}, "mode"),
        ({"loop": "pid"}, "loop"),
        ({"estimator": {"name": "particle_filter"}}, "estimator.name"),
        ({"estimator": {"name": "truth", "opts": {}}}, "estimator.opts"),
        ({"timeouts": {"startup": 3}}, "timeouts.startup"),
        ({"scripted": {"theta_bias_rad": 9.0}}, "scripted.theta_bias_rad"),
        ({"colour": "red"}, "colour"),
        ({"name": "has space"}, "name"),
        ({"loop": "controller", "controller": {"scheme": "pid"}}, "scheme"),
        ({"loop": "controller", "controller": {"scheme": "feedforward_estimates", "gain": 3}}, "gain"),
        ({"loop": "controller", "controller": {"ts_s": 0.01}}, "controller.ts_s"),
    ],
)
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
    assert s.n_steps == 2000 and s.plant_node["ts_s"] == 0.001 and s.config.scripted["ts_s"] == 0.001
    assert yaml.safe_load(s.source_text)["duration_s"] == 2.0


CASE2_CNN = SCENARIO_DIR / "case2_feedforward_cnn.yaml"


def test_python_overrides_deep_merge_and_take_dotted_keys():
    base = load_scenario(CASE2_CNN)
    assert base.plant_node["disturbance_case"] == 2
    nested = load_scenario(CASE2_CNN, {"plant": {"b_theta_nms_rad": 0.56}})
    dotted = load_scenario(CASE2_CNN, {"plant.b_theta_nms_rad": 0.56, "controller.options.theta_gains.k3": 11.0})
    for s in (nested, dotted):  # the scenario's disturbance case survives the override
        assert s.plant_node["disturbance_case"] == 2 and s.plant_node["b_theta_nms_rad"] == 0.56
        assert s.config.plant.params.b_theta_nms_rad == 0.56
    assert dotted.config.controller.theta_gains.k3 == 11.0
    assert dotted.config.controller.reference == base.config.controller.reference
    assert merge_overrides({"a": {"b": 1, "c": 2}}, {"a.b": 3, "d": {"e": 4}}) == {"a": {"b": 3, "c": 2}, "d": {"e": 4}}


def test_exponent_floats_are_floats(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("name: t\nloop: scripted\nduration_s: 1e1\nts_s: 1e-3\n")
    s = load_scenario(path)
    assert s.duration_s == 10.0 and s.ts_s == 0.001 and s.n_steps == 10000


def test_scheme_without_estimator_is_one_clear_error():
    with pytest.raises(ScenarioError, match=r"bad.yaml: field 'estimator' is required"):
        parse_scenario(BASE | {"loop": "controller", "controller": {"name": "feedforward_estimates"}}, where="bad.yaml")
    gains = {"name": "feedforward_estimates", "options": {"theta_gains": {"k3": float("inf")}}}
    with pytest.raises(ScenarioError, match=r"bad.yaml: .*theta_gains.k3.*finite"):
        parse_scenario(BASE | {"loop": "controller", "controller": gains, "estimator": "truth"}, where="bad.yaml")


def test_scenario_becomes_typed_configs_and_the_nodes_get_the_same_values(tmp_path):
    s = load_scenario(
        CASE2_CNN,
        {"controller.options.theta_gains.k3": 11.0, "estimator": {"name": "cnn", "options": {"backend": "torch"}}},
    )
    assert isinstance(s.config.controller, ControllerConfig) and isinstance(s.config.plant, PlantSetup)
    nodes = {n.name: n for n in build_graph(s, tmp_path / "bag")[0]}
    controller = nodes["controller"].params
    assert controller["scheme"] == "feedforward_estimates" and controller["theta_gains.k3"] == 11.0
    assert not any(isinstance(v, str) and "\n" in v for v in controller.values())  # no YAML strings
    choice = s.config.controller_choice
    assert choice is not None and choice.node_parameters(s.ts_s, s.config.nominal).items() <= controller.items()
    assert ReferenceSpec.from_parameters(controller) == choice.reference
    assert {name: controller[name] for name in choice.options} == dict(choice.options)
    assert choice.gpi_config(s.ts_s, s.config.nominal) == s.config.controller
    estimator = nodes["estimator"].params
    assert estimator["estimator"] == "cnn" and estimator["options.backend"] == "torch"
    assert estimator["options.warmup"] == "zero"
    assert PlantSetup.from_parameters(nodes["plant"].params) == s.config.plant


def test_the_disturbance_shape_is_a_plant_field():
    """Amplitude, durations and frequency of the tail-rotor disturbance are plant parameters: scenario fields
    a sweep can vary, validated, and what the simulator's disturbance is built with."""
    from heli_plant.core.disturbance import RandomStepDisturbance, SinusoidDisturbance

    s3 = load_scenario(
        SCENARIO_DIR / "case3_feedforward_truth.yaml",
        {"plant.disturbance_sine_amplitude_rad": 0.1, "plant.disturbance_sine_frequency_hz": 0.2},
    )
    d3 = s3.config.plant.simulator().disturbance
    assert isinstance(d3, SinusoidDisturbance) and (d3.amplitude_rad, d3.frequency_hz) == (0.1, 0.2)
    assert s3.plant_node["disturbance_sine_frequency_hz"] == 0.2  # the plant node's ROS parameter
    s2 = load_scenario(
        SCENARIO_DIR / "case2_feedforward_truth.yaml",
        {"plant.disturbance_step_amplitude_min_rad": 0.2, "plant.disturbance_step_amplitude_max_rad": 0.5},
    )
    d2 = s2.config.plant.simulator().disturbance
    assert isinstance(d2, RandomStepDisturbance) and d2.amplitude_range_rad == (0.2, 0.5)
    default = load_scenario(SCENARIO_DIR / "case2_feedforward_truth.yaml").config.plant.simulator().disturbance
    assert default == RandomStepDisturbance(seed=2007, duration_s=120.0, dt_s=0.001)  # the defaults: unchanged
    with pytest.raises(ScenarioError, match="disturbance_step_amplitude_min_rad"):
        load_scenario(SCENARIO_DIR / "case2_feedforward_truth.yaml", {"plant.disturbance_step_amplitude_min_rad": 0.9})
