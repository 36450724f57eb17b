"""The learned estimators trained on a rig's own bags (docs/decisions.md#rig-training,
docs/decisions.md#offline-reference): the offline reference's error on simulated bags against a bound derived
from the encoder quantisation and the model, and against the backward difference; its forward pass is the
Kalman filter's; ``heli-sil train --data`` on bags of a perturbed plant never reads plant truth, writes
checkpoints that carry the model file, the sensors, Ts and the reference's measured error; the selection picks
them from ``model_dir`` and says so; other sensors get the nearest preset family, named; bad input is one line,
exit 3. Small budgets: a tiny CNN, 30 s bags."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from heli_common import bags as bags_module
from heli_common import topics
from heli_common.model_file import RigModel, write_model
from heli_common.params import HeliParams
from heli_common.sensing import ACTUATOR_PRESETS, SENSOR_PRESETS, sensor_config
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.checkpoint_format import checkpoint_file_name, read_checkpoint_file
from heli_estimator.core.checkpoint_selection import REASON_NEAREST, REASON_RIG, select_checkpoints
from heli_estimator.core.kalman import make_kalman
from heli_estimator.core.offline_reference import offline_reference
from heli_estimator.core.registry import make_estimator
from heli_estimator.core.smoother import SmootherSettings, smooth_record
from heli_estimator.rig_data import read_rig_bag, rig_dataset
from heli_sim.closed_loop import replay_estimator
from heli_sim.reference_error import simulate_identification

REPO = Path(__file__).resolve().parents[1]
TS = DEFAULT_TS_S
BAG_S = 30.0
REALISTIC = SENSOR_PRESETS["realistic"]
TINY = ["--model", "cnn", "--max-steps", "60", "--eval-every", "20", "--lrs", "0.01", "--no-progress"]


def perturbed_model() -> RigModel:
    """A rig that is not Table 4: pitch inertia +20 %, k_pp −15 %, both frictions moved, realistic rotors."""
    p = HeliParams()
    params = dataclasses.replace(
        p, j_eq_p_kgm2=1.2 * p.j_eq_p_kgm2, k_pp=0.85 * p.k_pp, b_theta_nms_rad=1.0, b_psi_nms_rad=0.25
    )
    return RigModel(params=params, actuators=ACTUATOR_PRESETS["realistic"], name="test_rig")


def rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The model file, three bags of the identification experiment on the perturbed plant (realistic encoders,
    rotor lag on): one recording plant truth too (it must not be read), two without; a tiny CNN trained on them
    with ``heli-sil train --data``, the topics every bag read asked for."""
    from heli_bringup.record_bag import RIG_TOPICS, write_record_bag
    from heli_sim.rig_training import main as train_main

    root = tmp_path_factory.mktemp("rig")
    model = perturbed_model()
    model_file = write_model(model, root / "rig.yaml")
    scenario = {"ts_s": TS, "sensors": {"preset": "realistic"}}
    paths = []
    for i, seed in enumerate((301, 302, 303)):
        record = simulate_identification(model, REALISTIC, TS, BAG_S, seed)
        paths.append(
            write_record_bag(
                record,
                root / f"b{seed}" / "bag",
                (*RIG_TOPICS, topics.PLANT_TRUTH) if i == 0 else RIG_TOPICS,
                ts_s=TS,
                scenario=scenario,
            )
        )
    asked: list[tuple[str, ...]] = []
    original = bags_module.read_bag

    def spy(bag_dir, topic_names=None):
        asked.append(tuple(topic_names) if topic_names is not None else ("<all>",))
        return original(bag_dir, topic_names)

    bags_module.read_bag = spy
    try:
        argv = ["--data", *map(str, paths), "--model-file", str(model_file), "--out", str(root / "models")]
        code = train_main([*argv, "--reference-check-s", "10", "--orders", "6", "6", "18", "10", *TINY])
    finally:
        bags_module.read_bag = original
    assert code == 0
    return {"model": model, "file": model_file, "bags": paths, "models": root / "models", "asked": asked}


# ------------------------------------------------------------------------------------------ the reference
@pytest.mark.parametrize("sensors", ["exact", "realistic"])
def test_reference_error_is_below_its_derived_bound_and_beats_the_backward_difference(sensors):
    """On a simulated bag of the model (rotor lag on) the reference's velocity RMSE is below the smoother's own
    posterior standard deviation — the bound its Riccati recursion derives from the encoder quantisation
    (R = q²/12, floored at 1e-5 rad for exact angles), σ_a, Ts and the model's B/J; about twice the measured
    error, that is the margin — and at most a fifth of the backward difference's; β = B·γ̇ errs by B times as
    much."""
    model, sens = perturbed_model(), SENSOR_PRESETS[sensors]
    record = simulate_identification(model, sens, TS, BAG_S, 7)
    ref = offline_reference(record, model, sens)  # Ts from the record's time column
    truth, meas = record.truth, record.measurement
    assert ref.ts_s == pytest.approx(TS) and np.array_equal(ref.step, truth["step"])
    for axis in ("theta", "psi"):
        rate, std = getattr(ref, f"{axis}_dot_rad_s"), getattr(ref, f"{axis}_dot_std_rad_s")
        error = rmse(rate, truth[f"{axis}_dot_rad_s"])
        bound = float(np.median(std))
        backward = rmse(np.diff(meas[f"{axis}_rad"]) / TS, truth[f"{axis}_dot_rad_s"][1:])
        assert error < bound, (axis, error, bound)
        assert error < backward / 5.0, (axis, error, backward)
        b = getattr(model.params, f"b_{axis}_nms_rad")
        assert rmse(getattr(ref, f"friction_{axis}_nm"), truth[f"friction_{axis}_nm"]) == pytest.approx(b * error)
    # Without the rotor lag in its input the smoother does worse (what modelling it buys).
    unlagged = offline_reference(record, model, sens, settings=SmootherSettings(model_rotor_lag=False))
    assert rmse(unlagged.theta_dot_rad_s, truth["theta_dot_rad_s"]) > rmse(
        ref.theta_dot_rad_s, truth["theta_dot_rad_s"]
    )


def test_the_smoothers_forward_pass_is_the_kalman_filter():
    """One definition: the RTS smoother's forward pass (ideal rotors, the filter's σ_a) is the ``kalman``
    estimator, bit for bit."""
    model = RigModel(params=perturbed_model().params)
    record = simulate_identification(model, REALISTIC, TS, 10.0, 5)
    m = record.measurement
    sigma = {"accel_stddev_theta_rad_s2": 0.07, "accel_stddev_psi_rad_s2": 0.02}
    run = smooth_record(
        m["theta_rad"], m["psi_rad"], m["u_theta_pwm"], m["u_psi_pwm"], params=model.params,
        actuators=model.actuators, sensors=REALISTIC, ts_s=TS, settings=SmootherSettings(**sigma),
    )  # fmt: skip
    kalman = replay_estimator(make_kalman(TS, model.params, REALISTIC, **sigma), record, TS)
    assert np.array_equal(run.filtered_theta_dot_rad_s, kalman["theta_dot_rad_s"])
    assert np.array_equal(run.filtered_psi_dot_rad_s, kalman["psi_dot_rad_s"])
    assert rmse(run.theta_dot_rad_s, record.truth["theta_dot_rad_s"]) < rmse(
        kalman["theta_dot_rad_s"], record.truth["theta_dot_rad_s"]
    )


def test_reference_undoes_a_sensor_delay_and_cuts_at_step_gaps():
    model = perturbed_model()
    delayed = sensor_config({"preset": "realistic", "delay_steps": 2})
    record = simulate_identification(model, delayed, TS, 10.0, 9)
    cols = {k: np.asarray(v) for k, v in record.measurement.items()}
    gap = np.ones(cols["step"].size, dtype=bool)
    gap[400:410] = False  # ten samples lost
    ref = offline_reference({k: v[gap] for k, v in cols.items()}, model, delayed)
    assert ref.n_segments == 2 and ref.delay_steps == 2
    # the last two steps of each stretch have no angle of their own yet
    assert ref.step.size == gap.sum() - 4 and 398 not in ref.step and 397 in ref.step
    true = record.truth["theta_dot_rad_s"][ref.step]
    assert rmse(ref.theta_dot_rad_s, true) < 0.02
    shifted = offline_reference(record, model, REALISTIC)  # the delay ignored: the reference lags the truth
    assert rmse(shifted.theta_dot_rad_s, record.truth["theta_dot_rad_s"]) > 2 * rmse(ref.theta_dot_rad_s, true)


# ------------------------------------------------------------------------------------------ train --data
@pytest.mark.slow  # the fixture trains a (tiny) network
def test_training_never_reads_plant_truth(rig, tmp_path):
    assert rig["asked"] and set(rig["asked"]) == {(topics.MEASUREMENT,)}
    # the bag that recorded truth gives the same data set as the same run written without it
    from heli_bringup.record_bag import RIG_TOPICS, write_record_bag

    record = simulate_identification(rig["model"], REALISTIC, TS, BAG_S, 301)
    bare = write_record_bag(record, tmp_path / "bare" / "bag", RIG_TOPICS, ts_s=TS, scenario={"ts_s": TS})
    with_truth, without = (read_rig_bag(p) for p in (rig["bags"][0], bare))
    a, _ = rig_dataset(with_truth, rig["model"], REALISTIC)
    b, _ = rig_dataset(without, rig["model"], REALISTIC)
    assert a.dataset_id == b.dataset_id


@pytest.mark.slow
def test_rig_checkpoints_record_the_model_file_sensors_ts_and_the_reference(rig):
    model, models = rig["model"], rig["models"]
    digest = hashlib.sha256(rig["file"].read_bytes()).hexdigest()
    for axis in ("theta", "psi"):
        ck = read_checkpoint_file(models / checkpoint_file_name("cnn", axis, "realistic"), tensors=False)
        assert ck["model_file"]["name"] == "test_rig" and ck["model_file"]["sha256"] == digest
        assert ck["model_file"]["values"] == model.values()
        assert ck["sensor_preset"] == "realistic" and ck["sensors"]["theta.counts_per_rev"] == 4096
        assert ck["ts_s"] == TS and ck["params"]["b_theta_nms_rad"] == 1.0
        assert (ck["narx"]["r1"], ck["narx"]["r2"]) == ((6, 6) if axis == "theta" else (18, 10))  # --orders
        reference = ck["reference"]
        assert reference["smoother"]["method"] == "rts" and reference["b_theta_nms_rad"] == 1.0
        assert reference["split"]["split"] == "bag"  # three bags: the last one is DTE
        labels = [c["label"] for c in reference["measured_error"]["conditions"]]
        assert labels == ["bags' sensors", "exact"]  # the bags' sensors are the realistic preset
        assert ck["datasets"]["test_names"] == ["rig:b303"]
    measured = yaml.safe_load((models / "data" / "reference_error.json").read_text())
    row = measured["conditions"][0]
    assert row["theta"]["velocity_rmse_rad_s"] < row["theta"]["backward_difference_rmse_rad_s"] / 5
    assert sorted(p.name for p in (models / "data").glob("*.npz")) == ["dte_rig_b303.npz", "dtr_rig_b301.npz",
                                                                       "dtr_rig_b302.npz"]  # fmt: skip


@pytest.mark.slow
def test_selection_picks_the_rig_checkpoints_and_says_so(rig, tmp_path):
    from heli_bringup.graph import scenario_plan
    from heli_sim.scenario import load_scenario

    model, models = rig["model"], rig["models"]
    est = make_estimator("cnn", ts_s=TS, params=HeliParams(), options={"model_dir": str(models)}, sensors=REALISTIC)
    choice = est.checkpoint_choice
    assert (choice.family, choice.rule, choice.sensors_differ) == ("realistic", REASON_RIG, False)
    assert "rig's own bags" in choice.why and "'test_rig'" in choice.why
    # eq. (7) divides by the model file's B (the targets' B), whatever the run's nominal model
    assert est.b_bar == (model.params.b_theta_nms_rad, model.params.b_psi_nms_rad)
    assert (est.theta.order.r1, est.theta.order.r2) == (6, 6)  # the checkpoint's own orders
    record = simulate_identification(model, REALISTIC, TS, 3.0, 11)
    estimates = replay_estimator(est, record, TS)
    assert np.all(np.isfinite(estimates["theta_dot_rad_s"]))
    np.testing.assert_allclose(estimates["beta_theta_nm"], 1.0 * estimates["theta_dot_rad_s"])
    # the run summary note and the bag's metadata say the same
    s = load_scenario(
        REPO / "bringup/scenarios/case2_feedforward_cnn.yaml",
        {"estimator": {"name": "cnn", "options": {"model_dir": str(models)}}, "sensors": {"preset": "realistic"}},
    )
    plan = scenario_plan(s, tmp_path / "bag")
    assert any("rig's own bags" in note for note in plan.notes), plan.notes
    recorder = next(n for n in plan.nodes if n.name == "recorder")
    assert yaml.safe_load(recorder.params["checkpoints_yaml"])["estimator"]["rule"] == REASON_RIG


@pytest.mark.slow
def test_the_batched_engine_divides_by_the_rig_checkpoints_b_too(rig):
    """A run with the rig's checkpoints (here on the Table 4 plant, 5 s): batched equals in-process (eq. (7)
    with the model file's B in both)."""
    from heli_sim.batched import run_batched
    from heli_sim.scenario import load_scenario
    from heli_sim.scenario_run import run_inprocess

    s = load_scenario(
        REPO / "bringup/scenarios/case2_feedforward_cnn.yaml",
        {
            "duration_s": 5.0,
            "estimator": {"name": "cnn", "options": {"model_dir": str(rig["models"])}},
            "sensors": {"preset": "realistic"},
        },
    )
    scalar = run_inprocess(s.config)
    (batched,) = run_batched([s.config], trajectories=True)
    assert batched.ok and batched.record is not None, batched.error
    for field in ("beta_theta_nm", "theta_dot_rad_s", "psi_dot_rad_s"):
        np.testing.assert_allclose(batched.record.estimate[field], scalar.estimate[field], rtol=0, atol=1e-9)
    warm = np.asarray(scalar.estimate["warmed_up"], dtype=bool)
    ratio = np.asarray(scalar.estimate["beta_theta_nm"])[warm] / np.asarray(scalar.estimate["theta_dot_rad_s"])[warm]
    np.testing.assert_allclose(ratio[np.isfinite(ratio)], rig["model"].params.b_theta_nms_rad)


@pytest.mark.slow
def test_other_sensors_get_the_nearest_preset_family_named(rig):
    models = rig["models"]
    custom = sensor_config({"theta": {"counts_per_rev": 3000}, "psi": {"counts_per_rev": 6000}})
    choice = select_checkpoints("cnn", custom, TS, model_dir=models)
    # the rig's realistic pair and the shipped one are equally near; the model directory wins the tie
    assert (choice.rule, choice.family, choice.theta.parent) == (REASON_NEAREST, "realistic", models)
    assert "nearest preset family" in choice.why and "'custom'" in choice.why and "rig's own bags" in choice.why
    exact = select_checkpoints("cnn", SENSOR_PRESETS["exact"], TS, model_dir=models)
    assert exact.family == "exact" and "in the shipped models" in exact.why  # encoders are infinitely far


# ------------------------------------------------------------------------------------------ bad input
def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_bad_input_is_one_line_and_exit_3(tmp_path, capsys):
    from heli_bringup.record_bag import RIG_TOPICS, write_record_bag
    from heli_sim.rig_training import main

    model = perturbed_model()
    model_file = write_model(model, tmp_path / "rig.yaml")
    record = simulate_identification(model, REALISTIC, TS, 2.0, 1)
    good = write_record_bag(record, tmp_path / "good" / "bag", RIG_TOPICS, ts_s=TS, scenario={"ts_s": TS})  # no sensors
    slow = write_record_bag(
        simulate_identification(model, REALISTIC, 0.02, 2.0, 1), tmp_path / "slow" / "bag", RIG_TOPICS, ts_s=0.02,
        scenario={"ts_s": 0.02},
    )  # fmt: skip
    empty = tmp_path / "empty"
    empty.mkdir()
    base = ["--out", str(tmp_path / "out"), "--counts-per-rev", "4096", "8192", *TINY]
    cases = [
        (["--data", str(good), *base], "needs --model-file"),
        (["--data", str(good), "--model-file", str(tmp_path / "none.yaml"), *base], "cannot read"),
        (["--data", str(empty), "--model-file", str(model_file), *base], f"bag {empty}"),
        (["--data", str(good), str(slow), "--model-file", str(model_file), *base], "mixed Ts"),
        (["--data", str(good), "--model-file", str(model_file), *base[:2], *TINY], "does not record its sensor model"),
    ]
    for argv, expected in cases:
        assert main(argv) == 3, argv
        line = _one_line(capsys)
        assert line.startswith("error: ") and expected in line, line
    assert not (tmp_path / "out").exists()
