"""The training loop of the NARX friction estimators (Algorithm 1, steps 2–8): one seeded run with early
stopping on a validation set (:func:`train_model`), and the learning-rate grid over such runs
(:func:`tune_model`).

Deterministic: every run is seeded (weights, shuffling) and uses ``TrainConfig.threads`` CPU threads, so a
retraining on the same machine reproduces a checkpoint bit for bit (on another CPU only within a tolerance:
docs/decisions.md#training-reproducibility). The test set is not an input of anything here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.model import NarxNet, n_parameters, paper_config
from heli_estimator.core.narx import NarxOrder, default_order
from heli_estimator.core.scaling import Scaling
from heli_estimator.training_config import DEFAULT_LR_GRID, LOSS_FUNCTIONS, MIN_IMPROVEMENT, TrainConfig
from heli_estimator.training_metrics import mse, predict

__all__ = ["TrainResult", "TuneResult", "train_model", "tune_model"]


@dataclass
class TrainResult:
    """The kept network of one training run (best validation MSE, or the last step without validation
    rows) and its metrics; no test-set number in here."""

    net: NarxNet
    kind: str
    axis: str
    metrics: dict[str, Any]
    val_curve: list[tuple[int, float]] = field(default_factory=list)  # (step, validation MSE [N²m²])


@dataclass
class TuneResult:
    """The learning-rate grid of one model and axis: every run's record and the kept run."""

    best: TrainResult
    grid: list[dict[str, Any]]

    @property
    def lr(self) -> float:
        return float(self.best.metrics["lr"])


def _batches(n: int, batch_size: int, gen: torch.Generator) -> Iterator[torch.Tensor]:
    """Mini-batch indices forever: one seeded permutation of the rows after another (epochs)."""
    while True:
        perm = torch.randperm(n, generator=gen)
        for i in range(0, n, batch_size):
            yield perm[i : i + batch_size]


def train_model(
    kind: str,
    axis: str,
    train_xy: tuple[np.ndarray, np.ndarray],
    val_xy: tuple[np.ndarray, np.ndarray] | None,
    cfg: TrainConfig,
    *,
    order: NarxOrder | None = None,
    progress: bool = True,
) -> TrainResult:
    """Algorithm 1 steps 2–8 for one network and one learning rate, with early stopping on ``val_xy``.

    Every ``cfg.eval_every`` steps the validation MSE of β̂ [N²m²] is taken; the weights of the lowest one
    are kept, and training stops after ``cfg.patience`` evaluations without improvement (0: runs all
    ``cfg.max_steps``). ``val_xy`` None: no early stopping, the weights of the last step are kept. ``order``:
    the eq. (10) orders of the rows (default: the 10 ms orders of ``axis``)."""
    x_train, y_train = train_xy
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    order = order if order is not None else default_order(axis, DEFAULT_TS_S)
    if order.n_inputs != x_train.shape[1]:
        raise ValueError(f"{kind}/{axis}: rows of width {x_train.shape[1]} are not eq. (10) rows of order {order}")
    scaling = Scaling.fit(x_train, y_train, transform=cfg.input_transform, n_tau=order.r1 + 1)
    net = NarxNet(paper_config(kind, axis, x_train.shape[1], init=cfg.init), scaling)
    xs = torch.from_numpy(scaling.transform_x(x_train).astype(np.float32))
    ys = torch.from_numpy(scaling.transform_y(y_train).astype(np.float32))
    params = list(net.core.parameters())
    opt: torch.optim.Optimizer
    if cfg.optimizer == "adam":
        opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    else:
        opt = torch.optim.SGD(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.max_steps, eta_min=cfg.lr * cfg.lr_final_fraction)
    gen = torch.Generator().manual_seed(cfg.seed)
    loss_fn = LOSS_FUNCTIONS[cfg.loss]()
    batches = _batches(xs.shape[0], cfg.batch_size, gen)
    t0 = time.perf_counter()
    best_val, best_step, best_state = math.inf, 0, None
    curve: list[tuple[int, float]] = []
    since_best = 0
    step = 0
    window_loss, window_rows = 0.0, 0
    bar = tqdm(total=cfg.max_steps, desc=f"{kind}/{axis} lr {cfg.lr:g}", disable=not progress, leave=False)
    net.core.train()
    while step < cfg.max_steps:
        idx = next(batches)
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(net.core(xs[idx]), ys[idx])  # eq. (16), batch mean ('mse')
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        window_loss += loss.item() * idx.numel()
        window_rows += idx.numel()
        if step % cfg.eval_every and step != cfg.max_steps:
            continue
        train_loss = window_loss / window_rows
        window_loss, window_rows = 0.0, 0
        if not math.isfinite(train_loss):
            raise FloatingPointError(f"{kind}/{axis}: training diverged (loss {train_loss}) at lr {cfg.lr:g}")
        bar.update(step - bar.n)
        if val_xy is None:
            continue
        val = mse(predict(net, val_xy[0]), val_xy[1])
        net.core.train()
        curve.append((step, val))
        bar.set_postfix(loss=f"{train_loss:.2e}", val=f"{val:.2e}")
        if val < best_val * (1.0 - MIN_IMPROVEMENT):
            best_val, best_step, since_best = val, step, 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            since_best += 1
            if cfg.patience and since_best >= cfg.patience:
                break
    bar.close()
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    kept_step = best_step if best_state is not None else step
    metrics: dict[str, Any] = {
        "lr": cfg.lr,
        "train_mse_nm2": mse(predict(net, x_train), y_train),
        "val_mse_nm2": best_val if val_xy is not None else None,
        "best_step": kept_step,
        "steps_run": step,
        "stopped_early": step < cfg.max_steps,
        "passes_over_train": kept_step * cfg.batch_size / x_train.shape[0],
        "train_time_s": time.perf_counter() - t0,
        "n_train": int(x_train.shape[0]),
        "n_val": int(val_xy[0].shape[0]) if val_xy is not None else 0,
        "n_parameters": n_parameters(net.core),
    }
    return TrainResult(net, kind, axis, metrics, curve)


def tune_model(
    kind: str,
    axis: str,
    train_xy: tuple[np.ndarray, np.ndarray],
    val_xy: tuple[np.ndarray, np.ndarray],
    cfg: TrainConfig,
    lrs: Sequence[float] = DEFAULT_LR_GRID,
    *,
    order: NarxOrder | None = None,
    progress: bool = True,
) -> TuneResult:
    """:func:`train_model` for every learning rate of ``lrs`` (same seed, same split, same budget); keeps the
    run with the lowest best validation MSE (ties: the first in ``lrs``). Sees no test data."""
    if not lrs:
        raise ValueError("tune_model: empty learning-rate grid")
    best: TrainResult | None = None
    grid = []
    for lr in lrs:
        try:
            res = train_model(kind, axis, train_xy, val_xy, replace(cfg, lr=float(lr)), order=order, progress=progress)
        except FloatingPointError as exc:  # a diverged learning rate is a result of the grid, not a failure
            grid.append({"lr": float(lr), "val_mse_nm2": None, "diverged": str(exc)})
            continue
        m = res.metrics
        grid.append(
            {
                "lr": float(lr),
                "val_mse_nm2": m["val_mse_nm2"],
                "best_step": m["best_step"],
                "steps_run": m["steps_run"],
                "stopped_early": m["stopped_early"],
                "train_time_s": m["train_time_s"],
            }
        )
        if best is None or m["val_mse_nm2"] < best.metrics["val_mse_nm2"]:
            best = res
    if best is None:
        raise FloatingPointError(f"{kind}/{axis}: training diverged at every learning rate of {list(lrs)}")
    best.metrics["tune_time_s"] = sum(g.get("train_time_s", 0.0) for g in grid)
    return TuneResult(best, grid)
