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

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from heli_estimator.core.kinds import KIND_CNN, KIND_DNN, KIND_MLP, KINDS
from heli_estimator.core.scaling import Scaling

INIT_ALGORITHM1 = "algorithm1"
INIT_PYTORCH = "pytorch"
CNN_DEFAULT_INIT = INIT_PYTORCH  # documented deviation from Algorithm 1 (module docstring)
# Algorithm 1, step 3.
ALG1_FILTER_RANGE = (-1.0, 1.0)
ALG1_OUTPUT_RANGE = (0.0, 1.0)
# Section IV-A.
THETA_FILTERS = 10
PSI_FILTERS = 18
KERNEL_SIZE = 3
POOL_SIZE = 2
N_CONV_BLOCKS = 2
DNN_HIDDEN_LAYERS = 5
BASELINE_WIDTH = {"theta": 80, "psi": 150}
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}


@dataclass(frozen=True)
class CNNConfig:
    """Fig. 3 CNN: ``n_blocks`` × (conv ``kernel_size`` → ReLU → max-pool ``pool_size``) → linear V."""

    n_inputs: int
    n_filters: int = THETA_FILTERS
    kernel_size: int = KERNEL_SIZE
    pool_size: int = POOL_SIZE
    n_blocks: int = N_CONV_BLOCKS
    padding: int = 0
    bias: bool = True
    init: str = CNN_DEFAULT_INIT
    kind: str = KIND_CNN

    def feature_length(self) -> int:
        """Length of each last-block map (ρ has n_filters × this entries, eq. 15)."""
        length = self.n_inputs
        for block in range(self.n_blocks):
            length = length + 2 * self.padding - self.kernel_size + 1
            length //= self.pool_size
            if length < 1:
                raise ValueError(f"CNNConfig: input of length {self.n_inputs} vanishes in block {block + 1}")
        return length


@dataclass(frozen=True)
class MLPConfig:
    """Fully connected baseline: ``hidden`` widths (one entry: MLP; five: the DNN of Table 2)."""

    n_inputs: int
    hidden: tuple[int, ...] = (BASELINE_WIDTH["theta"],)
    activation: str = "tanh"
    init: str = INIT_PYTORCH
    kind: str = KIND_MLP


ModelConfig = CNNConfig | MLPConfig


def paper_config(kind: str, axis: str, n_inputs: int, *, init: str | None = None) -> ModelConfig:
    """The Section IV-A / Table 2 configuration of ``kind`` for ``axis`` ('theta' | 'psi')."""
    if kind == KIND_CNN:
        return CNNConfig(
            n_inputs, n_filters=THETA_FILTERS if axis == "theta" else PSI_FILTERS, init=init or CNN_DEFAULT_INIT
        )
    width = BASELINE_WIDTH[axis]
    if kind == KIND_MLP:
        return MLPConfig(n_inputs, hidden=(width,), activation="tanh", init=init or INIT_PYTORCH, kind=KIND_MLP)
    if kind == KIND_DNN:
        return MLPConfig(
            n_inputs, hidden=(width,) * DNN_HIDDEN_LAYERS, activation="relu", init=init or INIT_PYTORCH, kind=KIND_DNN
        )
    raise ValueError(f"unknown model kind {kind!r}; known: {list(KINDS)}")


def config_to_dict(cfg: ModelConfig) -> dict[str, Any]:
    """Plain dict of a model config (``hidden`` as a list) for a checkpoint."""
    d = asdict(cfg)
    if "hidden" in d:
        d["hidden"] = list(d["hidden"])
    return d


def config_from_dict(d: Mapping[str, Any]) -> ModelConfig:
    """Inverse of :func:`config_to_dict` (dispatch on ``kind``)."""
    d = dict(d)
    kind = d.get("kind")
    if kind == KIND_CNN:
        return CNNConfig(**d)
    if kind in (KIND_MLP, KIND_DNN):
        d["hidden"] = tuple(int(v) for v in d["hidden"])
        return MLPConfig(**d)
    raise ValueError(f"unknown model kind {kind!r}; known: {list(KINDS)}")


class CNN(nn.Module):
    """Eqs. (11)–(15): x (N, L) → (N, 1, L) → blocks → ρ (N, h·L_n) → β̃ = V ρ + c (N,)."""

    def __init__(self, cfg: CNNConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        in_ch = 1
        for _ in range(cfg.n_blocks):
            layers += [
                nn.Conv1d(in_ch, cfg.n_filters, cfg.kernel_size, padding=cfg.padding, bias=cfg.bias),
                nn.ReLU(),
                nn.MaxPool1d(cfg.pool_size),
            ]
            in_ch = cfg.n_filters
        self.blocks = nn.Sequential(*layers)
        self.output = nn.Linear(cfg.n_filters * cfg.feature_length(), 1, bias=cfg.bias)  # V, eq. (14)
        if cfg.init == INIT_ALGORITHM1:
            self._init_algorithm1()
        elif cfg.init != INIT_PYTORCH:
            raise ValueError(f"CNNConfig.init must be {INIT_ALGORITHM1!r} or {INIT_PYTORCH!r}, got {cfg.init!r}")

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
        if cfg.activation not in ACTIVATIONS:
            raise ValueError(f"MLPConfig.activation must be one of {sorted(ACTIVATIONS)}, got {cfg.activation!r}")
        if cfg.init != INIT_PYTORCH:
            raise ValueError(f"MLPConfig.init must be {INIT_PYTORCH!r}, got {cfg.init!r}")
        layers: list[nn.Module] = []
        width = cfg.n_inputs
        for h in cfg.hidden:
            layers += [nn.Linear(width, h), ACTIVATIONS[cfg.activation]()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.net = nn.Sequential(*layers)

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
