"""NARX data sets from a rig's own bags (docs/decisions.md#rig-training): what ``heli-sil train --data`` trains
on.

A rig's bag holds ``/heli/measurement`` (the encoders' angles, the applied PWM and its nominal torques) and no
plant truth. Each bag is read for that topic alone (:func:`read_rig_bag`: plant truth, if the bag has it, is
never read — the reader is not even asked for it) and becomes one :class:`~heli_estimator.core.dataset.NarxDataset`
(:func:`rig_dataset`): the measurement columns as recorded — the eq. (10) regressor takes τ and γ from them,
as the estimator will in the loop — and as targets β = B·γ̇ of the offline reference
(:func:`heli_estimator.core.offline_reference.offline_reference`) with the rig's model file; steps without a
reference (the last ``delay_steps`` of each stretch) are left out.

The split (:func:`split_rig_datasets`): with three bags or more **by bag** — the last bag given is the test set
DTE, the others DTR; with fewer **by contiguous blocks** — the last :data:`TEST_FRACTION` of every bag is
DTE, the rest DTR. The validation split of DTR is ``make train``'s (20 blocks, 3 held out). Every part is a data
set of its own, so no eq. (10) window spans two of them.

Bad input is a :class:`RigDataError`, one line naming the bag and the field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common import topics
from heli_common.model_file import RigModel
from heli_common.record import RunLoadError, RunRecord, read_scenario
from heli_common.sensing import SensorConfig, sensor_config
from heli_common.timing import same_ts
from heli_estimator.core.dataset import MEASUREMENT_FIELDS, NarxDataset, make_dataset, sensors_meta
from heli_estimator.core.narx import contiguous_segments
from heli_estimator.core.offline_reference import (
    OfflineReference,
    OfflineReferenceError,
    columns_ts_s,
    offline_reference,
)
from heli_estimator.core.smoother import SmootherSettings

__all__ = [
    "SPLIT_AUTO",
    "SPLIT_BAG",
    "SPLIT_BLOCKS",
    "SPLITS",
    "TEST_FRACTION",
    "RigBag",
    "RigDataError",
    "bags_sensors",
    "bags_ts_s",
    "read_rig_bag",
    "rig_dataset",
    "split_rig_datasets",
]

SPLIT_AUTO = "auto"
SPLIT_BAG = "bag"
SPLIT_BLOCKS = "blocks"
SPLITS = (SPLIT_AUTO, SPLIT_BAG, SPLIT_BLOCKS)
BAGS_FOR_BAG_SPLIT = 3  # auto: by bag from this many bags on
TEST_FRACTION = 0.2  # blocks: the last fifth of every bag is DTE
SOURCE = "rig_bag"


class RigDataError(ValueError):
    """A bag (or a set of bags) that cannot be trained on: one line naming it and the field."""


@dataclass(frozen=True)
class RigBag:
    """One bag as the rig training reads it: its measurement only, its Ts and — when its recorded scenario says
    — its sensor model."""

    path: Path
    label: str
    record: RunRecord
    ts_s: float
    sensors: SensorConfig | None  # None: the bag does not say

    @property
    def n_samples(self) -> int:
        return len(self.record.measurement)


def _label(path: Path) -> str:
    path = path.resolve()
    return path.parent.name if path.name == "bag" else path.name  # runs/<run>/bag -> <run>


def read_rig_bag(bag_dir: str | os.PathLike) -> RigBag:
    """The measurement of a bag (nothing else is read from it) and, from its ``scenario.yaml`` when present,
    its Ts and sensor model. Raises :class:`RigDataError`."""
    path = Path(bag_dir)
    if not path.is_dir():
        raise RigDataError(f"bag {path}: not a directory")
    try:
        record = RunRecord.from_bag(path, [topics.MEASUREMENT])
    except (RunLoadError, OSError, ValueError, KeyError) as exc:
        raise RigDataError(f"bag {path}: {exc}") from None
    meas = record.measurement
    missing = [f for f in ("step", *MEASUREMENT_FIELDS) if f not in meas]
    if missing:
        raise RigDataError(f"bag {path}: topic {topics.MEASUREMENT} lacks field(s) {missing}")
    if len(meas) < 3:
        raise RigDataError(f"bag {path}: topic {topics.MEASUREMENT} has {len(meas)} message(s)")
    scenario = read_scenario(path)
    ts = scenario.get("ts_s")
    if ts is None:
        ts = columns_ts_s(meas.columns)
    if not isinstance(ts, (int, float)) or not math.isfinite(float(ts)) or not float(ts) > 0.0:
        raise RigDataError(f"bag {path}: no sample period (scenario field 'ts_s' or the measurement stamps)")
    sensors = None
    if isinstance(scenario.get("sensors"), Mapping):
        try:
            sensors = sensor_config(scenario["sensors"])
        except ValueError as exc:
            raise RigDataError(f"bag {path}: scenario.yaml: {exc}") from None
    return RigBag(path, _label(path), record, float(ts), sensors)


def bags_ts_s(bags: Sequence[RigBag]) -> float:
    """The one Ts of the bags; mixed Ts is a :class:`RigDataError` naming two that differ."""
    first = bags[0]
    for bag in bags[1:]:
        if not same_ts(bag.ts_s, first.ts_s):
            raise RigDataError(
                f"mixed Ts: bag {bag.path} has Ts = {bag.ts_s:g} s, bag {first.path} {first.ts_s:g} s "
                "(a network is trained for one Ts: train each Ts on its own)"
            )
    return first.ts_s


def bags_sensors(bags: Sequence[RigBag], given: SensorConfig | None) -> SensorConfig:
    """The sensor model of the bags: what each recorded scenario says (all the same), else ``given`` (the
    ``--sensors`` / ``--counts-per-rev`` options); both, and different, or neither: :class:`RigDataError`."""
    recorded = [(b, b.sensors) for b in bags if b.sensors is not None]
    for bag, sensors in recorded:
        if sensors != recorded[0][1]:
            raise RigDataError(
                f"bags {recorded[0][0].path} and {bag.path} were recorded with different sensors "
                f"({recorded[0][1].preset!r}, {sensors.preset!r})"
            )
    silent = [b for b in bags if b.sensors is None]
    if recorded and given is not None and given != recorded[0][1]:
        raise RigDataError(
            f"bag {recorded[0][0].path} records sensors {recorded[0][1].preset!r} {sensors_meta(recorded[0][1])}, "
            f"the options say {given.preset!r} {sensors_meta(given)}"
        )
    if silent and given is None:
        raise RigDataError(
            f"bag {silent[0].path} does not record its sensor model: give --sensors PRESET or "
            "--counts-per-rev THETA PSI (the encoders' counts per revolution)"
        )
    if given is not None:
        return given
    return recorded[0][1]


def rig_dataset(
    bag: RigBag,
    model: RigModel,
    sensors: SensorConfig,
    *,
    settings: SmootherSettings | None = None,
    extra_meta: Mapping[str, Any] | None = None,
) -> tuple[NarxDataset, OfflineReference]:
    """One bag as a data set: its measurement columns and β = B·γ̇ of the offline reference as targets (module
    docstring), and the reference itself."""
    meas = bag.record.measurement
    try:
        ref = offline_reference(meas.columns, model, sensors, ts_s=bag.ts_s, settings=settings, where=f"bag {bag.path}")
    except OfflineReferenceError as exc:
        raise RigDataError(str(exc)) from None
    steps = np.asarray(meas["step"], dtype=np.int64)
    order = np.argsort(steps, kind="stable")
    unique = order[np.concatenate([[True], np.diff(steps[order]) != 0])]
    rows = unique[np.searchsorted(steps[unique], ref.step)]
    cols: dict[str, np.ndarray] = {"step": ref.step}
    for field in MEASUREMENT_FIELDS:
        cols[field] = np.asarray(meas[field], dtype=np.float64)[rows]
    cols["friction_theta_nm"] = ref.friction_theta_nm
    cols["friction_psi_nm"] = ref.friction_psi_nm
    if not all(np.all(np.isfinite(v)) for v in cols.values()):
        raise RigDataError(f"bag {bag.path}: non-finite measurement or reference values")
    dataset = make_dataset(
        cols,
        name=f"rig:{bag.label}",
        source=SOURCE,
        bag_dir=str(bag.path),
        ts_s=float(bag.ts_s),
        n_samples=int(ref.step.size),
        n_segments=len(contiguous_segments(ref.step)),
        sensors=sensors_meta(sensors),
        targets="offline reference β = B·γ̇ (no plant truth)",
        reference=ref.describe(),
        **dict(extra_meta or {}),
    )
    return dataset, ref


def _part(dataset: NarxDataset, mask: np.ndarray, part: str) -> NarxDataset:
    arrays = {k: v[mask] for k, v in dataset.arrays.items()}
    meta = {k: v for k, v in dataset.meta.items() if k not in ("format", "format_version", "ranges", "dataset_id")}
    meta.update(name=f"{dataset.meta['name']}:{part}", n_samples=int(mask.sum()), split_part=part)
    return make_dataset(arrays, **meta)


def split_rig_datasets(
    datasets: Sequence[NarxDataset], split: str = SPLIT_AUTO
) -> tuple[list[NarxDataset], list[NarxDataset], dict[str, Any]]:
    """(DTR, DTE, what was done) of the bags' data sets (module docstring)."""
    if split not in SPLITS:
        raise RigDataError(f"--split {split!r} is not one of {list(SPLITS)}")
    if split == SPLIT_AUTO:
        split = SPLIT_BAG if len(datasets) >= BAGS_FOR_BAG_SPLIT else SPLIT_BLOCKS
    if split == SPLIT_BAG:
        if len(datasets) < 2:
            raise RigDataError("--split bag needs at least two bags (the last one is the test set)")
        rule = "by bag: the last bag given is DTE, the others DTR"
        return list(datasets[:-1]), [datasets[-1]], {"split": SPLIT_BAG, "rule": rule}
    train, test = [], []
    for dataset in datasets:
        n = dataset.n_samples
        cut = int(math.floor((1.0 - TEST_FRACTION) * n))
        index = np.arange(n)
        train.append(_part(dataset, index < cut, "train"))
        test.append(_part(dataset, index >= cut, "test"))
    rule = f"by contiguous blocks: the last {TEST_FRACTION:.0%} of every bag is DTE, the rest DTR"
    return train, test, {"split": SPLIT_BLOCKS, "rule": rule, "test_fraction": TEST_FRACTION}
