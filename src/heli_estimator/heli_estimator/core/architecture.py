"""The architecture of the NARX networks without torch: their configurations (Section IV-A / Table 2), the
layer sequence a configuration builds (:func:`layer_plan`) and the weights it holds (:func:`state_shapes`).

One definition for both forms of a network: :mod:`heli_estimator.core.model` builds its torch modules from
:func:`layer_plan` (why the layers are these: its docstring), and the numpy forward pass
(:mod:`heli_estimator.core.forward_numpy`) runs the same plan on the weights as numpy arrays
(:class:`NetWeights`), so a process that only runs the default ``numpy`` backend never imports torch
(docs/decisions.md#start-up).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from heli_estimator.core.kinds import KIND_CNN, KIND_DNN, KIND_MLP, KINDS

INIT_ALGORITHM1 = "algorithm1"
INIT_PYTORCH = "pytorch"
CNN_DEFAULT_INIT = INIT_PYTORCH  # documented deviation from Algorithm 1 (heli_estimator.core.model)
# Section IV-A.
THETA_FILTERS = 10
PSI_FILTERS = 18
KERNEL_SIZE = 3
POOL_SIZE = 2
N_CONV_BLOCKS = 2
DNN_HIDDEN_LAYERS = 5
BASELINE_WIDTH = {"theta": 80, "psi": 150}

LAYER_CONV = "conv"  # eq. (11): stride-1 Conv1d with zero padding
LAYER_LINEAR = "linear"  # V of eq. (14), the dense layers of the baselines
LAYER_RELU = "relu"  # eq. (12)
LAYER_TANH = "tanh"
LAYER_POOL = "pool"  # eq. (13): non-overlapping max-pool (window = stride), floor
ACTIVATION_LAYERS = {"relu": LAYER_RELU, "tanh": LAYER_TANH}
# The fixed preprocessing and standardisation of NarxNet (heli_estimator.core.scaling), held as buffers.
BUFFER_KEYS = ("x_transform", "x_mean", "x_std", "y_mean", "y_std")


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


@dataclass(frozen=True)
class Layer:
    """One layer of a network, in order. ``key``: the state-dict prefix of its ``.weight`` / ``.bias`` (conv,
    linear: the torch module's path in NarxNet); ``n_in`` / ``n_out``: channels (conv) or features (linear);
    ``size``: the kernel (conv) or the window (pool)."""

    op: str
    key: str = ""
    n_in: int = 0
    n_out: int = 0
    size: int = 0
    padding: int = 0
    bias: bool = True


def layer_plan(cfg: ModelConfig) -> list[Layer]:
    """The layers of ``cfg`` in order (a ValueError names a setting the networks do not have)."""
    if isinstance(cfg, CNNConfig):
        if cfg.init not in (INIT_ALGORITHM1, INIT_PYTORCH):
            raise ValueError(f"CNNConfig.init must be {INIT_ALGORITHM1!r} or {INIT_PYTORCH!r}, got {cfg.init!r}")
        features = cfg.n_filters * cfg.feature_length()
        layers: list[Layer] = []
        in_ch = 1
        for _ in range(cfg.n_blocks):
            conv = Layer(
                LAYER_CONV, f"core.blocks.{len(layers)}", in_ch, cfg.n_filters, cfg.kernel_size, cfg.padding, cfg.bias
            )
            layers += [conv, Layer(LAYER_RELU), Layer(LAYER_POOL, size=cfg.pool_size)]
            in_ch = cfg.n_filters
        return [*layers, Layer(LAYER_LINEAR, "core.output", features, 1, bias=cfg.bias)]
    if cfg.activation not in ACTIVATION_LAYERS:
        raise ValueError(f"MLPConfig.activation must be one of {sorted(ACTIVATION_LAYERS)}, got {cfg.activation!r}")
    if cfg.init != INIT_PYTORCH:
        raise ValueError(f"MLPConfig.init must be {INIT_PYTORCH!r}, got {cfg.init!r}")
    layers = []
    width = cfg.n_inputs
    for h in cfg.hidden:
        layers += [Layer(LAYER_LINEAR, f"core.net.{len(layers)}", width, h), Layer(ACTIVATION_LAYERS[cfg.activation])]
        width = h
    return [*layers, Layer(LAYER_LINEAR, f"core.net.{len(layers)}", width, 1)]


def state_shapes(cfg: ModelConfig) -> dict[str, tuple[int, ...]]:
    """{state-dict key: shape} of a NarxNet of ``cfg``: every weight and bias, then the buffers."""
    shapes: dict[str, tuple[int, ...]] = {}
    for layer in layer_plan(cfg):
        if layer.op == LAYER_CONV:
            shapes[f"{layer.key}.weight"] = (layer.n_out, layer.n_in, layer.size)
        elif layer.op == LAYER_LINEAR:
            shapes[f"{layer.key}.weight"] = (layer.n_out, layer.n_in)
        else:
            continue
        if layer.bias:
            shapes[f"{layer.key}.bias"] = (layer.n_out,)
    n = cfg.n_inputs
    return shapes | {"x_transform": (n, n), "x_mean": (n,), "x_std": (n,), "y_mean": (), "y_std": ()}


@dataclass(frozen=True)
class NetWeights:
    """A network as numpy arrays: its config and {state-dict key: array} (weights, biases, buffers), what a
    checkpoint holds (:func:`heli_estimator.core.checkpoint_format.load_checkpoint_weights`: float32, as the
    torch net holds them) and what a torch NarxNet's ``state_dict()`` gives (:meth:`of_net`)."""

    cfg: ModelConfig
    state: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        expected = state_shapes(self.cfg)
        missing = sorted(set(expected) - set(self.state))
        unexpected = sorted(set(self.state) - set(expected))
        if missing or unexpected:
            raise ValueError(f"state dict: missing key(s) {missing}, unexpected key(s) {unexpected}")
        for key, shape in expected.items():
            if tuple(np.shape(self.state[key])) != shape:
                raise ValueError(f"state dict: {key} has shape {tuple(np.shape(self.state[key]))}, expected {shape}")

    @classmethod
    def of_net(cls, net: Any) -> NetWeights:
        """The weights of a torch NarxNet (duck-typed: ``cfg`` and ``state_dict()``)."""
        return cls(net.cfg, {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()})

    def array(self, key: str) -> np.ndarray:
        """One entry in float64 (exactly its value: a float32 one widened, as torch's ``.double()`` does)."""
        return np.asarray(self.state[key]).astype(np.float64)
