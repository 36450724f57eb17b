"""The batched engine (heli_sim.batched) against the scalar in-process loop: run i of a batch equals its scalar
run (and so the graph) to 1e-9 in every field of every table, for every scheme and estimator, with sensor and
actuator models on and off, in batches of mixed parameters; its streamed metrics equal heli_analysis.metrics;
a run that fails is a result, not an exception."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_analysis import metrics as mt
from heli_analysis.run_metrics import estimate_result
from heli_common.sensing import sensor_config
from heli_estimator.core.learned import LEARNED_KINDS
from heli_plant.core.sensors import NOISE_BLOCK, SensorBank, SensorModel
from heli_sim import batched
from heli_sim.batched import batch_key, run_batch, run_batched, unsupported_reason
from heli_sim.batched_metrics import MetricOptions
from heli_sim.scenario import load_scenario
from heli_sim.scenario_run import run_inprocess

TOL = 1e-9
ESTIMATORS = ("truth", "reconstructor", "cnn", "mlp", "dnn", "backward_difference", "levant", "kalman")
# Mixed physics per batch: cases 1-3, seeds, true friction, initial state, gains, sensors, actuators.
VARIANTS = (
    {"plant.disturbance_case": 1, "seed": 1},
    {"plant.disturbance_case": 2, "seed": 11, "plant.b_theta_nms_rad": 0.56, "sensors": {"preset": "realistic"}},
    {
        "plant.disturbance_case": 3,
        "seed": 3,
        "plant.b_psi_nms_rad": 0.41,
        "sensors": {"preset": "noisy"},
        "actuators": {"preset": "realistic"},
    },
    {
        "plant.disturbance_case": 2,
        "seed": 8,
        "plant.theta0_rad": 0.5,
        "controller": {"options": {"theta_gains": {"k3": 11.0}}},
        "actuators": {"tau_psi_s": 0.03},
    },
)


def _scenario(method: str, variant: dict, duration_s: float = 2.0, **extra):
    if method == "integral_reconstructor":
        over = {"controller.name": "integral_reconstructor", "estimator": None}
    else:
        options = {"allow_sensor_mismatch": True} if method in LEARNED_KINDS else {}
        over = {"estimator": {"name": method, "options": options}}
    return load_scenario(
        "bringup/scenarios/case2_feedforward_cnn.yaml", {**variant, **over, "duration_s": duration_s, **extra}
    )


def _max_diff(ref, rec) -> float:
    worst = 0.0
    ref_tables, got_tables = ref.tables(), rec.tables()
    assert set(ref_tables) == set(got_tables)
    for topic, table in ref_tables.items():
        other = got_tables[topic]
        assert set(table) == set(other), topic
        for name in table:
            a, b = np.asarray(table[name]), np.asarray(other[name])
            assert a.shape == b.shape, (topic, name)
            if a.dtype.kind in "fiub":
                worst = max(worst, float(np.max(np.abs(a.astype(float) - b.astype(float)))) if a.size else 0.0)
            else:
                assert (a == b).all(), (topic, name)
    return worst


@pytest.fixture(autouse=True)
def _repo_cwd(repo_root, monkeypatch):
    monkeypatch.chdir(repo_root)


def test_every_scheme_and_estimator_equals_the_scalar_loop_in_a_mixed_batch():
    scenarios = [_scenario(m, v) for m in (*ESTIMATORS, "integral_reconstructor") for v in VARIANTS]
    scenarios.append(
        _scenario(
            "cnn",
            VARIANTS[1],
            shadow_estimators=["kalman", "levant", {"name": "mlp", "options": {"allow_sensor_mismatch": True}}],
        )
    )
    results = run_batched([s.config for s in scenarios], trajectories=True)
    for s, r in zip(scenarios, results, strict=True):
        assert r.ok, (s.name, r.error)
        diff = _max_diff(run_inprocess(s.config, s.mapping()), r.record)
        assert diff <= TOL, (s.config.estimator, s.mapping().get("plant"), diff)


def test_exact_paths_are_bitwise_equal():
    """Plant, sensors, actuators, disturbances, controller and the classical estimators repeat the scalar
    arithmetic operation for operation: no difference at all."""
    scenarios = [
        _scenario(m, v, 3.0)
        for m in ("truth", "reconstructor", "backward_difference", "levant", "kalman", "integral_reconstructor")
        for v in VARIANTS
    ]
    results = run_batched([s.config for s in scenarios], trajectories=True)
    for s, r in zip(scenarios, results, strict=True):
        assert _max_diff(run_inprocess(s.config, s.mapping()), r.record) == 0.0, s.name


def test_20_s_runs_across_case_2_edges_with_lag_slew_and_noisy_delayed_encoders_are_bitwise():
    """Runs of 20 s crossing case-2 step edges (the first at 5–8 s, shortened gaps), rotor lag, slew limit,
    noisy delayed encoders, every estimator (the learned ones through the scalar row kernel,
    ``exact_learned``): the batched engine is the scalar loop bit for bit, shadows included."""
    hard = {
        "sensors": {"preset": "noisy"},
        "actuators": {"preset": "realistic"},
        "plant.disturbance_gap_min_s": 1.0,
        "plant.disturbance_gap_max_s": 2.0,
    }
    scenarios = [
        _scenario(m, {**hard, "plant.disturbance_case": 2, "seed": 30 + i}, 20.0)
        for i, m in enumerate((*ESTIMATORS, "integral_reconstructor"))
    ]
    scenarios.append(
        _scenario(
            "kalman",
            {**hard, "plant.disturbance_case": 2, "seed": 41},
            20.0,
            shadow_estimators=[
                "levant",
                "backward_difference",
                {"name": "cnn", "options": {"allow_sensor_mismatch": True}},
            ],
        )
    )
    for s in scenarios:
        steps = s.config.plant.simulator().disturbance.steps
        assert any(0.0 < t < 20.0 for start, end, _ in steps for t in (start, end)), s.name
    results = run_batched([s.config for s in scenarios], trajectories=True, exact_learned=True)
    for s, r in zip(scenarios, results, strict=True):
        assert r.ok, (s.name, r.error)
        assert _max_diff(run_inprocess(s.config, s.mapping()), r.record) == 0.0, s.config.estimator


# Per-run plant models in one batch, and a nominal model the plant does not have (shared by the batch):
# inertias, torque constants, mass and arm of the plant differ run to run (docs/decisions.md#plant-and-nominal-model).
NOMINAL = {"nominal_model": {"j_eq_p_kgm2": 0.1, "k_pp": 0.76, "k_yy": -0.53, "b_theta_nms_rad": 0.75}}
PLANTS = (
    {"plant.model.j_eq_p_kgm2": 0.085, "plant.model.k_pp": 0.82, "seed": 1},
    {"plant.model.j_eq_y_kgm2": 0.11, "plant.model.k_yy": -0.45, "plant.model.k_yp": 0.16, "seed": 2},
    {"plant.model.m_h_kg": 1.1, "plant.model.l_cm_m": 0.17, "plant.model.k_py": 0.04, "seed": 3},
    {"plant.model.j_eq_p_kgm2": 0.1, "plant.model.k_pp": 0.76, "plant.model.k_yy": -0.53, "seed": 4},
)


@pytest.mark.parametrize(
    "method", ["truth", "reconstructor", "kalman", "levant", "backward_difference", "cnn", "integral_reconstructor"]
)
def test_per_run_plant_models_with_a_nominal_model_in_one_batch_are_bitwise_the_scalar_loop(method):
    scenarios = [
        _scenario(method, {"plant.disturbance_case": 2 + i % 2, **plant, **NOMINAL}, 2.0)
        for i, plant in enumerate(PLANTS)
    ]
    assert len({batch_key(s.config) for s in scenarios}) == 1  # one batch: the plants differ, the nominal not
    assert len({s.config.plant.params for s in scenarios}) == len(PLANTS)
    assert all(s.config.plant.nominal == s.config.nominal.params != s.config.plant.params for s in scenarios)
    results = run_batch([s.config for s in scenarios], trajectories=True, exact_learned=True)
    for s, r in zip(scenarios, results, strict=True):
        assert r.ok, (s.name, r.error)
        assert _max_diff(run_inprocess(s.config, s.mapping()), r.record) == 0.0, s.mapping().get("plant")


@pytest.mark.parametrize("controller", ["pid", "lqr"])
def test_the_baselines_with_per_run_plants_and_a_nominal_model_are_bitwise_the_scalar_loop(controller):
    scenarios = [
        _scenario("kalman", {"plant.disturbance_case": 2, **plant, **NOMINAL, "controller": controller}, 2.0)
        for plant in PLANTS
    ]
    results = run_batch([s.config for s in scenarios], trajectories=True)
    for s, r in zip(scenarios, results, strict=True):
        assert r.ok, (s.name, r.error)
        assert _max_diff(run_inprocess(s.config, s.mapping()), r.record) == 0.0


def test_runs_of_another_nominal_model_are_another_batch():
    a = _scenario("kalman", {"plant.disturbance_case": 2, **NOMINAL}, 1.0)
    b = _scenario("kalman", {"plant.disturbance_case": 2, "nominal_model": {"k_pp": 0.7}}, 1.0)
    c = _scenario("kalman", {"plant.disturbance_case": 2, "plant.model.k_pp": 0.7}, 1.0)
    assert len({batch_key(x.config) for x in (a, b, c)}) == 3
    assert batch_key(c.config) == batch_key(_scenario("kalman", {"plant.disturbance_case": 2}, 1.0).config)
    results = run_batched([x.config for x in (a, b, c)], trajectories=True)
    for x, r in zip((a, b, c), results, strict=True):
        assert _max_diff(run_inprocess(x.config, x.mapping()), r.record) == 0.0


@pytest.mark.parametrize(("method", "tol"), [("truth", 0.0), ("cnn", 0.0), ("dnn", TOL)])
def test_a_run_does_not_depend_on_its_batch(method, tol):
    """Bitwise for every kernel looped over runs, the CNN's included; the DNN's BLAS product of 5 rows rounds
    differently from that of 1 row (BLAS blocking), within the contract."""
    scenarios = [_scenario(method, {"plant.disturbance_case": 2, "seed": s}) for s in range(5)]
    together = run_batch([s.config for s in scenarios], trajectories=True)
    alone = run_batch([scenarios[3].config], trajectories=True)[0]
    assert _max_diff(alone.record, together[3].record) <= tol


def test_batched_sensor_draws_are_the_scalar_stream():
    """Noise drawn NOISE_BLOCK samples at a time is the scalar model's one-sample-at-a-time stream."""
    configs = [
        sensor_config({"preset": "noisy"}),
        sensor_config({"preset": "realistic"}),
        sensor_config({"preset": "noisy", "delay_steps": 3}),
        sensor_config({}),
    ]
    seeds = [5, 6, 7, 8]
    batch = SensorBank(configs, seeds)
    scalar = [SensorModel(c, s) for c, s in zip(configs, seeds, strict=True)]
    rng = np.random.default_rng(0)
    for _ in range(NOISE_BLOCK * 2 + 17):
        theta, psi = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4)
        got = batch.measure(theta, psi)
        for i, model in enumerate(scalar):
            assert model.measure(float(theta[i]), float(psi[i])) == (got[0][i], got[1][i])


def test_streamed_metrics_equal_heli_analysis():
    settings = MetricOptions(window_start_s=1.5, velocity_warmup_s=0.5)
    scenarios = [
        _scenario("cnn", VARIANTS[1], 3.0, shadow_estimators=["kalman"]),
        _scenario("integral_reconstructor", VARIANTS[2], 3.0),
    ]
    results = run_batched([s.config for s in scenarios], settings=settings)
    for s, r in zip(scenarios, results, strict=True):
        rec = run_inprocess(s.config, s.mapping())
        t = rec.t_s
        got = r.metrics
        for axis in ("theta", "psi"):
            e = rec.tracking[f"e_{axis}_rad"]
            for window, start in (("whole", None), ("window", settings.window_start_s)):
                want = mt.tracking_metrics(t, e, start_s=start)
                assert math.isclose(got[f"iae_{axis}_{window}"], want.iae_rad_s, rel_tol=1e-9)
                assert math.isclose(got[f"mse_{axis}_{window}"], want.mse_rad2, rel_tol=1e-9)
                assert math.isclose(got[f"ie_{axis}_{window}"], want.ie_rad_s, rel_tol=1e-9, abs_tol=1e-12)
            pwm = mt.pwm_stats(rec.command[f"u_{axis}_pwm"])
            assert math.isclose(got[f"u_{axis}_maxabs"], max(abs(pwm.min_pwm), abs(pwm.max_pwm)), rel_tol=1e-12)
            assert got[f"u_{axis}_sat_fraction"] == pwm.fraction_saturated
            if rec.estimate is not None:
                for source, table in (("", rec.estimate), ("shadow_kalman_", rec.shadows["kalman"])):
                    v = estimate_result(t, table, rec.truth, axis, settings)  # the report's, from the record
                    assert math.isclose(got[f"{source}vel_rmse_{axis}"], v.stats.rmse_rad_s, rel_tol=1e-9)
                    assert math.isclose(got[f"{source}vel_maxabs_{axis}"], v.stats.max_abs_rad_s, rel_tol=1e-9)
                    assert got[f"{source}vel_conv_{axis}_s"] == pytest.approx(v.convergence_s, nan_ok=True)
            else:  # the comparison scheme: its reconstructor's velocities
                assert math.isfinite(got[f"vel_rmse_{axis}"]) and math.isnan(got[f"beta_rmse_{axis}"])


def test_a_failing_run_is_a_result_and_the_others_finish(monkeypatch):
    scenarios = [_scenario("truth", {"plant.disturbance_case": 2, "seed": s}, 1.0) for s in range(3)]
    step = batched.BatchedController.step

    def poisoned(self, t_s, theta, *args):
        cs = step(self, t_s, theta, *args)
        if t_s >= 0.5:
            cs.u_theta = cs.u_theta.copy()
            cs.u_theta[1] = np.nan
        return cs

    monkeypatch.setattr(batched.BatchedController, "step", poisoned)
    results = run_batch([s.config for s in scenarios])
    assert [r.ok for r in results] == [True, False, True]
    assert results[1].failed_step == 50 and "not finite" in results[1].error
    assert all(math.isnan(v) for v in results[1].metrics.values())
    assert results[0].steps_run == results[2].steps_run == 100


def test_batch_keys_and_unsupported_runs():
    a = _scenario("cnn", VARIANTS[0])
    b = _scenario(
        "cnn",
        {
            "plant.disturbance_case": 2,
            "seed": 5,
            "plant.b_theta_nms_rad": 0.6,
            "controller": {"options": {"theta_gains": {"k3": 11.0}}},
        },
    )
    assert batch_key(a.config) == batch_key(b.config)  # physics, gains and seeds differ, the batch is shared
    lev = [_scenario("levant", v).config for v in VARIANTS[:3]]
    assert len({batch_key(c) for c in lev if not c.plant.config.actuators.lagged}) == 1  # sensors too
    # A learned estimator loads the checkpoints of the run's sensor preset: other sensors, another batch.
    assert batch_key(a.config) != batch_key(_scenario("cnn", VARIANTS[1]).config)
    assert batch_key(a.config) != batch_key(_scenario("kalman", VARIANTS[0]).config)
    with pytest.raises(ValueError, match="one batch key"):
        run_batch([a.config, _scenario("kalman", VARIANTS[0]).config])
    scripted = load_scenario("bringup/scenarios/openloop_excitation.yaml", {"duration_s": 1.0})
    assert "open loop" in unsupported_reason(scripted.config)


@pytest.mark.slow
def test_a_whole_120_s_run_with_exact_sensors_stays_within_1e_9():
    scenarios = [
        _scenario(m, {"plant.disturbance_case": c, "seed": 7}, 120.0)
        for m in ("cnn", "integral_reconstructor")
        for c in (2, 3)
    ]
    results = run_batched([s.config for s in scenarios], trajectories=True)
    for s, r in zip(scenarios, results, strict=True):
        assert _max_diff(run_inprocess(s.config, s.mapping()), r.record) <= TOL


@pytest.mark.slow
def test_the_benchmark_runs(tmp_path):
    from heli_sim.batched_bench import run_bench, run_trial, trial_configs

    out = run_bench(runs=4, duration_s=0.5, estimator="cnn", jobs=1, batch=4, scalar_runs=1)
    assert out["failed"] == 0 and out["batched_run_steps_per_s"] > 0 and out["scalar_s_per_run"] > 0
    assert out["floor_network_macs_per_run_step"] > 10_000 and out["floor_us_per_run_step"] > 0
    assert {batch_key(c) for c in trial_configs("lqr")} == {batch_key(trial_configs("lqr")[0])}  # one batch
    trial = run_trial("pid", plants=2, duration_s=0.5)
    assert trial["trial_pid_failed"] == 0 and trial["trial_pid_cpu_s"] >= 0.0


@pytest.mark.slow
def test_learned_forward_is_bitwise_over_a_quantised_120_s_run():
    """With encoders the scalar run's state between counts is not observed: last-bit differences of a
    batched BLAS product would grow until a count flips (seen after ~90 s). The CNN's and MLP's default
    batched pass (forward_columns, slabs of runs) is the scalar row kernel's arithmetic, so the whole
    closed-loop run is the same bits, without ``exact_learned``."""
    options = {"allow_sensor_mismatch": True}
    scenarios = [
        _scenario(
            m,
            {
                "plant.disturbance_case": 2,
                "seed": 9,
                "sensors": {"preset": "noisy"},
                "plant.b_theta_nms_rad": 0.56,
                "estimator": {"name": m, "options": options},
            },
            120.0,
        )
        for m in ("cnn", "mlp")
    ]
    results = run_batched([s.config for s in scenarios], trajectories=True)
    for s, r in zip(scenarios, results, strict=True):
        assert _max_diff(run_inprocess(s.config, s.mapping()), r.record) == 0.0
