"""Checkpoints per (sensor preset, Ts): the committed combinations load and are picked by the run's sensors and
Ts, mismatches are clear start-up errors, sensors without checkpoints get the randomised or the nearest preset
family, the realistic data sets are on the
encoder grid, and the learned estimator tracks the velocities at realistic / 10 ms and exact / 1 ms
(in-process, no graph)."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import torch

from heli_common.params import HeliParams
from heli_common.sensing import QUANSER_PITCH_COUNTS, QUANSER_YAW_COUNTS, SENSOR_PRESETS, sensor_config
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.checkpoint import (
    checkpoint_file_name,
    compare_checkpoints,
    load_checkpoint,
    read_checkpoint_dict,
)
from heli_estimator.core.checkpoint_selection import REASON_EXACT_PRESET, REASON_NEAREST
from heli_estimator.core.dataset import OPENLOOP_SENSOR_PRESETS, OPENLOOP_TS_S, default_n_samples, load_openloop
from heli_estimator.core.learned import (
    LEARNED_KINDS,
    CheckpointSelectionError,
    available_checkpoints,
    default_checkpoint_path,
)
from heli_estimator.core.narx import AXES, default_order
from heli_estimator.core.paths import default_model_dir
from heli_estimator.core.registry import BUILTIN_ESTIMATORS, make_estimator

PARAMS = HeliParams()
TS_FAST_S = 0.001
COMBOS = [(p, ts) for p in OPENLOOP_SENSOR_PRESETS for ts in OPENLOOP_TS_S]
REALISTIC = SENSOR_PRESETS["realistic"]
EXACT = SENSOR_PRESETS["exact"]
# The learned estimator on a fresh open-loop run (seed never used for DTR/DTE), after warm-up.
ONLINE_SEED = 77
ONLINE_DURATION_S = 15.0
VELOCITY_RMSE_MAX_RAD_S = 0.05
# The (kind, Ts) whose randomised family is committed: every kind at 1 ms, the MLP and the DNN at 10 ms; the
# 10 ms CNN pair destabilises the closed loop and is withheld (docs/decisions.md#randomised-sensor-training).
RANDOMISED_KINDS = ("mlp", "dnn")
RANDOMISED_COMMITTED = {(kind, 0.001) for kind in LEARNED_KINDS} | {(kind, 0.01) for kind in RANDOMISED_KINDS}
GRID_TOLERANCE = 1e-3  # in counts: the data sets store float32 angles


def _build(kind: str, ts_s: float, sensors, **options):
    return make_estimator(kind, ts_s=ts_s, params=PARAMS, options=options, sensors=sensors)


def test_learned_entries_read_the_sensor_preset():
    assert all(BUILTIN_ESTIMATORS[kind].uses_sensors for kind in LEARNED_KINDS)
    assert {"allow_ts_mismatch", "allow_sensor_mismatch"} <= {s.name for s in BUILTIN_ESTIMATORS["cnn"].options}


def test_file_names():
    assert checkpoint_file_name("cnn", "theta") == "cnn_theta.pt"  # the original names stay valid
    assert checkpoint_file_name("cnn", "theta", "realistic") == "cnn_theta_realistic.pt"
    assert checkpoint_file_name("cnn", "theta", "exact", TS_FAST_S) == "cnn_theta_ts1ms.pt"
    assert checkpoint_file_name("dnn", "psi", "realistic", TS_FAST_S) == "dnn_psi_realistic_ts1ms.pt"


@pytest.mark.parametrize("kind", LEARNED_KINDS)
def test_every_committed_combination_loads_and_is_picked_by_preset_and_ts(kind):
    randomised = [("randomised", ts) for ts in (0.01, 0.001) if (kind, ts) in RANDOMISED_COMMITTED]
    assert available_checkpoints(kind) == [
        ("exact", 0.01),
        ("exact", 0.001),
        *randomised,
        ("realistic", 0.01),
        ("realistic", 0.001),
    ]
    for preset, ts in COMBOS:
        est = _build(kind, ts, SENSOR_PRESETS[preset])
        for axis in AXES:
            model = getattr(est, axis)
            assert model.checkpoint_path == default_checkpoint_path(kind, axis, sensor_preset=preset, ts_s=ts)
            assert model.checkpoint_path.name == checkpoint_file_name(kind, axis, preset, ts)
            assert model.sensor_preset == preset and math.isclose(model.ts_s, ts)
            assert model.order == default_order(axis, ts, preset)
            ck = load_checkpoint(model.checkpoint_path, expect_axis=axis, expect_kind=kind)
            assert ck.sensors["preset"] == preset
            assert ck.meta["datasets"]["train_names"] == [
                load_openloop("train", ts_s=ts, sensor_preset=preset).meta["name"]
            ]


def test_sensor_mismatch_is_a_start_up_error_naming_both_presets():
    exact_paths = {f"checkpoint_{a}": str(default_checkpoint_path("cnn", a)) for a in AXES}
    with pytest.raises(CheckpointSelectionError, match=r"sensors 'exact' but the run's sensors are 'realistic'"):
        _build("cnn", DEFAULT_TS_S, REALISTIC, **exact_paths)
    est = _build("cnn", DEFAULT_TS_S, REALISTIC, allow_sensor_mismatch=True, **exact_paths)
    assert est.theta.sensor_preset == "exact"
    realistic_paths = {
        f"checkpoint_{a}": str(default_checkpoint_path("mlp", a, sensor_preset="realistic")) for a in AXES
    }
    with pytest.raises(ValueError, match=r"sensors 'realistic' but the run's sensors are 'exact'"):
        _build("mlp", DEFAULT_TS_S, EXACT, **realistic_paths)


def test_ts_mismatch_is_a_start_up_error_naming_both_periods():
    slow_paths = {f"checkpoint_{a}": str(default_checkpoint_path("cnn", a)) for a in AXES}
    with pytest.raises(CheckpointSelectionError, match=r"Ts = 0\.01 s but the estimator runs at Ts = 0\.001 s"):
        _build("cnn", TS_FAST_S, EXACT, **slow_paths)
    # a Ts without checkpoints lists the ones that exist; allow_ts_mismatch falls back to the 10 ms one
    with pytest.raises(CheckpointSelectionError, match=r"Ts = 0\.002 s.*exact at Ts = 0\.01 s, exact at Ts = 0\.001 s"):
        _build("cnn", 0.002, EXACT)
    est = _build("cnn", 0.002, EXACT, allow_ts_mismatch=True)
    assert est.theta.checkpoint_path.name == "cnn_theta.pt"


@pytest.mark.parametrize(
    "sensors",
    [sensor_config({"preset": "realistic", "delay_steps": 1}), sensor_config({"preset": "noisy"})],
    ids=["custom", "noisy"],
)
def test_sensors_without_checkpoints_use_the_randomised_family_or_the_nearest_preset(sensors, tmp_path):
    kind = RANDOMISED_KINDS[0]
    est = _build(kind, DEFAULT_TS_S, sensors)  # the committed randomised family (selection rule)
    assert est.theta.checkpoint_path.name == f"{kind}_theta_randomised.pt" and est.psi.sensor_preset == "randomised"
    for preset in OPENLOOP_SENSOR_PRESETS:  # a model directory without a randomised family
        for axis in AXES:
            shutil.copy(default_checkpoint_path("cnn", axis, sensor_preset=preset), tmp_path)
    # The nearest preset family (the Quanser encoders, like these sensors; exact angles are infinitely far),
    # from the model directory, named with why (docs/decisions.md#nearest-preset-family).
    est = _build("cnn", DEFAULT_TS_S, sensors, model_dir=str(tmp_path))
    choice = est.checkpoint_choice
    assert (choice.family, choice.rule, choice.sensors_differ) == ("realistic", REASON_NEAREST, True)
    assert est.theta.checkpoint_path == tmp_path / "cnn_theta_realistic.pt"
    assert f"run's sensors {sensors.preset!r}" in choice.why and "nearest preset family" in choice.why
    assert "θ 4096 counts/rev" in choice.why and str(tmp_path) in choice.why
    # A pinned family that is missing still fails, naming it.
    with pytest.raises(CheckpointSelectionError, match=r"checkpoint_family = 'randomised' has no checkpoints"):
        _build("cnn", DEFAULT_TS_S, sensors, model_dir=str(tmp_path), checkpoint_family="randomised")


def test_custom_checkpoint_must_match_the_custom_sensor_fields(tmp_path):
    custom = sensor_config({"preset": "realistic", "delay_steps": 1})
    other = sensor_config({"preset": "realistic", "delay_steps": 2})
    from heli_estimator.core.dataset import sensors_meta

    for axis in AXES:
        ck = read_checkpoint_dict(default_checkpoint_path("mlp", axis, sensor_preset="realistic"))
        ck["sensor_preset"], ck["sensors"] = "custom", sensors_meta(custom)
        torch.save(ck, tmp_path / checkpoint_file_name("mlp", axis, "custom"))
    est = _build("mlp", DEFAULT_TS_S, custom, model_dir=str(tmp_path))
    assert est.psi.checkpoint_path.parent == tmp_path and est.psi.sensor_preset == "custom"
    # other custom sensors: the rule does not pick them (their fields differ; the nearest preset instead) ...
    est = _build("mlp", DEFAULT_TS_S, other, model_dir=str(tmp_path))
    assert est.psi.checkpoint_path.parent != tmp_path and est.checkpoint_choice.family == "realistic"
    # ... and given as files they are refused
    given = {f"checkpoint_{a}": str(tmp_path / checkpoint_file_name("mlp", a, "custom")) for a in AXES}
    with pytest.raises(CheckpointSelectionError, match="other 'custom' sensors"):
        _build("mlp", DEFAULT_TS_S, other, model_dir=str(tmp_path), **given)


def test_format_1_checkpoints_load_as_exact(tmp_path):
    for axis in AXES:
        ck = read_checkpoint_dict(default_checkpoint_path("mlp", axis))
        ck["format_version"] = 1
        del ck["sensor_preset"], ck["sensors"]
        torch.save(ck, tmp_path / checkpoint_file_name("mlp", axis))
    assert load_checkpoint(tmp_path / "mlp_theta.pt").sensor_preset == "exact"
    assert available_checkpoints("mlp", tmp_path) == [("exact", DEFAULT_TS_S)]
    # realistic sensors: the directory's exact pair is infinitely far, the shipped realistic pair is theirs
    est = _build("mlp", DEFAULT_TS_S, REALISTIC, model_dir=str(tmp_path))
    assert est.theta.checkpoint_path == default_checkpoint_path("mlp", "theta", sensor_preset="realistic")
    assert est.checkpoint_choice.rule == REASON_NEAREST and not est.checkpoint_choice.sensors_differ


def test_compare_checkpoints_ignores_only_volatile_metadata(tmp_path):
    src = default_checkpoint_path("mlp", "theta")
    ck = read_checkpoint_dict(src)
    ck["created_utc"], ck["metrics"]["train_time_s"] = "2000-01-01T00:00:00+00:00", 1e9
    torch.save(ck, tmp_path / "same.pt")
    assert compare_checkpoints(src, tmp_path / "same.pt") == []
    ck["metrics"]["best_step"] += 1
    name = next(iter(ck["state_dict"]))
    ck["state_dict"][name] = ck["state_dict"][name].clone()
    ck["state_dict"][name].view(-1)[0] += 1e-7
    torch.save(ck, tmp_path / "other.pt")
    diffs = compare_checkpoints(src, tmp_path / "other.pt")
    assert any("best_step" in d for d in diffs) and any(name in d and "tensors differ" in d for d in diffs)


@pytest.mark.parametrize("preset,ts", COMBOS)
def test_committed_data_sets_describe_themselves(preset, ts):
    for which in ("train", "test"):
        d = load_openloop(which, ts_s=ts, sensor_preset=preset)
        assert d.sensor_preset == preset and math.isclose(d.meta["ts_s"], ts)
        assert d.n_samples == default_n_samples(ts) and math.isclose(d.n_samples * ts, 92.5)
        assert d.meta["seed"] == (1 if which == "train" else 2) and len(d.dataset_id) == 16
        assert ("sensors" in d.meta) == (preset != "exact")


@pytest.mark.parametrize("ts", OPENLOOP_TS_S)
def test_realistic_data_sets_are_on_the_encoder_grid(ts):
    for which in ("train", "test"):
        d = load_openloop(which, ts_s=ts, sensor_preset="realistic")
        exact = load_openloop(which, ts_s=ts)
        for field, counts in (("theta_rad", QUANSER_PITCH_COUNTS), ("psi_rad", QUANSER_YAW_COUNTS)):
            n = d.arrays[field].astype(np.float64) / (2.0 * math.pi / counts)
            assert np.max(np.abs(n - np.round(n))) < GRID_TOLERANCE, field
            m = exact.arrays[field].astype(np.float64) / (2.0 * math.pi / counts)
            assert np.mean(np.abs(m - np.round(m)) > GRID_TOLERANCE) > 0.9  # exact angles are not
        # the targets are the true friction B·θ̇, not quantised like the angles' differences
        step_counts = (
            d.arrays["friction_theta_nm"].astype(np.float64)
            / d.meta["params"]["b_theta_nms_rad"]
            * ts
            / (2.0 * math.pi / QUANSER_PITCH_COUNTS)
        )
        moving = np.abs(step_counts) > 0.01
        assert np.mean(np.abs(step_counts[moving] - np.round(step_counts[moving])) > GRID_TOLERANCE) > 0.9


def _online_run(ts_s: float, sensors) -> tuple[list, np.ndarray]:
    """A fresh simulated open-loop run (DTE-like: the identification excitation, another seed)."""
    from heli_plant.core.simulator import PlantConfig, PlantSimulator
    from heli_sim.identification import IdentificationExcitation

    n = int(round(ONLINE_DURATION_S / ts_s))
    sim = PlantSimulator(PARAMS, PlantConfig(ts_s=ts_s, sensors=sensors, sensor_seed=ONLINE_SEED))
    exc = IdentificationExcitation(seed=ONLINE_SEED, duration_s=ONLINE_DURATION_S)
    meas, vel = [], []
    for _ in range(n):
        m, tr = sim.measurement(), sim.truth()
        meas.append(m)
        vel.append((tr.theta_dot_rad_s, tr.psi_dot_rad_s))
        sim.advance(*exc.command(m.t_s, m.theta_rad, m.psi_rad, PARAMS))
    return meas, np.asarray(vel)


@pytest.mark.slow
@pytest.mark.parametrize("preset,ts", [("realistic", DEFAULT_TS_S), ("exact", TS_FAST_S)])
def test_cnn_velocity_rmse_after_warmup(preset, ts):
    meas, vel = _online_run(ts, SENSOR_PRESETS[preset])
    est = _build("cnn", ts, SENSOR_PRESETS[preset])
    estimates = [est.update(m) for m in meas]
    warm = est.warmup_steps
    assert all(e.warmed_up for e in estimates[warm:]) and not estimates[warm - 1].warmed_up
    est_vel = np.array([(e.theta_dot_rad_s, e.psi_dot_rad_s) for e in estimates])
    rmse = np.sqrt(np.mean((est_vel[warm:] - vel[warm:]) ** 2, axis=0))
    assert rmse[0] < VELOCITY_RMSE_MAX_RAD_S and rmse[1] < VELOCITY_RMSE_MAX_RAD_S, rmse


def test_checkpoints_are_small():
    for path in default_model_dir().glob("*.pt"):
        assert path.stat().st_size < 600_000, path


def test_model_dir_copy_is_self_contained(tmp_path):
    """A model directory holding only the realistic 1 ms pair serves exactly that combination."""
    for axis in AXES:
        shutil.copy(default_checkpoint_path("dnn", axis, sensor_preset="realistic", ts_s=TS_FAST_S), tmp_path)
    assert available_checkpoints("dnn", tmp_path) == [("realistic", TS_FAST_S)]
    est = _build("dnn", TS_FAST_S, REALISTIC, model_dir=str(tmp_path))
    assert est.theta.checkpoint_path.parent == tmp_path and est.checkpoint_choice.rule == REASON_EXACT_PRESET
    # exact sensors: none in the directory; the nearest preset family is the shipped exact one, said so
    est = _build("dnn", TS_FAST_S, EXACT, model_dir=str(tmp_path))
    assert est.theta.checkpoint_path == default_checkpoint_path("dnn", "theta", ts_s=TS_FAST_S)
    assert est.checkpoint_choice.rule == REASON_NEAREST and "in the shipped models" in est.checkpoint_choice.why
