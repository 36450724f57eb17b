"""``heli-sil tune``: a bad tune file is one line and exit 3, a tuning killed by SIGKILL goes on where it stopped
(the trial it was running failed and run again with the same values, its stored runs reused, no trial counted
twice), a plug-in controller with declared ranges is tuned (the example plug-in), the GPI's pole
parametrisation is always Hurwitz, and a tuned value at the edge of its range gets the report's warning.

Every tuning here is tiny: 2 plants of 6 s (metrics from 2 s), 1-3 trials.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from heli_controller.core.controller import GAIN_RANGE
from heli_controller.core.gpi import PSI_GAINS_TABLE1, THETA_GAINS_TABLE1, GpiGains
from heli_controller.core.gpi_poles import (
    POLE_PARAMS,
    TABLE1_POLES,
    gains_from_poles,
    pole_options,
    poles_of,
    unstable_roots,
)
from heli_sweep.table import ResultsTable
from heli_sweep.tune_spec import TuneError, edge_warnings, load_tune

ROOT = Path(__file__).resolve().parents[1]
CASE2_TRUTH = ROOT / "bringup" / "scenarios" / "case2_feedforward_truth.yaml"
EXAMPLE_DIR = ROOT / "examples" / "controller_plugin"
CLI = [sys.executable, "-m", "heli_sil", "tune"]


def tiny(tmp_path: Path, name: str = "tiny", **fields: object) -> Path:
    """A tune file of the PID + Kalman on 2 plants of 6 s (window from 2 s), normalised by the oracle."""
    doc: dict[str, object] = {
        "name": name,
        "controller": "pid",
        "estimator": "kalman",
        "tune": {"omega_theta_rad_s": {"range": [1.0, 30.0]}, "omega_psi_rad_s": {"range": [1.0, 30.0]}},
        "plants": {
            "base": str(CASE2_TRUTH),
            "set": {"duration_s": 6.0},
            "random": {"samples": 2, "seed": 5, "axes": {"friction_scale": {"uniform": [0.8, 1.2]}}},
            "metrics": {"window_start_s": 2.0},
        },
        "objective": {"reference": {"controller": "feedforward_estimates", "estimator": "truth"}},
        "budget": {"trials": 3, "parallel": 1},
        "sampler": {"seed": 1, "startup_trials": 2},
    }
    doc.update(fields)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def tune_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=300, env=env)


def trials_of(out: Path, name: str) -> list:
    import optuna

    return optuna.load_study(study_name=name, storage=f"sqlite:///{out / 'tune.db'}").get_trials(deepcopy=False)


# --- bad tune files -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        ({"tune": {"omega_theta": {}}}, "field 'tune.omega_theta': controller 'pid' has no option 'omega_theta'"),
        (
            {"tune": {"omega_theta_rad_s": {"range": [0.01, 50.0]}}},
            "field 'tune.omega_theta_rad_s.range' = [0.01, 50.0] is outside the option's range [0.05, 100]",
        ),
        ({"budget": {"trials": 0}}, "field 'budget.trials' = 0 must be in [1,"),
    ],
    ids=["unknown-option", "range-outside-the-spec", "empty-budget"],
)
def test_a_bad_tune_file_is_one_line_exit_3(tmp_path, fields, needle):
    proc = tune_cli(str(tiny(tmp_path, **fields)), "--dry-run")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"error: tune {tmp_path / 'tiny.yaml'}: "), lines[0]
    assert needle in lines[0], lines[0]


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        ({"budget": {}}, "field 'budget.trials' is required"),
        ({"tune": {}}, "field 'tune' names no option to tune"),
        (
            {"tune": {"omega_theta_rad_s": {"range": [1.0, 5.0], "step": 1}}},
            "unknown field(s) ['tune.omega_theta_rad_s.step']",
        ),
        ({"tune": {"omega_theta_rad_s": {"range": [5.0, 1.0]}}}, "needs low < high"),
        ({"tune": {"anti_windup": {"range": [0, 1]}}}, "a categorical option takes 'choices'"),
        ({"parametrisation": "poles"}, "controller 'pid' has no parametrisation 'poles'"),
        (
            {
                "controller": "feedforward_estimates",
                "estimator": "cnn",
                "parametrisation": "poles",
                "tune": {"theta.bandwidth_rad_s": {"range": [0.1, 10.0]}},
            },
            "is outside the option's range [0.5, 50]",
        ),
        (
            {
                "controller": "feedforward_estimates",
                "estimator": "cnn",
                "parametrisation": "poles",
                "options": {"theta_gains.k3": 1.0},
                "tune": {"psi.zeta_fast": {}},
            },
            "parametrisation 'poles' sets it",
        ),
        ({"options": {"omega_theta_rad_s": 3.0}}, "the option is tuned"),
        ({"estimator": None}, "the tuned controller: point 0 (friction_scale="),
        ({"controller": "no_such"}, "field 'controller': unknown controller 'no_such'"),
        ({"objective": {"aggregate": "median"}}, "field 'objective.aggregate' must be one of ['mean', 'cvar']"),
        ({"objective": {"metrics": ["iae_theta"]}}, "field 'objective.metrics' must be a non-empty list"),
        ({"plants": None}, "field 'plants' is required"),
        ({"plants": {"base": str(CASE2_TRUTH), "set": {"estimator": "cnn"}}}, "field 'plants.set.estimator'"),
        ({"plants": {"base": str(CASE2_TRUTH), "grid": {"plant.disturbance_case": []}}}, "field 'plants': field 'grid"),
        ({"plants": "no_such_plants.yaml"}, "field 'plants': plants"),
        ({"backend": "gpu"}, "field 'backend' must be one of"),
        ({"sampler": {"seed": -1}}, "field 'sampler.seed' = -1 must be in"),
    ],
)
def test_tune_file_mistakes_name_the_field(tmp_path, fields, needle):
    with pytest.raises(TuneError) as err:
        load_tune(tiny(tmp_path, **fields))
    message = str(err.value)
    assert message.startswith(f"tune {tmp_path / 'tiny.yaml'}: ") and "\n" not in message, message
    assert needle in message, message


def test_ranges_default_to_the_paramspec_bounds_log_when_positive_and_wide(tmp_path):
    spec = load_tune(
        tiny(tmp_path, tune={"omega_theta_rad_s": {}, "anti_windup": {}, "omega_psi_rad_s": {"range": [2.0, 8.0]}})
    )
    by = {t.name: t for t in spec.tunables}
    assert (by["omega_theta_rad_s"].low, by["omega_theta_rad_s"].high, by["omega_theta_rad_s"].log) == (
        0.05,
        100.0,
        True,
    )
    assert not by["omega_psi_rad_s"].log  # positive but narrow
    assert by["anti_windup"].kind == "categorical" and by["anti_windup"].choices == (False, True)


# --- resume after SIGKILL -------------------------------------------------------------------------------------


@pytest.mark.slow  # three tuning processes, each importing the stack (~3 s idle, ~10 s under load)
def test_a_killed_tuning_resumes_and_counts_no_trial_twice(tmp_path):
    path, out = tiny(tmp_path), tmp_path / "out"
    env = dict(os.environ, HELI_SIL_TUNE_FAULT_KILL="1")  # SIGKILL once trial 1 runs and its runs are stored
    killed = tune_cli(str(path), "--out", str(out), "--jobs", "1", "--no-progress", env=env)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    before = trials_of(out, "tiny")
    assert [t.state.name for t in before] == ["COMPLETE", "RUNNING"]
    stored = {r["run_id"] for r in ResultsTable(out).rows()}
    assert len(stored) == 2 + 2 + 2  # the reference's, trial 0's and the killed trial 1's runs

    again = tune_cli(str(path), "--out", str(out), "--jobs", "1", "--no-progress")
    assert again.returncode == 0, again.stderr
    assert "trial(s) [1] of a process that is gone failed and run again" in again.stdout
    assert "3 of 3 trials complete (2 now, 2 runs)" in again.stdout  # the retry reused trial 1's runs
    after = trials_of(out, "tiny")
    states = [t.state.name for t in after]
    assert states == ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"]
    retry = after[2]
    assert retry.system_attrs["failed_trial"] == 1 and retry.params == before[1].params
    complete = [t for t in after if t.state.name == "COMPLETE"]
    assert len(complete) == 3 and len({tuple(sorted(t.params.items())) for t in complete}) == 3
    rows = ResultsTable(out).rows()
    assert len(rows) == len({r["run_id"] for r in rows}) == 2 + 3 * 2
    assert set(retry.user_attrs["run_ids"]) <= stored
    best = yaml.safe_load((out / "best.yaml").read_text(encoding="utf-8"))
    assert best["controller"]["name"] == "pid" and best["estimator"] == "kalman"
    assert (out / "report" / "report.md").is_file() and (out / "report" / "history.png").is_file()


# --- a plug-in controller --------------------------------------------------------------------------------------


@pytest.mark.slow  # two tuning processes
def test_the_example_plugin_with_declared_ranges_is_tuned(tmp_path):
    dist = tmp_path / "site" / "heli_controller_plugin_example-0.1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: heli-controller-plugin-example\nVersion: 0.1.0\n")
    (dist / "entry_points.txt").write_text(
        "[heli_sil.controllers]\nexample_pd = heli_controller_plugin_example:ENTRY\n", encoding="utf-8"
    )
    path = tiny(
        tmp_path,
        name="plugin",
        controller="example_pd",
        tune={"kp_theta": {"range": [2.0, 50.0]}, "kd_psi": {}},  # kd_psi: the plug-in's ParamSpec bounds
        budget={"trials": 2, "parallel": 2},
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "site"), str(EXAMPLE_DIR), env.get("PYTHONPATH", "")])
    out = tmp_path / "out"
    proc = tune_cli(str(path), "--out", str(out), "--jobs", "1", "--no-progress", env=env)
    assert proc.returncode == 0, proc.stderr
    trials = trials_of(out, "plugin")
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"]
    for t in trials:
        assert 2.0 <= t.params["kp_theta"] <= 50.0 and 0.0 <= t.params["kd_psi"] <= 1e4
    rows = ResultsTable(out).rows()
    tuned = [r for r in rows if r["scheme"] == "example_pd"]
    assert len(tuned) == 4 and {r["backend"] for r in tuned} == {"inprocess"}  # not batched: in process
    best = yaml.safe_load((out / "best.yaml").read_text(encoding="utf-8"))
    assert best["controller"]["name"] == "example_pd" and set(best["controller"]["options"]) == {"kp_theta", "kd_psi"}
    without = tune_cli(str(path), "--dry-run")  # without the plug-in installed: one line naming it
    assert without.returncode == 3 and "unknown controller 'example_pd'" in without.stderr


# --- the GPI by its poles ---------------------------------------------------------------------------------------


def test_the_pole_parametrisation_is_always_hurwitz_and_inside_the_gain_range():
    rng = np.random.default_rng(33)
    by_name = {s.name.split(".")[1]: s for s in POLE_PARAMS if s.name.startswith("theta.")}
    names = ("bandwidth_rad_s", "slow_ratio", "zeta_fast", "zeta_slow")
    corners = [[getattr(by_name[n], end) for n in names] for end in ("min_value", "max_value")]
    draws = [
        [float(np.exp(rng.uniform(np.log(by_name[n].min_value), np.log(by_name[n].max_value)))) for n in names]
        for _ in range(2000)
    ]
    for values in corners + draws:
        gains = gains_from_poles(*values)
        assert not unstable_roots(gains), (values, gains)
        assert all(GAIN_RANGE[0] <= getattr(gains, k) <= GAIN_RANGE[1] for k in ("k3", "k2", "k1", "k0")), values
        # the gains' own factorisation gives them back (real roots may pair differently: the same polynomial)
        again = gains_from_poles(**poles_of(gains))
        assert np.allclose(
            [getattr(again, k) for k in ("k3", "k2", "k1", "k0")],
            [getattr(gains, k) for k in ("k3", "k2", "k1", "k0")],
            rtol=1e-6,
        ), (values, again)


def test_the_pole_defaults_are_table1_and_the_33_check_still_refuses():
    options = pole_options({})
    for axis, table in (("theta", THETA_GAINS_TABLE1), ("psi", PSI_GAINS_TABLE1)):
        for k in ("k3", "k2", "k1", "k0"):
            assert options[f"{axis}_gains.{k}"] == pytest.approx(getattr(table, k), rel=1e-12)
        assert TABLE1_POLES[axis]["slow_ratio"] < 1.0
    assert not unstable_roots(THETA_GAINS_TABLE1) and not unstable_roots(PSI_GAINS_TABLE1)
    # positive gains whose (33) is not Hurwitz (K3 K2 K1 < K1² + K3² K0 fails Routh): refused as before
    assert unstable_roots(GpiGains(k3=1.0, k2=1.0, k1=10.0, k0=1.0))
    with pytest.raises(ValueError, match="slow_ratio must be <= 1"):
        gains_from_poles(5.0, 1.5, 1.0, 1.0)


def test_a_gpi_tune_file_tunes_hurwitz_gains(tmp_path):
    spec = load_tune(
        tiny(
            tmp_path,
            controller="feedforward_estimates",
            estimator="truth",
            parametrisation="poles",
            tune={"theta.bandwidth_rad_s": {}, "psi.zeta_slow": {"range": [0.5, 2.0]}},
        )
    )
    options = spec.options_of({"theta.bandwidth_rad_s": 40.0, "psi.zeta_slow": 0.5})
    theta = GpiGains(*(options[f"theta_gains.{k}"] for k in ("k3", "k2", "k1", "k0")))
    assert not unstable_roots(theta) and poles_of(theta)["bandwidth_rad_s"] == pytest.approx(40.0)
    points = spec.points(spec.method({"theta.bandwidth_rad_s": 40.0, "psi.zeta_slow": 0.5}))
    assert points[0].parsed.config.controller.theta_gains == theta


# --- the edge warning ------------------------------------------------------------------------------------------


def test_the_edge_warning_fires_within_2_percent_of_a_range_edge(tmp_path):
    spec = load_tune(
        tiny(tmp_path, tune={"omega_theta_rad_s": {"range": [1.0, 30.0]}, "omega_psi_rad_s": {"range": [1.0, 100.0]}})
    )
    assert edge_warnings(spec, {"omega_theta_rad_s": 15.0, "omega_psi_rad_s": 10.0}) == []
    (top,) = edge_warnings(spec, {"omega_theta_rad_s": 29.5, "omega_psi_rad_s": 10.0})
    assert top.startswith("omega_theta_rad_s = 29.5 lies within 2% of the upper edge of its range [1, 30]")
    # omega_psi is searched on a log scale: 1.08 is 1.7 % of the way from 1 to 100 there
    (low,) = edge_warnings(spec, {"omega_theta_rad_s": 15.0, "omega_psi_rad_s": 1.08})
    assert "lower edge" in low and "(log scale)" in low


def test_the_report_warns_of_a_best_value_at_an_edge(tmp_path):
    from heli_sweep.tune_report import write_report
    from heli_sweep.tune_study import TuneOptions, load_study, run_tuning

    spec = load_tune(tiny(tmp_path, budget={"trials": 1, "parallel": 1}))
    out = tmp_path / "out"
    out.mkdir()
    load_study(spec, out, create=True).enqueue_trial({"omega_theta_rad_s": 30.0, "omega_psi_rad_s": 10.0})
    outcome = run_tuning(spec, TuneOptions(out=out, jobs=1, progress=False))
    assert outcome.finished and outcome.best_trial == 0
    report, warnings = write_report(spec, out, load_study(spec, out))
    assert len(warnings) == 1 and warnings[0].startswith("omega_theta_rad_s = 30 lies within 2% of the upper edge")
    assert f"> **Warning:** {warnings[0]}" in report.read_text(encoding="utf-8")
