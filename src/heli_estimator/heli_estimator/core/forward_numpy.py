"""Fast per-step inference of a :class:`~heli_estimator.core.model.NarxNet` without torch autograd overhead.

:class:`NumpyForward` compiles the network once into a short list of float64 numpy operations:

* every ``Conv1d`` (eq. (11)) becomes the equivalent dense (Toeplitz) matrix acting on the flattened,
  channel-major feature maps, so a conv layer is one matmul;
* ReLU (eq. (12)) is ``np.maximum(·, 0)``; max-pool (eq. (13)) a reshape + ``max``; the flattening of eq. (15) is
  free (the maps are already kept flat, in torch's ``flatten(1)`` order);
* the fixed preprocessing D and the input standardisation are folded into the first layer and the target
  de-standardisation into the last (V, eq. (14)), so the compiled pass maps raw eq. (10) regressors to β̂ [N·m]
  directly.

It is built from the network's weights as numpy arrays and its layer plan
(:class:`~heli_estimator.core.architecture.NetWeights`: a checkpoint read without torch, or a torch net's
``state_dict()``), the same program either way, so the default backend runs in a process without torch
(docs/decisions.md#start-up); torch is imported only by the 'torch'/'torchscript' paths.

It equals torch eager run in float64 to ~1e-12 N·m (tests: ≤ 1e-9), and the float32 training-precision
net to float32 rounding (~1e-6 N·m, tests: ≤ 1e-5). The 'torch'/'torchscript' per-step backends of
:func:`make_predictor` run a float64 copy, so all three backends agree to ≤ 1e-9 N·m. :func:`trace_torchscript`
gives a TorchScript (``torch.jit.trace``) module; :func:`benchmark_backends` times all three at batch 1
(the command-line benchmark is :mod:`heli_estimator.bench_forward`).
"""

from __future__ import annotations

import copy
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from heli_estimator.core.architecture import (
    LAYER_CONV,
    LAYER_LINEAR,
    LAYER_POOL,
    LAYER_RELU,
    LAYER_TANH,
    Layer,
    NetWeights,
    layer_plan,
)

if TYPE_CHECKING:
    import torch

    from heli_estimator.core.model import NarxNet

BACKEND_NUMPY = "numpy"
BACKEND_TORCH = "torch"
BACKEND_TORCHSCRIPT = "torchscript"
BACKENDS = (BACKEND_NUMPY, BACKEND_TORCH, BACKEND_TORCHSCRIPT)
BENCHMARK_WARMUP_CALLS = 200
COMPILED_MAX_WEIGHTS = 50_000  # above (the ψ DNNs, 94 650): BLAS on the dense matrices beats the row kernel (measured)


@dataclass
class _Affine:
    weight_t: np.ndarray  # (in, out)
    bias: np.ndarray  # (out,)


@dataclass
class _Pool:
    channels: int
    length: int
    size: int


def _affine_arrays(weights: NetWeights, layer: Layer) -> tuple[np.ndarray, np.ndarray]:
    """Weight (conv: (C_out, C_in, K); linear: (out, in)) and bias of an affine layer in float64."""
    w = weights.array(f"{layer.key}.weight")
    b = weights.array(f"{layer.key}.bias") if layer.bias else np.zeros(w.shape[0])
    return w, b


def _conv_as_dense(w: np.ndarray, bias: np.ndarray, pad: int, length_in: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Dense matrix W (C_out·L_out, C_in·L_in) and bias of a stride-1 Conv1d (zero padding), weight ``w``
    (C_out, C_in, K)."""
    c_out, c_in, k = w.shape
    length_out = length_in + 2 * pad - k + 1
    dense = np.zeros((c_out, length_out, c_in, length_in))
    for j in range(length_out):
        for a in range(k):
            src = j + a - pad
            if 0 <= src < length_in:
                dense[:, j, :, src] = w[:, :, a]
    return dense.reshape(c_out * length_out, c_in * length_in), np.repeat(bias, length_out), length_out


def _standardisation(weights: NetWeights) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(Dᵀ, μ_x, σ_x, μ_y, σ_y) of the net's fixed preprocessing in float64: x̃ = (x Dᵀ − μ_x)/σ_x,
    y = ỹ σ_y + μ_y — what both compiled forms fold into their first and last layers."""
    return (
        weights.array("x_transform"),
        weights.array("x_mean"),
        weights.array("x_std"),
        float(weights.array("y_mean")),
        float(weights.array("y_std")),
    )


def net_weights(net: NarxNet | NetWeights) -> NetWeights:
    """The weights of a torch NarxNet as numpy arrays (a NetWeights is returned as it is)."""
    return net if isinstance(net, NetWeights) else NetWeights.of_net(net)


class NumpyForward:
    """Compiled float64 forward pass of a NarxNet (or of its weights, :class:`NetWeights`):
    ``__call__(x (N, d)) -> (N,)``, ``predict_one(row) -> float``."""

    def __init__(self, net: NarxNet | NetWeights) -> None:
        weights = net_weights(net)
        layers = layer_plan(weights.cfg)
        n_inputs = weights.cfg.n_inputs
        ops: list[tuple[str, Any]] = []
        channels, length = 1, n_inputs
        dense_layers: list[tuple[np.ndarray, np.ndarray]] = []
        for layer in layers:
            if layer.op == LAYER_CONV:
                w, b, length = _conv_as_dense(*_affine_arrays(weights, layer), layer.padding, length)
                channels = layer.n_out
                ops.append(("affine", len(dense_layers)))
                dense_layers.append((w, b))
            elif layer.op == LAYER_LINEAR:
                w, b = _affine_arrays(weights, layer)
                ops.append(("affine", len(dense_layers)))
                dense_layers.append((w, b))
                channels, length = 1, w.shape[0]
            elif layer.op == LAYER_RELU:
                ops.append(("relu", None))
            elif layer.op == LAYER_TANH:
                ops.append(("tanh", None))
            elif layer.op == LAYER_POOL:  # non-overlapping, unpadded, floor (the plan's only max-pool)
                ops.append(("pool", _Pool(channels, length, layer.size)))
                length //= layer.size
            else:
                raise ValueError(f"NumpyForward: unsupported layer {layer.op!r}")
        # Fold x̃ = (x − μ)/σ into the first affine layer and y = ỹ σ_y + μ_y into the last.
        d_t, x_mean, x_std, y_mean, y_std = _standardisation(weights)
        w0, b0 = dense_layers[0]
        dense_layers[0] = ((w0 / x_std) @ d_t.T, b0 - (w0 / x_std) @ x_mean)
        wl, bl = dense_layers[-1]
        dense_layers[-1] = (wl * y_std, bl * y_std + y_mean)
        affines = [_Affine(np.ascontiguousarray(w.T), b.copy()) for w, b in dense_layers]
        self._ops = [(kind, affines[arg] if kind == "affine" else arg) for kind, arg in ops]
        self.n_inputs = n_inputs
        self.nonzeros = sum(int(np.count_nonzero(a.weight_t)) for a in affines)
        # The single-row program (predict_one): the layers as they are (direct convolutions, dense layers),
        # in one int table and one float array (three arguments per call: the dispatch cost is per argument).
        self.program, self.weights = _row_program(weights, layers)
        self.compiled = self.nonzeros <= COMPILED_MAX_WEIGHTS

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, dtype=np.float64).reshape(-1, self.n_inputs)
        for kind, arg in self._ops:
            if kind == "affine":
                h = h @ arg.weight_t + arg.bias
            elif kind == "relu":
                h = np.maximum(h, 0.0)
            elif kind == "tanh":
                h = np.tanh(h)
            elif arg.size == 2 and arg.length % 2 == 0:  # pool: the pairs are adjacent columns (same maxima)
                h = np.maximum(h[:, 0::2], h[:, 1::2])
            else:  # pool
                n = h.shape[0]
                keep = (arg.length // arg.size) * arg.size
                h = h.reshape(n, arg.channels, arg.length)[:, :, :keep]
                h = h.reshape(n, arg.channels, keep // arg.size, arg.size).max(axis=3).reshape(n, -1)
        return h[:, 0]

    def predict_one(self, row: np.ndarray) -> float:
        """One regressor row → β̂. Small nets (the CNNs, the MLPs) run the compiled single-row kernel
        (:func:`forward_row`: the convolutions computed directly, not as Toeplitz matrices, every layer in
        loops that vectorise), which equals :meth:`__call__` to ~1e-13 N·m (tested); big dense ones (the DNNs)
        keep BLAS, which is faster there."""
        if not self.compiled:
            return float(self(row)[0])
        return float(forward_row(self.program, self.weights, np.asarray(row, dtype=np.float64)))


# The single-row program: one row of OP_WIDTH ints per operation, [code, arguments...]; weights and biases
# are offsets into one float64 array.
OP_DENSE = 0  # n_in, n_out, w_off (n_in × n_out, row-major: W[i, j] = weight from input i to output j), b_off
OP_RELU = 1
OP_TANH = 2
OP_POOL = 3  # channels, length, size (non-overlapping, floor)
OP_CONV = 4  # c_in, l_in, c_out, k, pad, w_off (c_in × k × c_out), b_off
OP_WIDTH = 8


def _row_program(weights: NetWeights, layers: list[Layer]) -> tuple[np.ndarray, np.ndarray]:
    """(program, weights) of :func:`forward_row` for a network's ``weights`` and ``layers``: x̃ = (x Dᵀ − μ)/σ
    folded into the first layer when it is dense, else its own dense step; the de-standardisation
    y = ỹ σ_y + μ_y folded into the last."""
    ops: list[list[int]] = []
    chunks: list[np.ndarray] = []
    size = 0

    def put(a: np.ndarray) -> int:
        nonlocal size
        chunks.append(np.ascontiguousarray(a, dtype=np.float64).ravel())
        size += chunks[-1].size
        return size - chunks[-1].size

    d_t, x_mean, x_std, y_mean, y_std = _standardisation(weights)
    pre_w, pre_b = d_t / x_std, -x_mean / x_std  # x̃ = x @ pre_w + pre_b
    last = max(i for i, layer in enumerate(layers) if layer.op in (LAYER_LINEAR, LAYER_CONV))
    if layers[0].op != LAYER_LINEAR:
        ops.append([OP_DENSE, pre_w.shape[0], pre_w.shape[1], put(pre_w), put(pre_b)])
    channels, length = 1, weights.cfg.n_inputs
    for i, layer in enumerate(layers):
        if layer.op == LAYER_LINEAR:
            w_t, b = _affine_arrays(weights, layer)
            w_t = w_t.T  # (in, out)
            if i == 0:
                w_t, b = pre_w @ w_t, pre_b @ w_t + b
            if i == last:
                w_t, b = w_t * y_std, b * y_std + y_mean
            ops.append([OP_DENSE, w_t.shape[0], w_t.shape[1], put(w_t), put(b)])
            channels, length = 1, w_t.shape[1]
        elif layer.op == LAYER_CONV:
            w, b = _affine_arrays(weights, layer)  # (c_out, c_in, k)
            if i == last:
                w, b = w * y_std, b * y_std + y_mean
            pad = layer.padding
            w_t = np.transpose(w, (1, 2, 0))  # (c_in, k, c_out): output channels innermost
            ops.append([OP_CONV, w.shape[1], length, w.shape[0], w.shape[2], pad, put(w_t), put(b)])
            channels, length = w.shape[0], length + 2 * pad - w.shape[2] + 1
        elif layer.op == LAYER_RELU:
            ops.append([OP_RELU])
        elif layer.op == LAYER_TANH:
            ops.append([OP_TANH])
        elif layer.op == LAYER_POOL:  # non-overlapping, unpadded
            ops.append([OP_POOL, channels, length, layer.size])
            length //= layer.size
        else:
            raise ValueError(f"NumpyForward: unsupported layer {layer.op!r}")
    program = np.zeros((len(ops), OP_WIDTH), dtype=np.int64)
    for i, op in enumerate(ops):
        program[i, : len(op)] = op
    return program, np.concatenate(chunks)


@njit(cache=True)
def buffer_size(program: np.ndarray, n_inputs: int) -> int:
    """The largest layer width of ``program`` (the scratch buffers :func:`forward_row_into` needs)."""
    size = n_inputs
    for i in range(program.shape[0]):
        code = program[i, 0]
        if code == OP_DENSE:
            size = max(size, program[i, 2])
        elif code == OP_CONV:
            size = max(size, program[i, 3] * (program[i, 2] + 2 * program[i, 5] - program[i, 4] + 1))
    return size


@njit(cache=True)
def forward_row_into(
    program: np.ndarray, weights: np.ndarray, x: np.ndarray, a: np.ndarray, b: np.ndarray, acc: np.ndarray
) -> float:
    """The compiled single-row forward pass of :class:`NumpyForward` (``program``/``weights`` from
    :func:`_row_program`) in the scratch buffers ``a``, ``b``, ``acc`` (each :func:`buffer_size` long):
    dense layers and direct stride-1 convolutions with zero padding, each output the bias plus its terms in
    input order (bitwise the textbook sum), the inner loops running over contiguous outputs so that they
    vectorise without reassociation; ReLU, tanh, non-overlapping max-pool."""
    cur, nxt = a, b
    n = x.shape[0]
    for j in range(n):
        cur[j] = x[j]
    for i in range(program.shape[0]):
        code = program[i, 0]
        if code == OP_DENSE:
            n_in, n_out, w0, b0 = program[i, 1], program[i, 2], program[i, 3], program[i, 4]
            for j in range(n_out):
                nxt[j] = weights[b0 + j]
            for r in range(n_in):
                hr = cur[r]
                base = w0 + r * n_out
                for j in range(n_out):
                    nxt[j] += weights[base + j] * hr
            n = n_out
            cur, nxt = nxt, cur
        elif code == OP_CONV:
            c_in, l_in, c_out, k, pad = program[i, 1], program[i, 2], program[i, 3], program[i, 4], program[i, 5]
            w0, b0 = program[i, 6], program[i, 7]
            l_out = l_in + 2 * pad - k + 1
            for j in range(l_out):  # position-major: the inner loop runs over output channels
                for o in range(c_out):
                    acc[j * c_out + o] = weights[b0 + o]
                for c in range(c_in):
                    for q in range(k):
                        src = j + q - pad
                        if 0 <= src < l_in:
                            hv = cur[c * l_in + src]
                            base = w0 + (c * k + q) * c_out
                            for o in range(c_out):
                                acc[j * c_out + o] += weights[base + o] * hv
            for j in range(l_out):  # channel-major, torch's flatten order
                for o in range(c_out):
                    nxt[o * l_out + j] = acc[j * c_out + o]
            n = c_out * l_out
            cur, nxt = nxt, cur
        elif code == OP_RELU:
            for j in range(n):
                if cur[j] < 0.0:  # NaN stays NaN, as np.maximum(h, 0) keeps it
                    cur[j] = 0.0
        elif code == OP_TANH:
            for j in range(n):
                cur[j] = math.tanh(cur[j])
        else:  # OP_POOL
            channels, length, size = program[i, 1], program[i, 2], program[i, 3]
            m = length // size
            for c in range(channels):
                for q in range(m):
                    best = cur[c * length + q * size]
                    for t in range(1, size):
                        v = cur[c * length + q * size + t]
                        if v > best:
                            best = v
                    nxt[c * m + q] = best
            n = channels * m
            cur, nxt = nxt, cur
    return cur[0]


@njit(cache=True)
def forward_row(program: np.ndarray, weights: np.ndarray, x: np.ndarray) -> float:
    """:func:`forward_row_into` of one row (its own scratch buffers)."""
    size = buffer_size(program, x.shape[0])
    return forward_row_into(program, weights, x, np.empty(size), np.empty(size), np.empty(size))


def float64_copy(net: NarxNet) -> NarxNet:
    """An eval-mode float64 copy (the per-step torch paths run in float64: float32 rounding of the raw
    angles, amplified by the 1/σ of the small 'delta' columns, alone is ~1e-6 N·m)."""
    return copy.deepcopy(net).double().eval()


def trace_torchscript(net: NarxNet) -> torch.jit.ScriptModule:
    """``torch.jit.trace`` of the eval-mode net with a (1, d) example, frozen (deprecation warning silenced:
    TorchScript still works in torch 2.x and is the optional third path). Traced in the net's dtype."""
    import torch

    example = torch.zeros(1, net.cfg.n_inputs, dtype=net.x_mean.dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(net.eval(), example)
        return torch.jit.freeze(traced)


def make_predictor(net: NarxNet, backend: str) -> Callable[[np.ndarray], float]:
    """A per-step callable: raw eq. (10) row (float64, (d,)) → β̂ [N·m] (float). All backends compute in
    float64 and agree to ~1e-12 N·m."""
    if backend == BACKEND_NUMPY:
        return NumpyForward(net).predict_one
    if backend in (BACKEND_TORCH, BACKEND_TORCHSCRIPT):
        import torch

        net64 = float64_copy(net)
        module = net64 if backend == BACKEND_TORCH else trace_torchscript(net64)

        def predict(row: np.ndarray) -> float:
            with torch.inference_mode():
                return float(module(torch.from_numpy(np.asarray(row, dtype=np.float64)).unsqueeze(0))[0])

        return predict
    raise ValueError(f"unknown inference backend {backend!r}; known: {list(BACKENDS)}")


SLAB_BLOCK = 128  # runs per block of forward_columns (measured: 128–256 best at batch 500; the block's maps stay in L2)
SLAB_TERMS = 4  # terms added per pass over an output slab (one load and store of the slab per 4 terms)


@njit(cache=True)
def _add_terms(
    y: np.ndarray,
    x0: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    x3: np.ndarray,
    w0: float,
    w1: float,
    w2: float,
    w3: float,
    g: int,
    init: bool,
    bias: float,
) -> None:
    """y ← (((y + w0·x0) + w1·x1) + w2·x2) + w3·x3 elementwise, the first ``g`` terms only, each product and
    sum rounded in that order (``init``: y starts at ``bias``): :func:`forward_row_into`'s running sum of one
    output, ``g`` of its terms at once, for every element of the slab (a contiguous loop that vectorises; no
    reassociation, no fused multiply-add)."""
    if init:
        if g == 4:
            for i in range(y.shape[0]):
                y[i] = (((bias + w0 * x0[i]) + w1 * x1[i]) + w2 * x2[i]) + w3 * x3[i]
        elif g == 3:
            for i in range(y.shape[0]):
                y[i] = ((bias + w0 * x0[i]) + w1 * x1[i]) + w2 * x2[i]
        elif g == 2:
            for i in range(y.shape[0]):
                y[i] = (bias + w0 * x0[i]) + w1 * x1[i]
        else:
            for i in range(y.shape[0]):
                y[i] = bias + w0 * x0[i]
    elif g == 4:
        for i in range(y.shape[0]):
            y[i] = (((y[i] + w0 * x0[i]) + w1 * x1[i]) + w2 * x2[i]) + w3 * x3[i]
    elif g == 3:
        for i in range(y.shape[0]):
            y[i] = ((y[i] + w0 * x0[i]) + w1 * x1[i]) + w2 * x2[i]
    elif g == 2:
        for i in range(y.shape[0]):
            y[i] = (y[i] + w0 * x0[i]) + w1 * x1[i]
    else:
        for i in range(y.shape[0]):
            y[i] = y[i] + w0 * x0[i]


@njit(cache=True)
def _term_offset(t: int, k: int, l_in: int, nb: int) -> int:
    """Start of the input slab of term t = c·k + q of an unpadded convolution: (c·l_in + q)·nb."""
    return ((t // k) * l_in + t % k) * nb


@njit(cache=True)
def _conv_channel(
    cur: np.ndarray,
    y: np.ndarray,
    weights: np.ndarray,
    w0: int,
    b0: int,
    c_in: int,
    l_in: int,
    c_out: int,
    k: int,
    pad: int,
    nb: int,
    o: int,
) -> None:
    """Output channel ``o`` of a stride-1 convolution (a dense layer: ``l_in`` = ``k`` = 1) of ``nb`` runs into
    the slab ``y`` (l_out·nb). Feature maps are kept as slabs: feature f of run r at ``f * nb + r`` (f = channel
    · length + position, torch's flatten order), so the input of term (c, q) for all output positions is the
    contiguous slab starting at (c·l_in + q − pad)·nb. Each output is its bias plus the terms (c, q) in
    :func:`forward_row_into`'s order; without padding every term covers the whole slab and :data:`SLAB_TERMS`
    of them go per pass, with padding each term its valid positions, one per pass."""
    l_out = l_in + 2 * pad - k + 1
    n_terms = c_in * k
    length = l_out * nb
    bias = weights[b0 + o]
    if pad == 0:
        for t in range(0, n_terms, SLAB_TERMS):
            g = min(SLAB_TERMS, n_terms - t)
            # terms t … t + g − 1: their input slabs and weights (the unused ones, g < 4, repeat the last)
            t1, t2, t3 = min(t + 1, n_terms - 1), min(t + 2, n_terms - 1), min(t + 3, n_terms - 1)
            a0, a1 = _term_offset(t, k, l_in, nb), _term_offset(t1, k, l_in, nb)
            a2, a3 = _term_offset(t2, k, l_in, nb), _term_offset(t3, k, l_in, nb)
            _add_terms(
                y,
                cur[a0 : a0 + length],
                cur[a1 : a1 + length],
                cur[a2 : a2 + length],
                cur[a3 : a3 + length],
                weights[w0 + t * c_out + o],
                weights[w0 + t1 * c_out + o],
                weights[w0 + t2 * c_out + o],
                weights[w0 + t3 * c_out + o],
                g,
                t == 0,
                bias,
            )
        return
    for j in range(length):
        y[j] = bias
    for c in range(c_in):
        for q in range(k):
            j0, j1 = max(0, pad - q), min(l_out, l_in + pad - q)
            if j1 <= j0:
                continue
            s0 = (c * l_in + j0 + q - pad) * nb
            src = cur[s0 : s0 + (j1 - j0) * nb]
            wv = weights[w0 + (c * k + q) * c_out + o]
            _add_terms(y[j0 * nb : j1 * nb], src, src, src, src, wv, 0.0, 0.0, 0.0, 1, False, 0.0)


@njit(cache=True)
def _relu_into(src: np.ndarray, dst: np.ndarray) -> None:
    """dst = ReLU(src), NaN staying NaN as in the row kernel. Out of place on purpose: written in place the
    select becomes a masked store, which is microcoded (slow) on this machine's AMD cores."""
    for j in range(src.shape[0]):
        v = src[j]
        dst[j] = 0.0 if v < 0.0 else v


@njit(cache=True)
def _pool_channel(src: np.ndarray, dst: np.ndarray, length: int, size: int, nb: int, relu: bool) -> None:
    """Non-overlapping max-pool (of the ReLU when ``relu``) of one channel's slab (``length`` positions × nb
    runs) into ``dst``: as in the row kernel the first of equal candidates wins and a NaN candidate after a
    number is passed over (selects, so that the loop over runs vectorises)."""
    for q in range(length // size):
        first = q * size * nb
        if size == 2:
            for r in range(nb):
                u, v = src[first + r], src[first + nb + r]
                if relu:
                    u = 0.0 if u < 0.0 else u
                    v = 0.0 if v < 0.0 else v
                dst[q * nb + r] = v if v > u else u
            continue
        for r in range(nb):
            best = src[first + r]
            if relu:
                best = 0.0 if best < 0.0 else best
            for t in range(1, size):
                v = src[first + t * nb + r]
                if relu:
                    v = 0.0 if v < 0.0 else v
                best = v if v > best else best
            dst[q * nb + r] = best


@njit(cache=True)
def _forward_slabs(
    program: np.ndarray,
    weights: np.ndarray,
    x: np.ndarray,
    out: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """The single-row program of :func:`forward_row_into` for the ``nb`` rows of ``x`` (nb, d) at once, in
    slabs (:func:`_conv_channel`): a dense layer or convolution is a few passes of contiguous, vectorised
    multiply-adds per output channel, and a ReLU and max-pool after it are applied to each channel's slab
    while it is in cache (``scratch``); the other ReLU, tanh, max-pool steps run over whole maps. Every value
    of every run is computed by the same operations in the same order as in the single-row kernel (the loop
    over runs is the innermost one), so ``out`` (nb,) is bitwise the single-row β̂ of each row."""
    nb, d = x.shape
    cur, nxt = a, b
    for j in range(d):
        for r in range(nb):
            cur[j * nb + r] = x[r, j]
    n = d
    n_ops = program.shape[0]
    i = 0
    while i < n_ops:
        code = program[i, 0]
        if code == OP_DENSE or code == OP_CONV:
            if code == OP_DENSE:
                c_in, l_in, c_out, k, pad = program[i, 1], 1, program[i, 2], 1, 0
                w0, b0 = program[i, 3], program[i, 4]
            else:
                c_in, l_in, c_out, k, pad = program[i, 1], program[i, 2], program[i, 3], program[i, 4], program[i, 5]
                w0, b0 = program[i, 6], program[i, 7]
            l_out = l_in + 2 * pad - k + 1
            relu = i + 1 < n_ops and program[i + 1, 0] == OP_RELU
            pool = relu and i + 2 < n_ops and program[i + 2, 0] == OP_POOL
            size = program[i + 2, 3] if pool else 1
            m = l_out // size
            for o in range(c_out):
                dst = nxt[o * m * nb : (o + 1) * m * nb]
                y = scratch[: l_out * nb] if relu else dst
                _conv_channel(cur, y, weights, w0, b0, c_in, l_in, c_out, k, pad, nb, o)
                if pool:
                    _pool_channel(y, dst, l_out, size, nb, True)
                elif relu:
                    _relu_into(y, dst)
            n = c_out * m
            cur, nxt = nxt, cur
            i += 3 if pool else (2 if relu else 1)
            continue
        if code == OP_RELU:
            _relu_into(cur[: n * nb], nxt[: n * nb])
            cur, nxt = nxt, cur
        elif code == OP_TANH:
            for j in range(n * nb):
                cur[j] = math.tanh(cur[j])
        else:  # OP_POOL
            channels, length, size = program[i, 1], program[i, 2], program[i, 3]
            m = length // size
            for c in range(channels):
                src = cur[c * length * nb : (c + 1) * length * nb]
                _pool_channel(src, nxt[c * m * nb : (c + 1) * m * nb], length, size, nb, False)
            n = channels * m
            cur, nxt = nxt, cur
        i += 1
    for r in range(nb):
        out[r] = cur[r]


@njit(cache=True)
def forward_columns(program: np.ndarray, weights: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """β̂ (N,) of the rows of ``x`` (N, d): :func:`_forward_slabs` over blocks of :data:`SLAB_BLOCK` runs,
    bitwise the single-row kernel's, the multiply-adds vectorised across the runs of a block."""
    size = buffer_size(program, x.shape[1]) * SLAB_BLOCK
    a, b, scratch = np.empty(size), np.empty(size), np.empty(size)
    for r0 in range(0, x.shape[0], SLAB_BLOCK):
        r1 = min(r0 + SLAB_BLOCK, x.shape[0])
        _forward_slabs(program, weights, x[r0:r1], out[r0:r1], a, b, scratch)


def make_batch_predictor(net: NarxNet, backend: str, exact: bool = False) -> Callable[[np.ndarray], np.ndarray]:
    """The batched engine's forward pass for ``backend``: raw eq. (10) rows (N, d) → β̂ (N,). ``numpy``: for the
    nets the scalar path runs through the row kernel (the CNNs, the MLPs), the same program over the rows with
    the runs innermost (:func:`forward_columns`: bitwise :meth:`NumpyForward.predict_one`, and vectorised
    across runs); for the big dense ones (the DNNs) the BLAS pass :meth:`NumpyForward.__call__` on the whole
    batch (the matrices of the scalar's (1, d) BLAS call; a (N, d) product rounds its sums differently, in the
    last bits, ≤ 3e-15 N·m) — or with ``exact`` row by row, bitwise. ``torch`` / ``torchscript``: the float64
    module on the batch (``exact``: row by row, as the scalar predictor)."""
    if backend == BACKEND_NUMPY:
        fwd = NumpyForward(net)
        if not fwd.compiled:
            return (lambda x: np.array([fwd(row)[0] for row in x])) if exact else fwd
        program, weights = fwd.program, fwd.weights

        def columns(x: np.ndarray) -> np.ndarray:
            out = np.empty(x.shape[0])
            forward_columns(program, weights, np.ascontiguousarray(x, dtype=np.float64), out)
            return out

        return columns
    if backend in (BACKEND_TORCH, BACKEND_TORCHSCRIPT):
        if exact:
            one = make_predictor(net, backend)
            return lambda x: np.array([one(row) for row in x])
        import torch

        net64 = float64_copy(net)
        module = net64 if backend == BACKEND_TORCH else trace_torchscript(net64)

        def batch(x: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                return module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float64))).numpy().reshape(-1)

        return batch
    raise ValueError(f"unknown inference backend {backend!r}; known: {list(BACKENDS)}")


def benchmark_backends(net: NarxNet, *, n_calls: int = 2000, seed: int = 0) -> dict[str, float]:
    """Mean µs per step (batch 1, one torch thread) of each backend on random rows, incl. conversion."""
    import torch

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = np.random.default_rng(seed).normal(size=(n_calls, net.cfg.n_inputs))
        result = {}
        for backend in BACKENDS:
            predict = make_predictor(net, backend)
            for row in rows[:BENCHMARK_WARMUP_CALLS]:
                predict(row)
            t0 = time.perf_counter()
            for row in rows:
                predict(row)
            result[backend] = (time.perf_counter() - t0) / n_calls * 1e6
        return result
    finally:
        torch.set_num_threads(previous_threads)
