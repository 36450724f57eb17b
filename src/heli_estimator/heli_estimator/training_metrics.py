"""Evaluation of a trained NARX friction estimator: β̂ of a network on raw regressors, the mean squared error,
and the test metrics of Algorithm 1 steps 9–11 (the test MSE of β̂ on DTE, Table 2).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from heli_common.params import HeliParams
from heli_estimator.core.model import NarxNet

__all__ = ["EVAL_BATCH", "evaluate_test", "mse", "predict"]

EVAL_BATCH = 4096


def predict(net: NarxNet, x: np.ndarray) -> np.ndarray:
    """β̂ [N·m] for raw regressors x (n, d), torch eager float32."""
    net.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, x.shape[0], EVAL_BATCH):
            out.append(net(torch.from_numpy(x[i : i + EVAL_BATCH].astype(np.float32))).double().numpy())
    return np.concatenate(out) if out else np.zeros(0)


def mse(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared difference (float64)."""
    return float(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2))


def evaluate_test(
    net: NarxNet, axis: str, test_xy: tuple[np.ndarray, np.ndarray], *, b_nms_rad: float | None = None
) -> dict[str, Any]:
    """Algorithm 1 steps 9–11: the test MSE of β̂ on DTE [N²m²] (Table 2) and the velocity RMSE it implies
    (through the B the targets were made with: ``b_nms_rad``, default Table 4's)."""
    x_test, y_test = test_xy
    b_nom = b_nms_rad or (HeliParams().b_theta_nms_rad if axis == "theta" else HeliParams().b_psi_nms_rad)
    test_mse = mse(predict(net, x_test), y_test)
    return {
        "test_mse_nm2": test_mse,
        "test_rmse_nm": math.sqrt(test_mse),
        "test_velocity_rmse_rad_s": math.sqrt(test_mse) / b_nom,
        "test_target_var_nm2": float(np.var(y_test)),
        "n_test": int(x_test.shape[0]),
    }
