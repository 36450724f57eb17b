"""Offline training of the NARX friction estimators (Algorithm 1) and the Table 2 / Fig. 5 report.

    python -m heli_estimator.train [--model cnn|mlp|dnn|all] [--axis theta|psi|both]
        [--sensors exact [realistic ...]] [--ts 0.01 [0.001 ...]] [--out DIR] [--data-dir DIR]
        [--data-source openloop|FILE.npz|BAGDIR ...] [--test-source openloop|FILE.npz|BAGDIR ...]
        [--lrs 1e-3 3e-3 1e-2] [--max-steps N | --epochs N] [--eval-every N] [--patience N] [--seed S]
        [--loss mse|l1|huber] [--orders THETA_R1 THETA_R2 PSI_R1 PSI_R2] [--summary-only]

One checkpoint per (model, axis, sensor preset, Ts): every combination of ``--sensors`` × ``--ts`` is
trained on its own open-loop DTR and tested on its own DTE (``make train``: exact and realistic sensors at
10 ms and 1 ms). File names: :func:`heli_estimator.core.checkpoint.checkpoint_file_name`.

Algorithm 1: (1) DTR/DTE as :mod:`heli_estimator.core.dataset` data sets: the committed open-loop sets
(different seeds; written by ``python -m heli_sim.identification``, which this module does not import), other
``.npz`` data sets, or recorded closed-loop bags; (2) hyper-parameters below; (3) initialisation (PyTorch
default; ``--init algorithm1`` for the CNN gives Algorithm 1's filters U[−1, 1], V U[0, 1] — see
heli_estimator.core.model for why it is not the default); (4–8) training with the squared error (16) — here
its mean over a mini-batch (MSE) on standardised targets (``TrainConfig.loss`` / ``--loss``: 'mse', the
default; 'l1' and 'huber' are available); (9–11) test forward pass and MSE of β̂ [N·m²] on DTE (Table 2).

The same tuning budget for every model (docs/decisions.md#training-and-baselines):

* a validation split of DTR — :data:`VAL_BLOCKS` contiguous blocks of equal length, :data:`VAL_FRACTION` of
  them (seeded by :data:`SPLIT_SEED`, the same blocks for every model) held out; regressors are built
  inside each part only, so no eq. (10) window spans a training and a validation sample;
* Adam, mini-batches of :data:`DEFAULT_BATCH_SIZE`, at most :data:`DEFAULT_MAX_STEPS` optimiser steps with
  the learning rate cosine-decayed to 1 % over them, the validation MSE every :data:`DEFAULT_EVAL_EVERY`
  steps, early stopping after :data:`DEFAULT_PATIENCE` evaluations without improvement; the weights of the
  best validation MSE are kept;
* the learning-rate grid :data:`DEFAULT_LR_GRID`: the run with the lowest best validation MSE is kept.

DTE is used for nothing but the reported test MSE of the kept network: :func:`tune_model` never sees it.
Deterministic: every run is seeded (weights, shuffling, split) and uses one CPU thread, so on one machine
``make train`` gives the same checkpoints bit for bit (:func:`heli_estimator.core.checkpoint.compare_checkpoint_dirs`);
each records the fingerprint of the machine that trained it, and against checkpoints of another machine a
retraining agrees within the tolerance of :mod:`heli_estimator.training_reproduction`
(docs/decisions.md#training-reproducibility).

Outputs in ``--out`` (default: the package ``models/`` directory): the checkpoints
(:mod:`heli_estimator.core.checkpoint`), ``train_summary.json`` and ``train_summary.md`` (Table 2 per
(sensor preset, Ts), built from every checkpoint present in ``--out``, beside the paper's values, with the
ranking that comes out and what the tuning chose) and ``fig5_friction_estimates.png`` (exact sensors,
10 ms, when that set is trained).

The code, one concern a module: :mod:`heli_estimator.training_config` (the budget, :class:`TrainConfig`),
:mod:`heli_estimator.training_data` (data sets, the validation split), :mod:`heli_estimator.training_loop`
(:func:`train_model`, :func:`tune_model`), :mod:`heli_estimator.training_metrics` (β̂, the test MSE),
:mod:`heli_estimator.training_checkpoint` (checkpoint writing) and :mod:`heli_estimator.training_summary`
(Table 2, Fig. 5); this module is the command line and re-exports their names.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from heli_common.command_line import parse_args, prog
from heli_common.paper_tables import PAPER_TABLE2
from heli_common.params import HeliParams
from heli_common.sensing import SENSOR_FAMILY_RANDOMISED, SENSOR_PRESET_EXACT, TRAINING_SENSOR_SETS
from heli_common.timing import DEFAULT_TS_S, same_ts
from heli_estimator.core.dataset import OPENLOOP_SENSOR_PRESETS, TEST, TRAIN, NarxDataset, load_openloop
from heli_estimator.core.model import KINDS
from heli_estimator.core.narx import AXES, NarxOrder, axis_dataset, default_order
from heli_estimator.core.paths import default_model_dir
from heli_estimator.core.scaling import DEFAULT_TRANSFORM, TRANSFORMS
from heli_estimator.training_checkpoint import write_checkpoint
from heli_estimator.training_config import (
    DEFAULT_BATCH_SIZE,
    DEFAULT_EVAL_EVERY,
    DEFAULT_LOSS,
    DEFAULT_LR,
    DEFAULT_LR_GRID,
    DEFAULT_MAX_STEPS,
    DEFAULT_PATIENCE,
    LOSS_FUNCTIONS,
    LR_FINAL_FRACTION,
    MIN_IMPROVEMENT,
    OPTIMIZERS,
    TrainConfig,
)
from heli_estimator.training_data import (
    DATASET_SUFFIX,
    OPENLOOP,
    SPLIT_SEED,
    VAL_BLOCKS,
    VAL_FRACTION,
    datasets_record,
    load_datasets,
    training_sensors,
    validation_split,
)
from heli_estimator.training_loop import TrainResult, TuneResult, train_model, tune_model
from heli_estimator.training_metrics import EVAL_BATCH, evaluate_test, mse, predict
from heli_estimator.training_summary import (
    FIGURE_PNG,
    SUMMARY_JSON,
    SUMMARY_MD,
    TABLE_ORDER,
    plot_fig5,
    set_key,
    summarize,
)

# The names of the training modules that other code and the tests import from here.
__all__ = [
    "DATASET_SUFFIX",
    "DEFAULT_BATCH_SIZE",
    "DEFAULT_EVAL_EVERY",
    "DEFAULT_LOSS",
    "DEFAULT_LR",
    "DEFAULT_LR_GRID",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_PATIENCE",
    "EVAL_BATCH",
    "FIGURE_PNG",
    "LOSS_FUNCTIONS",
    "LR_FINAL_FRACTION",
    "MIN_IMPROVEMENT",
    "OPENLOOP",
    "OPTIMIZERS",
    "PAPER_TABLE2",
    "SPLIT_SEED",
    "SUMMARY_JSON",
    "SUMMARY_MD",
    "TABLE_ORDER",
    "VAL_BLOCKS",
    "VAL_FRACTION",
    "TrainConfig",
    "TrainResult",
    "TuneResult",
    "evaluate_test",
    "load_datasets",
    "main",
    "mse",
    "parser",
    "plot_fig5",
    "predict",
    "summarize",
    "train_model",
    "train_datasets",
    "train_set",
    "training_sensors",
    "tune_model",
]


# --- the CLI ------------------------------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    """The command line of the training (also the base of ``heli-sil train``, which adds ``--data``)."""
    ap = argparse.ArgumentParser(prog=prog("python -m heli_estimator.train"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", choices=list(KINDS) + ["all"], default="all")
    ap.add_argument("--axis", choices=list(AXES) + ["both"], default="both")
    ap.add_argument(
        "--sensors",
        nargs="+",
        default=[SENSOR_PRESET_EXACT],
        choices=sorted(TRAINING_SENSOR_SETS),
        help="sensor preset(s) of the training / test data (one checkpoint set each; default exact); "
        "'randomised': data whose sensor model is drawn per segment (heli_sim.sensor_distribution)",
    )
    ap.add_argument(
        "--ts",
        nargs="+",
        type=float,
        default=[DEFAULT_TS_S],
        help="sample period(s) Ts [s] of the data and models (default 0.01)",
    )
    ap.add_argument("--out", default=None, help="output directory (default: the package models/ directory)")
    ap.add_argument(
        "--data-source",
        nargs="+",
        default=[OPENLOOP],
        help="'openloop' (DTR), .npz data sets and/or recorded bag directories, concatenated",
    )
    ap.add_argument(
        "--test-source", nargs="+", default=[OPENLOOP], help="'openloop' (DTE), .npz data sets and/or bag directories"
    )
    ap.add_argument("--data-dir", default=None, help="directory of the open-loop .npz sets (default: package data/)")
    ap.add_argument(
        "--lrs",
        nargs="+",
        type=float,
        default=list(DEFAULT_LR_GRID),
        help=f"learning-rate grid, the same for every model (default {list(DEFAULT_LR_GRID)})",
    )
    budget = ap.add_mutually_exclusive_group()
    budget.add_argument("--max-steps", type=int, default=None, help=f"optimiser steps (default {DEFAULT_MAX_STEPS})")
    budget.add_argument(
        "--epochs",
        type=int,
        default=None,
        help="the step budget as passes over the training rows (instead of --max-steps)",
    )
    ap.add_argument("--eval-every", type=int, default=DEFAULT_EVAL_EVERY, help="steps between validation MSEs")
    ap.add_argument(
        "--patience",
        type=int,
        default=DEFAULT_PATIENCE,
        help="validations without improvement before stopping (0: never stop early)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE)
    ap.add_argument("--optimizer", choices=list(OPTIMIZERS), default="adam")
    ap.add_argument(
        "--loss",
        choices=list(LOSS_FUNCTIONS),
        default=DEFAULT_LOSS,
        help="training criterion on standardised targets (default 'mse': eq. (16))",
    )
    ap.add_argument(
        "--init",
        choices=["algorithm1", "pytorch"],
        default=None,
        help="initialisation (default pytorch; 'algorithm1' = filters U[-1,1], V U[0,1], CNN only)",
    )
    ap.add_argument(
        "--input-transform",
        choices=list(TRANSFORMS),
        default=DEFAULT_TRANSFORM,
        help="fixed regressor preprocessing D (core/scaling.py); 'raw' = paper-literal",
    )
    ap.add_argument(
        "--orders",
        nargs=4,
        type=int,
        default=None,
        metavar=("THETA_R1", "THETA_R2", "PSI_R1", "PSI_R2"),
        help="eq. (10) orders r1, r2 of θ then ψ (default: the committed checkpoints' for the sensors and Ts, "
        "heli_estimator.core.narx.default_order); each checkpoint stores its own",
    )
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument(
        "--summary-only",
        action="store_true",
        help="train nothing: rebuild train_summary.json/.md (and Fig. 5) from the checkpoints in --out",
    )
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def train_set(
    args: argparse.Namespace, out_dir: Path, sensor_preset: str, ts_s: float, kinds: Sequence[str], axes: Sequence[str]
) -> tuple[list[dict[str, Any]], list[NarxDataset]]:
    """Every requested model and axis on the data of one (sensor preset, Ts); returns this run's rows and
    the test sets."""
    try:
        train_sets = load_datasets(
            args.data_source, TRAIN, ts_s=ts_s, data_dir=args.data_dir, sensor_preset=sensor_preset
        )
        test_sets = load_datasets(
            args.test_source, TEST, ts_s=ts_s, data_dir=args.data_dir, sensor_preset=sensor_preset
        )
    except (FileNotFoundError, ValueError) as exc:  # one line: which file, and the command that writes it
        raise SystemExit(str(exc)) from None
    rows = train_datasets(
        args,
        out_dir,
        train_sets,
        test_sets,
        sensor_preset,
        ts_s,
        kinds,
        axes,
        preset_tests=_preset_test_sets(args, sensor_preset, ts_s),
    )
    return rows, test_sets


def train_datasets(
    args: argparse.Namespace,
    out_dir: Path,
    train_sets: Sequence[NarxDataset],
    test_sets: Sequence[NarxDataset],
    sensor_preset: str,
    ts_s: float,
    kinds: Sequence[str],
    axes: Sequence[str],
    *,
    preset_tests: Mapping[str, NarxDataset] | None = None,
    sensors: Mapping[str, Any] | None = None,
    params: Mapping[str, Any] | None = None,
    target_friction: Mapping[str, float] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Every requested model and axis trained on ``train_sets`` (validation split of them) and tested on
    ``test_sets``, with the budget of ``args``; writes one checkpoint each and returns this run's rows.
    ``sensors`` / ``params``: the checkpoints' records (default: the data sets'); ``target_friction``: {axis: B}
    the targets were made with (the test velocity RMSE divides by it; default Table 4's); ``extra``: further
    checkpoint metadata (a rig's model file and reference)."""
    train_ids = [r.dataset_id for r in train_sets]
    test_ids = [r.dataset_id for r in test_sets]
    overlap = sorted(set(train_ids) & set(test_ids))
    if overlap:
        raise SystemExit(f"DTR and DTE share data set(s) {overlap} (Algorithm 1 needs DTR ≠ DTE)")
    fit_sets, val_sets = validation_split(train_sets)
    datasets = datasets_record(train_sets, test_sets, val_sets)
    if params is None:
        params = train_sets[0].meta.get("params", HeliParams().as_dict())
    if sensors is None:
        sensors = training_sensors(train_sets, sensor_preset)
    preset_tests = preset_tests or {}
    results = []
    for axis in axes:
        order = _order(args, axis, ts_s, sensor_preset)
        fit_xy = axis_dataset(fit_sets, axis, order)
        val_xy = axis_dataset(val_sets, axis, order)
        test_xy = axis_dataset(test_sets, axis, order)
        preset_xy = {p: axis_dataset([d], axis, order) for p, d in preset_tests.items()}
        max_steps = args.max_steps or (
            math.ceil(args.epochs * fit_xy[0].shape[0] / args.batch_size) if args.epochs else DEFAULT_MAX_STEPS
        )
        b_target = (target_friction or {}).get(axis)
        for kind in kinds:
            cfg = TrainConfig(
                max_steps=max_steps,
                batch_size=args.batch_size,
                seed=args.seed,
                optimizer=args.optimizer,
                init=args.init,
                input_transform=args.input_transform,
                loss=args.loss,
                threads=args.threads,
                eval_every=args.eval_every,
                patience=args.patience,
            )
            tuned = tune_model(kind, axis, fit_xy, val_xy, cfg, args.lrs, order=order, progress=not args.no_progress)
            res = tuned.best
            tested = evaluate_test(res.net, axis, test_xy, b_nms_rad=b_target)
            metrics = {**res.metrics, **tested, "tuning": tuned.grid}
            if preset_xy:  # the randomised family on every preset's DTE too (Table 2's extra columns)
                metrics["test_mse_by_dte_nm2"] = {
                    sensor_preset: metrics["test_mse_nm2"],
                    **{p: evaluate_test(res.net, axis, xy)["test_mse_nm2"] for p, xy in preset_xy.items()},
                }
            path = write_checkpoint(
                out_dir,
                kind,
                axis,
                tuned,
                cfg,
                args.lrs,
                metrics=metrics,
                order=order,
                ts_s=ts_s,
                datasets=datasets,
                params=params,
                sensor_preset=sensor_preset,
                sensors=sensors,
                extra=extra,
            )
            m = metrics
            print(
                f"{set_key(sensor_preset, ts_s)} {kind}/{axis}: test MSE {m['test_mse_nm2']:.3e} N²m² "
                f"(paper {PAPER_TABLE2[kind][axis]:.3g}), val MSE {m['val_mse_nm2']:.3e}, lr {m['lr']:g}, "
                f"best step {m['best_step']} of {m['steps_run']}, velocity RMSE "
                f"{m['test_velocity_rmse_rad_s']:.3e} rad/s, {m['tune_time_s']:.0f} s -> {path}",
                flush=True,
            )
            results.append(
                {
                    "kind": kind,
                    "axis": axis,
                    "sensor_preset": sensor_preset,
                    "ts_s": ts_s,
                    **{k: v for k, v in m.items() if k != "tuning"},
                }
            )
    return results


def _order(args: argparse.Namespace, axis: str, ts_s: float, sensor_preset: str) -> NarxOrder:
    """The eq. (10) orders of ``axis``: ``--orders`` when given, else :func:`default_order`."""
    given = getattr(args, "orders", None)
    if not given:
        return default_order(axis, ts_s, sensor_preset)
    try:
        return NarxOrder(*given[:2]) if axis == AXES[0] else NarxOrder(*given[2:])
    except ValueError as exc:
        raise SystemExit(f"--orders: {exc}") from None


def _preset_test_sets(args: argparse.Namespace, sensor_preset: str, ts_s: float) -> dict[str, NarxDataset]:
    """For the randomised family trained on the open-loop sets: the DTE of every committed preset at ``ts_s``
    found in ``--data-dir`` (each is a test set only: the randomised DTR never holds them); else {}."""
    if sensor_preset != SENSOR_FAMILY_RANDOMISED or args.test_source != [OPENLOOP]:
        return {}
    found = {}
    for preset in OPENLOOP_SENSOR_PRESETS:
        try:
            found[preset] = load_openloop(TEST, data_dir=args.data_dir, ts_s=ts_s, sensor_preset=preset)
        except FileNotFoundError:
            continue
    return found


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The training CLI (module docstring); returns the summary (Table 2 rows and this run's metrics)."""
    args = parse_args(parser(), argv)
    torch.set_num_threads(args.threads)
    out_dir = Path(args.out) if args.out else default_model_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    kinds = list(KINDS) if args.model == "all" else [args.model]
    axes = list(AXES) if args.axis == "both" else [args.axis]
    combos = [(p, ts) for p in dict.fromkeys(args.sensors) for ts in dict.fromkeys(args.ts)]
    non_openloop = [s for s in args.data_source + args.test_source if s != OPENLOOP]
    if non_openloop and len(combos) > 1:
        raise SystemExit(f"data sources {non_openloop} need one --sensors and one --ts (got {len(combos)} sets)")
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    fig_sets: list[NarxDataset] | None = None
    if args.summary_only:
        if not args.no_plot and (SENSOR_PRESET_EXACT, DEFAULT_TS_S) in combos:
            fig_sets = load_datasets(args.test_source, TEST, ts_s=DEFAULT_TS_S, data_dir=args.data_dir)
        combos = []
    for preset, ts_s in combos:
        rows, test_sets = train_set(args, out_dir, preset, ts_s, kinds, axes)
        results += rows
        if preset == SENSOR_PRESET_EXACT and same_ts(ts_s, DEFAULT_TS_S):
            fig_sets = test_sets
    summary = summarize(out_dir, fig_sets, figure=not args.no_plot)
    summary["this_run"] = results
    print((out_dir / SUMMARY_MD).read_text(encoding="utf-8"))
    print(f"trained {len(results)} networks in {time.perf_counter() - t0:.0f} s")
    return summary


if __name__ == "__main__":
    main()
