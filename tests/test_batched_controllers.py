"""The baseline controllers in the batched engine: `pid` and `lqr` run through the same law functions as the
scalar controllers, so a batch of runs (different seeds, friction, sensors) equals the in-process runs; a
controller without a batched form (a plug-in, an external node) is named by `unsupported_reason`, and the
sweep runner then runs it in process."""

from __future__ import annotations

import numpy as np
import pytest

from heli_sim.batched import batch_key, run_batch, run_batched, unsupported_reason
from heli_sim.scenario import load_scenario
from heli_sim.scenario_run import run_inprocess

CASE2_CNN = "bringup/scenarios/case2_feedforward_cnn.yaml"
TOL = 1e-12  # the Kalman filter's last bits (numpy's exp and x*x vs pow, heli_sim.batched); the laws are shared


@pytest.fixture(autouse=True)
def _repo_cwd(repo_root, monkeypatch):
    monkeypatch.chdir(repo_root)


def _config(
    controller: str,
    seed: int,
    friction: float,
    sensors: str = "realistic",
    estimator: str = "kalman",
    duration_s: float = 6.0,
    **extra,
):
    return load_scenario(
        CASE2_CNN,
        {
            "duration_s": duration_s,
            "seed": seed,
            "estimator": estimator,
            "sensors": {"preset": sensors},
            "plant.b_theta_nms_rad": 0.8 * friction,
            # the first disturbance step early, so that a short run crosses its edges
            "plant.disturbance_first_after_s": 1.0,
            **extra,
        },
        replace={"controller": {"name": controller}},
    ).config


def _worst(ref, rec) -> float:
    worst = 0.0
    a_tables, b_tables = ref.tables(), rec.tables()
    assert set(a_tables) == set(b_tables)
    for topic, table in a_tables.items():
        for name, col in table.items():
            a, b = np.asarray(col), np.asarray(b_tables[topic][name])
            if a.dtype.kind == "f":
                worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


@pytest.mark.parametrize("controller", ["pid", "lqr"])
def test_batched_baselines_equal_their_in_process_runs(controller):
    configs = [
        _config(controller, 11, 1.0),
        _config(controller, 12, 0.7),
        _config(controller, 13, 1.3, sensors="exact", estimator="kalman"),
    ]
    assert all(unsupported_reason(c) is None for c in configs)
    results = run_batched(configs, trajectories=True)
    for config, result in zip(configs, results, strict=True):
        assert result.ok, result.error
        ref = run_inprocess(config)
        assert _worst(ref, result.record) < TOL
        assert np.ptp(np.asarray(ref.command["u_theta_pwm"])) > 1.0  # the controller acted


def test_a_batch_of_one_baseline_shares_its_options():
    a, b = _config("pid", 1, 1.0), _config("pid", 2, 0.9)
    assert batch_key(a) == batch_key(b)
    other = load_scenario(
        CASE2_CNN,
        {"duration_s": 6.0, "estimator": "kalman"},
        replace={"controller": {"name": "pid", "options": {"omega_theta_rad_s": 3.0}}},
    ).config
    assert batch_key(other) != batch_key(a)
    with pytest.raises(ValueError, match="one batch key"):
        run_batch([a, other])


def test_unbatched_controllers_are_named(tmp_path):
    ext = load_scenario("examples/external_controller/case2_external.yaml").config
    assert "external node" in unsupported_reason(ext)
    csv = tmp_path / "ref.csv"
    csv.write_text("t_s,theta_rad,psi_rad\n0,0,0\n1,0.1,0\n", encoding="utf-8")
    sin = _config("lqr", 1, 1.0, reference={"kind": "csv", "path": str(csv)})
    assert "reference kind 'csv' is not batched" in unsupported_reason(sin)
