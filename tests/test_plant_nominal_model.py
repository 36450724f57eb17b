"""The plant's model and the nominal model of a run (docs/decisions.md#plant-and-nominal-model): both Table 4
by default (every shipped scenario's node parameters as before), each settable field by field or from a model
file (explicit fields over the file), reaching the typed run and the nodes' parameters, recorded by content so
that a bag stands alone; a perturbed plant moves the trajectory, a perturbed nominal the controller; every
mistake one line naming the field; relative sweep axes multiply the base's value."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from heli_bringup.graph import build_graph
from heli_common.model_file import FORMAT, PARAMETER_NAMES, RigModel, write_model
from heli_common.model_params import NOMINAL_PARAMS, PLANT_NAMES, nominal_from_parameters
from heli_common.params import HeliParams, PwmLimits
from heli_common.paramspec import ParameterValidationError
from heli_plant.plant_config import PLANT_PARAMS, PlantSetup
from heli_sim.config import RunConfig
from heli_sim.scenario import ScenarioError, load_scenario, parse_scenario, scenario_from_mapping
from heli_sim.scenario_run import run_inprocess
from heli_sweep.spec import SweepError, expand, parse_sweep

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "bringup" / "scenarios"
CASE2 = SCENARIOS / "case2_feedforward_truth.yaml"
GOLDEN = Path(__file__).parent / "data" / "shipped_node_parameters_c100fbc.json"
NEW_PLANT_PARAMETERS = {PLANT_NAMES[f] for f in PARAMETER_NAMES} | {s.name for s in NOMINAL_PARAMS}
# added since c100fbc beside the models: the plant's command watchdog (docs/plant.md), checked by test_plant_safety
SAFETY_PARAMETERS = {"watchdog_s"}


def _rig(name: str, **values: float) -> RigModel:
    return RigModel(name=name, source={"tool": "test"}).with_values(values)


def _write(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _scenario_file(tmp_path: Path, **fields) -> Path:
    base = yaml.safe_load(CASE2.read_text(encoding="utf-8"))
    return _write(tmp_path / "scenario.yaml", base | {"duration_s": 1.0} | fields)


# ------------------------------------------------------------------------------------------ defaults
def test_the_default_models_are_table_4():
    assert RigModel().params == HeliParams() and RigModel().limits == PwmLimits()
    config = load_scenario(CASE2).config
    assert config.nominal == RigModel() and config.nominal.params == HeliParams()
    assert config.plant.params == HeliParams() and config.plant.nominal == HeliParams()
    assert nominal_from_parameters({s.name: s.default for s in NOMINAL_PARAMS}) == RigModel(name="nominal")
    plant_defaults = {s.name: s.default for s in PLANT_PARAMS}
    assert {f: plant_defaults[PLANT_NAMES[f]] for f in PARAMETER_NAMES} == RigModel().values()


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_scenario_gives_the_nodes_what_it_gave_them_before(path, tmp_path):
    """The node parameters of every shipped scenario equal those the code before the nominal model built
    (tests/data, made at commit c100fbc; a scenario shipped since has none to compare); the only new
    parameters are the models' and they hold Table 4."""
    s = load_scenario(path)
    nodes = {n.name: n.params for n in build_graph(s, tmp_path / "bag")[0] if n.name not in ("recorder", "viewer")}
    shipped_before = json.loads(GOLDEN.read_text(encoding="utf-8"))["scenarios"]
    table4 = RigModel().values()
    if path.name in shipped_before:
        golden = shipped_before[path.name]
        assert set(nodes) == set(golden)
    else:  # shipped after c100fbc: no record of before, so only its model's parameters (not actuators) are checked
        golden = {
            name: {k: v for k, v in params.items() if k not in NEW_PLANT_PARAMETERS or k.startswith("actuators.")}
            for name, params in nodes.items()
        }
    for node, before in golden.items():
        now = nodes[node]
        assert {k: now.get(k) for k in before} == before, node
        new = set(now) - set(before) - SAFETY_PARAMETERS
        assert new <= NEW_PLANT_PARAMETERS, (node, sorted(new - NEW_PLANT_PARAMETERS))
        for name in new:
            field = name.removeprefix("nominal.").removeprefix("actuators.")
            assert now[name] == table4[field], (node, name)
    assert s.config.nominal == RigModel() and s.config.plant.nominal == s.config.nominal.params
    assert s.config.plant.params == HeliParams(
        b_theta_nms_rad=s.plant_node["b_theta_nms_rad"], b_psi_nms_rad=s.plant_node["b_psi_nms_rad"]
    )


# ------------------------------------------------------------------------------------- model files
def test_model_files_for_the_plant_and_the_nominal_reach_the_run_and_the_nodes(tmp_path):
    rig = _rig("rig_a", j_eq_p_kgm2=0.11, k_pp=0.70, k_yy=-0.45, tau_theta_s=0.02, u_theta_max_pwm=80.0)
    nominal = _rig("identified", j_eq_p_kgm2=0.095, k_pp=0.75, u_psi_min_pwm=-90.0)
    write_model(rig, tmp_path / "models" / "rig.yaml")
    write_model(nominal, tmp_path / "models" / "nominal.yaml")
    path = _scenario_file(
        tmp_path,
        plant={"disturbance_case": 2, "b_theta_nms_rad": 0.7, "model": {"file": "models/rig.yaml", "k_yp": 0.15}},
        nominal_model={"file": "models/nominal.yaml", "b_psi_nms_rad": 0.3},
    )
    s = load_scenario(path)
    p, n = s.config.plant, s.config.nominal
    # the plant: the file, fields over it (plant.model.<f> and flat plant.<f>)
    assert p.params == HeliParams(j_eq_p_kgm2=0.11, k_pp=0.70, k_yy=-0.45, k_yp=0.15, b_theta_nms_rad=0.7)
    assert p.config.actuators.tau_theta_s == 0.02 and p.config.actuators.preset == "custom"
    assert p.config.saturation == PwmLimits(u_theta_max_pwm=80.0)
    # the nominal model: its own file and fields; the plant's measurement uses it; the controller saturates to it
    assert n.params == HeliParams(j_eq_p_kgm2=0.095, k_pp=0.75, b_psi_nms_rad=0.3) and n.name == "identified"
    assert p.nominal == n.params
    assert s.config.controller_choice.pwm_limits == PwmLimits(u_psi_min_pwm=-90.0)
    # the nodes' parameters: the plant's under its names, nominal.* on every node that uses the model
    nodes = {x.name: x.params for x in build_graph(s, tmp_path / "bag")[0]}
    assert nodes["plant"]["j_eq_p_kgm2"] == 0.11 and nodes["plant"]["actuators.tau_theta_s"] == 0.02
    assert nodes["plant"]["nominal.k_pp"] == 0.75 and nodes["plant"]["u_theta_max_pwm"] == 80.0
    for node in ("controller", "estimator"):
        assert {k: nodes[node][f"nominal.{k}"] for k in PARAMETER_NAMES} == n.values(), node
    assert PlantSetup.from_parameters(nodes["plant"]) == p
    assert nominal_from_parameters(nodes["controller"]).params == n.params
    # recorded by content: the bag's scenario stands alone, the files gone
    recorded = s.mapping()
    assert recorded["plant"]["model"]["file"]["path"] == "models/rig.yaml"
    assert recorded["plant"]["model"]["file"]["parameters"]["j_eq_p_kgm2"] == 0.11
    assert recorded["nominal_model"]["file"]["name"] == "identified"
    shutil.rmtree(tmp_path / "models")
    again = parse_scenario(recorded, where="<bag>")
    assert again.config == s.config and again.plant_node == s.plant_node


def test_precedence_file_then_actuator_preset_then_fields(tmp_path):
    write_model(_rig("lagged", tau_theta_s=0.05, tau_psi_s=0.05, k_pp=0.6), tmp_path / "rig.yaml")
    path = _scenario_file(tmp_path, plant={"model": {"file": "rig.yaml"}})
    assert load_scenario(path).config.plant.config.actuators.tau_theta_s == 0.05  # the file's rotors
    s = load_scenario(path, {"actuators": {"preset": "realistic"}})
    assert s.config.plant.config.actuators.preset == "realistic" and s.config.plant.params.k_pp == 0.6
    s = load_scenario(path, {"actuators": {"preset": "realistic", "tau_psi_s": 0.03}})
    assert (s.config.plant.config.actuators.tau_theta_s, s.config.plant.config.actuators.tau_psi_s) == (0.02, 0.03)
    s = load_scenario(path, {"plant.model.tau_psi_s": 0.01, "plant.model.k_pp": 0.65, "nominal_model.k_pp": 0.8})
    assert s.config.plant.config.actuators.tau_psi_s == 0.01 and s.config.plant.params.k_pp == 0.65
    assert s.config.nominal.params.k_pp == 0.8 and s.config.nominal.params.j_eq_p_kgm2 == HeliParams().j_eq_p_kgm2
    # an embedded file is read as the file was
    embedded = load_scenario(path).mapping()["plant"]["model"]["file"]
    inline = scenario_from_mapping({"name": "x", "loop": "scripted", "plant": {"model": {"file": embedded}}})
    assert inline.config.plant.params.k_pp == 0.6


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"plant": {"model": {"k_pq": 1.0}}}, "unknown field 'plant.model.k_pq'"),
        ({"plant": {"model": {"j_eq_p_kgm2": 0.0}}}, "field 'plant.model.j_eq_p_kgm2' = 0.0 is below its minimum"),
        ({"plant": {"m_h_kg": -1.0}}, "field 'plant.m_h_kg' = -1.0 is below its minimum"),
        ({"plant": {"model": {"l_cm_m": "long"}}}, "field 'plant.model.l_cm_m' must be of type float"),
        ({"nominal_model": {"j_eq_y_kgm2": -0.1}}, "field 'nominal_model.j_eq_y_kgm2' = -0.1 is below its minimum"),
        ({"nominal_model": {"k_pp": 0.0, "k_py": 0.0}}, "'nominal_model.k_pp' = 0.0"),
        ({"nominal_model": {"k_yy": 0.0, "k_py": 0.0}}, "det K(0)"),
        ({"nominal_model": {"u_theta_min_pwm": 50.0, "u_theta_max_pwm": 10.0}}, "'nominal_model.u_theta_min_pwm'"),
        ({"nominal_model": 3}, "field 'nominal_model' must be a mapping"),
        ({"nominal_model": {"file": "missing.yaml"}}, "field 'nominal_model.file': model file"),
        ({"plant": {"model": {"file": 7}}}, "field 'plant.model.file' must be the path of a model file"),
        ({"plant": {"model": {"b_theta_nms_rad": 0.5}, "b_theta_nms_rad": 0.6}}, "also given as 'plant.b_theta"),
        ({"plant": {"model": {"tau_psi_s": 0.1}}, "actuators": {"tau_psi_s": 0.2}}, "also given as 'actuators.tau"),
        (
            {"plant": {"nominal.k_pp": 0.5}},
            "field 'plant.nominal.k_pp' is set from the top-level field 'nominal_model'",
        ),
        ({"plant": {"u_psi_min_pwm": 20.0, "u_psi_max_pwm": 10.0}}, "'plant.u_psi_min_pwm' (20.0) must be below"),
    ],
)
def test_a_mistake_is_one_line_naming_the_field(tmp_path, fields, named):
    path = _scenario_file(tmp_path, **fields)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"scenario {path}: ") and named in message, message


def test_a_bad_model_file_is_one_line_naming_the_file_and_its_field(tmp_path):
    _write(tmp_path / "rig.yaml", {"format": FORMAT, "name": "r", "parameters": {"k_pp": "big"}})
    path = _scenario_file(tmp_path, plant={"model": {"file": "rig.yaml"}})
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message and "field 'plant.model.file': model file" in message, message
    assert "rig.yaml" in message and "parameters.k_pp" in message
    proc = subprocess.run(
        [sys.executable, "-m", "heli_sil", "run", str(path), "--print-scenario"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1 and "parameters.k_pp" in lines[0], proc.stderr


def test_the_node_side_refuses_a_singular_nominal_naming_the_parameters():
    values = {s.name: s.default for s in NOMINAL_PARAMS} | {"nominal.k_yy": 0.0, "nominal.k_py": 0.0}
    with pytest.raises(ParameterValidationError, match=r"'nominal.k_pp'.*det K\(0\)"):
        nominal_from_parameters(values)
    with pytest.raises(ValueError, match="plant's nominal model"):
        config = load_scenario(CASE2).config
        RunConfig(**{**config.__dict__, "nominal": _rig("other", k_pp=0.5), "controller": None})


# ------------------------------------------------------------------------------ what each model moves
def _run(**overrides):
    s = load_scenario(CASE2, {"duration_s": 1.0, "estimator": "kalman", **overrides})
    return s, run_inprocess(s.config, s.mapping())


def test_a_perturbed_plant_moves_the_trajectory_and_a_perturbed_nominal_the_controller():
    _, base = _run()
    _, plant = _run(**{"plant.model.j_eq_p_kgm2": 0.09359 * 1.2, "plant.model.k_pp": 0.7901 * 0.9})
    _, nominal = _run(**{"nominal_model.j_eq_p_kgm2": 0.09359 * 1.2, "nominal_model.k_pp": 0.7901 * 0.9})
    # the plant: the same first command (the controller did not change), then another trajectory
    assert plant.command["u_theta_pwm"][0] == base.command["u_theta_pwm"][0]
    assert np.max(np.abs(plant.truth["theta_rad"] - base.truth["theta_rad"])) > 1e-3
    # ... whose measured nominal torques are still K̄(0)·U with Table 4's K
    u = np.asarray(plant.measurement["u_theta_pwm"])
    assert np.allclose(plant.measurement["tau_theta_nominal_nm"] - 0.0329 * np.asarray(plant.measurement["u_psi_pwm"]),
                       0.7901 * u, rtol=0, atol=1e-12)  # fmt: skip
    # the nominal model: the controller computes another command from the same first measurement
    assert nominal.measurement["theta_rad"][0] == base.measurement["theta_rad"][0]
    assert abs(nominal.command["u_theta_pwm"][0] - base.command["u_theta_pwm"][0]) > 1e-3
    # the same change in both: the nominal moves the controller on top of the plant's change
    _, both = _run(**{"plant.model.k_pp": 0.7901 * 0.9, "nominal_model.k_pp": 0.7901 * 0.9})
    _, only_plant = _run(**{"plant.model.k_pp": 0.7901 * 0.9})
    assert np.max(np.abs(both.truth["theta_rad"] - only_plant.truth["theta_rad"])) > 1e-4


# ---------------------------------------------------------------------------------------- sweeps
def _sweep(tmp_path: Path, **fields) -> list:
    doc = {"name": "mm", "base": str(CASE2), "set": {"duration_s": 1.0}} | fields
    return expand(parse_sweep(doc, str(tmp_path / "sweep.yaml"), tmp_path))


def test_relative_grid_axes_multiply_the_bases_value():
    points = _sweep(
        Path("."),
        set={"duration_s": 1.0, "nominal_model": {"k_pp": 0.8}},
        grid={"plant.model.j_eq_p_kgm2": {"relative": [0.8, 1.25]}, "nominal_model.k_pp": {"relative": [0.5]}},
    )
    assert [p.labels["plant.model.j_eq_p_kgm2"] for p in points] == [0.8, 1.25]
    for p in points:
        factor = p.labels["plant.model.j_eq_p_kgm2"]
        assert p.parsed.config.plant.params.j_eq_p_kgm2 == factor * 0.09359  # x the base's plant (Table 4)
        assert p.parsed.config.nominal.params.k_pp == 0.5 * 0.8  # x the base's nominal (with set)
        assert p.parsed.config.nominal.params.j_eq_p_kgm2 == 0.09359  # the nominal kept


def test_relative_random_axes_are_drawn_per_run_from_the_sweep_seed():
    random = {
        "samples": 6,
        "seed": 11,
        "axes": {
            "plant.model.k_pp": {"relative": [0.8, 1.2], "distribution": "uniform"},
            "plant.j_eq_y_kgm2": {"relative": [0.8, 1.2]},
            "actuators.tau_theta_s": {"relative": [1.0, 0.1], "distribution": "normal"},
        },
    }
    first = _sweep(Path("."), random=random)
    again = _sweep(Path("."), random=random)
    other = _sweep(Path("."), random=random | {"seed": 12})
    assert [p.labels for p in first] == [p.labels for p in again] != [p.labels for p in other]
    factors = [p.labels["plant.model.k_pp"] for p in first]
    assert len(set(factors)) == 6 and all(0.8 <= f <= 1.2 for f in factors)
    for p in first:
        params = p.parsed.config.plant.params
        assert params.k_pp == p.labels["plant.model.k_pp"] * 0.7901
        assert params.j_eq_y_kgm2 == p.labels["plant.j_eq_y_kgm2"] * 0.0947
        assert p.parsed.config.plant.config.actuators.tau_theta_s == 0.0  # x 0: the base has no lag
        assert p.parsed.config.nominal == RigModel()


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"grid": {"plant.theta0_rad": {"relative": [0.9]}}}, "a relative axis must be a model parameter"),
        ({"grid": {"nominal_model.k_qq": {"relative": [0.9]}}}, "a relative axis must be a model parameter"),
        ({"grid": {"plant.model.k_pp": {"relative": "big"}}}, "field 'grid.plant.model.k_pp.relative' must be"),
        ({"grid": {"plant.model.k_pp": {"relative": [True]}}}, "must be a number (a factor)"),
        (
            {"random": {"axes": {"plant.model.k_pp": {"relative": [0.8, 1.2], "distribution": "choice"}}}},
            "field 'random.axes.plant.model.k_pp.distribution' must be one of",
        ),
        ({"random": {"axes": {"plant.model.k_pp": {"relative": [1.2, 0.8]}}}}, "needs low <= high"),
        ({"random": {"axes": {"plant.model.k_pp": {"relative": [0.8, 1.2], "x": 1}}}}, "unknown field(s)"),
    ],
)
def test_a_bad_relative_axis_is_one_line_naming_it(fields, named):
    with pytest.raises(SweepError) as info:
        _sweep(Path("."), **fields)
    assert "\n" not in str(info.value) and named in str(info.value), str(info.value)


def test_sweep_model_files_are_read_from_their_files_directory_and_inlined(tmp_path):
    """The base's model files relative to the base scenario, those of `set` and the axes relative to the sweep
    file; every point holds the values (run ids do not depend on where the files are)."""
    ids = []
    for where in ("a", "b"):
        root = tmp_path / where
        write_model(_rig("plant_rig", k_pp=0.7), root / "scenarios" / "models" / "rig.yaml")
        write_model(_rig("nominal_rig", k_pp=0.75), root / "nominal.yaml")
        base = _scenario_file(root / "scenarios", plant={"model": {"file": "models/rig.yaml"}})
        doc = {
            "name": "files",
            "base": "scenarios/scenario.yaml",
            "set": {"nominal_model": {"file": "nominal.yaml"}},
            "grid": {"plant.model.k_pp": {"relative": [1.0, 1.1]}},
        }
        assert base.is_file()
        points = expand(parse_sweep(doc, str(root / "sweep.yaml"), root))
        assert [p.parsed.config.plant.params.k_pp for p in points] == [0.7, 0.7 * 1.1]
        assert all(p.parsed.config.nominal.params.k_pp == 0.75 for p in points)
        assert all(p.scenario["nominal_model"]["file"]["parameters"]["k_pp"] == 0.75 for p in points)
        ids.append([p.run_id for p in points])
    assert ids[0] == ids[1]
