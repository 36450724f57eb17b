"""heli_common.model_file: a rig's model as a file — round trip, defaults, and one line per mistake."""

from __future__ import annotations

import pytest

from heli_common.model_file import (
    FORMAT,
    PARAMETER_NAMES,
    ModelFileError,
    RigModel,
    parse_model,
    read_model,
    write_model,
)
from heli_common.params import HeliParams, PwmLimits
from heli_common.sensing import ACTUATOR_PRESETS, ActuatorConfig


def test_defaults_are_table_4_and_ideal_actuators():
    model = parse_model({"format": FORMAT, "name": "t"})
    assert model.params == HeliParams()
    assert model.actuators == ActuatorConfig()
    assert model.limits == PwmLimits()
    assert set(model.values()) == set(PARAMETER_NAMES)


def test_round_trip_keeps_every_value_interval_and_provenance(tmp_path):
    values = {name: value * 1.1 if value > 0 else value for name, value in RigModel().values().items()}
    values |= {"tau_theta_s": 0.02, "tau_psi_s": 0.02, "slew_theta_pwm_s": 1000.0, "slew_psi_pwm_s": 1000.0}
    model = RigModel(
        name="rig-a",
        input_unit="V",
        intervals95={"k_pp": (0.8, 0.9)},
        fixed=("m_h_kg", "l_cm_m"),
        source={"bags": ["a", "b"]},
    ).with_values(values)
    back = read_model(write_model(model, tmp_path / "sub" / "rig.yaml"))
    assert back == model
    assert back.values() == pytest.approx(values, rel=0, abs=0)
    assert back.actuators.preset == "realistic"  # the values of a preset carry its label
    assert back.unit("k_pp") == "N*m/V"
    text = (tmp_path / "sub" / "rig.yaml").read_text()
    assert "units:" in text and "intervals95:" in text


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        ({"format": "other/2"}, "field 'format'"),
        ({"parameters": {"j_eq_p_kgm2": -1.0}}, "j_eq_p_kgm2"),
        ({"parameters": {"k_pq": 1.0}}, "unknown parameter(s) ['k_pq']"),
        ({"parameters": {"k_pp": "big"}}, "parameters.k_pp"),
        ({"parameters": {"k_pp": float("nan")}}, "parameters.k_pp"),
        ({"parameters": {"u_theta_min_pwm": 10.0, "u_theta_max_pwm": 5.0}}, "u_theta_min_pwm"),
        ({"parameters": {"tau_theta_s": -0.1}}, "tau_theta_s"),
        ({"input_unit": "A"}, "input_unit"),
        ({"intervals95": {"k_pp": [2.0, 1.0]}}, "intervals95.k_pp"),
        ({"intervals95": {"nope": [1.0, 2.0]}}, "intervals95.nope"),
        ({"fixed": ["mass"]}, "field 'fixed'"),
        ({"extra": 1}, "unknown field(s) ['extra']"),
    ],
)
def test_a_mistake_is_one_line_naming_the_field(edit, named):
    with pytest.raises(ModelFileError) as info:
        parse_model({"format": FORMAT, "name": "t"} | edit, "rig.yaml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("model file rig.yaml: ") and named in message


def test_unreadable_and_non_yaml_files_are_one_line(tmp_path):
    with pytest.raises(ModelFileError, match="cannot read"):
        read_model(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("parameters: [unclosed\n")
    with pytest.raises(ModelFileError, match="not YAML") as info:
        read_model(bad)
    assert "\n" not in str(info.value)


def test_a_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "rig.yaml"

    def broken(*_args, **_kwargs):
        raise RuntimeError("disk went away")

    monkeypatch.setattr("heli_common.model_file.os.replace", broken)
    with pytest.raises(RuntimeError):
        write_model(RigModel(), target)
    assert not target.exists() and not list(tmp_path.iterdir())


def test_actuator_presets_are_recognised():
    realistic = ACTUATOR_PRESETS["realistic"]
    model = RigModel().with_values(
        {
            "tau_theta_s": realistic.tau_theta_s,
            "tau_psi_s": realistic.tau_psi_s,
            "slew_theta_pwm_s": realistic.slew_theta_pwm_s,
            "slew_psi_pwm_s": realistic.slew_psi_pwm_s,
        }
    )
    assert model.actuators == realistic
    assert RigModel().with_values({"tau_theta_s": 0.05}).actuators.preset == "custom"
