"""The checkpoint file: its names, its required contents, and reading it without torch.

:mod:`heli_estimator.core.checkpoint` writes a checkpoint with ``torch.save`` (the contents: its docstring)
and reads it back into a torch :class:`~heli_estimator.core.model.NarxNet`. This module is what needs no
torch: the default file names (:func:`checkpoint_file_name`), the format checks every reader applies
(:func:`check_checkpoint_dict`, :func:`checkpoint_parts`), and :func:`read_checkpoint_file`, which reads the
file ``torch.save`` writes — a zip holding one pickle whose tensors point into raw little-endian storage
records — with a restricted unpickler that admits only what ``torch.load(weights_only=True)`` admits for
these files (dicts, lists, str, numbers, bools, None and tensors, which become numpy arrays). The checkpoint
selection reads the metadata this way, and the default ``numpy`` backend loads its weights this way
(:func:`load_checkpoint_weights`), so that neither the bringup nor an estimator node imports torch
(docs/decisions.md#start-up). A file this reader does not recognise (another torch serialisation, a global
it does not admit) is read with ``torch.load`` instead, so every file torch reads still loads.

Any problem (missing file, not a torch file, wrong format, missing key, weights that do not fit the config)
raises :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import collections
import os
import pickle
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from heli_common.sensing import SENSOR_PRESET_EXACT
from heli_common.signals import AXES
from heli_common.timing import DEFAULT_TS_S, same_ts

if TYPE_CHECKING:
    from heli_estimator.core.architecture import ModelConfig, NetWeights
    from heli_estimator.core.narx import NarxOrder
    from heli_estimator.core.scaling import Scaling

CHECKPOINT_FORMAT = "heli_estimator.narx_checkpoint"
CHECKPOINT_FORMAT_VERSION = 2
READABLE_FORMAT_VERSIONS = (1, 2)
CHECKPOINT_SUFFIX = ".pt"
# Metadata that differs between two otherwise identical training runs (compare_checkpoint_dirs skips them).
VOLATILE_KEYS = ("created_utc", "train_time_s", "tune_time_s")
MODEL_FILE_KEY = "model_file"  # a rig-trained checkpoint's model file (docs/decisions.md#rig-training)
MACHINE_KEY = "machine"  # the machine fingerprint: compared on its own (fingerprint_differences), not bitwise
REQUIRED_KEYS = ("format", "format_version", "kind", "axis", "narx", "ts_s", "model_config", "scaling", "state_dict")
# torch's storage classes (as a torch.save pickle names them) and the dtype of their little-endian records.
STORAGE_DTYPES = {
    "DoubleStorage": "<f8",
    "FloatStorage": "<f4",
    "HalfStorage": "<f2",
    "LongStorage": "<i8",
    "IntStorage": "<i4",
    "ShortStorage": "<i2",
    "CharStorage": "i1",
    "ByteStorage": "u1",
    "BoolStorage": "?",
}


# What torch.load raises on unreadable / tampered files (no broad except).
_TORCH_LOAD_ERRORS = (
    RuntimeError,
    EOFError,
    OSError,
    ValueError,
    pickle.UnpicklingError,
    zipfile.BadZipFile,
    KeyError,
    AttributeError,
    TypeError,
    ImportError,
    IndexError,
)
# What reading a damaged zip or pickle raises here.
_READ_ERRORS = (
    pickle.UnpicklingError,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    TypeError,
    AttributeError,
    IndexError,
    zipfile.BadZipFile,
)


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, unreadable or inconsistent; the message names the file."""


def data_label(ts_s: float) -> str:
    """A sample period as a short label: 0.01 → ``10ms``, 0.001 → ``1ms``, 0.0005 → ``0.5ms``."""
    return f"{round(ts_s * 1000.0, 6):g}ms"


def checkpoint_file_name(
    kind: str, axis: str, sensor_preset: str = SENSOR_PRESET_EXACT, ts_s: float = DEFAULT_TS_S
) -> str:
    """The default checkpoint of (kind, axis, sensor preset, Ts): ``<kind>_<axis>.pt`` for exact sensors at
    10 ms (the original names), else ``_<preset>`` (unless exact) and ``_ts<ms>ms`` (unless 10 ms) appended,
    e.g. ``cnn_theta_realistic.pt``, ``cnn_theta_ts1ms.pt``, ``cnn_theta_realistic_ts1ms.pt``."""
    preset = "" if sensor_preset == SENSOR_PRESET_EXACT else f"_{sensor_preset}"
    ts = "" if same_ts(ts_s, DEFAULT_TS_S) else f"_ts{data_label(ts_s)}"
    return f"{kind}_{axis}{preset}{ts}{CHECKPOINT_SUFFIX}"


def check_checkpoint_dict(path: Path, ckpt: Any) -> dict[str, Any]:
    """The checks every reader applies to what it read: a dict with the required keys, this format, an axis."""
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"checkpoint {path} does not hold a dict (got {type(ckpt).__name__})")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks key(s) {missing}")
    if ckpt["format"] != CHECKPOINT_FORMAT or int(ckpt["format_version"]) not in READABLE_FORMAT_VERSIONS:
        raise CheckpointError(
            f"checkpoint {path}: format {ckpt['format']!r} v{ckpt['format_version']} is not "
            f"{CHECKPOINT_FORMAT!r} v{'/'.join(map(str, READABLE_FORMAT_VERSIONS))}"
        )
    if ckpt["axis"] not in AXES:
        raise CheckpointError(f"checkpoint {path}: axis {ckpt['axis']!r} is not one of {AXES}")
    return ckpt


# ------------------------------------------------------------------------------- reading without torch
class _NotTorchFree(Exception):
    """The file is not the serialisation this reader knows: torch.load reads it instead."""


@dataclass(frozen=True)
class _Storage:
    dtype: np.dtype
    numel: int
    data: np.ndarray | None  # None: metadata only (the records are not read)


@dataclass(frozen=True)
class TensorStub:
    """A tensor of a checkpoint read without its data (metadata only): its shape and dtype."""

    shape: tuple[int, ...]
    dtype: np.dtype


def _rebuild_tensor(
    storage: _Storage, offset: int, size: tuple[int, ...], stride: tuple[int, ...], *_args: Any
) -> np.ndarray | TensorStub:
    """What ``torch._utils._rebuild_tensor_v2`` builds, as a numpy array (a copy, C-contiguous)."""
    size, stride = tuple(int(s) for s in size), tuple(int(s) for s in stride)
    if len(size) != len(stride) or offset < 0 or any(s < 0 for s in size + stride):
        raise pickle.UnpicklingError(f"tensor of size {size}, stride {stride}, offset {offset}")
    last = offset + sum((n - 1) * s for n, s in zip(size, stride, strict=True)) if all(size) else offset - 1
    if last >= storage.numel:
        raise pickle.UnpicklingError(f"tensor of size {size} at offset {offset} exceeds its storage ({storage.numel})")
    if storage.data is None:
        return TensorStub(size, storage.dtype)
    itemsize = storage.dtype.itemsize
    view = np.lib.stride_tricks.as_strided(
        storage.data[offset:], shape=size, strides=tuple(s * itemsize for s in stride), writeable=False
    )
    return np.array(view, dtype=storage.dtype.newbyteorder("="), order="C")


class _StorageType:
    def __init__(self, name: str) -> None:
        self.dtype = np.dtype(STORAGE_DTYPES[name])


class _Unpickler(pickle.Unpickler):
    """The globals of a weights-only torch pickle of plain types and tensors; anything else is refused."""

    def __init__(self, file: Any, archive: zipfile.ZipFile, prefix: str, tensors: bool) -> None:
        super().__init__(file)
        self._archive, self._prefix, self._tensors = archive, prefix, tensors

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return _rebuild_tensor
        if module == "torch" and name in STORAGE_DTYPES:
            return _StorageType(name)
        raise _NotTorchFree(f"global {module}.{name}")

    def persistent_load(self, pid: Any) -> _Storage:
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"):
            raise _NotTorchFree(f"persistent id {pid!r}")
        _, storage_type, key, _location, numel = pid
        if not isinstance(storage_type, _StorageType):
            raise _NotTorchFree(f"storage type {storage_type!r}")
        if not self._tensors:
            return _Storage(storage_type.dtype, int(numel), None)
        raw = self._archive.read(f"{self._prefix}/data/{key}")
        if len(raw) < int(numel) * storage_type.dtype.itemsize:
            raise pickle.UnpicklingError(f"storage {key}: {len(raw)} bytes for {numel} elements")
        return _Storage(storage_type.dtype, int(numel), np.frombuffer(raw, dtype=storage_type.dtype, count=int(numel)))


def _read_zip(path: Path, tensors: bool) -> Any:
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile as exc:  # not torch's zip serialisation (or not a torch file: torch says which)
        raise _NotTorchFree(str(exc)) from exc
    with archive:
        pickles = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
        if len(pickles) != 1:
            raise _NotTorchFree(f"{len(pickles)} data.pkl records")
        prefix = pickles[0].split("/", 1)[0]
        if f"{prefix}/byteorder" in archive.namelist() and archive.read(f"{prefix}/byteorder") != b"little":
            raise _NotTorchFree("big-endian storage")
        with archive.open(pickles[0]) as data:
            return _Unpickler(data, archive, prefix, tensors).load()


def read_checkpoint_file(path: str | os.PathLike, *, tensors: bool = True) -> dict[str, Any]:
    """A checkpoint's contents without torch, format-checked (:func:`check_checkpoint_dict`): tensors as numpy
    arrays, or as :class:`TensorStub` with ``tensors=False`` (metadata only: the weights are not read). A file
    of another serialisation is read with ``torch.load`` (imported then). Raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found")
    try:
        ckpt = _read_zip(path, tensors)
    except _NotTorchFree:
        return _tensors_as_arrays(torch_load_checkpoint(path))
    except _READ_ERRORS as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(exc).__name__}: {exc}") from exc
    return check_checkpoint_dict(path, ckpt)


def torch_load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` (torch imported here) + the format checks; tensors stay torch tensors.
    Raises :class:`CheckpointError` naming the file."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except _TORCH_LOAD_ERRORS as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(exc).__name__}: {exc}") from exc
    return check_checkpoint_dict(path, ckpt)


def _tensors_as_arrays(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _tensors_as_arrays(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_tensors_as_arrays(v) for v in value]
    if hasattr(value, "detach"):  # a torch tensor (torch.load's)
        return value.detach().cpu().numpy()
    return value


# ------------------------------------------------------------------------------- what a checkpoint describes
@dataclass
class CheckpointInfo:
    """A loaded checkpoint's description: where it is, what it estimates, at which Ts, its metadata."""

    path: Path
    kind: str
    axis: str
    order: NarxOrder
    ts_s: float
    meta: dict[str, Any]

    @property
    def sensor_preset(self) -> str:
        """The sensor preset of the training data's angles (``exact`` for a format-1 file)."""
        return str(self.meta.get("sensor_preset") or SENSOR_PRESET_EXACT)

    @property
    def sensors(self) -> dict[str, Any]:
        """The fields of the training data's sensor model ({} for a format-1 file)."""
        value = self.meta.get("sensors")
        return dict(value) if isinstance(value, Mapping) else {}

    @property
    def machine(self) -> dict[str, Any] | None:
        """The fingerprint of the machine that trained it; None when not recorded (older files)."""
        value = self.meta.get(MACHINE_KEY)
        return dict(value) if isinstance(value, Mapping) else None

    @property
    def model_file(self) -> dict[str, Any] | None:
        """The rig's model file a checkpoint trained on a rig's own bags records (name, file, sha256, values);
        None for the others (docs/decisions.md#rig-training)."""
        value = self.meta.get(MODEL_FILE_KEY)
        return dict(value) if isinstance(value, Mapping) else None

    @property
    def target_friction_nms_rad(self) -> float | None:
        """The B of the model file its targets β = B·γ̇ were computed with (eq. (7) divides by it); None
        without a model file."""
        model = self.model_file
        values = model.get("values") if model else None
        if not isinstance(values, Mapping):
            return None
        value = values.get(f"b_{self.axis}_nms_rad")
        return float(value) if isinstance(value, (int, float)) and value > 0 else None

    @property
    def test_mse_nm2(self) -> float | None:
        value = self.meta.get("metrics", {}).get("test_mse_nm2")
        return None if value is None else float(value)


def checkpoint_parts(
    path: Path, ckpt: Mapping[str, Any], expect_axis: str | None = None, expect_kind: str | None = None
) -> tuple[ModelConfig, Scaling, NarxOrder]:
    """The model config, scaling and NARX orders of a format-checked checkpoint, checked against each other and
    the expected axis / kind (what every loader checks before it builds the network)."""
    from heli_estimator.core.architecture import config_from_dict
    from heli_estimator.core.narx import NarxOrder
    from heli_estimator.core.scaling import Scaling

    if expect_axis is not None and ckpt["axis"] != expect_axis:
        raise CheckpointError(f"checkpoint {path} is for axis {ckpt['axis']!r}, expected {expect_axis!r}")
    if expect_kind is not None and ckpt["kind"] != expect_kind:
        raise CheckpointError(f"checkpoint {path} holds a {ckpt['kind']!r} model, expected {expect_kind!r}")
    try:
        cfg = config_from_dict(ckpt["model_config"])
        scaling = Scaling.from_dict(ckpt["scaling"])
        order = NarxOrder(int(ckpt["narx"]["r1"]), int(ckpt["narx"]["r2"]))
        if order.n_inputs != cfg.n_inputs:
            raise ValueError(f"NARX order {order} gives {order.n_inputs} inputs, model expects {cfg.n_inputs}")
        if scaling.n_inputs != cfg.n_inputs:
            raise ValueError(f"scaling has {scaling.n_inputs} inputs, model config {cfg.n_inputs}")
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} is inconsistent: {type(exc).__name__}: {exc}") from exc
    return cfg, scaling, order


@dataclass
class LoadedWeights(CheckpointInfo):
    """A checkpoint loaded without torch: its description and its network as numpy arrays."""

    weights: NetWeights


def load_checkpoint_weights(
    path: str | os.PathLike, *, expect_axis: str | None = None, expect_kind: str | None = None
) -> LoadedWeights:
    """A checkpoint's network as numpy arrays (what the ``numpy`` backend runs), with the checks of
    :func:`heli_estimator.core.checkpoint.load_checkpoint` and without torch."""
    from heli_estimator.core.architecture import NetWeights

    path = Path(path)
    ckpt = read_checkpoint_file(path)
    cfg, _scaling, order = checkpoint_parts(path, ckpt, expect_axis, expect_kind)
    state = ckpt["state_dict"]
    try:
        if not isinstance(state, Mapping) or not all(isinstance(v, np.ndarray) for v in state.values()):
            raise TypeError("state_dict is not a mapping of tensors")
        # float32, as torch's load_state_dict copies them into the float32 parameters of a NarxNet
        weights = NetWeights(cfg, {k: np.asarray(v, dtype=np.float32) for k, v in state.items()})
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} is inconsistent: {type(exc).__name__}: {exc}") from exc
    meta = {k: v for k, v in ckpt.items() if k != "state_dict"}
    return LoadedWeights(path, str(ckpt["kind"]), str(ckpt["axis"]), order, float(ckpt["ts_s"]), meta, weights=weights)
