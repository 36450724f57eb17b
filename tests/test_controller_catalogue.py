"""The controller contract and catalogue: the built-ins are an explicit table, third-party controllers come
from the ``heli_sil.controllers`` entry-point group (proved with ``examples/controller_plugin`` declared through
a distribution's metadata on a temporary path, as the estimator plug-in is), options are validated, and a
controller that raises or returns a non-finite PWM is named."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from heli_common.params import HeliParams, PwmLimits
from heli_common.paramspec import ParameterValidationError
from heli_common.signals import Command, Estimate, Measurement
from heli_controller.core.catalogue import (
    BUILTIN_CONTROLLERS,
    ENTRY_POINT_GROUP,
    ControllerPluginError,
    controller_entry,
    discover_plugins,
    known_controllers,
    make_controller,
)
from heli_controller.core.contract import ControllerEntry, ControllerFault, ControllerSetup, control_step
from heli_controller.core.lqr import LQR_OPTIONS, gain_schedule, lqr_law
from heli_controller.core.pid import pid_axis_gains, pid_law
from heli_controller.core.reference import ReferencePoint
from heli_controller.core.references import ReferenceSpec
from heli_sim.scenario import ScenarioError, load_scenario
from heli_sim.scenario_run import run_inprocess

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_DIR = ROOT / "examples" / "controller_plugin"
CASE2_TRUTH = ROOT / "bringup" / "scenarios" / "case2_feedforward_truth.yaml"
TS = 0.01


@pytest.fixture
def plugin_on_path(tmp_path, monkeypatch):
    """The example plug-in as if pip-installed: its module and a dist-info with its entry points."""
    dist = tmp_path / "heli_controller_plugin_example-0.1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: heli-controller-plugin-example\nVersion: 0.1.0\n", encoding="utf-8"
    )
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nexample_pd = heli_controller_plugin_example:ENTRY\n", encoding="utf-8"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(EXAMPLE_DIR))
    return tmp_path


def _point(name: str, value: str):
    from importlib import metadata

    return metadata.EntryPoint(name, value, ENTRY_POINT_GROUP)


def test_builtins_are_explicit():
    assert list(BUILTIN_CONTROLLERS) == ["feedforward_estimates", "integral_reconstructor", "pid", "lqr"]
    assert [n for n, e in BUILTIN_CONTROLLERS.items() if not e.reads_estimate] == ["integral_reconstructor"]


def test_unknown_controller_and_option_are_named_with_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown controller 'mpc'.*'lqr'.*'pid'"):
        controller_entry("mpc")
    with pytest.raises(ParameterValidationError, match=r"unknown option\(s\) \['kp'\]; known: \['anti_windup'"):
        controller_entry("pid").resolve_options({"kp": 1.0})
    with pytest.raises(ScenarioError, match=r"field 'controller.name': unknown controller 'mpc'"):
        load_scenario(CASE2_TRUTH, replace={"controller": {"name": "mpc"}})
    with pytest.raises(ScenarioError, match=r"controller 'lqr': unknown option\(s\) \['q'\]"):
        load_scenario(CASE2_TRUTH, replace={"controller": {"name": "lqr", "options": {"q": 1.0}}})
    with pytest.raises(ScenarioError, match=r"'omega_theta_rad_s' = -1.0 is below its minimum"):
        load_scenario(CASE2_TRUTH, replace={"controller": {"name": "pid", "options": {"omega_theta_rad_s": -1.0}}})


def test_legacy_scheme_field_is_the_catalogue_entry(tmp_path):
    legacy_file = tmp_path / "legacy.yaml"  # the shipped file as it was written before the name form
    legacy_file.write_text(
        CASE2_TRUTH.read_text().replace("  name: feedforward_estimates", "  scheme: feedforward_estimates")
    )
    with pytest.warns(FutureWarning, match="legacy controller form"):
        legacy = load_scenario(legacy_file)
    new = load_scenario(CASE2_TRUTH, replace={"controller": {"name": "feedforward_estimates"}})
    assert legacy.config.controller_choice == new.config.controller_choice
    assert legacy.config.controller == new.config.controller


def test_entry_point_plugin_is_discovered_and_runs_in_process(plugin_on_path):
    assert "example_pd" in known_controllers()
    s = load_scenario(
        CASE2_TRUTH,
        {"duration_s": 20.0},
        replace={"controller": {"name": "example_pd", "options": {"kp_theta": 12.0}}},
    )
    assert s.config.controller is None and s.config.controller_choice.options["kp_theta"] == 12.0
    from heli_sim.batched import unsupported_reason

    assert "controller 'example_pd' is not batched" in unsupported_reason(s.config)  # sweeps run it in process
    record = run_inprocess(s.config)
    e_theta = np.asarray(record.tracking["e_theta_rad"])
    assert len(e_theta) == 2000 and np.all(np.isfinite(e_theta))
    assert abs(e_theta[-100:]).max() < 0.05  # the PD holds the pitch at θ*


def test_plugin_without_the_path_is_not_known():
    assert "example_pd" not in known_controllers()


def test_malformed_plugins_are_named(plugin_on_path):
    with pytest.raises(ControllerPluginError, match="'broken'.*failed to load"):
        discover_plugins([_point("broken", "no_such_module_xyz:ENTRY")])
    with pytest.raises(ControllerPluginError, match="not a ControllerEntry"):
        discover_plugins([_point("bad", "heli_controller_plugin_example:NAME")])
    with pytest.raises(ControllerPluginError, match="names its entry 'example_pd'"):
        discover_plugins([_point("other_name", "heli_controller_plugin_example:ENTRY")])
    with pytest.raises(ControllerPluginError, match="would replace a built-in"):
        discover_plugins([_point("pid", "heli_controller_plugin_example:ENTRY")])


class _Faulty:
    name = "faulty"
    reads_estimate = False

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def reset(self) -> None:
        pass

    def step(self, measurement, estimate, reference):
        if self.mode == "raise":
            raise ZeroDivisionError("division by zero")
        return Command(measurement.step, measurement.t_s, math.nan, 0.0)


def _measurement(step: int = 3) -> Measurement:
    return Measurement(step, step * TS, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_a_controller_that_raises_or_returns_nan_is_named():
    with pytest.raises(ControllerFault, match=r"controller 'faulty' raised ZeroDivisionError at step 3"):
        control_step(_Faulty("raise"), ReferenceSpec(), _measurement(), None)
    with pytest.raises(ControllerFault, match=r"controller 'faulty' returned non-finite u_theta_pwm = nan at step 3"):
        control_step(_Faulty("nan"), ReferenceSpec(), _measurement(), None)


def test_gpi_entries_equal_the_controller_core():
    """The catalogue's feedforward-GPI is the Controller of heli_controller.core.controller, unchanged."""
    from heli_controller.core.controller import Controller, ControllerConfig

    p = HeliParams()
    core = Controller(ControllerConfig(ts_s=TS), p)
    wrapped = make_controller("feedforward_estimates", ControllerSetup(TS, p))
    for k in range(50):
        m = Measurement(k, k * TS, 0.9 - 0.01 * k, 0.001 * k, 0.0, 0.0, 0.0, 0.0)
        est = Estimate(k, k * TS, -0.008, 0.0003, -0.01, 0.001, "truth", True)
        a, ta = core.step(m, est)
        b, tb = control_step(wrapped, ReferenceSpec(), m, est)
        assert a == b and ta == tb


@pytest.mark.parametrize("law", ["pid", "lqr"])
def test_baseline_laws_over_a_run_axis_equal_their_scalar_form(law):
    """One definition: the (N,) call gives, per run, the numbers of N scalar calls."""
    rng = np.random.default_rng(3)
    p, lim = HeliParams(), PwmLimits(-4.0, 4.0, -4.0, 4.0)
    n = 7
    x = [rng.normal(0, s, n) for s in (0.5, 0.3, 2.0, 1.0, 0.2, 0.1)]
    theta = rng.uniform(-1, 1, n)
    if law == "pid":
        gt, gp = pid_axis_gains(p, 4.0, 2.0)
        gravity = p.m_h_kg * p.g_m_s2 * p.l_cm_m * np.cos(theta)
        batch = pid_law(p, lim, TS, gravity, *x, gt, gp, True)
        scalar = [pid_law(p, lim, TS, float(gravity[i]), *(float(v[i]) for v in x), gt, gp, True) for i in range(n)]
    else:
        sched = gain_schedule(p, TS, {s.name: s.default for s in LQR_OPTIONS})
        batch = lqr_law(p, lim, TS, sched.at(theta), theta, tuple(x), True)
        scalar = [
            lqr_law(p, lim, TS, sched.at(float(theta[i])), float(theta[i]), tuple(float(v[i]) for v in x), True)
            for i in range(n)
        ]
    for j in range(6):
        np.testing.assert_allclose(batch[j], [s[j] for s in scalar], rtol=1e-13, atol=1e-13)
    assert np.any(np.abs(batch[2]) > 4.0)  # some runs saturate, so the anti-windup path is exercised


def test_pid_anti_windup_freezes_the_integrator_only_when_pushing_into_the_limit():
    p, lim = HeliParams(), PwmLimits(-5.0, 5.0, -5.0, 5.0)
    gt, gp = pid_axis_gains(p, 4.0, 2.0)
    # e_θ > 0 with U_θ below its lower limit: the integral would push U_θ further down -> frozen.
    out = pid_law(p, lim, TS, 0.0, 2.0, 0.0, 0.0, 0.0, 0.5, 0.0, gt, gp, True)
    assert out[2] < -5.0 and out[4] == 0.5
    out = pid_law(p, lim, TS, 0.0, 2.0, 0.0, 0.0, 0.0, 0.5, 0.0, gt, gp, False)
    assert out[4] == pytest.approx(0.5 + TS * 2.0)


def test_reference_kinds(tmp_path):
    steps = ReferenceSpec.from_parameters(
        ReferenceSpec().to_parameters()
        | {
            "reference.kind": "steps",
            "reference.steps.t_s": [0.0, 10.0],
            "reference.steps.theta_rad": [-0.5, 0.1],
            "reference.steps.psi_rad": [0.0, 0.2],
        }
    )
    assert steps.evaluate(9.99)[0] == ReferencePoint(-0.5, 0.0, 0.0) and steps.evaluate(10.0)[1].pos_rad == 0.2
    csv = tmp_path / "ref.csv"
    csv.write_text("t_s,theta_rad,psi_rad\n0,0,0\n10,1,-1\n", encoding="utf-8")
    s = load_scenario(CASE2_TRUTH, {"reference": {"kind": "csv", "path": str(csv)}})
    theta, psi = s.config.controller_choice.reference.evaluate(2.5)
    assert theta == ReferencePoint(0.25, 0.1, 0.0) and psi.pos_rad == pytest.approx(-0.25)
    sin = load_scenario(
        CASE2_TRUTH, {"reference": {"kind": "sinusoid", "theta": {"amplitude_rad": 0.1, "frequency_hz": 0.5}}}
    )
    th = sin.config.controller_choice.reference.evaluate(0.5)[0]
    assert th.pos_rad == pytest.approx(-0.25 + 0.1) and th.vel_rad_s == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ScenarioError, match=r"field 'reference.kind' must be one of"):
        load_scenario(CASE2_TRUTH, {"reference": {"kind": "ramp"}})
    with pytest.raises(ScenarioError, match=r"reference csv .*missing.csv: cannot read"):
        load_scenario(CASE2_TRUTH, {"reference": {"kind": "csv", "path": str(tmp_path / "missing.csv")}})
    run = run_inprocess(
        load_scenario(CASE2_TRUTH, {"duration_s": 2.0, "reference": {"kind": "csv", "path": str(csv)}}).config
    )
    np.testing.assert_allclose(np.asarray(run.tracking["theta_ref_rad"])[:3], [0.0, 0.001, 0.002])


def test_an_entry_may_not_reuse_a_common_parameter_name():
    with pytest.raises(ValueError, match="reuses a common parameter name"):
        ControllerEntry(
            "x", lambda setup: None, "", False, options=(controller_entry("pid").options[0].__class__("ts_s", 0.1, ""),)
        )
