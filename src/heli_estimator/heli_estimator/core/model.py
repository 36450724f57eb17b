"""The networks of Section II-A / IV-A: the CNN of Fig. 3 (eqs. 11–15) and the Table 2 baselines (MLP, DNN).

No I/O here (see :mod:`heli_estimator.core.checkpoint`). Every network maps a standardised eq. (10)
regressor batch (N, r₁ + r₂ + 2) to a standardised β̂ (N,); :class:`NarxNet` wraps one with the
:class:`~heli_estimator.core.scaling.Scaling` affine maps (buffers) so that it maps raw regressors to β̂ [N·m].

Design decisions (documented, see also the report of the training run):

* Input layout — ONE channel of length r₁ + r₂ + 2, the regressor φ exactly as the vector of eq. (10)
  (newest torque first, then newest angle first). The paper treats φ as a vector and convolves the filters
  κ along it (eq. 11); two channels (torques | angles) would need padding because r₁ ≠ r₂ for ψ. A kernel
  that straddles the torque/angle boundary is simply one more feature the training can use or ignore.
* Blocks — conv (kernel 3, no padding, h filters) → ReLU (eq. 12) → max-pool 2 (eq. 13, floor), twice
  (n = 4 layers), then ρ = the flattened maps (eq. 15) and β̂ = V ρ + c (eq. 14). Lengths: θ 10 → 8 → 4 → 2
  → 1 (ρ has h = 10 entries); ψ 30 → 28 → 14 → 12 → 6 (ρ has 6 h = 108 entries). The longer regressors of
  the realistic-sensor 1 ms checkpoints (:func:`heli_estimator.core.narx.default_order`): θ 82 → … → 19
  (ρ: 190), ψ 72 → … → 16 (ρ: 288).
* Biases — conv and output layers carry biases (the equations print none; with standardised inputs a
  bias before each ReLU lets a filter threshold its response). ``bias=False`` gives the bias-free form.
* Initialisation (Algorithm 1, step 3) — ``init='algorithm1'``: filters κ ~ U[−1, 1], V ~ U[0, 1], biases 0.
  ``init='pytorch'``: PyTorch's default (Kaiming-uniform, fan-in scaled). DEFAULT for the trained CNNs:
  ``paper_config`` uses ``CNN_DEFAULT_INIT = 'pytorch'`` because it reached a lower test MSE than Algorithm 1
  in the same budget when that choice was made (pytorch init, 150 epochs, 'delta' inputs: 1.79e-4 N²m² on θ;
  today's committed checkpoints carry their own ``metrics.test_mse_nm2``, see ``models/train_summary.md``).
  Algorithm 1 stays available (``CNNConfig(init='algorithm1')``, ``train --init algorithm1``). With V ≥ 0 and
  ρ ≥ 0 (ReLU/max-pool outputs) Algorithm 1 starts with a large positive output bias that Adam must first
  undo.
* Baselines — "a DNN with 5 hidden layers and 80 entries for θ, 150 entries for ψ": we read "entries" as
  neurons per hidden layer (the regressor is the same eq. (10) input as the CNN's: 10 / 30 values), ReLU
  activations. The MLP "under similar conditions": ONE hidden layer of 80 / 150 tanh neurons (the classic
  MLP). Both use PyTorch's default random initialisation ("randomly initialized").
"""

from __future__ import annotations

import torch
from torch import nn

from heli_estimator.core.architecture import (
    BASELINE_WIDTH,
    CNN_DEFAULT_INIT,
    DNN_HIDDEN_LAYERS,
    INIT_ALGORITHM1,
    INIT_PYTORCH,
    KERNEL_SIZE,
    LAYER_CONV,
    LAYER_LINEAR,
    LAYER_POOL,
    LAYER_RELU,
    LAYER_TANH,
    N_CONV_BLOCKS,
    POOL_SIZE,
    PSI_FILTERS,
    THETA_FILTERS,
    CNNConfig,
    Layer,
    MLPConfig,
    ModelConfig,
    config_from_dict,
    config_to_dict,
    layer_plan,
    paper_config,
)
from heli_estimator.core.kinds import KINDS
from heli_estimator.core.scaling import Scaling

__all__ = [
    "ALG1_FILTER_RANGE",
    "ALG1_OUTPUT_RANGE",
    "BASELINE_WIDTH",
    "CNN",
    "CNN_DEFAULT_INIT",
    "DNN_HIDDEN_LAYERS",
    "INIT_ALGORITHM1",
    "INIT_PYTORCH",
    "KERNEL_SIZE",
    "KINDS",
    "MLP",
    "N_CONV_BLOCKS",
    "POOL_SIZE",
    "PSI_FILTERS",
    "THETA_FILTERS",
    "CNNConfig",
    "MLPConfig",
    "ModelConfig",
    "NarxNet",
    "build_core",
    "config_from_dict",
    "config_to_dict",
    "n_parameters",
    "paper_config",
]

# Algorithm 1, step 3.
ALG1_FILTER_RANGE = (-1.0, 1.0)
ALG1_OUTPUT_RANGE = (0.0, 1.0)


def torch_layer(layer: Layer) -> nn.Module:
    """The torch module of one layer of :func:`heli_estimator.core.architecture.layer_plan`."""
    if layer.op == LAYER_CONV:
        return nn.Conv1d(layer.n_in, layer.n_out, layer.size, padding=layer.padding, bias=layer.bias)
    if layer.op == LAYER_LINEAR:
        return nn.Linear(layer.n_in, layer.n_out, bias=layer.bias)
    if layer.op == LAYER_RELU:
        return nn.ReLU()
    if layer.op == LAYER_TANH:
        return nn.Tanh()
    if layer.op == LAYER_POOL:
        return nn.MaxPool1d(layer.size)
    raise ValueError(f"unknown layer {layer.op!r}")


class CNN(nn.Module):
    """Eqs. (11)–(15): x (N, L) → (N, 1, L) → blocks → ρ (N, h·L_n) → β̃ = V ρ + c (N,)."""

    def __init__(self, cfg: CNNConfig) -> None:
        super().__init__()
        self.cfg = cfg
        *blocks, output = (torch_layer(layer) for layer in layer_plan(cfg))
        self.blocks = nn.Sequential(*blocks)
        self.output = output  # V, eq. (14)
        if cfg.init == INIT_ALGORITHM1:
            self._init_algorithm1()

    @torch.no_grad()
    def _init_algorithm1(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv1d):
                m.weight.uniform_(*ALG1_FILTER_RANGE)
            elif isinstance(m, nn.Linear):
                m.weight.uniform_(*ALG1_OUTPUT_RANGE)
            if isinstance(m, (nn.Conv1d, nn.Linear)) and m.bias is not None:
                m.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rho = self.blocks(x.unsqueeze(1)).flatten(1)  # eq. (15)
        return self.output(rho).squeeze(-1)


class MLP(nn.Module):
    """Fully connected baseline: Linear → act, repeated per hidden width, → Linear(1)."""

    def __init__(self, cfg: MLPConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = nn.Sequential(*(torch_layer(layer) for layer in layer_plan(cfg)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def build_core(cfg: ModelConfig) -> nn.Module:
    """The bare network (standardised in, standardised out) of a config."""
    return CNN(cfg) if isinstance(cfg, CNNConfig) else MLP(cfg)


class NarxNet(nn.Module):
    """Raw eq. (10) regressor (N, d) [N·m, rad] → β̂ (N,) [N·m]: D (fixed preprocessing) → standardise → core
    → de-standardise (see :mod:`heli_estimator.core.scaling`)."""

    # Buffers (registered in __init__; declared for the type checker).
    x_transform: torch.Tensor
    x_mean: torch.Tensor
    x_std: torch.Tensor
    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(self, cfg: ModelConfig, scaling: Scaling) -> None:
        super().__init__()
        if scaling.n_inputs != cfg.n_inputs:
            raise ValueError(f"scaling has {scaling.n_inputs} inputs, model config {cfg.n_inputs}")
        self.cfg = cfg
        self.core = build_core(cfg)
        self.transform = scaling.transform
        self.n_tau = scaling.n_tau
        self.register_buffer("x_transform", torch.tensor(scaling.matrix().T, dtype=torch.float32))  # Dᵀ
        self.register_buffer("x_mean", torch.tensor(scaling.x_mean, dtype=torch.float32))
        self.register_buffer("x_std", torch.tensor(scaling.x_std, dtype=torch.float32))
        self.register_buffer("y_mean", torch.tensor(scaling.y_mean, dtype=torch.float32))
        self.register_buffer("y_std", torch.tensor(scaling.y_std, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.core((x @ self.x_transform - self.x_mean) / self.x_std) * self.y_std + self.y_mean

    def scaling(self) -> Scaling:
        """The (float32-rounded) scaling held in the buffers."""
        return Scaling(
            tuple(self.x_mean.tolist()),
            tuple(self.x_std.tolist()),
            float(self.y_mean),
            float(self.y_std),
            self.transform,
            self.n_tau,
        )


def n_parameters(module: nn.Module) -> int:
    """Number of scalar parameters (weights and biases)."""
    return sum(p.numel() for p in module.parameters())
