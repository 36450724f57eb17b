"""Scenario fragments (docs/decisions.md#scenario-fragments): what ``heli-sil tune`` writes as ``best.yaml``,
included by a sweep file (a choice, ``set``, ``base``) or a scenario file (top level) with ``include: FILE``;
the including mapping's own fields win; every mistake is one line naming the including field and the file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from heli_sim.scenario import ScenarioError, load_scenario
from heli_sweep.spec import SweepError, expand, load_sweep

ROOT = Path(__file__).resolve().parents[1]
CASE2 = ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml"
FRAGMENT = {"controller": {"name": "pid", "options": {"omega_theta_rad_s": 7.5, "omega_psi_rad_s": 9.0}},
            "estimator": "kalman"}  # fmt: skip


def _sweep(tmp_path: Path, grid: dict, **more: object) -> Path:
    doc = {"name": "inc", "base": str(CASE2), "set": {"duration_s": 1.0, "controller": None}, "grid": grid, **more}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def test_a_sweep_choice_includes_a_fragment_and_its_own_fields_win(tmp_path):
    (tmp_path / "tuned").mkdir()
    (tmp_path / "tuned" / "pid.yaml").write_text("# tuned\n" + yaml.safe_dump(FRAGMENT), encoding="utf-8")
    path = _sweep(
        tmp_path,
        {"method": {"tuned": {"include": "tuned/pid.yaml"},
                    "slow": {"include": "tuned/pid.yaml", "controller.options.omega_psi_rad_s": 2.0}}},
    )  # fmt: skip
    tuned, slow = expand(load_sweep(path))
    assert tuned.parsed.config.controller_choice.options["omega_theta_rad_s"] == 7.5
    assert tuned.parsed.config.estimator.name == "kalman"
    assert slow.parsed.config.controller_choice.options["omega_psi_rad_s"] == 2.0
    assert slow.parsed.config.controller_choice.options["omega_theta_rad_s"] == 7.5


def test_a_scenario_includes_a_fragment_at_its_top_level(tmp_path):
    (tmp_path / "best.yaml").write_text(yaml.safe_dump(FRAGMENT), encoding="utf-8")
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "name: with_tuned\nduration_s: 2.0\nplant: {disturbance_case: 3}\ninclude: best.yaml\n", encoding="utf-8"
    )
    s = load_scenario(scenario)
    assert s.config.controller_choice.name == "pid" and s.config.controller_choice.options["omega_psi_rad_s"] == 9.0
    assert s.plant_node["disturbance_case"] == 3 and "include" not in s.mapping()


@pytest.mark.parametrize(
    ("content", "target", "needle"),
    [
        (None, "missing.yaml", "cannot read: No such file"),
        ("[1, 2]\n", "f.yaml", "must hold a mapping of scenario fields"),
        ("include: other.yaml\n", "f.yaml", "includes another fragment (one level only)"),
        ("a: [\n", "f.yaml", "not valid YAML"),
        ("estimator: kalman\n", 3, "must be the path of a scenario fragment"),
    ],
)
def test_include_mistakes_are_one_line_naming_the_field(tmp_path, content, target, needle):
    if content is not None:
        (tmp_path / "f.yaml").write_text(content, encoding="utf-8")
    path = _sweep(tmp_path, {"method": {"x": {"include": target}}})
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    message = str(err.value)
    assert message.startswith(f"sweep {path}: field 'grid.method.x.include'") and "\n" not in message, message
    assert needle in message, message
    scenario = tmp_path / "sc.yaml"
    scenario.write_text(f"name: x\ninclude: {target}\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"^scenario .*sc\.yaml: field 'include'"):
        load_scenario(scenario)
