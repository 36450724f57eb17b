"""CNN of Fig. 3 / baselines: shapes, Algorithm 1 init, numpy/TorchScript forward = torch eager, checkpoints; the
torch-free forms (the layer plan, the checkpoint read without torch) equal the torch ones bitwise."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.architecture import MLPConfig, NetWeights, layer_plan, state_shapes
from heli_estimator.core.checkpoint import (
    CheckpointError,
    checkpoint_file_name,
    load_checkpoint,
    read_checkpoint_dict,
    save_checkpoint,
)
from heli_estimator.core.checkpoint_format import TensorStub, load_checkpoint_weights, read_checkpoint_file
from heli_estimator.core.dataset import OPENLOOP_SENSOR_PRESETS, OPENLOOP_TS_S
from heli_estimator.core.forward_numpy import (
    BACKENDS,
    SLAB_BLOCK,
    NumpyForward,
    benchmark_backends,
    forward_columns,
    make_predictor,
    trace_torchscript,
)
from heli_estimator.core.model import CNN, KINDS, CNNConfig, NarxNet, paper_config
from heli_estimator.core.narx import AXES, DEFAULT_ORDERS, default_order
from heli_estimator.core.paths import source_resource_dir
from heli_estimator.core.scaling import TRANSFORMS, Scaling

FLOAT32_TOLERANCE_NM = 1e-5  # numpy (float64) vs the float32 net: float32 rounding of the inputs
FLOAT64_TOLERANCE_NM = 1e-9  # numpy vs torch eager in float64 (what the 'torch' backend runs); brief: 1e-6
N_ROWS = 256


def _fake_xy(axis: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Regressor-like rows: torques ~ 1 N·m, angles ~ 0.5 rad with small sample-to-sample changes."""
    order = DEFAULT_ORDERS[axis]
    rng = np.random.default_rng(seed)
    n1, n2 = order.r1 + 1, order.r2 + 1
    base = rng.normal(0.0, 0.5, size=(N_ROWS, 1))
    angles = base + np.cumsum(rng.normal(0.0, 0.01, size=(N_ROWS, n2)), axis=1)
    torques = rng.normal(1.0, 1.0, size=(N_ROWS, n1))
    x = np.concatenate([torques, angles], axis=1)
    return x, 0.8 * (angles[:, 0] - angles[:, 1]) / 0.01


def _net(kind: str, axis: str, transform: str = "delta", seed: int = 0) -> NarxNet:
    x, y = _fake_xy(axis, seed)
    torch.manual_seed(seed)
    scaling = Scaling.fit(x, y, transform=transform, n_tau=DEFAULT_ORDERS[axis].r1 + 1)
    net = NarxNet(paper_config(kind, axis, x.shape[1]), scaling)
    if kind == "cnn":  # Algorithm 1's V ∈ [0, 1] gives a large initial output; shrink it to a trained-like scale
        with torch.no_grad():
            net.core.output.weight.mul_(0.05)
    return net.eval()


def test_cnn_shapes_match_section_iv_a():
    assert CNNConfig(10, n_filters=10).feature_length() == 1  # θ: 10 → 8 → 4 → 2 → 1
    assert CNNConfig(30, n_filters=18).feature_length() == 6  # ψ: 30 → 28 → 14 → 12 → 6
    for axis, n_rho in (("theta", 10), ("psi", 108)):
        n_in = DEFAULT_ORDERS[axis].n_inputs
        cnn = CNN(paper_config("cnn", axis, n_in))
        assert cnn.output.in_features == n_rho
        assert cnn(torch.zeros(3, n_in)).shape == (3,)
    with pytest.raises(ValueError):
        CNNConfig(4).feature_length()


def test_algorithm1_initialisation_ranges():
    torch.manual_seed(1)
    cnn = CNN(paper_config("cnn", "psi", 30, init="algorithm1"))
    convs = [m for m in cnn.modules() if isinstance(m, torch.nn.Conv1d)]
    assert len(convs) == 2
    for c in convs:
        assert c.weight.min() >= -1.0 and c.weight.max() <= 1.0 and c.weight.std() > 0.4
        assert torch.all(c.bias == 0)
    assert cnn.output.weight.min() >= 0.0 and cnn.output.weight.max() <= 1.0


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("transform", TRANSFORMS)
def test_numpy_forward_equals_torch_eager(kind, axis, transform):
    net = _net(kind, axis, transform)
    x, _ = _fake_xy(axis, seed=9)
    with torch.no_grad():
        eager32 = net(torch.from_numpy(x.astype(np.float32))).double().numpy()
    fast = NumpyForward(net)(x)
    assert np.max(np.abs(fast - eager32)) <= FLOAT32_TOLERANCE_NM * max(1.0, np.abs(eager32).max())
    net64 = _net(kind, axis, transform).double()
    with torch.no_grad():
        eager64 = net64(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(fast, eager64, rtol=0, atol=FLOAT64_TOLERANCE_NM)
    # the per-step predictors (torch paths in float64) agree to the float64 tolerance
    for backend in BACKENDS if transform == "delta" else ():
        predict = make_predictor(net, backend)
        assert abs(predict(x[0]) - eager64[0]) <= FLOAT64_TOLERANCE_NM


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("axis", AXES)
def test_single_row_kernel_equals_eager_float64(kind, axis):
    """predict_one (the compiled kernel: direct convolutions, dense loops) = torch eager in float64, row by row."""
    net64 = _net(kind, axis).double()
    x, _ = _fake_xy(axis, seed=4)
    with torch.no_grad():
        eager64 = net64(torch.from_numpy(x)).numpy()
    one = np.array([NumpyForward(_net(kind, axis)).predict_one(row) for row in x[:64]])
    np.testing.assert_allclose(one, eager64[:64], rtol=0, atol=1e-12 * max(1.0, np.abs(eager64).max()))


def test_single_row_kernel_handles_padded_convolutions():
    """Zero padding at both ends of a map (the Toeplitz rows of the batched path vs the direct loops)."""
    x, y = _fake_xy("psi", seed=5)
    torch.manual_seed(3)
    scaling = Scaling.fit(x, y, transform="delta", n_tau=DEFAULT_ORDERS["psi"].r1 + 1)
    net = NarxNet(CNNConfig(x.shape[1], n_filters=5, kernel_size=5, padding=2), scaling).eval()
    fast = NumpyForward(net)
    batch = fast(x)
    one = np.array([fast.predict_one(row) for row in x])
    np.testing.assert_allclose(one, batch, rtol=0, atol=1e-12 * max(1.0, np.abs(batch).max()))


def _padded_cnn(pool: int) -> NarxNet:
    x, y = _fake_xy("psi", seed=5)
    torch.manual_seed(3)
    scaling = Scaling.fit(x, y, transform="delta", n_tau=DEFAULT_ORDERS["psi"].r1 + 1)
    return NarxNet(CNNConfig(x.shape[1], n_filters=5, kernel_size=5, padding=2, pool_size=pool), scaling).eval()


@pytest.mark.parametrize(
    "make",
    [
        lambda: _net("cnn", "theta"),
        lambda: _net("cnn", "psi"),
        lambda: _net("mlp", "psi"),
        lambda: _net("dnn", "theta"),  # a DNN small enough for the row kernel: ReLU without max-pool
        lambda: _padded_cnn(2),
        lambda: _padded_cnn(3),
    ],
    ids=["cnn-theta", "cnn-psi", "mlp-psi", "dnn-theta", "padded-pool2", "padded-pool3"],
)
def test_batched_forward_is_bitwise_the_row_kernel(make):
    """forward_columns (the batched engine's CNN/MLP pass: the row program in slabs of runs) repeats the
    single-row kernel's operations in its order for every run: equal bit for bit, at any batch size (blocks
    of SLAB_BLOCK runs and a remainder), for rows with NaN and ±inf too."""
    net = make()
    fast = NumpyForward(net)
    assert fast.compiled
    x, _ = _fake_xy("theta" if net.cfg.n_inputs == 10 else "psi", seed=6)
    x = np.concatenate([x, -x[:40]])  # negative pre-activations: both sides of every ReLU and max-pool
    x[3, 0], x[5, -1], x[7, 2] = np.nan, np.inf, -np.inf
    one = np.array([fast.predict_one(row) for row in x])
    assert np.isnan(one[3]) and np.isfinite(one[10:]).all()
    for n in (1, 7, SLAB_BLOCK, SLAB_BLOCK + 1, len(x)):
        out = np.empty(n)
        forward_columns(fast.program, fast.weights, np.ascontiguousarray(x[:n]), out)
        assert np.array_equal(out, one[:n], equal_nan=True), n
        assert np.array_equal(np.signbit(out), np.signbit(one[:n]))


def test_torchscript_equals_eager():
    net = _net("cnn", "psi")
    x, _ = _fake_xy("psi", seed=4)
    xt = torch.from_numpy(x.astype(np.float32))
    with torch.no_grad():
        np.testing.assert_allclose(trace_torchscript(net)(xt).numpy(), net(xt).numpy(), atol=1e-6)


def test_benchmark_reports_every_backend():
    result = benchmark_backends(_net("cnn", "theta"), n_calls=300)
    assert set(result) == set(BACKENDS) and all(v > 0.0 for v in result.values())


def test_checkpoint_roundtrip(tmp_path):
    net = _net("cnn", "theta")
    path = save_checkpoint(
        tmp_path / "cnn_theta.pt",
        net,
        axis="theta",
        order=DEFAULT_ORDERS["theta"],
        ts_s=DEFAULT_TS_S,
        train_config={"epochs": 3, "hidden": (1, 2)},
        metrics={"test_mse_nm2": np.float64(1e-4)},
        datasets={"train": ["a"], "test": ["b"]},
    )
    raw = torch.load(path, weights_only=True)  # plain types only
    assert raw["kind"] == "cnn" and raw["metrics"]["test_mse_nm2"] == pytest.approx(1e-4)
    assert raw["train_config"]["hidden"] == [1, 2]
    loaded = load_checkpoint(path, expect_axis="theta", expect_kind="cnn")
    x, _ = _fake_xy("theta", seed=2)
    xt = torch.from_numpy(x.astype(np.float32))
    with torch.no_grad():
        torch.testing.assert_close(loaded.net(xt), net(xt), rtol=0, atol=0)
    assert loaded.order == DEFAULT_ORDERS["theta"] and loaded.ts_s == 0.01
    assert loaded.test_mse_nm2 == pytest.approx(1e-4)
    assert loaded.net.scaling() == net.scaling()
    assert loaded.sensor_preset == "exact" and raw["format_version"] == 2
    realistic = save_checkpoint(
        tmp_path / "cnn_theta_realistic.pt",
        net,
        axis="theta",
        order=DEFAULT_ORDERS["theta"],
        ts_s=DEFAULT_TS_S,
        sensor_preset="realistic",
        sensors={"preset": "realistic"},
    )
    assert load_checkpoint(realistic).sensor_preset == "realistic"
    assert load_checkpoint(realistic).sensors == {"preset": "realistic"}
    with pytest.raises(CheckpointError, match="cnn_theta.pt.*axis"):
        load_checkpoint(path, expect_axis="psi")


# Both loaders: torch's, and the numpy backend's without torch (which hands files it does not know to torch).
LOADERS = {"torch": load_checkpoint, "without torch": load_checkpoint_weights}


@pytest.mark.parametrize("loader", LOADERS.values(), ids=LOADERS.keys())
def test_missing_and_corrupt_checkpoints_name_the_file(tmp_path, loader):
    load_checkpoint = loader
    with pytest.raises(CheckpointError, match="nowhere.pt"):
        load_checkpoint(tmp_path / "nowhere.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00\x01 this is not a checkpoint")
    with pytest.raises(CheckpointError, match="garbage.pt"):
        load_checkpoint(garbage)
    good = save_checkpoint(
        tmp_path / "good.pt", _net("mlp", "psi"), axis="psi", order=DEFAULT_ORDERS["psi"], ts_s=DEFAULT_TS_S
    )
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated.pt"):
        load_checkpoint(truncated)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty.pt"):
        load_checkpoint(empty)
    wrong = tmp_path / "wrong.pt"
    torch.save({"format": "something else"}, wrong)
    with pytest.raises(CheckpointError, match="wrong.pt"):
        read_checkpoint_dict(wrong)
    with pytest.raises(CheckpointError, match="wrong.pt"):
        read_checkpoint_file(wrong)
    tampered = tmp_path / "tampered.pt"
    ck = torch.load(good, weights_only=True)
    ck["state_dict"].pop(next(iter(ck["state_dict"])))
    torch.save(ck, tampered)
    with pytest.raises(CheckpointError, match="tampered.pt"):
        load_checkpoint(tampered)


def test_reading_without_torch_stops_at_a_damaged_record(tmp_path):
    """A zip whose tensor record is cut short, or whose pickle names a global torch's weights-only load refuses,
    is not loaded: the first is named as corrupt, the second is handed to torch, which refuses it (one torch
    admits loads through torch)."""
    import collections
    import pathlib
    import zipfile

    good = save_checkpoint(
        tmp_path / "good.pt", _net("mlp", "theta"), axis="theta", order=DEFAULT_ORDERS["theta"], ts_s=DEFAULT_TS_S
    )
    short = tmp_path / "short.pt"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(short, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, data[:-4] if item.filename.endswith("/data/0") else data)
    with pytest.raises(CheckpointError, match=r"short\.pt is corrupt"):
        load_checkpoint_weights(short)
    ck = read_checkpoint_dict(good)
    ck["extra"] = collections.Counter(a=1)  # a global this reader does not know, torch's weights-only load does
    torch.save(ck, tmp_path / "other.pt")
    assert read_checkpoint_file(tmp_path / "other.pt")["extra"] == {"a": 1}
    ck["extra"] = pathlib.PurePosixPath("/x")  # a global outside the weights-only set
    torch.save(ck, tmp_path / "hostile.pt")
    with pytest.raises(CheckpointError, match=r"hostile\.pt is corrupt or not a torch file"):
        read_checkpoint_file(tmp_path / "hostile.pt")


def _same(a: object, b: object) -> bool:
    if isinstance(a, torch.Tensor):
        b_arr = np.asarray(b)
        return a.numpy().dtype == b_arr.dtype and a.shape == b_arr.shape and np.array_equal(a.numpy(), b_arr)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_committed_checkpoints_read_without_torch_as_torch_reads_them():
    """Every committed checkpoint: the torch-free reader gives torch.load's contents (metadata equal, every
    tensor bitwise with its dtype and shape), without the weights the same metadata, and the numpy backend's
    forward pass built from it is the one built from the torch net, bitwise (program, weights, outputs)."""
    rows = np.random.default_rng(3).normal(size=(16, 200))
    paths = sorted(source_resource_dir("models").glob("*.pt"))
    assert len(paths) >= 30
    for path in paths:
        by_torch, free = read_checkpoint_dict(path), read_checkpoint_file(path)
        assert _same(by_torch, free), path.name
        meta_only = read_checkpoint_file(path, tensors=False)
        assert all(isinstance(v, TensorStub) for v in meta_only["state_dict"].values())
        assert {k: v for k, v in meta_only.items() if k != "state_dict"} == {
            k: v for k, v in free.items() if k != "state_dict"
        }
        net, weights = load_checkpoint(path).net, load_checkpoint_weights(path).weights
        a, b = NumpyForward(net), NumpyForward(weights)
        assert np.array_equal(a.program, b.program) and np.array_equal(a.weights, b.weights), path.name
        x = rows[:, : a.n_inputs]
        assert np.array_equal(a(x), b(x)) and [a.predict_one(r) for r in x] == [b.predict_one(r) for r in x]


@pytest.mark.parametrize(
    "cfg",
    [
        *(paper_config(kind, axis, DEFAULT_ORDERS[axis].n_inputs) for kind in KINDS for axis in AXES),
        CNNConfig(14, n_filters=3, padding=1, bias=False),
        MLPConfig(6, hidden=(5, 4), activation="relu"),
    ],
    ids=lambda c: f"{c.kind}-{c.n_inputs}",
)
def test_layer_plan_is_the_torch_network(cfg):
    """The torch modules are built from the layer plan: the state dict's keys and shapes are the plan's, and
    the numpy weights of the net round-trip through :class:`NetWeights`."""
    scaling = Scaling.fit(
        np.random.default_rng(0).normal(size=(40, cfg.n_inputs)), np.zeros(40), transform="raw", n_tau=1
    )
    net = NarxNet(cfg, scaling)
    assert {k: tuple(v.shape) for k, v in net.state_dict().items()} == state_shapes(cfg)
    modules = [m for m in net.core.modules() if not isinstance(m, (torch.nn.Sequential, type(net.core)))]
    assert [type(m).__name__ for m in modules] == [
        {"conv": "Conv1d", "linear": "Linear", "relu": "ReLU", "tanh": "Tanh", "pool": "MaxPool1d"}[layer.op]
        for layer in layer_plan(cfg)
    ]
    weights = NetWeights.of_net(net)
    with pytest.raises(ValueError, match="missing key"):
        NetWeights(cfg, {k: v for k, v in weights.state.items() if k != "x_mean"})


def test_committed_checkpoints_are_small_and_loadable():
    """Every (model, axis) × (sensor preset, Ts) of the committed set, under its default name."""
    model_dir = source_resource_dir("models")
    for kind in KINDS:
        for axis in AXES:
            for preset in OPENLOOP_SENSOR_PRESETS:
                for ts in OPENLOOP_TS_S:
                    path = model_dir / checkpoint_file_name(kind, axis, preset, ts)
                    assert path.is_file(), f"missing committed checkpoint {path}"
                    assert path.stat().st_size < 600_000
                    ck = load_checkpoint(path, expect_axis=axis, expect_kind=kind)
                    assert ck.order == default_order(axis, ts, preset) and ck.ts_s == pytest.approx(ts)
                    assert ck.sensor_preset == preset
                    assert ck.meta["metrics"]["test_mse_nm2"] > 0.0 and ck.meta["metrics"]["val_mse_nm2"] > 0.0
