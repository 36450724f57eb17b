"""Training (Algorithm 1) on generated data, the train CLI, the tuning budget (validation split of DTR, early
stopping, learning-rate grid; DTE only for the test MSE), reproduction (bitwise on one machine, of a committed
checkpoint within a tolerance), and the learned estimators on a simulated run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from heli_common.params import HeliParams
from heli_common.signals import Measurement, NonFiniteSignal
from heli_common.timing import DEFAULT_TS_S
from heli_estimator import train as train_module
from heli_estimator.core.checkpoint import (
    CheckpointError,
    compare_checkpoints,
    load_checkpoint,
    machine_differences,
    read_checkpoint_dict,
)
from heli_estimator.core.dataset import openloop_file_name, save_dataset, split_blocks
from heli_estimator.core.fingerprint import fingerprint_differences, machine_fingerprint
from heli_estimator.core.learned import LEARNED_KINDS, default_checkpoint_path
from heli_estimator.core.narx import DEFAULT_ORDERS, axis_dataset
from heli_estimator.core.paths import source_resource_dir
from heli_estimator.core.registry import make_estimator
from heli_estimator.train import (
    DEFAULT_LR_GRID,
    TrainConfig,
    evaluate_test,
    main,
    mse,
    predict,
    train_model,
    tune_model,
)
from heli_estimator.training_reproduction import check_reproduction
from heli_sim.identification import IdentificationExcitation, generate_openloop_dataset

TS_S = DEFAULT_TS_S
SMALL_TRAIN_SAMPLES = 1500
SMALL_TEST_SAMPLES = 800
SMALL_STEPS = 240
# A 240-step CNN θ on 1500 samples must explain > 90 % of the test variance of β_θ.
SMALL_RUN_MAX_RELATIVE_MSE = 0.1
# The committed CNN on a fresh open-loop run (seed never used for DTR/DTE), after warm-up.
ONLINE_RUN_SAMPLES = 1500
ONLINE_SEED = 77
CNN_THETA_DOT_RMSE_MAX_RAD_S = 0.05
CNN_PSI_DOT_RMSE_MAX_RAD_S = 0.02
MODELS_DIR = source_resource_dir("models")


@pytest.fixture(scope="module")
def small_runs():
    return (
        generate_openloop_dataset(seed=11, n_samples=SMALL_TRAIN_SAMPLES),
        generate_openloop_dataset(seed=12, n_samples=SMALL_TEST_SAMPLES),
    )


@pytest.fixture(scope="module")
def online_run():
    """A simulated open-loop run as Measurement records + true velocities."""
    from heli_plant.core.simulator import PlantConfig, PlantSimulator

    params = HeliParams()
    sim = PlantSimulator(params, PlantConfig(ts_s=TS_S))
    exc = IdentificationExcitation(seed=ONLINE_SEED, duration_s=ONLINE_RUN_SAMPLES * TS_S)
    meas, vel = [], []
    for _ in range(ONLINE_RUN_SAMPLES):
        m, tr = sim.measurement(), sim.truth()
        meas.append(m)
        vel.append((tr.theta_dot_rad_s, tr.psi_dot_rad_s))
        sim.advance(*exc.command(m.t_s, m.theta_rad, m.psi_rad, params))
    return meas, np.asarray(vel)


def _split_xy(dataset, axis="theta"):
    fit, val = split_blocks([dataset], 0.15, 20, 0)
    return axis_dataset(fit, axis), axis_dataset(val, axis)


def test_small_seeded_training_lowers_test_mse(small_runs):
    train, test = small_runs
    fit_xy, val_xy = _split_xy(train)
    test_xy = axis_dataset([test], "theta")
    cfg = TrainConfig(max_steps=SMALL_STEPS, seed=3, lr=1e-2, eval_every=20)
    result = train_model("cnn", "theta", fit_xy, val_xy, cfg, progress=False)
    variance = float(np.var(test_xy[1]))
    assert evaluate_test(result.net, "theta", test_xy)["test_mse_nm2"] < SMALL_RUN_MAX_RELATIVE_MSE * variance
    again = train_model("cnn", "theta", fit_xy, val_xy, cfg, progress=False)
    assert again.metrics["val_mse_nm2"] == result.metrics["val_mse_nm2"]  # seeds are explicit
    np.testing.assert_array_equal(predict(again.net, test_xy[0][:50]), predict(result.net, test_xy[0][:50]))


def test_validation_split_is_blocks_of_dtr_without_shared_windows(small_runs):
    train, _ = small_runs
    fit, val = split_blocks([train], 0.15, 20, 0)
    steps_fit, steps_val = fit[0].arrays["step"], val[0].arrays["step"]
    assert np.intersect1d(steps_fit, steps_val).size == 0
    assert steps_fit.size + steps_val.size == train.n_samples
    assert steps_val.size == pytest.approx(0.15 * train.n_samples, abs=20)
    assert val[0].meta["val_blocks"] == split_blocks([train], 0.15, 20, 0)[1][0].meta["val_blocks"]  # seeded
    for axis in ("theta", "psi"):
        r = DEFAULT_ORDERS[axis].warmup_steps
        x_val, _ = axis_dataset(val, axis)
        x_fit, _ = axis_dataset(fit, axis)
        n_val_segments = len(np.flatnonzero(np.diff(steps_val) != 1)) + 1
        n_fit_segments = len(np.flatnonzero(np.diff(steps_fit) != 1)) + 1
        # every contiguous part drops its first r rows: no eq. (10) window spans a held-out block's edge
        assert x_val.shape[0] == steps_val.size - r * n_val_segments
        assert x_fit.shape[0] == steps_fit.size - r * n_fit_segments
        # and every validation regressor row is built from validation samples only
        val_angles = set(np.asarray(val[0].arrays["theta_rad" if axis == "theta" else "psi_rad"], float))
        assert set(x_val[:, -1]) <= val_angles and set(x_val[:, DEFAULT_ORDERS[axis].r1 + 1]) <= val_angles


def test_early_stopping_keeps_the_best_validation_weights(small_runs):
    train, _ = small_runs
    fit_xy, val_xy = _split_xy(train, "psi")
    # a deliberately far too large learning rate without decay: the validation MSE stops improving early
    cfg = TrainConfig(max_steps=3000, batch_size=256, lr=0.3, lr_final_fraction=1.0, eval_every=10, patience=3, seed=1)
    res = train_model("dnn", "psi", fit_xy, val_xy, cfg, progress=False)
    m = res.metrics
    assert m["stopped_early"] and m["steps_run"] < cfg.max_steps
    assert m["steps_run"] - m["best_step"] == cfg.patience * cfg.eval_every
    best_step, best_val = min(res.val_curve, key=lambda sv: sv[1])
    assert best_step == m["best_step"] and best_val == m["val_mse_nm2"]
    assert mse(predict(res.net, val_xy[0]), val_xy[1]) == pytest.approx(best_val, rel=1e-6)  # weights restored
    assert res.val_curve[-1][1] > best_val


def test_tuning_grid_selects_by_validation_only(small_runs):
    train, test = small_runs
    fit_xy, val_xy = _split_xy(train)
    cfg = TrainConfig(max_steps=60, eval_every=20)
    tuned = tune_model("mlp", "theta", fit_xy, val_xy, cfg, (1e-3, 1e-2))
    vals = [g["val_mse_nm2"] for g in tuned.grid]
    assert [g["lr"] for g in tuned.grid] == [1e-3, 1e-2] and tuned.lr == [1e-3, 1e-2][int(np.argmin(vals))]
    assert tuned.best.metrics["val_mse_nm2"] == min(vals)
    assert "test_mse_nm2" not in tuned.best.metrics  # tune_model never sees DTE


def _write_small_sets(tmp_path, small_runs, scrambled: bool = False):
    """A DTR and a DTE under the open-loop names; ``scrambled``: the DTE targets permuted (a DTE that would
    pick other weights if it were used for any selection)."""
    from heli_estimator.core.dataset import make_dataset

    train, test = small_runs
    arrays = dict(test.arrays)
    if scrambled:
        rng = np.random.default_rng(0)
        for f in ("friction_theta_nm", "friction_psi_nm"):
            arrays[f] = rng.permutation(arrays[f])
    meta = {k: v for k, v in test.meta.items() if k not in ("ranges", "dataset_id", "format", "format_version")}
    test = make_dataset(arrays, **meta)
    data = tmp_path / ("data_scrambled" if scrambled else "data")
    save_dataset(train, data / openloop_file_name("train"))
    save_dataset(test, data / openloop_file_name("test"))
    return data


@pytest.mark.slow
def test_dte_is_used_for_nothing_but_the_test_mse(tmp_path, small_runs, monkeypatch):
    """Two DTEs (one with its targets scrambled) give the same checkpoint but for the test metrics; and DTE
    rows never reach the tuning."""
    seen = []
    real_tune = train_module.tune_model

    def spy(kind, axis, train_xy, val_xy, cfg, lrs, **kw):
        seen.append((train_xy[0].shape[0], val_xy[0].shape[0]))
        return real_tune(kind, axis, train_xy, val_xy, cfg, lrs, **kw)

    monkeypatch.setattr(train_module, "tune_model", spy)
    outs = []
    for scrambled in (False, True):
        data = _write_small_sets(tmp_path, small_runs, scrambled)
        out = tmp_path / f"models_{scrambled}"
        main(
            [
                "--model",
                "mlp",
                "--axis",
                "theta",
                "--max-steps",
                "80",
                "--eval-every",
                "20",
                "--lrs",
                "1e-3",
                "1e-2",
                "--data-dir",
                str(data),
                "--out",
                str(out),
                "--no-progress",
                "--no-plot",
            ]
        )
        outs.append(out / "mlp_theta.pt")
    a, b = (load_checkpoint(p) for p in outs)
    for name, tensor in a.net.state_dict().items():
        assert torch.equal(tensor, b.net.state_dict()[name]), name
    assert a.meta["metrics"]["test_mse_nm2"] != b.meta["metrics"]["test_mse_nm2"]
    diffs = compare_checkpoints(*outs)
    assert diffs and all(".metrics.test_" in d or ".datasets.test" in d for d in diffs), diffs
    n_dtr_rows = SMALL_TRAIN_SAMPLES - DEFAULT_ORDERS["theta"].warmup_steps
    assert seen and all(SMALL_TEST_SAMPLES < n_fit + n_val < n_dtr_rows for n_fit, n_val in seen)  # DTR, split


def test_train_cli_writes_checkpoint_summary_and_figure(tmp_path):
    out = tmp_path / "models"
    main(
        [
            "--model",
            "mlp",
            "--axis",
            "theta",
            "--epochs",
            "1",
            "--lrs",
            "1e-2",
            "--seed",
            "1",
            "--out",
            str(out),
            "--data-dir",
            str(source_resource_dir("data")),
            "--no-progress",
        ]
    )
    assert (out / "mlp_theta.pt").is_file() and (out / "fig5_friction_estimates.png").is_file()
    summary = json.loads((out / "train_summary.json").read_text())
    row = summary["table2"]["mlp"]["theta"]
    assert math.isfinite(row["test_mse_nm2"]) and row["paper_mse_nm2"] == pytest.approx(2.75e-2)
    assert [s["key"] for s in summary["table2_sets"]] == ["exact/10ms"]
    assert summary["table2_sets"][0]["ranking"] == {"theta": ["mlp"], "psi": []}
    md = (out / "train_summary.md").read_text()
    assert "| MLP |" in md and "## exact sensors, Ts = 10 ms" in md and "Ranking by test MSE" in md
    # the summary alone is rebuilt from the checkpoints
    (out / "train_summary.json").unlink()
    main(["--summary-only", "--out", str(out), "--no-plot"])
    assert json.loads((out / "train_summary.json").read_text())["table2"] == summary["table2"]


def _train_mlp_theta(out, *extra: str):
    """The MLP θ of exact / 10 ms (the cheapest) through the train CLI with ``make train``'s defaults (``extra``
    options on top); returns its checkpoint."""
    main(
        [
            "--model",
            "mlp",
            "--axis",
            "theta",
            "--data-dir",
            str(source_resource_dir("data")),
            "--out",
            str(out),
            "--no-progress",
            "--no-plot",
            *extra,
        ]
    )
    return out / "mlp_theta.pt"


# A budget of a few hundred steps: the whole path of `make train` (data sets, validation split, the
# learning-rate grid, selection, checkpoint and metadata, test metrics), in a fraction of a second.
SHORT_MAX_STEPS = 300


@pytest.fixture(scope="module")
def short_train_twice(tmp_path_factory):
    """The MLP θ trained twice with ``make train``'s settings but ``SHORT_MAX_STEPS`` optimiser steps."""
    return [
        _train_mlp_theta(tmp_path_factory.mktemp(f"short_train_{i}"), "--max-steps", str(SHORT_MAX_STEPS))
        for i in range(2)
    ]


@pytest.mark.slow
def test_make_train_is_bitwise_reproducible_on_one_machine(short_train_twice):
    """Two trainings on this machine (make train's path, a short budget): every tensor and all metadata but
    time stamps and durations equal, and both record this machine's fingerprint."""
    first, second = short_train_twice
    assert load_checkpoint(first).meta["train_config"]["max_steps"] == SHORT_MAX_STEPS
    assert compare_checkpoints(first, second) == []
    assert machine_differences(first, second) == []
    assert load_checkpoint(first).machine == machine_fingerprint(threads=1)


# One full training takes ~20 s of CPU, several times that on a loaded 2-core machine.
MAKE_TRAIN_TIMEOUT_S = 900


@pytest.mark.slow
@pytest.mark.timeout(MAKE_TRAIN_TIMEOUT_S)
def test_make_train_reproduces_the_committed_checkpoint_within_tolerance(tmp_path):
    """On any machine: ``make train``'s MLP θ (the full budget) has test MSE and β̂ on DTE within the stated
    tolerance of the committed checkpoint. (Bitwise equality with it is not tested: the committed networks
    were trained before machine fingerprints were recorded, so no machine is known to match them.)"""
    trained = _train_mlp_theta(tmp_path / "make_train")
    result = check_reproduction(trained, MODELS_DIR / "mlp_theta.pt")
    print(result.describe())
    assert result.within_tolerance, result.describe()
    assert result.reproduced, result.describe()
    assert load_checkpoint(MODELS_DIR / "mlp_theta.pt").meta["train_config"]["lr_grid"] == list(DEFAULT_LR_GRID)


def test_a_checkpoint_without_a_fingerprint_loads_and_matches_no_machine(tmp_path):
    """Checkpoints trained before fingerprints existed load as before, with an unknown fingerprint; a
    fingerprint that differs in one field (e.g. the CPU capability) does not match either."""
    ck = read_checkpoint_dict(MODELS_DIR / "mlp_theta.pt")
    ck.pop("machine", None)
    torch.save(ck, tmp_path / "old.pt")
    old = load_checkpoint(tmp_path / "old.pt")
    assert old.machine is None and old.kind == "mlp"
    here = machine_fingerprint(threads=1)
    assert fingerprint_differences(here, here) == []
    assert fingerprint_differences(None, here) and fingerprint_differences(here, None)
    other = here | {"cpu_capability": "AVX512" if here["cpu_capability"] != "AVX512" else "AVX2"}
    assert [d.split(":")[0] for d in fingerprint_differences(here, other)] == ["cpu_capability"]
    ck["machine"] = here
    torch.save(ck, tmp_path / "new.pt")
    assert load_checkpoint(tmp_path / "new.pt").machine == here
    assert machine_differences(tmp_path / "new.pt", tmp_path / "new.pt") == []
    assert machine_differences(tmp_path / "old.pt", tmp_path / "new.pt")
    assert compare_checkpoints(tmp_path / "old.pt", tmp_path / "new.pt") == []  # the fingerprint is compared apart


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_cnn_estimator_velocity_error_after_warmup(online_run, backend):
    meas, vel = online_run
    est = make_estimator("cnn", ts_s=TS_S, params=HeliParams(), options={"backend": backend})
    estimates = [est.update(m) for m in meas]
    warm = est.warmup_steps
    assert warm == max(DEFAULT_ORDERS["theta"].warmup_steps, DEFAULT_ORDERS["psi"].warmup_steps)
    assert not any(e.warmed_up for e in estimates[:warm]) and all(e.warmed_up for e in estimates[warm:])
    # 'zero' warm-up policy: nothing but zeros before an axis' history is full
    assert all(e.beta_theta_nm == 0.0 for e in estimates[: DEFAULT_ORDERS["theta"].warmup_steps])
    assert all(e.psi_dot_rad_s == 0.0 for e in estimates[:warm])
    est_vel = np.array([(e.theta_dot_rad_s, e.psi_dot_rad_s) for e in estimates])
    rmse = np.sqrt(np.mean((est_vel[warm:] - vel[warm:]) ** 2, axis=0))
    assert rmse[0] < CNN_THETA_DOT_RMSE_MAX_RAD_S and rmse[1] < CNN_PSI_DOT_RMSE_MAX_RAD_S
    # eq. (7): velocity = β̂ / B̄
    e = estimates[-1]
    assert e.theta_dot_rad_s == pytest.approx(e.beta_theta_nm / HeliParams().b_theta_nms_rad)


def test_learned_estimators_agree_with_batch_inference(online_run):
    """The online path (ring buffer + numpy forward) equals batch torch inference on dataset rows."""
    from heli_estimator.core.checkpoint import load_checkpoint
    from heli_estimator.core.narx import build_regressors

    meas, _ = online_run
    for kind in LEARNED_KINDS:
        est = make_estimator(kind, ts_s=TS_S, params=HeliParams())
        betas = np.array([est.update(m).beta_psi_nm for m in meas[:200]])
        ck = load_checkpoint(default_checkpoint_path(kind, "psi"))
        assert ck.path.name == est.psi.checkpoint_path.name
        x = build_regressors([m.tau_psi_nominal_nm for m in meas[:200]], [m.psi_rad for m in meas[:200]], ck.order)
        np.testing.assert_allclose(betas[ck.order.warmup_steps :], predict(ck.net, x), atol=1e-5)


def test_estimator_guards(online_run, tmp_path):
    meas, _ = online_run
    est = make_estimator("cnn", ts_s=TS_S, params=HeliParams(), options={"warmup": "network"})
    for m in meas[:30]:
        last = est.update(m)
    assert last.warmed_up
    # a gap restarts the history (warm-up again)
    after_gap = est.update(meas[40])
    assert not after_gap.warmed_up and est.history_restarts == 1
    bad = Measurement(41, 0.41, float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(NonFiniteSignal):
        est.update(bad)
    with pytest.raises(ValueError, match=r"Ts = 0\.002 s"):
        make_estimator("cnn", ts_s=0.002, params=HeliParams())
    with pytest.raises(ValueError, match="unknown option"):
        make_estimator("cnn", ts_s=TS_S, params=HeliParams(), options={"bogus": 1})
    with pytest.raises(CheckpointError, match="nope.pt"):
        make_estimator("mlp", ts_s=TS_S, params=HeliParams(), options={"checkpoint_theta": str(tmp_path / "nope.pt")})


def test_report_judges_the_paper_ranking_on_every_data_set():
    """A summary with several data sets: the report's Table 2 section has one table each, and claim (d) is
    judged on each (CNN against each baseline, and the paper's whole ranking)."""
    from pathlib import Path

    from heli_analysis import paper, tables

    def rows(cnn, dnn, mlp):
        return {
            k: {a: {"test_mse_nm2": v} for a in ("theta", "psi")} for k, v in (("cnn", cnn), ("dnn", dnn), ("mlp", mlp))
        }

    summary = {
        "table2": rows(1e-4, 2e-4, 3e-4),
        "paper_table2": train_module.PAPER_TABLE2,
        "table2_sets": [
            {"label": "exact sensors, Ts = 10 ms", "table2": rows(1e-4, 2e-4, 3e-4)},
            {"label": "realistic sensors, Ts = 10 ms", "table2": rows(5e-4, 2e-4, 3e-4)},
        ],
    }
    claims = paper.claims_table2(summary)
    verdicts = {c.claim.split(" (paper")[0]: c.verdict for c in claims}
    assert len(claims) == 2 * 2 * 3
    assert verdicts["Table 2 [exact sensors, Ts = 10 ms], β̂θ: ranking CNN < DNN < MLP"] == paper.AGREES
    assert verdicts["Table 2 [realistic sensors, Ts = 10 ms], β̂ψ: ranking CNN < DNN < MLP"] == paper.DISAGREES
    assert verdicts["Table 2 [realistic sensors, Ts = 10 ms], β̂θ: CNN test MSE < DNN"] == paper.DISAGREES
    md = "\n".join(tables.table2_section(Path("train_summary.json"), summary, None))
    assert "### exact sensors, Ts = 10 ms" in md and "### realistic sensors, Ts = 10 ms" in md
    assert "β̂θ: DNN < MLP < CNN (paper: CNN < DNN < MLP)" in md
    # the committed summary: one table per committed (sensor preset, Ts)
    committed = json.loads((MODELS_DIR / "train_summary.json").read_text(encoding="utf-8"))
    assert [s["key"] for s in committed["table2_sets"]] == [
        "exact/10ms",
        "exact/1ms",
        "realistic/10ms",
        "realistic/1ms",
        "randomised/10ms",
        "randomised/1ms",
    ]
    assert committed["table2"] == committed["table2_sets"][0]["table2"]
