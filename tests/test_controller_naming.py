"""One way to name a controller (issue 27, docs/decisions.md#naming-a-controller): every shipped file uses the
``controller: {name, options}`` form; the legacy ``controller: {scheme: ...}`` form still parses to the same
typed run, with one deprecation warning naming the file and the replacement; an override naming another
controller replaces the section (as ``--controller``), one of the same controller merges; the Python API has
``controller=`` where the command line has ``--controller``; every verb that takes a scenario takes a shipped
scenario's name. No ROS graph."""

from __future__ import annotations

import copy
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

import heli_sil
from heli_bringup import run as run_cli
from heli_bringup.graph import build_graph
from heli_common.model_file import FORMAT
from heli_controller.core.controller import ControllerConfig
from heli_sim.config import ControllerChoice
from heli_sim.scenario import (
    ScenarioDeprecationWarning,
    ScenarioError,
    is_legacy_controller,
    load_scenario,
    load_yaml,
    merge_overrides,
    parse_scenario,
)
from heli_sim.scenario_run import run_inprocess
from heli_sim.shipped import scenario_source, shipped_names
from heli_sweep.spec import expand, load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "bringup" / "scenarios").glob("*.yaml"))
# the examples' YAML files but model files (heli_common.model_file: a rig's parameters, not a scenario)
EXAMPLE_SCENARIOS = sorted(
    p
    for p in (ROOT / "examples").glob("*/*.yaml")
    if yaml.safe_load(p.read_text(encoding="utf-8")).get("format") != FORMAT
)
# The sweep files (tune files, sweeps/tune_*.yaml, and the plants they share, validation_plants.yaml, are no
# sweeps: tests/test_tune_files.py reads them; controllers_tuned.yaml includes what `make tune` publishes).
NOT_SWEEPS = {"validation_plants.yaml", "controllers_tuned.yaml"}
SWEEPS = sorted(
    p for p in (ROOT / "sweeps").glob("*.yaml") if not p.name.startswith("tune_") and p.name not in NOT_SWEEPS
)
SCRIPTS = [ROOT / "examples" / "bringup_script.py", ROOT / "bringup" / "demo.py", ROOT / "bringup" / "compare.py"]
CASE2 = ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml"
CLI = [sys.executable, "-m", "heli_sil"]
FF = "feedforward_estimates"
IR = "integral_reconstructor"


def _data(path: Path) -> dict:
    return load_yaml(path.read_text(encoding="utf-8"), str(path))


def _legacy_keys(value, path: str = "") -> list[str]:
    """Where a document uses the legacy controller form: a ``controller`` mapping of that form, or an override
    key ``controller.scheme``."""
    found = []
    if isinstance(value, dict):
        for key, item in value.items():
            where = f"{path}.{key}" if path else key
            if (key == "controller" and is_legacy_controller(item)) or str(key).startswith("controller.scheme"):
                found.append(where)
            found += _legacy_keys(item, where)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            found += _legacy_keys(item, f"{path}[{i}]")
    return found


def _notes(caught) -> list[warnings.WarningMessage]:
    return [w for w in caught if issubclass(w.category, ScenarioDeprecationWarning)]


# ------------------------------------------------------------------------------------------ shipped files


@pytest.mark.parametrize("path", SCENARIOS + EXAMPLE_SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_scenario_names_its_controller_in_the_name_form(path):
    assert _legacy_keys(_data(path)) == []


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.name)
def test_every_shipped_sweep_names_its_controller_in_the_name_form(path):
    raw, spec = _data(path), load_sweep(path)
    documents = [raw["base"] if isinstance(raw["base"], dict) else {}, spec.set]
    documents += [o for axis in spec.grid for o in axis.overrides] + [
        o for axis in spec.random_axes for o in axis.choice_overrides
    ]
    assert [key for document in documents for key in _legacy_keys(document)] == []


def test_the_shipped_scripts_name_controllers_in_the_name_form():
    for path in SCRIPTS:
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"controller\.scheme|[\"']scheme[\"']\s*:", text), path


def test_loading_every_shipped_scenario_and_sweep_warns_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioDeprecationWarning)
        for path in SCENARIOS + EXAMPLE_SCENARIOS:
            load_scenario(path)
        for path in SWEEPS:
            expand(load_sweep(path), validate=False)  # base, set and every axis merged


# A GPI tuning in both forms: options, PWM limits and a Bezier reference (the legacy form kept it in the section).
LEGACY_TUNING = {
    "theta_gains": {"k3": 11.0, "k0": 14},
    "psi_gains.k2": 20.0,
    "anti_windup": False,
    "pwm_limits": {"u_theta_max_pwm": 60.0},
    "pwm_limits.u_psi_min_pwm": -70,
    "reference": {"theta": {"t_start_s": 40.0}},
}
NEW_TUNING = {
    "controller": {
        "options": {"theta_gains": {"k3": 11.0, "k0": 14}, "psi_gains.k2": 20.0, "anti_windup": False},
        "pwm_limits": {"u_theta_max_pwm": 60.0, "u_psi_min_pwm": -70},
    },
    "reference": {"theta": {"t_start_s": 40.0}},
}
CONTROLLED = [p for p in SCENARIOS + EXAMPLE_SCENARIOS if _data(p).get("loop") == "controller"]
PAPER_SCHEMES = [p for p in CONTROLLED if _data(p)["controller"].get("name") in (FF, IR)]


def _both_forms(path: Path, tuned: bool) -> tuple[dict, dict]:
    """The shipped file (name form, plus the tuning) and the same file in the legacy form."""
    new = _data(path)
    name = new["controller"]["name"]
    legacy = copy.deepcopy(new)
    legacy["controller"] = {"scheme": name}
    if tuned:
        legacy["controller"] |= copy.deepcopy(LEGACY_TUNING)
        new = merge_overrides(new, NEW_TUNING)
        if name == IR:  # the reconstructor's constants of integration (the paper's scheme never read them)
            legacy["controller"]["theta_dot0_rad_s"] = 0.1
            new["controller"]["options"]["theta_dot0_rad_s"] = 0.1
    return legacy, new


@pytest.mark.parametrize("tuned", [False, True], ids=["as-shipped", "tuned"])
@pytest.mark.parametrize("path", PAPER_SCHEMES, ids=lambda p: p.name)
def test_the_legacy_form_and_the_name_form_are_the_same_run(path, tuned, tmp_path):
    legacy, new = _both_forms(path, tuned)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old_s = parse_scenario(legacy, where="legacy.yaml")
    assert len(_notes(caught)) == 1
    new_s = parse_scenario(new, where="new.yaml")
    assert old_s.config == new_s.config  # RunConfig: ControllerChoice (name, options, limits, reference) too
    assert old_s.config.controller == new_s.config.controller  # the GPI's ControllerConfig
    # what the legacy form always meant: ControllerConfig of the section, as the catalogue choice
    section = {k: v for k, v in legacy["controller"].items() if k != "reference"}
    oracle = ControllerChoice.from_gpi_config(ControllerConfig.from_mapping(section | {"ts_s": new_s.ts_s}))
    choice = new_s.config.controller_choice
    assert choice is not None and (choice.name, choice.options, choice.pwm_limits) == (
        oracle.name,
        oracle.options,
        oracle.pwm_limits,
    )
    if tuned:
        assert choice.options["theta_gains.k3"] == 11.0 and choice.pwm_limits.u_psi_min_pwm == -70.0
        assert choice.reference.bezier.theta.t_start_s == 40.0
    else:
        assert choice.reference == oracle.reference
    # the nodes get the same parameters
    nodes = [{n.name: n.params for n in build_graph(s, tmp_path / "bag")[0]} for s in (old_s, new_s)]
    for node in nodes[0]:
        if node != "recorder":  # which records the scenario text
            assert nodes[0][node] == nodes[1][node], node


def test_the_in_process_loop_is_the_same_for_both_forms():
    legacy, new = _both_forms(ROOT / "bringup" / "scenarios" / "case2_integral_reconstructor.yaml", tuned=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioDeprecationWarning)
        runs = [run_inprocess(parse_scenario(d | {"duration_s": 0.5}).config) for d in (legacy, new)]
    tables = [r.tables() for r in runs]
    assert set(tables[0]) == set(tables[1])
    for topic, table in tables[0].items():
        assert set(table.columns) == set(tables[1][topic].columns)
        for column, values in table.columns.items():  # one process, one CPU: bitwise
            assert np.array_equal(values, tables[1][topic].columns[column], equal_nan=values.dtype.kind == "f")


# ------------------------------------------------------------------------------------------ legacy form

LEGACY_FILE = """\
# an old scenario
name: old
duration_s: 1.0
plant:
  disturbance_case: 2
loop: controller
controller:
  scheme: integral_reconstructor
  theta_gains: {k3: 11.0}
"""


def test_a_legacy_file_is_converted_with_one_warning_naming_the_file_and_the_replacement(tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text(LEGACY_FILE)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")  # what a user sees: each warning once
        first = load_scenario(path)
        again = load_scenario(path, {"duration_s": 2.0})
    (note,) = _notes(caught)
    assert note.filename == f"scenario {path}" and note.lineno == 7  # the `controller:` line
    text = str(note.message)
    assert "'controller: {scheme: integral_reconstructor, ...}' is deprecated" in text
    assert "write 'controller: {name: integral_reconstructor, options: {...}}'" in text and "\n" not in text
    for s in (first, again):
        assert s.mapping()["controller"] == {"name": IR, "options": {"theta_gains": {"k3": 11.0}}}
        assert s.config.controller.theta_gains.k3 == 11.0 and s.config.controller.scheme == IR
    # the legacy form's mistakes still name the field as written
    path.write_text(LEGACY_FILE.replace("k3: 11.0", "k3: 1.0e8"))
    with pytest.raises(ScenarioError, match=r"old.yaml: field 'controller.theta_gains.k3' = 100000000.0 is above"):
        load_scenario(path)


@pytest.mark.slow  # two processes
def test_print_scenario_prints_a_legacy_file_in_the_name_form(tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text(LEGACY_FILE)
    proc = subprocess.run(
        CLI + ["run", str(path), "--print-scenario"], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    printed = yaml.safe_load(proc.stdout)
    assert printed["controller"] == {"name": IR, "options": {"theta_gains": {"k3": 11.0}}}
    assert "scheme" not in proc.stdout
    (line,) = proc.stderr.strip().splitlines()  # exactly one line: where, what, and what to write instead
    assert line.startswith(f"scenario {path}:7: ScenarioDeprecationWarning: the legacy controller form"), line
    assert "write 'controller: {name: integral_reconstructor, options: {...}}'" in line
    # a legacy file with a mistake: the mistake alone, one line
    path.write_text(LEGACY_FILE.replace("duration_s: 1.0", "duration_s: -1.0"))
    proc = subprocess.run(CLI + ["run", str(path), "--print-scenario"], capture_output=True, text=True, timeout=120)
    (line,) = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and line.startswith(f"error: scenario {path}: field 'duration_s'"), proc.stderr


def test_a_legacy_mapping_in_code_warns_at_the_calling_line():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = heli_sil.build_scenario(name="x", duration_s=1, controller={"scheme": IR})
    (note,) = _notes(caught)
    assert note.filename == __file__ and "scenario <code>: the legacy controller form" in str(note.message)
    assert s.config.controller_choice.name == IR and s.mapping()["controller"] == {"name": IR}


# ------------------------------------------------------------------------------------------ overrides

TUNED = {
    "name": FF,
    "options": {"theta_gains": {"k3": 11.0}, "anti_windup": False},
    "pwm_limits": {"u_theta_max_pwm": 50.0},
}


@pytest.mark.parametrize(
    "override, section",
    [
        # another controller: the section is the override's alone
        ({"controller.name": "lqr"}, {"name": "lqr"}),
        ({"controller": "lqr"}, "lqr"),
        ({"controller": {"name": "pid", "options": {"kp": 1}}}, {"name": "pid", "options": {"kp": 1}}),
        ({"controller": {"external": True, "name": "my_pd"}}, {"external": True, "name": "my_pd"}),
        # the same controller, or none named: merged
        ({"controller.name": FF}, TUNED),
        ({"controller": FF}, TUNED),
        (
            {"controller.options.theta_gains.k2": 40.0},
            TUNED | {"options": {"theta_gains": {"k3": 11.0, "k2": 40.0}, "anti_windup": False}},
        ),
        (
            {"controller": {"name": FF, "options": {"anti_windup": True}}},
            TUNED | {"options": {"theta_gains": {"k3": 11.0}, "anti_windup": True}},
        ),
        (
            {"controller.pwm_limits.u_psi_max_pwm": 40.0},
            TUNED | {"pwm_limits": {"u_theta_max_pwm": 50.0, "u_psi_max_pwm": 40.0}},
        ),
        # the last name wins: the options given after it belong to it
        (
            {"controller.name": "pid", "controller.options.omega_theta_rad_s": 3.0},
            {"name": "pid", "options": {"omega_theta_rad_s": 3.0}},
        ),
    ],
)
def test_an_override_naming_another_controller_replaces_the_section(override, section):
    assert merge_overrides({"controller": TUNED}, override) == {"controller": section}


def test_controller_overrides_on_a_name_a_missing_section_and_a_dotted_option():
    assert merge_overrides({"controller": "pid"}, {"controller.options.omega_theta_rad_s": 3.0}) == {
        "controller": {"name": "pid", "options": {"omega_theta_rad_s": 3.0}}
    }
    assert merge_overrides({}, {"controller.options.anti_windup": False}) == {
        "controller": {"name": FF, "options": {"anti_windup": False}}
    }
    dotted = {"controller": {"name": FF, "options": {"theta_gains.k3": 11.0}}}  # an option written dotted
    assert merge_overrides(dotted, {"controller.options.theta_gains.k3": 12.0}) == {
        "controller": {"name": FF, "options": {"theta_gains.k3": 12.0}}
    }
    bad = {"name": FF, "options": {"theta_gains.k3": 11.0, "theta_gains": {"k3": 12.0}}}
    with pytest.raises(ScenarioError, match=r"field 'controller.options.theta_gains.k3' is given twice"):
        parse_scenario({"name": "x", "controller": bad, "estimator": "truth"})


def test_a_name_override_replaces_what_the_file_set_and_an_options_override_keeps_it(tmp_path):
    path = tmp_path / "tuned.yaml"
    path.write_text(yaml.safe_dump({"name": "tuned", "duration_s": 1.0, "estimator": "truth", "controller": TUNED}))
    lqr = load_scenario(path, {"controller.name": "lqr"}).config.controller_choice
    default_lqr = load_scenario(path, replace={"controller": {"name": "lqr"}}).config.controller_choice
    assert lqr == default_lqr and lqr.pwm_limits.u_theta_max_pwm == 100.0  # the FF's limits went with it
    kept = load_scenario(path, {"controller.name": FF, "controller.options.theta_gains.k2": 40.0}).config
    assert kept.controller.theta_gains.k3 == 11.0 and kept.controller.theta_gains.k2 == 40.0
    assert kept.controller.anti_windup is False and kept.controller.pwm_limits.u_theta_max_pwm == 50.0
    # --controller replaces the section even for the same name; --set controller.name of the same name keeps it
    args = [str(path), "--print-scenario"]
    for extra, expected in (
        (["--controller", FF], {"name": FF}),
        (["--set", f"controller.name={FF}"], TUNED),
        (["--set", "controller.name=lqr"], {"name": "lqr"}),
    ):
        assert _printed(run_cli, args + extra)["controller"] == expected, extra


def _printed(module, argv: list[str]) -> dict:
    from contextlib import redirect_stdout
    from io import StringIO

    out = StringIO()
    with redirect_stdout(out):
        assert module.main(argv) == 0
    return yaml.safe_load(out.getvalue())


def test_legacy_override_keys_still_work_with_one_warning_each():
    base = {"controller": {"name": FF}}
    cases = [
        ({"controller.scheme": IR}, {"controller": {"name": IR}}, "write 'controller.name'"),
        (
            {"controller.theta_gains.k3": 11.0},
            {"controller": {"name": FF, "options": {"theta_gains": {"k3": 11.0}}}},
            "write 'controller.options.theta_gains.k3'",
        ),
        (
            {"controller.reference.theta.t_start_s": 40.0},
            {"controller": {"name": FF}, "reference": {"theta": {"t_start_s": 40.0}}},
            "write 'reference.theta.t_start_s'",
        ),
    ]
    for override, merged, replacement in cases:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert merge_overrides(base, override) == merged
        (note,) = _notes(caught)
        assert replacement in str(note.message) and note.filename == __file__
    # a legacy section in the data is converted before the override applies
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioDeprecationWarning)
        legacy = {"controller": {"scheme": IR, "theta_gains": {"k3": 11.0}}}
        assert merge_overrides(legacy, {"controller.options.anti_windup": False}) == {
            "controller": {"name": IR, "options": {"theta_gains": {"k3": 11.0}, "anti_windup": False}}
        }
        assert merge_overrides(legacy, {"controller.name": "lqr"}) == {"controller": {"name": "lqr"}}


# ------------------------------------------------------------------------------------------ the issue's commands


def test_the_api_command_of_the_issue_works():
    s = heli_sil.with_overrides(heli_sil.load_scenario("case2_feedforward_cnn"), {"controller.name": "lqr"})
    assert s.config.controller_choice.name == "lqr" and s.estimator.name == "cnn" and s.config.controller is None


@pytest.mark.slow  # two processes
def test_the_command_lines_of_the_issue_work():
    for argv in (
        ["bringup/scenarios/case2_feedforward_cnn.yaml", "--set", "controller.name=lqr"],
        ["case2_feedforward_cnn", "--set", "controller.name=lqr"],
    ):
        proc = subprocess.run(
            CLI + ["run", *argv, "--print-scenario"], capture_output=True, text=True, timeout=120, cwd=ROOT
        )
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr
        printed = yaml.safe_load(proc.stdout)
        assert printed["controller"] == {"name": "lqr"} and printed["name"] == "case2_feedforward_cnn"


# ------------------------------------------------------------------------------------------ the Python API


def test_the_api_controller_keyword_replaces_the_controller_as_the_command_line_does(monkeypatch, tmp_path):
    tuned = heli_sil.load_scenario("case2_feedforward_truth", {"controller.options.theta_gains.k3": 11.0})
    assert tuned.config.controller.theta_gains.k3 == 11.0
    same = heli_sil.with_overrides(tuned, controller=FF)  # as --controller: the options go
    assert same.config.controller.theta_gains.k3 != 11.0 and same.mapping()["controller"] == FF
    pid = heli_sil.with_overrides(
        tuned, {"duration_s": 1}, controller={"name": "pid", "options": {"omega_psi_rad_s": 3}}
    )
    assert pid.config.controller_choice.options["omega_psi_rad_s"] == 3.0 and pid.n_steps == 100
    assert heli_sil.load_scenario("case2_feedforward_cnn", controller="lqr").config.controller_choice.name == "lqr"
    with pytest.raises(ScenarioError, match=r"with overrides: field 'controller.name': unknown controller 'mpc'"):
        heli_sil.load_scenario("case2_feedforward_cnn", controller="mpc")
    result = heli_sil.run_inprocess("case2_feedforward_truth", controller="pid", overrides={"duration_s": 0.2})
    assert result.ok and result.scenario.config.controller_choice.name == "pid" and len(result.record().steps) == 20
    # run: what reaches the supervisor (no graph started here)
    seen = {}

    def fake_run(scenario, run_dir, **kwargs):
        seen["scenario"] = scenario
        return heli_sil.api.RunResult(0, run_dir, run_dir / "bag", scenario.n_steps, 0.0)

    monkeypatch.setattr(heli_sil.api, "run_scenario", fake_run)
    heli_sil.run("case2_feedforward_cnn", tmp_path / "r", controller="lqr", overrides={"duration_s": 1})
    assert seen["scenario"].config.controller_choice.name == "lqr" and seen["scenario"].n_steps == 100


# ------------------------------------------------------------------------------------------ shipped names


def test_every_verb_that_takes_a_scenario_takes_a_shipped_name(tmp_path, capsys):
    assert shipped_names() == sorted(p.stem for p in SCENARIOS)
    assert scenario_source("case2_feedforward_cnn").samefile(CASE2)
    assert scenario_source("case2_feedforward_cnn.yaml").samefile(CASE2)
    own = tmp_path / "case2_feedforward_cnn.yaml"  # a file of that name wins where it is
    own.write_text(CASE2.read_text())
    assert scenario_source(own) == own and scenario_source("case2_feedforward_cnn.yaml", tmp_path) == own
    # run and --print-scenario
    assert _printed(run_cli, ["case2_feedforward_truth", "--print-scenario"])["name"] == "case2_feedforward_truth"
    # a sweep's base
    doc = {"name": "s", "base": "case3_integral_reconstructor", "grid": {"plant.disturbance_case": [2, 3]}}
    spec = parse_sweep(doc, "s.yaml", tmp_path)
    assert spec.base["name"] == "case3_integral_reconstructor" and len(expand(spec)) == 2
    # the Python API
    assert heli_sil.load_scenario("case1_feedforward_truth").name == "case1_feedforward_truth"


def test_a_name_that_is_neither_a_file_nor_shipped_is_one_line_listing_the_shipped(tmp_path, capsys):
    capsys.readouterr()
    assert run_cli.main(["case9_nothing", "--print-scenario"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "case9_nothing: neither a file nor a shipped scenario" in err[0]
    assert all(name in err[0] for name in shipped_names())
    with pytest.raises(ScenarioError, match="neither a file nor a shipped scenario; shipped: case1_feedforward_cnn"):
        heli_sil.load_scenario("case9_nothing")
    with pytest.raises(Exception, match=r"field 'base': scenario case9_nothing: neither a file"):
        parse_sweep({"name": "s", "base": "case9_nothing"}, "s.yaml", tmp_path)
    # a path with a directory part is read as given, and the failure names it
    assert run_cli.main([str(tmp_path / "missing.yaml"), "--print-scenario"]) == 3
    assert "missing.yaml: cannot read" in capsys.readouterr().err
