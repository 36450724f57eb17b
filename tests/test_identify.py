"""The grey-box identification core (heli_sim.grey_box, issue 24): its simulation is the plant's, the true
parameters of a perturbed rig are recovered within their 95 % intervals on exact and on realistic encoders
with rotor lag, a held-out run is fitted ≥ 95 %, the scale invariance of eq. (6) shows as "not identified by
this data", and the data reader and the settings refuse bad input in one line. The shipped identification
experiment is the generator's output. (The command line and its files: tests/test_identify_cli.py.)"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from heli_common.params import HeliParams
from heli_common.sensing import ActuatorConfig
from heli_plant.core.simulator import PlantConfig, PlantSimulator
from heli_sim.grey_box import (
    IDENTIFIABLE,
    SCALE_PARAMETERS,
    Experiment,
    FitSettings,
    IdentificationError,
    fit,
    fit_percent,
    validate,
)
from heli_sim.grey_box_sim import segment_starts, simulate_batch
from heli_sim.identify_data import experiments_from_tables
from heli_sim.identify_experiment import SHIPPED_SEED, SHIPPED_SPAN_S, identification_steps
from heli_sim.identify_report import not_identified_line
from heli_sim.identify_rigs import experiment_scenario, hidden_rig, record_experiment, rig_record

RIG_SEED = 1
FIT_S = 30.0  # two runs of 30 s: what the tests can afford; the shipped experiment is 120 s


@pytest.fixture(scope="module")
def rig():
    return hidden_rig(RIG_SEED)


@pytest.fixture(scope="module")
def runs(rig):
    """(fit runs, held-out run) of the rig: realistic encoders and rotors, three excitations."""
    seeds = (SHIPPED_SEED, SHIPPED_SEED + 1, SHIPPED_SEED + 2)
    exps = [
        record_experiment(rig_record(rig, experiment_scenario(FIT_S, identification_steps(seed=s))), f"steps{s}")
        for s in seeds
    ]
    return exps[:2], exps[2]


def _within(result, truth):
    return {n: result.intervals95[n][0] <= truth[n] <= result.intervals95[n][1] for n in result.free}


def test_the_fit_simulates_with_the_plant_s_kernel():
    """One segment from the plant's initial state, the plant's applied PWM: the fit's simulation is the
    plant's own integration (the same kernel, the same numbers), with the rotor lag on."""
    params = dataclasses.replace(HeliParams(), k_pp=0.7, b_psi_nms_rad=0.25)
    actuators = ActuatorConfig(0.02, 0.03)
    plant = PlantSimulator(params, PlantConfig(theta0_rad=-0.4, actuators=actuators))
    rng = np.random.default_rng(3)
    theta, psi, applied = [], [], []
    for k in range(600):
        m = plant.measurement()
        theta.append(m.theta_rad)
        psi.append(m.psi_rad)
        applied.append((m.u_theta_pwm, m.u_psi_pwm))
        plant.advance(20.0 + 15.0 * rng.standard_normal() - 40.0 * (m.theta_rad + 0.4), 10.0 * np.sin(0.02 * k))
    u = np.array(applied[1:] + applied[-1:])
    out = np.empty((1, 600, 2))
    x0 = np.array([[[-0.4, 0.0, 0.0, 0.0]]])
    c = params.constants[None]
    simulate_batch(
        u, np.array([0, 600]), np.array([0]), x0, np.zeros((1, 2)), c,
        np.array([[params.b_theta_nms_rad, params.b_psi_nms_rad]]), np.array([[0.02, 0.03]]), 0.001, 10, 0.01, out,
    )  # fmt: skip
    assert np.max(np.abs(out[0] - np.column_stack([theta, psi]))) < 1e-12


def test_segments_cover_the_experiment():
    assert segment_starts(1000, 200).tolist() == [0, 200, 400, 600, 800]
    assert segment_starts(1050, 200).tolist() == [0, 200, 400, 600, 800]  # a short tail joins the last
    assert segment_starts(1150, 200).tolist() == [0, 200, 400, 600, 800, 1000]


@pytest.mark.slow
def test_realistic_encoders_and_rotor_lag_recovered_within_their_intervals(rig, runs):
    fitting, held_out = runs
    result = fit(fitting, FitSettings())
    truth = rig.truth()
    assert set(result.free) == set(IDENTIFIABLE)
    within = _within(result, truth)
    assert all(within.values()), {n: (result.values[n], truth[n], result.intervals95[n]) for n in result.free}
    assert result.not_identified == ()
    assert all(result.relative_halfwidth(n) < 0.1 for n in result.free)
    assert all(np.all(f >= 95.0) for f in result.fit_percent)
    # the residual is the encoders' quantisation: (2π/N)/√12 per axis, to 15 %
    q = 2 * np.pi / np.array(rig.counts) / np.sqrt(12.0)
    assert np.all(np.abs(result.sigma / q - 1.0) < 0.15)
    held = validate(result.model, [held_out])
    assert np.all(held.fit_percent[0] >= 95.0)


@pytest.mark.slow
def test_exact_encoders_recovered_within_their_intervals(rig):
    exp = record_experiment(rig_record(rig, experiment_scenario(FIT_S), exact=True), "exact")
    result = fit([exp], FitSettings())
    truth = rig.truth()
    assert all(_within(result, truth).values())
    assert all(abs(result.values[n] / truth[n] - 1.0) < 1e-6 for n in result.free)


@pytest.mark.slow
def test_freeing_m_h_and_l_cm_names_what_the_data_cannot_separate(rig, runs):
    fitting, _ = runs
    short = [dataclasses.replace(e, theta=e.theta[:1501], psi=e.psi[:1501], u=e.u[:1501]) for e in fitting[:1]]
    result = fit(short, FitSettings(free=IDENTIFIABLE + SCALE_PARAMETERS))
    # every torque constant, friction and inertia scales with m_h (L_cm is the ratio m L² / m g L: identified)
    scaled = {
        "m_h_kg",
        "j_eq_p_kgm2",
        "j_eq_y_kgm2",
        "k_pp",
        "k_yp",
        "k_yy",
        "k_py",
        "b_theta_nms_rad",
        "b_psi_nms_rad",
    }
    assert set(result.not_identified) == scaled
    i, j = result.free.index("m_h_kg"), result.free.index("k_pp")
    assert abs(result.correlation[i, j]) > 0.99
    line = not_identified_line(result)
    assert "\n" not in line and line.startswith("not identified by this data: ") and "m_h_kg" in line


def test_fit_percent():
    y = np.column_stack([np.sin(np.linspace(0, 6, 100)), np.cos(np.linspace(0, 6, 100))])
    assert np.allclose(fit_percent(y, y), 100.0)
    assert np.allclose(fit_percent(y, np.tile(y.mean(axis=0), (100, 1))), 0.0)


def test_a_parameter_fixed_outside_its_bounds_is_one_line():
    with pytest.raises(IdentificationError, match=r"^--fix k_py=5 is outside its bounds \[0\.00329, 0\.329\]$"):
        FitSettings().check_fixed({"k_py": 5.0})
    with pytest.raises(IdentificationError, match="cannot free"):
        FitSettings(free=("r_p_m",))
    with pytest.raises(IdentificationError, match="start value k_pp"):
        FitSettings(bounds={"k_pp": (1.0, 2.0)})


@pytest.mark.slow
def test_a_diverging_fit_is_an_error():
    rng = np.random.default_rng(0)
    n = 401
    noise = Experiment(
        "noise", 0.3 * rng.standard_normal(n), 0.3 * rng.standard_normal(n), 20 * rng.standard_normal((n, 2)), 0.01
    )
    with pytest.raises(IdentificationError, match="the fit diverged"):
        fit([noise], FitSettings())


def test_gaps_in_the_steps_cut_a_recording_into_experiments():
    n = 700
    steps = np.delete(np.arange(n), [300, 301])
    t = steps * 0.01
    cols = {
        "step": steps,
        "t_s": t,
        "theta_rad": np.sin(t),
        "psi_rad": np.cos(t),
        "u_theta_pwm": t.copy(),
        "u_psi_pwm": -t,
    }
    exps, ts, n_samples, _, dropped = experiments_from_tables("rec", cols, None, min_duration_s=2.0)
    assert ts == pytest.approx(0.01) and n_samples == n - 2 and dropped == 0
    assert [e.n for e in exps] == [300, 398] and [e.name for e in exps] == ["rec#0", "rec#1"]
    # the input of sample k is the PWM applied over [t_k, t_k+1): the next measurement's
    assert exps[0].u[0, 0] == pytest.approx(0.01) and exps[1].lag0 == pytest.approx((3.02, -3.02))
    with pytest.raises(IdentificationError, match="stamps are not k·Ts"):
        experiments_from_tables("bad", cols | {"t_s": t + np.where(steps == 500, 0.003, 0.0)}, None)


def test_the_shipped_experiment_is_the_generator_s(repo_root):
    data = yaml.safe_load((repo_root / "bringup/scenarios/identification_steps.yaml").read_text())
    assert data["reference"] == identification_steps(SHIPPED_SPAN_S, SHIPPED_SEED)
    assert data["ts_s"] == 0.01 and data["plant"]["disturbance_case"] == 1
    assert data["controller"]["name"] == "pid"
    ref = data["reference"]
    assert max(ref["t_s"]) > SHIPPED_SPAN_S - 2.0 and data["duration_s"] <= SHIPPED_SPAN_S
