"""The metrics of a run are one function for every path (docs/decisions.md#one-model-many-engines): the report's
bag path (:func:`heli_analysis.run_metrics.compute_run_metrics` on a record read from a bag), the sweep's
in-process path (:func:`heli_sweep.tasks.record_metrics`) and the batched engine give the same numbers for the
same run: bit for bit, except IE and IAE of the bag path, whose Ts is its stamps' median spacing (sec + ns,
so Ts differs from the scenario's by ~1e-13 relative): within 1e-12·IAE, and the convergence time (steps × Ts)
within 1e-12 relative."""

from __future__ import annotations

import math

import numpy as np

from heli_analysis.run_metrics import MetricOptions, compute_run_metrics
from heli_common.record import RunRecord
from heli_sim.batched import run_batched
from heli_sim.scenario import load_scenario
from heli_sim.scenario_run import run_inprocess
from heli_sweep.tasks import record_metrics

OPTIONS = MetricOptions(window_start_s=5.0, velocity_warmup_s=0.5)  # case 2's first step edge is at 5 s


def _as_bag(rec: RunRecord) -> RunRecord:
    """The record as :func:`heli_analysis.runs.load_run` gets it from a bag: every table stamped with its sim
    time as a ROS header (sec + nanosec·1e-9, as :mod:`heli_common.bags` reads it) instead of ``t_s``."""
    data = {}
    for topic, table in rec.tables().items():
        cols = {k: np.asarray(v) for k, v in table.columns.items() if k != "t_s"}
        t = np.asarray(table["t_s"], dtype=float)
        sec = np.floor(t)
        cols["header.stamp_s"] = sec + np.round((t - sec) * 1e9) * 1e-9
        data[topic] = cols
    return RunRecord.from_topics(data, rec.scenario)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_bag_inprocess_and_batched_metrics_are_one_function(repo_root, monkeypatch):
    monkeypatch.chdir(repo_root)
    scn = load_scenario(
        "bringup/scenarios/case2_feedforward_cnn.yaml",
        {"duration_s": 8.0, "seed": 4, "sensors": {"preset": "realistic"}, "shadow_estimators": ["kalman"]},
    )
    rec = run_inprocess(scn.config, scn.mapping())
    inproc = record_metrics(rec, scn.config, OPTIONS)
    batched = run_batched([scn.config], settings=OPTIONS)[0].metrics
    report = compute_run_metrics(_as_bag(rec), OPTIONS)
    assert set(inproc) == set(batched)
    differ = {k: (inproc[k], batched[k]) for k in inproc if not _same(inproc[k], batched[k])}
    assert not differ, differ
    for axis in ("theta", "psi"):
        for window, got in (("whole", report.whole[axis]), ("window", report.window[axis])):
            iae = inproc[f"iae_{axis}_{window}"]
            assert abs(got.ie_rad_s - inproc[f"ie_{axis}_{window}"]) <= 1e-12 * iae, (axis, window)
            assert abs(got.iae_rad_s - iae) <= 1e-12 * iae, (axis, window)
            assert got.mse_rad2 == inproc[f"mse_{axis}_{window}"], (axis, window)
        for label, pre in (("estimate (cnn)", ""), ("shadow kalman", "shadow_kalman_")):
            v = report.velocity[label][axis]
            assert v.stats.rmse_rad_s == inproc[f"{pre}vel_rmse_{axis}"], (label, axis)
            assert v.stats.max_abs_rad_s == inproc[f"{pre}vel_maxabs_{axis}"], (label, axis)
            assert v.stats.mean_rad_s == inproc[f"{pre}vel_mean_{axis}"], (label, axis)
            conv = inproc[f"{pre}vel_conv_{axis}_s"]  # steps × Ts: within 1e-12 relative, like IE
            assert _same(v.convergence_s, conv) or abs(v.convergence_s - conv) <= 1e-12 * conv, (label, axis)
            assert v.friction is not None and v.friction.rmse == inproc[f"{pre}beta_rmse_{axis}"], (label, axis)
    assert math.isfinite(report.window["theta"].iae_rad_s) and report.window["theta"].iae_rad_s > 0.0
