"""The randomised family and the checkpoint selection rule (docs/decisions.md#randomised-sensor-training):
randomised identification data (a sensor model per segment, true targets), a small randomised training run
(tiny budget, seconds) with its test MSE on every preset's DTE, and which checkpoints a learned estimator
loads — and why — for preset, other and custom sensors, with and without overrides, and the nearest preset
family when a directory has neither the run's own nor a randomised family; the bringup's run
summary notes and the bag's metadata say the same."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from heli_common.params import HeliParams
from heli_common.sensing import SENSOR_FAMILY_RANDOMISED, SENSOR_PRESETS, sensor_config
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.checkpoint import checkpoint_file_name, load_checkpoint
from heli_estimator.core.checkpoint_selection import (
    REASON_EXACT_PRESET,
    REASON_FAMILY_OPTION,
    REASON_GIVEN,
    REASON_NEAREST,
    REASON_RANDOMISED,
    CheckpointSelectionError,
    choice_for_estimator,
    select_checkpoints,
)
from heli_estimator.core.dataset import TEST, TRAIN, openloop_file_name, save_dataset
from heli_estimator.core.learned import default_checkpoint_path
from heli_estimator.core.narx import AXES, contiguous_segments
from heli_estimator.core.registry import make_estimator
from heli_sim.identification import generate_openloop_dataset, generate_randomised_dataset, segment_seed
from heli_sim.sensor_distribution import DEFAULT_SENSOR_DISTRIBUTION

REPO = Path(__file__).resolve().parents[1]
KIND = "mlp"  # the smallest network: the tiny training run takes a second
SEGMENT_SAMPLES = 400
CUSTOM = sensor_config({"theta": {"counts_per_rev": 3000}, "psi": {"counts_per_rev": 6000}, "delay_steps": 1})


@pytest.fixture(scope="module")
def randomised_dirs(tmp_path_factory):
    """A data directory with tiny randomised DTR / DTE and the committed exact DTE, and a model directory
    with the committed exact and realistic MLP checkpoints plus a randomised pair trained here."""
    from heli_estimator.train import main as train_main

    data = tmp_path_factory.mktemp("data")
    models = tmp_path_factory.mktemp("models")
    for which, seed, segments in ((TRAIN, 11, 3), (TEST, 12, 2)):
        ds = generate_randomised_dataset(seed, n_segments=segments, n_samples=SEGMENT_SAMPLES)
        save_dataset(ds, data / openloop_file_name(which, sensor_preset=SENSOR_FAMILY_RANDOMISED))
    shutil.copy(load_openloop_path(TEST), data)
    train_main(
        [
            "--model", KIND, "--axis", "both", "--sensors", SENSOR_FAMILY_RANDOMISED, "--max-steps", "40",
            "--eval-every", "20", "--lrs", "0.01", "--data-dir", str(data), "--out", str(models),
            "--no-progress", "--no-plot",
        ]
    )  # fmt: skip
    for preset in ("exact", "realistic"):
        for axis in AXES:
            shutil.copy(default_checkpoint_path(KIND, axis, sensor_preset=preset), models)
    return data, models


def load_openloop_path(which: str):
    from heli_estimator.core.paths import default_data_dir

    return default_data_dir() / openloop_file_name(which)


def test_randomised_data_draw_a_sensor_model_per_segment_and_keep_true_targets():
    ds = generate_randomised_dataset(5, n_segments=3, n_samples=SEGMENT_SAMPLES)
    segments = contiguous_segments(ds.arrays["step"])
    assert [s.stop - s.start for s in segments] == [SEGMENT_SAMPLES] * 3  # a gap between segments
    assert ds.sensor_preset == SENSOR_FAMILY_RANDOMISED and ds.meta["sensors"]["distribution"]["delay_support"]
    draws = ds.meta["segments"]
    assert len({yaml.safe_dump(d["sensors"]) for d in draws}) > 1  # the sensors differ between segments
    # Segment 1 alone, simulated with its own sensors: the same measured angles and the TRUE friction target.
    d = draws[1]
    sensors = sensor_config(
        {
            "preset": "exact",
            "theta": d["sensors"]["theta"],
            "psi": d["sensors"]["psi"],
            "delay_steps": d["sensors"]["delay_steps"],
        }
    )
    alone = generate_openloop_dataset(segment_seed(5, 1), n_samples=SEGMENT_SAMPLES, sensors=sensors)
    for field in ("theta_rad", "friction_theta_nm", "friction_psi_nm"):
        np.testing.assert_array_equal(ds.arrays[field][segments[1]], alone.arrays[field])
    exact = generate_openloop_dataset(segment_seed(5, 1), n_samples=SEGMENT_SAMPLES)
    np.testing.assert_allclose(ds.arrays["friction_theta_nm"][segments[1]], exact.arrays["friction_theta_nm"], atol=0.5)


def test_distribution_draws_stay_on_its_documented_support():
    dist = DEFAULT_SENSOR_DISTRIBUTION
    rng = np.random.default_rng(0)
    for _ in range(200):
        draw = dist.draw(rng)
        assert draw.sensors.delay_steps in dist.delay_support
        for axis in AXES:
            assert dist.on_support(axis, getattr(draw.sensors, axis))
    assert not dist.on_support("theta", sensor_config({"theta": {"counts_per_rev": 3000}}).theta)


@pytest.mark.slow  # the fixture trains a network
def test_tiny_randomised_training_run(randomised_dirs):
    _, models = randomised_dirs
    for axis in AXES:
        ck = load_checkpoint(models / checkpoint_file_name(KIND, axis, SENSOR_FAMILY_RANDOMISED))
        assert ck.sensor_preset == SENSOR_FAMILY_RANDOMISED and ck.ts_s == DEFAULT_TS_S
        assert ck.sensors["distribution"]["counts_support"] == list(DEFAULT_SENSOR_DISTRIBUTION.counts_support)
        by_dte = ck.meta["metrics"]["test_mse_by_dte_nm2"]
        assert set(by_dte) == {SENSOR_FAMILY_RANDOMISED, "exact"}  # the presets' DTE found in --data-dir
        assert by_dte[SENSOR_FAMILY_RANDOMISED] == ck.meta["metrics"]["test_mse_nm2"]
        assert all(np.isfinite(v) and v > 0 for v in by_dte.values())
    summary = (models / "train_summary.md").read_text(encoding="utf-8")
    assert "randomised sensors, Ts = 10 ms" in summary and "exact DTE" in summary


@pytest.mark.slow  # the fixture trains a network
@pytest.mark.parametrize(
    ("sensors", "family", "rule"),
    [
        (SENSOR_PRESETS["exact"], "exact", REASON_EXACT_PRESET),
        (SENSOR_PRESETS["realistic"], "realistic", REASON_EXACT_PRESET),
        (SENSOR_PRESETS["noisy"], SENSOR_FAMILY_RANDOMISED, REASON_RANDOMISED),  # a preset without its own
        (CUSTOM, SENSOR_FAMILY_RANDOMISED, REASON_RANDOMISED),
    ],
    ids=["exact", "realistic", "noisy", "custom"],
)
def test_selection_rule_without_overrides(randomised_dirs, sensors, family, rule):
    _, models = randomised_dirs
    est = make_estimator(
        KIND, ts_s=DEFAULT_TS_S, params=HeliParams(), options={"model_dir": str(models)}, sensors=sensors
    )
    choice = est.checkpoint_choice
    assert (choice.family, choice.rule) == (family, rule)
    assert est.theta.checkpoint_path == models / checkpoint_file_name(KIND, "theta", family)
    assert est.psi.sensor_preset == family
    assert repr(sensors.preset) in choice.why and family in choice.describe()


@pytest.mark.slow  # the fixture trains a network
def test_selection_overrides_and_errors(randomised_dirs, tmp_path):
    _, models = randomised_dirs
    opts = {"model_dir": str(models)}
    # The preset-trained network on other sensors: only with allow_sensor_mismatch (an experiment).
    with pytest.raises(CheckpointSelectionError, match="allow_sensor_mismatch"):
        make_estimator(
            KIND,
            ts_s=DEFAULT_TS_S,
            params=HeliParams(),
            sensors=CUSTOM,
            options=opts | {"checkpoint_family": "realistic"},
        )
    est = make_estimator(
        KIND,
        ts_s=DEFAULT_TS_S,
        params=HeliParams(),
        sensors=CUSTOM,
        options=opts | {"checkpoint_family": "realistic", "allow_sensor_mismatch": True},
    )
    assert (est.checkpoint_choice.family, est.checkpoint_choice.rule) == ("realistic", REASON_FAMILY_OPTION)
    # a model_dir that does not exist is named, not silently replaced by the shipped models
    with pytest.raises(CheckpointSelectionError, match="model_dir .*missing-models.* is not a directory"):
        make_estimator(
            KIND,
            ts_s=DEFAULT_TS_S,
            params=HeliParams(),
            sensors=CUSTOM,
            options={"model_dir": str(tmp_path / "missing-models")},
        )
    # The randomised family on preset sensors, by the option; given files win over the rule.
    est = make_estimator(
        KIND,
        ts_s=DEFAULT_TS_S,
        params=HeliParams(),
        sensors=SENSOR_PRESETS["exact"],
        options=opts | {"checkpoint_family": SENSOR_FAMILY_RANDOMISED},
    )
    assert est.theta.sensor_preset == SENSOR_FAMILY_RANDOMISED
    given = models / checkpoint_file_name(KIND, "psi", SENSOR_FAMILY_RANDOMISED)
    choice = select_checkpoints(KIND, CUSTOM, DEFAULT_TS_S, model_dir=models, given={"psi": given})
    assert choice.rule == REASON_GIVEN and choice.psi == given
    # No randomised family in the directory: other sensors get the nearest preset family, named with why (here
    # the shipped realistic pair: its encoders are nearest 3000 / 6000 counts; the directory's exact pair is
    # infinitely far); a pinned family that is missing still fails, naming it.
    for axis in AXES:
        shutil.copy(models / checkpoint_file_name(KIND, axis, "exact"), tmp_path)
    choice = select_checkpoints(KIND, CUSTOM, DEFAULT_TS_S, model_dir=tmp_path)
    assert (choice.family, choice.rule, choice.sensors_differ) == ("realistic", REASON_NEAREST, True)
    assert "in the shipped models" in choice.why and "θ 3000 counts/rev" in choice.why
    with pytest.raises(CheckpointSelectionError, match=r"checkpoint_family = 'randomised' has no checkpoints"):
        select_checkpoints(KIND, CUSTOM, DEFAULT_TS_S, model_dir=tmp_path, family=SENSOR_FAMILY_RANDOMISED)
    assert choice_for_estimator("kalman", DEFAULT_TS_S, CUSTOM, {}) is None


@pytest.mark.slow  # the fixture trains a network
def test_run_summary_and_bag_metadata_name_the_choice(randomised_dirs, tmp_path):
    """The bringup's plan (pure, no processes): the summary notes and the recorder's custom_data."""
    from heli_bringup.graph import scenario_plan
    from heli_sim.scenario import load_scenario

    _, models = randomised_dirs
    s = load_scenario(
        REPO / "bringup/scenarios/case2_feedforward_cnn.yaml",
        {
            "estimator": {"name": KIND, "options": {"model_dir": str(models)}},
            "sensors": {"theta": {"counts_per_rev": 3000}, "psi": {"counts_per_rev": 6000}, "delay_steps": 1},
        },
    )
    plan = scenario_plan(s, tmp_path / "bag")
    assert any("randomised family" in note and "custom" in note for note in plan.notes)
    recorder = next(n for n in plan.nodes if n.name == "recorder")
    record = yaml.safe_load(recorder.params["checkpoints_yaml"])["estimator"]
    assert record["family"] == SENSOR_FAMILY_RANDOMISED and record["rule"] == REASON_RANDOMISED
    assert record["checkpoint_theta"].endswith(checkpoint_file_name(KIND, "theta", SENSOR_FAMILY_RANDOMISED))


# The selection, its failure (which lists the checkpoints found, reading their metadata) and a learned estimator on
# the default numpy backend, in a fresh interpreter: none of it imports torch (docs/decisions.md#start-up).
_NO_TORCH_PROBE = """
import shutil, sys, tempfile
from pathlib import Path
from heli_common.params import HeliParams
from heli_common.sensing import SENSOR_PRESETS
from heli_common.signals import Measurement
from heli_estimator.core.checkpoint_selection import (
    CheckpointSelectionError, available_checkpoints, choice_for_estimator, select_checkpoints,
)
from heli_estimator.core.learned import default_checkpoint_path
from heli_estimator.core.registry import make_estimator

choice = select_checkpoints("cnn", SENSOR_PRESETS["realistic"], 0.001)
assert choice.theta.name == "cnn_theta_realistic_ts1ms.pt" and choice.rule == "exact-preset", choice
assert choice_for_estimator("mlp", 0.01, SENSOR_PRESETS["noisy"], {}).family == "randomised"
assert ("realistic", 0.01) in available_checkpoints("dnn")
with tempfile.TemporaryDirectory() as tmp:
    for axis in ("theta", "psi"):
        shutil.copy(default_checkpoint_path("mlp", axis), tmp)
    near = select_checkpoints("mlp", SENSOR_PRESETS["realistic"], 0.01, model_dir=tmp)
    assert near.rule == "nearest preset family" and near.theta.name == "mlp_theta_realistic.pt", near
    try:
        select_checkpoints("mlp", SENSOR_PRESETS["realistic"], 0.002, model_dir=tmp)
    except CheckpointSelectionError as exc:
        assert "no checkpoint at Ts = 0.002 s" in str(exc) and "exact at Ts = 0.01 s" in str(exc), exc
    else:
        raise AssertionError("no error")
est = make_estimator("cnn", ts_s=0.01, params=HeliParams())
print(est.update(Measurement(0, 0.0, 0.1, 0.2, 1.0, 0.5, 0.0, 0.0)).estimator)
print(sorted(m for m in sys.modules if m.split(".")[0] == "torch"))
"""


def test_selection_and_the_numpy_backend_need_no_torch():
    done = subprocess.run([sys.executable, "-c", _NO_TORCH_PROBE], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-2:] == ["cnn", "[]"], done.stdout
