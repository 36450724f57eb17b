"""Closed loop through the ROS graph: identical to the in-process reference (also with sensor and actuator
models), estimator faults stop the run (bag readable), the CNN estimator node in the loop, swapping, shadows
and bag replay. The comparisons run the composed layout (one process: test_graph_layouts proves it records the
same bags as one process per node); the estimator fault runs the separate one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from graph_util import max_abs_diff, run, scenario
from heli_analysis import metrics as mt
from heli_bringup.graph import scenario_plan
from heli_bringup.replay import replay_plan
from heli_bringup.supervisor import Runner
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.faults import FAULTS_ENV
from heli_sim.scenario import estimator_choice
from heli_sim.scenario_run import run_inprocess

pytestmark = pytest.mark.graph
RECORDS = {
    "measurement": topics.MEASUREMENT,
    "truth": topics.PLANT_TRUTH,
    "estimate": topics.ESTIMATE,
    "command": topics.COMMAND,
    "tracking": topics.TRACKING,
}
CNN_WARMUP_S = 0.5  # the paper: the CNN velocity estimate converges in about 0.5 s
CNN_VELOCITY_RMSE_BOUND = 0.05  # rad/s after warm-up; open-loop test RMSE of the committed CNN is ~0.015


def assert_equal_to_inprocess(bag, ref, records=RECORDS) -> None:
    for key, topic in records.items():
        for name, column in getattr(ref, key).items():
            if name in ("t_s", "estimator", "warmed_up") or name not in bag[topic]:
                continue
            assert max_abs_diff(bag[topic][name], column) <= 1e-9, f"{topic}.{name}"


def tracking_metrics(columns: dict[str, np.ndarray], ts_s: float) -> list[float]:
    t = np.asarray(columns["step"], dtype=float) * ts_s
    out = []
    for axis in ("theta", "psi"):
        m = mt.tracking_metrics(t, np.asarray(columns[f"e_{axis}_rad"], dtype=float))
        out += [m.ie_rad_s, m.iae_rad_s, m.mse_rad2]
    return out


@pytest.mark.parametrize(
    "name, duration_s", [("case1_feedforward_truth", 20.0), ("case2_integral_reconstructor", 50.0)]
)
def test_graph_equals_inprocess_closed_loop(tmp_path, name, duration_s):
    s = scenario(name, duration_s=duration_s, layout="composed")
    result = run(s, tmp_path)
    assert result.exit_code == 0, result.summary()
    assert set(result.counts.values()) == {s.n_steps}
    bag, ref = read_bag(result.bag_path), run_inprocess(s.config)
    records = {k: v for k, v in RECORDS.items() if getattr(ref, k) is not None}
    assert_equal_to_inprocess(bag, ref, records)
    graph_metrics = tracking_metrics(bag[topics.TRACKING], s.ts_s)
    ref_metrics = tracking_metrics(ref.tracking, s.ts_s)
    assert max(abs(a - b) for a, b in zip(graph_metrics, ref_metrics, strict=True)) <= 1e-9


def test_graph_equals_inprocess_with_sensor_and_actuator_models(tmp_path):
    """Encoders with noise, bias and delay, lagged and slew-limited rotors, case-2 steps (edges at 5–8 s and
    later): the graph equals the in-process loop, and the batched engine equals both (every classical
    estimator in shadow; 1e-9, in practice bitwise), and the bag keeps the true angles beside the measured
    ones."""
    from heli_sim.batched import run_batch

    shadows = ("reconstructor", "kalman", "levant", "backward_difference")
    s = scenario(
        "case2_integral_reconstructor",
        duration_s=20.0,
        sensors={"preset": "noisy"},
        actuators={"preset": "realistic"},
        shadow_estimators=[{"name": name} for name in shadows],
        layout="composed",
    )
    result = run(s, tmp_path)
    assert result.exit_code == 0, result.summary()
    bag, ref = read_bag(result.bag_path), run_inprocess(s.config)
    records = {k: v for k, v in RECORDS.items() if getattr(ref, k) is not None}
    assert_equal_to_inprocess(bag, ref, records)
    batched = run_batch([s.config], trajectories=True)[0].record
    assert batched is not None
    for key in records:
        for name, column in getattr(ref, key).items():
            if np.asarray(column).dtype.kind == "f":
                assert max_abs_diff(getattr(batched, key)[name], column) == 0.0, (key, name)
    for name in shadows:
        shadow = bag[topics.shadow_estimate_topic(name)]
        for field in ("theta_dot_rad_s", "psi_dot_rad_s", "beta_theta_nm", "beta_psi_nm"):
            assert max_abs_diff(shadow[field], ref.shadows[name][field]) <= 1e-9, (name, field)
            assert max_abs_diff(batched.shadows[name][field], ref.shadows[name][field]) == 0.0, (name, field)
    measured, true = bag[topics.MEASUREMENT]["theta_rad"], bag[topics.PLANT_TRUTH]["theta_rad"]
    assert 0.0 < float(np.max(np.abs(measured[1:] - true[1:]))) < 0.05


def test_invalid_estimate_stops_the_run_with_a_clear_error(tmp_path, monkeypatch):
    s = scenario("case1_feedforward_truth", duration_s=20.0)
    plan = scenario_plan(s, tmp_path / "run" / "bag")
    monkeypatch.setenv(FAULTS_ENV, "estimator.nan_at_step=300")
    result = Runner(plan, tmp_path / "run", echo=False).run()
    assert result.exit_code != 0
    assert "controller" in result.failure and "invalid estimate" in result.failure, result.failure
    with AnyReader([result.bag_path]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    assert counts[topics.ESTIMATE] == 301 and counts[topics.COMMAND] == 300  # nothing wrong was published
    assert counts[topics.MEASUREMENT] == 301


def test_cnn_estimator_in_the_loop_with_shadows_and_replay(tmp_path):
    # The CNN drives the paper's scheme in case 3; the reconstructor and the MLP run in shadow.
    s = scenario(
        "case3_feedforward_truth",
        duration_s=15.0,
        estimator={"name": "cnn"},
        shadow_estimators=[{"name": "reconstructor"}, {"name": "mlp"}],
        layout="composed",
    )
    live = run(s, tmp_path, "live")
    assert live.exit_code == 0, live.summary()
    assert set(live.counts.values()) == {s.n_steps}
    bag = read_bag(live.bag_path)
    est, truth = bag[topics.ESTIMATE], bag[topics.PLANT_TRUTH]
    assert list(est["step"]) == list(range(s.n_steps)) and set(est["estimator"]) == {"cnn"}
    assert all(
        math.isfinite(v) for f in ("beta_theta_nm", "beta_psi_nm", "theta_dot_rad_s", "psi_dot_rad_s") for v in est[f]
    )
    after = int(CNN_WARMUP_S / s.ts_s)
    for axis in ("theta", "psi"):
        err = est[f"{axis}_dot_rad_s"][after:] - truth[f"{axis}_dot_rad_s"][after:]
        assert float(np.sqrt(np.mean(err**2))) < CNN_VELOCITY_RMSE_BOUND, axis
    # Same numbers as the in-process loop (the shadows are fed the same measurements).
    ref = run_inprocess(s.config)
    assert_equal_to_inprocess(bag, ref)
    shadow = bag[topics.shadow_estimate_topic("mlp")]
    assert max_abs_diff(shadow["theta_dot_rad_s"], ref.shadows["mlp"]["theta_dot_rad_s"]) <= 1e-9

    # The recorded bag is a second source of training data: same regressors as the in-process arrays.
    from heli_estimator.core.dataset import dataset_from_bag, dataset_from_record
    from heli_estimator.core.narx import axis_dataset

    from_bag = dataset_from_bag(live.bag_path, ts_s=s.ts_s)
    from_ref = dataset_from_record(ref, ts_s=s.ts_s, source="inprocess")
    for axis in ("theta", "psi"):
        (xb, yb), (xr, yr) = axis_dataset([from_bag], axis), axis_dataset([from_ref], axis)
        assert xb.shape == xr.shape and max_abs_diff(xb, xr) == 0.0 and max_abs_diff(yb, yr) == 0.0

    # Replay the recorded measurements into the CNN (in the loop's place) and the reconstructor.
    plan = replay_plan(
        live.bag_path,
        [estimator_choice("cnn"), estimator_choice("reconstructor")],
        tmp_path / "replay" / "bag",
        s.ts_s,
        layout="composed",
    )
    replayed = Runner(plan, tmp_path / "replay", echo=False).run()
    assert replayed.exit_code == 0, replayed.summary()
    rbag = read_bag(replayed.bag_path)
    for f in ("beta_theta_nm", "beta_psi_nm", "theta_dot_rad_s", "psi_dot_rad_s"):
        assert max_abs_diff(rbag[topics.ESTIMATE][f], est[f]) == 0.0, f
        assert (
            max_abs_diff(
                rbag[topics.shadow_estimate_topic("reconstructor")][f],
                bag[topics.shadow_estimate_topic("reconstructor")][f],
            )
            == 0.0
        ), f
