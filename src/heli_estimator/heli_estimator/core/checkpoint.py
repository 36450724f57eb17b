"""Small self-describing checkpoints of one NARX network (one axis).

A checkpoint is a plain dict saved with ``torch.save`` and readable with ``torch.load(path,
weights_only=True)`` (only tensors, dicts, lists, str, numbers, bools, None):

    format, format_version, kind ('cnn'|'mlp'|'dnn'), axis ('theta'|'psi'),
    narx {r1, r2, tau_field, angle_field, target_field}, ts_s,
    sensor_preset (the sensor preset that measured the training data's angles), sensors {its fields},
    model_config {...CNNConfig/MLPConfig fields...}, scaling {x_mean, x_std, y_mean, y_std},
    state_dict {name: tensor} (core weights and the scaling buffers of NarxNet),
    train_config {...}, metrics {test_mse_nm2, val_mse_nm2, train_mse_nm2, tuning, ...},
    datasets {train: [ids], test: [ids], validation: {...}}, params {HeliParams of the data}, created_utc,
    torch_version, n_parameters, machine {the machine fingerprint: heli_estimator.core.fingerprint},
    and for a checkpoint trained on a rig's own bags (docs/decisions.md#rig-training) model_file {name, file,
    sha256, input_unit, values} and reference {how its targets were made, the reference's measured error}

Format version 2 added ``sensor_preset`` / ``sensors``; a version-1 file loads as trained on ``exact`` angles
(the only data there was). ``machine`` is optional (added within version 2): a file without it (the checkpoints
trained before fingerprints were recorded) loads with an unknown fingerprint, ``LoadedCheckpoint.machine``
None. File names of the default checkpoints: :func:`checkpoint_file_name`, one per (kind, axis, sensor
preset, Ts). :func:`compare_checkpoint_dirs` checks two training outputs for bitwise
equality of every tensor and every metadata entry but the volatile ones (time stamps, durations) and the
machine fingerprint, which it compares on its own: bitwise equality is expected only between checkpoints
trained on machines with the same fingerprint (docs/decisions.md#training-reproducibility), and the command
says so for each pair whose fingerprints differ or are unknown:

    python -m heli_estimator.core.checkpoint DIR_A DIR_B

Reading a checkpoint without torch (its metadata for the checkpoint selection, its weights for the default
``numpy`` backend): :mod:`heli_estimator.core.checkpoint_format`, which also holds the names and the format
checks. Any problem reading one (missing file, not a torch file, wrong format, missing key, weights that do not
fit the config) raises :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch

from heli_common.sensing import SENSOR_PRESET_EXACT
from heli_estimator.core.checkpoint_format import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_FORMAT_VERSION,
    CHECKPOINT_SUFFIX,
    MACHINE_KEY,
    READABLE_FORMAT_VERSIONS,
    REQUIRED_KEYS,
    VOLATILE_KEYS,
    CheckpointError,
    CheckpointInfo,
    checkpoint_file_name,
    checkpoint_parts,
    data_label,
    torch_load_checkpoint,
)
from heli_estimator.core.fingerprint import fingerprint_differences, machine_fingerprint
from heli_estimator.core.model import NarxNet, config_to_dict, n_parameters
from heli_estimator.core.narx import ANGLE_FIELD, AXES, TARGET_FIELD, TAU_FIELD, NarxOrder

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_FORMAT_VERSION",
    "CHECKPOINT_SUFFIX",
    "MACHINE_KEY",
    "READABLE_FORMAT_VERSIONS",
    "REQUIRED_KEYS",
    "VOLATILE_KEYS",
    "CheckpointError",
    "LoadedCheckpoint",
    "checkpoint_file_name",
    "compare_checkpoint_dirs",
    "compare_checkpoints",
    "data_label",
    "load_checkpoint",
    "machine_differences",
    "read_checkpoint_dict",
    "save_checkpoint",
]


@dataclass
class LoadedCheckpoint(CheckpointInfo):
    """A checkpoint loaded with torch: its description and its network (eval mode, no gradients)."""

    net: NarxNet


def save_checkpoint(
    path: str | os.PathLike,
    net: NarxNet,
    *,
    axis: str,
    order: NarxOrder,
    ts_s: float,
    train_config: Mapping[str, Any] | None = None,
    metrics: Mapping[str, Any] | None = None,
    datasets: Mapping[str, Any] | None = None,
    params: Mapping[str, Any] | None = None,
    sensor_preset: str = SENSOR_PRESET_EXACT,
    sensors: Mapping[str, Any] | None = None,
    machine: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """``machine``: the fingerprint of the machine that trained ``net`` (default: this one's, with torch's
    thread count now); ``extra``: further metadata keys (a rig-trained checkpoint's ``model_file`` and
    ``reference``), none of which may replace a key above."""
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, got {axis!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "kind": net.cfg.kind,
        "axis": axis,
        "narx": {
            **order.as_dict(),
            "tau_field": TAU_FIELD[axis],
            "angle_field": ANGLE_FIELD[axis],
            "target_field": TARGET_FIELD[axis],
        },
        "ts_s": float(ts_s),
        "sensor_preset": str(sensor_preset),
        "sensors": _plain(sensors or {}),
        "model_config": config_to_dict(net.cfg),
        "scaling": net.scaling().as_dict(),
        "state_dict": {k: v.detach().clone().contiguous() for k, v in net.state_dict().items()},
        "train_config": _plain(train_config or {}),
        "metrics": _plain(metrics or {}),
        "datasets": _plain(datasets or {}),
        "params": _plain(params or {}),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "torch_version": str(torch.__version__),
        "n_parameters": n_parameters(net),
        MACHINE_KEY: _plain(machine_fingerprint() if machine is None else machine),
    }
    clash = sorted(set(extra or {}) & set(ckpt))
    if clash:
        raise ValueError(f"save_checkpoint: extra metadata may not replace {clash}")
    ckpt.update({str(k): _plain(v) for k, v in (extra or {}).items()})
    torch.save(ckpt, path)
    return path


def _plain(value: Any) -> Any:
    """Only weights_only-safe types: dict/list/str/int/float/bool/None (tuples become lists)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (str, bool)) or value is None:
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):  # also numpy.float64, a float subclass that weights_only refuses
        return float(value)
    if hasattr(value, "item"):  # numpy / torch scalars
        return value.item()
    return str(value)


def read_checkpoint_dict(path: str | os.PathLike) -> dict[str, Any]:
    """torch.load(weights_only=True) + format checks; raises CheckpointError naming the file (the torch-free
    reading is :func:`heli_estimator.core.checkpoint_format.read_checkpoint_file`)."""
    return torch_load_checkpoint(path)


def load_checkpoint(
    path: str | os.PathLike, *, expect_axis: str | None = None, expect_kind: str | None = None
) -> LoadedCheckpoint:
    """Rebuild the NarxNet (eval mode) of a checkpoint; optional axis/kind checks."""
    path = Path(path)
    ckpt = read_checkpoint_dict(path)
    cfg, scaling, order = checkpoint_parts(path, ckpt, expect_axis, expect_kind)
    try:
        net = NarxNet(cfg, scaling)
        net.load_state_dict(ckpt["state_dict"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path} is inconsistent: {type(exc).__name__}: {exc}") from exc
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    meta = {k: v for k, v in ckpt.items() if k != "state_dict"}
    return LoadedCheckpoint(path, str(ckpt["kind"]), str(ckpt["axis"]), order, float(ckpt["ts_s"]), meta, net=net)


# --- bitwise comparison of two training outputs --------------------------------------------------------------
def _diff(a: Any, b: Any, where: str, out: list[str]) -> None:
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if (
            not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor))
            or a.dtype != b.dtype
            or a.shape != b.shape
            or not torch.equal(a, b)
        ):
            out.append(f"{where}: tensors differ")
    elif isinstance(a, Mapping) and isinstance(b, Mapping):
        for key in sorted(set(a) | set(b), key=str):
            if key in VOLATILE_KEYS or key == MACHINE_KEY:
                continue
            if key not in a or key not in b:
                out.append(f"{where}.{key}: only in {'the second' if key not in a else 'the first'}")
            else:
                _diff(a[key], b[key], f"{where}.{key}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff(x, y, f"{where}[{i}]", out)
    elif type(a) is not type(b) or a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def compare_checkpoints(a: str | os.PathLike, b: str | os.PathLike) -> list[str]:
    """Differences between two checkpoints: every tensor bitwise, every metadata entry exactly, except the
    :data:`VOLATILE_KEYS` (time stamps, durations) at any depth and the machine fingerprint
    (:func:`machine_differences`). [] when equal."""
    out: list[str] = []
    _diff(read_checkpoint_dict(a), read_checkpoint_dict(b), Path(a).name, out)
    return out


def machine_differences(a: str | os.PathLike, b: str | os.PathLike) -> list[str]:
    """Why the machines that trained checkpoints ``a`` and ``b`` differ ([]: same fingerprint, so bitwise equality
    is expected; a file without a fingerprint matches nothing)."""
    return fingerprint_differences(read_checkpoint_dict(a).get(MACHINE_KEY), read_checkpoint_dict(b).get(MACHINE_KEY))


def compare_checkpoint_dirs(a: str | os.PathLike, b: str | os.PathLike) -> list[str]:
    """:func:`compare_checkpoints` for every ``*.pt`` of two directories (a file in only one is a difference)."""
    names_a = {p.name for p in Path(a).glob(f"*{CHECKPOINT_SUFFIX}")}
    names_b = {p.name for p in Path(b).glob(f"*{CHECKPOINT_SUFFIX}")}
    out = [f"{name}: only in {a if name in names_a else b}" for name in sorted(names_a ^ names_b)]
    for name in sorted(names_a & names_b):
        out += compare_checkpoints(Path(a) / name, Path(b) / name)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m heli_estimator.core.checkpoint DIR_A DIR_B``: 0 when every checkpoint is equal; a note for
    the pairs trained on machines whose fingerprints differ (or are unknown)."""
    ap = argparse.ArgumentParser(
        prog="python -m heli_estimator.core.checkpoint",
        description="Compare the checkpoints of two directories (tensors bitwise, "
        "metadata but time stamps, durations and the machine fingerprint, which is reported on its own).",
    )
    ap.add_argument("dir_a")
    ap.add_argument("dir_b")
    args = ap.parse_args(argv)
    diffs = compare_checkpoint_dirs(args.dir_a, args.dir_b)
    n = len(list(Path(args.dir_a).glob(f"*{CHECKPOINT_SUFFIX}")))
    for line in diffs:
        print(line)
    other_machines: dict[str, list[str]] = {}
    for path in sorted(Path(args.dir_a).glob(f"*{CHECKPOINT_SUFFIX}")):
        if (Path(args.dir_b) / path.name).is_file():
            differences = machine_differences(path, Path(args.dir_b) / path.name)
            if differences:
                other_machines.setdefault("; ".join(differences), []).append(path.name)
    for reason, files in other_machines.items():
        print(
            f"note: {len(files)} checkpoint(s) ({', '.join(files[:3])}{', ...' if len(files) > 3 else ''}) were "
            f"trained on machines whose fingerprints differ ({reason}): bitwise equality is expected only on the same "
            "fingerprint; elsewhere a retraining agrees within the tolerance of "
            "docs/decisions.md#training-reproducibility"
        )
    print(f"{n} checkpoint(s) in {args.dir_a}: " + ("identical" if not diffs else f"{len(diffs)} difference(s)"))
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
