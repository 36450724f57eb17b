"""Checkpoint writing of a tuned NARX friction estimator: the training record (the configuration of the kept
run, the learning-rate grid, how it was selected) beside the network, its metrics, its data and the fingerprint
of the machine that trained it, in the file
:func:`heli_estimator.core.checkpoint.checkpoint_file_name` names (format: :mod:`heli_estimator.core.checkpoint`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from heli_estimator.core.checkpoint import checkpoint_file_name, save_checkpoint
from heli_estimator.core.fingerprint import machine_fingerprint
from heli_estimator.core.narx import NarxOrder
from heli_estimator.training_config import TrainConfig
from heli_estimator.training_loop import TuneResult

__all__ = ["train_config_record", "write_checkpoint"]


def train_config_record(cfg: TrainConfig, tuned: TuneResult, lrs: Sequence[float]) -> dict[str, Any]:
    """The ``train_config`` of a checkpoint: ``cfg`` with the kept learning rate and the initialisation the
    network got, the grid ``lrs`` it was chosen from, the schedule and the selection rule."""
    return {
        **asdict(replace(cfg, lr=tuned.lr)),
        "init": getattr(tuned.best.net.cfg, "init", cfg.init),
        "lr_grid": [float(v) for v in lrs],
        "lr_schedule": "cosine over max_steps",
        "loss_on": "standardised targets",
        "selection": "lowest validation MSE (early stopping, lr grid)",
    }


def write_checkpoint(
    out_dir: Path,
    kind: str,
    axis: str,
    tuned: TuneResult,
    cfg: TrainConfig,
    lrs: Sequence[float],
    *,
    metrics: Mapping[str, Any],
    order: NarxOrder,
    ts_s: float,
    datasets: Mapping[str, Any],
    params: Mapping[str, Any],
    sensor_preset: str,
    sensors: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """The kept network of ``tuned`` (model ``kind``, ``axis``) as ``out_dir``/its canonical file name, with
    :func:`train_config_record`, ``metrics`` (tuning and test), the data records and the fingerprint of this
    machine with the training's thread count (``extra``: further metadata, e.g. a rig's model file); returns the
    path."""
    return save_checkpoint(
        out_dir / checkpoint_file_name(kind, axis, sensor_preset, ts_s),
        tuned.best.net,
        axis=axis,
        order=order,
        ts_s=ts_s,
        train_config=train_config_record(cfg, tuned, lrs),
        metrics=metrics,
        datasets=datasets,
        params=params,
        sensor_preset=sensor_preset,
        sensors=sensors,
        machine=machine_fingerprint(threads=cfg.threads),
        extra=extra,
    )
