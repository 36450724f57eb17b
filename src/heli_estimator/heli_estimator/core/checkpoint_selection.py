"""Which checkpoints a learned estimator (``cnn``, ``mlp``, ``dnn``) loads, and why
(docs/decisions.md#randomised-sensor-training, docs/decisions.md#nearest-preset-family).

The rule, without overrides (option ``checkpoint_family: auto``, the default), at the run's Ts:

1. checkpoints made for the run's own sensors in ``model_dir``: a preset's (``exact``, ``realistic``,
   ``noisy``: :func:`heli_common.sensing.sensor_config` names a configuration by its preset only when it
   equals it; ``exact-preset``), or a rig's, trained on its own bags by ``heli-sil train --data`` (they
   record the rig's model file; ``rig``), or ``custom`` ones whose recorded sensor fields are the run's;
2. any other sensor model: the ``randomised`` family in ``model_dir``, trained on data whose sensor model is
   drawn per segment (``randomised``);
3. else the **nearest preset family** (:func:`sensor_distance`: encoder resolution, then noise, then delay) in
   ``model_dir`` or the shipped models (``nearest preset family``; the choice says which and why);
4. with ``allow_ts_mismatch``, the same three at 10 ms (``fall-back``); else a
   :class:`CheckpointSelectionError` naming what exists (no checkpoint at the run's Ts at all: a network is
   Ts-specific).

Overrides, for experiments: ``checkpoint_theta`` / ``checkpoint_psi`` (given files), or ``checkpoint_family``
= a preset or ``randomised`` (that family's checkpoints, or a start-up error naming it; a preset other than the
run's still needs ``allow_sensor_mismatch``, which the load checks). :class:`CheckpointChoice` records the
files, the family and the reason; the estimator node logs it, the bringup prints it in the run summary and
stores it in the bag's metadata (:func:`choice_for_estimator` answers for any estimator name and its options).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from heli_common.sensing import (
    PRESET_CUSTOM,
    QUANSER_PITCH_COUNTS,
    QUANSER_YAW_COUNTS,
    SENSOR_FAMILY_RANDOMISED,
    SENSOR_PRESET_EXACT,
    SENSOR_PRESETS,
    TRAINING_SENSOR_SETS,
    TWO_PI,
    SensorConfig,
)
from heli_common.signals import AXIS_PSI, AXIS_THETA
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.checkpoint_format import (
    CHECKPOINT_SUFFIX,
    MODEL_FILE_KEY,
    CheckpointError,
    checkpoint_file_name,
    read_checkpoint_file,
)
from heli_estimator.core.kinds import KINDS as LEARNED_KINDS
from heli_estimator.core.paths import default_model_dir

__all__ = [
    "FAMILY_AUTO",
    "FAMILY_CHOICES",
    "REASON_EXACT_PRESET",
    "REASON_FALLBACK",
    "REASON_FAMILY_OPTION",
    "REASON_GIVEN",
    "REASON_NEAREST",
    "REASON_RANDOMISED",
    "REASON_RIG",
    "CheckpointChoice",
    "CheckpointSelectionError",
    "available_checkpoints",
    "choice_for_estimator",
    "select_checkpoints",
    "sensor_distance",
]

FAMILY_AUTO = "auto"
FAMILY_CHOICES = (FAMILY_AUTO, *TRAINING_SENSOR_SETS)
TRAIN_COMMAND = "python -m heli_estimator.train"
_AXIS_SYMBOL = {AXIS_THETA: "θ", AXIS_PSI: "ψ"}
_QUANSER_COUNTS = {AXIS_THETA: QUANSER_PITCH_COUNTS, AXIS_PSI: QUANSER_YAW_COUNTS}

REASON_EXACT_PRESET = "exact-preset"
REASON_RIG = "rig"
REASON_RANDOMISED = "randomised"
REASON_NEAREST = "nearest preset family"
REASON_FALLBACK = "fall-back"
REASON_FAMILY_OPTION = "checkpoint_family option"
REASON_GIVEN = "given files"


class CheckpointSelectionError(ValueError):
    """No checkpoint fits the run's sensor preset and Ts, or the given one does not; the message names the
    presets / Ts on both sides and what exists."""


@dataclass(frozen=True)
class CheckpointChoice:
    """The checkpoints of one learned estimator and why they were chosen."""

    kind: str
    theta: Path
    psi: Path
    family: str  # the sensor set the checkpoints were made for (a preset, 'randomised'; '' for given files)
    rule: str  # one of the REASON_* constants
    why: str  # one sentence
    sensors_differ: bool = False  # the rule chose a family made for other sensors (the nearest one) on purpose

    def path(self, axis: str) -> Path:
        return self.theta if axis == AXIS_THETA else self.psi

    def describe(self) -> str:
        """One line for logs and run summaries."""
        family = f" ({self.family} family)" if self.family else ""
        return f"{self.kind}: checkpoints {self.theta.name}, {self.psi.name}{family} — {self.rule}: {self.why}"

    def record(self) -> dict[str, Any]:
        """Plain fields for the bag's metadata."""
        return {
            "kind": self.kind,
            "checkpoint_theta": str(self.theta),
            "checkpoint_psi": str(self.psi),
            "family": self.family,
            "rule": self.rule,
            "why": self.why,
            "sensors_differ": self.sensors_differ,
        }


def _pair(kind: str, directory: Path, family: str, ts_s: float) -> tuple[Path, Path] | None:
    paths = tuple(directory / checkpoint_file_name(kind, axis, family, ts_s) for axis in (AXIS_THETA, AXIS_PSI))
    return (paths[0], paths[1]) if all(p.is_file() for p in paths) else None


def _describe(pairs: list[tuple[str, float]]) -> str:
    return ", ".join(f"{preset} at Ts = {ts:g} s" for preset, ts in pairs) or "none"


def available_checkpoints(kind: str, model_dir: str | os.PathLike | None = None) -> list[tuple[str, float]]:
    """(sensor preset, Ts) of every checkpoint pair (θ and ψ) of ``kind`` in ``model_dir`` under its default
    name, read from the checkpoints themselves (their metadata, without torch: the weights are not read;
    exact first, then by preset, the slower Ts first)."""
    directory = Path(model_dir if model_dir is not None else default_model_dir())
    found: dict[str, set[tuple[str, float]]] = {AXIS_THETA: set(), AXIS_PSI: set()}
    for path in sorted(directory.glob(f"{kind}_*{CHECKPOINT_SUFFIX}")):
        try:
            ck = read_checkpoint_file(path, tensors=False)
        except CheckpointError:
            continue
        preset, ts, axis = str(ck.get("sensor_preset") or SENSOR_PRESET_EXACT), float(ck["ts_s"]), str(ck["axis"])
        if ck.get("kind") == kind and path.name == checkpoint_file_name(kind, axis, preset, ts):
            found[axis].add((preset, ts))
    return sorted(found[AXIS_THETA] & found[AXIS_PSI], key=lambda p: (p[0] != SENSOR_PRESET_EXACT, p[0], -p[1]))


def select_checkpoints(
    kind: str,
    sensors: SensorConfig,
    ts_s: float,
    *,
    model_dir: str | os.PathLike | None = None,
    family: str = FAMILY_AUTO,
    allow_ts_mismatch: bool = False,
    allow_sensor_mismatch: bool = False,
    given: Mapping[str, str | os.PathLike | None] | None = None,
) -> CheckpointChoice:
    """The checkpoints of a learned estimator ``kind`` for a run with ``sensors`` at ``ts_s`` (the rule of the
    module docstring). ``given``: ``{axis: path}`` of the ``checkpoint_*`` options (an axis without one
    follows the rule). ``allow_sensor_mismatch`` is the load's (given files, a pinned family on other
    sensors); the rule's own choices need none."""
    del allow_sensor_mismatch
    if family not in FAMILY_CHOICES:
        raise CheckpointSelectionError(f"checkpoint_family {family!r} is not one of {list(FAMILY_CHOICES)}")
    directory = Path(model_dir) if model_dir else default_model_dir()
    if not directory.is_dir():  # a directory the user named and mistyped must not fall back unseen
        raise CheckpointSelectionError(f"model_dir {str(directory)!r} is not a directory")
    paths: dict[str, Path] = {a: Path(p) for a, p in (given or {}).items() if p}
    ts_s = float(ts_s)
    rule_choice = _by_rule(kind, sensors, ts_s, directory, family, allow_ts_mismatch) if len(paths) < 2 else None
    if not paths:
        assert rule_choice is not None
        return rule_choice
    theta = paths.get(AXIS_THETA) or (rule_choice.theta if rule_choice else None)
    psi = paths.get(AXIS_PSI) or (rule_choice.psi if rule_choice else None)
    assert theta is not None and psi is not None
    axes = " and ".join(f"checkpoint_{a}" for a in (AXIS_THETA, AXIS_PSI) if a in paths)
    return CheckpointChoice(kind, theta, psi, "", REASON_GIVEN, f"{axes} set by the estimator's options")


def _describe_sensors(sensors: SensorConfig) -> str:
    """A sensor model in a few words: encoder resolution, then noise and delay when present."""
    parts = []
    for axis in (AXIS_THETA, AXIS_PSI):
        a = getattr(sensors, axis)
        symbol = _AXIS_SYMBOL[axis]
        text = f"{symbol} {a.counts_per_rev} counts/rev" if a.counts_per_rev else f"{symbol} exact"
        if a.noise_stddev_rad > 0.0:
            text += f" + noise {a.noise_stddev_rad:.2g} rad"
        parts.append(text)
    if sensors.delay_steps:
        parts.append(f"delay {sensors.delay_steps}")
    return ", ".join(parts)


def sensor_distance(run: SensorConfig, family: SensorConfig) -> tuple[float, float, int]:
    """How far a family's sensor model is from the run's, compared in this order
    (docs/decisions.md#nearest-preset-family): the encoder resolution (Σ over the axes of |log₂ counts −
    log₂ counts'|; exact against exact 0, exact against an encoder infinite), the white noise (Σ |σ − σ'| in
    counts of the run's encoder, of the Quanser encoder for an exact axis) and the delay (|d − d'| samples)."""
    resolution = noise = 0.0
    for axis in (AXIS_THETA, AXIS_PSI):
        a, b = getattr(run, axis), getattr(family, axis)
        if a.counts_per_rev and b.counts_per_rev:
            resolution += abs(math.log2(a.counts_per_rev) - math.log2(b.counts_per_rev))
        elif a.counts_per_rev or b.counts_per_rev:
            resolution = math.inf
        count = TWO_PI / (a.counts_per_rev or _QUANSER_COUNTS[axis])
        noise += abs(a.noise_stddev_rad - b.noise_stddev_rad) / count
    return resolution, noise, abs(run.delay_steps - family.delay_steps)


def _meta(path: Path) -> dict[str, Any]:
    try:
        return read_checkpoint_file(path, tensors=False)
    except CheckpointError:
        return {}


def _same_fields(meta: Mapping[str, Any], sensors: SensorConfig) -> bool:
    """A checkpoint's recorded sensor fields are the run's (the preset label aside)."""
    from heli_estimator.core.dataset import sensors_meta

    recorded = meta.get("sensors")
    if not isinstance(recorded, Mapping):
        return False
    strip = {k: v for k, v in sensors_meta(sensors).items() if k != "preset"}
    return {k: v for k, v in recorded.items() if k != "preset"} == strip


def _rig_note(meta: Mapping[str, Any]) -> str:
    model = meta.get(MODEL_FILE_KEY)
    if not isinstance(model, Mapping):
        return ""
    digest = str(model.get("sha256", ""))[:12]
    return f"trained on the rig's own bags (model file {model.get('name')!r}, sha256 {digest})"


def _where(directory: Path) -> str:
    return "the shipped models" if directory == default_model_dir() else str(directory)


def _own(kind: str, sensors: SensorConfig, ts_s: float, directory: Path, rule: str) -> CheckpointChoice | None:
    """The checkpoints made for the run's own sensors at ``ts_s`` in ``directory`` (for ``custom`` sensors: only
    when their recorded fields are the run's), as a rig's or a preset's."""
    preset = sensors.preset
    pair = _pair(kind, directory, preset, ts_s)
    if pair is None:
        return None
    meta = _meta(pair[0])
    if preset == PRESET_CUSTOM and not _same_fields(meta, sensors):
        return None
    rig = _rig_note(meta)
    if rig and rule == REASON_EXACT_PRESET:
        why = f"{rig} for the run's sensors {preset!r} ({_describe_sensors(sensors)}) at Ts = {ts_s:g} s"
        return CheckpointChoice(kind, pair[0], pair[1], preset, REASON_RIG, why)
    why = f"the run's sensors {preset!r} have checkpoints of their own" + (f" ({rig})" if rig else "")
    if rule != REASON_EXACT_PRESET:
        why = f"allow_ts_mismatch: the {ts_s:g} s checkpoints of the run's sensors {preset!r}"
    return CheckpointChoice(kind, pair[0], pair[1], preset, rule, why)


def _nearest(
    kind: str, sensors: SensorConfig, ts_s: float, directories: list[Path], rule: str, allow_ts: bool
) -> CheckpointChoice | None:
    """The preset family at ``ts_s`` nearest the run's sensors (:func:`sensor_distance`) in ``directories``
    (the first directory wins a tie)."""
    best: tuple[tuple[float, float, int, int, int], str, Path, tuple[Path, Path]] | None = None
    for d_index, directory in enumerate(directories):
        for family in SENSOR_PRESETS:
            pair = _pair(kind, directory, family, ts_s)
            if pair is None:
                continue
            key = (*sensor_distance(sensors, SENSOR_PRESETS[family]), list(SENSOR_PRESETS).index(family), d_index)
            if best is None or key < best[0]:
                best = (key, family, directory, pair)
    if best is None:
        return None
    key, family, directory, pair = best
    rig = _rig_note(_meta(pair[0]))
    own = family == sensors.preset
    own_note = "; the run's own preset" if own else ""
    rig_note = f", {rig}" if rig else ""
    why = (
        f"{'allow_ts_mismatch: ' if allow_ts else ''}the run's sensors {sensors.preset!r} "
        f"({_describe_sensors(sensors)}) have no checkpoints of their own at Ts = {ts_s:g} s in "
        f"{_where(directories[0])} and no randomised {kind} family there; the nearest preset family by encoder "
        f"resolution, then noise, then delay is {family!r} ({_describe_sensors(SENSOR_PRESETS[family])}"
        f"{own_note}), in {_where(directory)}{rig_note}"
    )
    return CheckpointChoice(kind, pair[0], pair[1], family, rule, why, sensors_differ=not own)


def _by_rule(
    kind: str,
    sensors: SensorConfig,
    ts_s: float,
    directory: Path,
    family: str,
    allow_ts: bool,
) -> CheckpointChoice:
    preset = sensors.preset
    if family != FAMILY_AUTO:  # pinned: that family or a clear failure naming it
        options = [(ts_s, f"checkpoint_family = {family!r}")]
        if allow_ts:
            options.append((DEFAULT_TS_S, f"checkpoint_family = {family!r}, allow_ts_mismatch"))
        for cand_ts, why in options:
            pair = _pair(kind, directory, family, cand_ts)
            if pair is not None:
                return CheckpointChoice(kind, pair[0], pair[1], family, REASON_FAMILY_OPTION, why)
        wanted = directory / checkpoint_file_name(kind, AXIS_THETA, family, ts_s)
        raise CheckpointSelectionError(
            f"estimator {kind!r}: checkpoint_family = {family!r} has no checkpoints at Ts = {ts_s:g} s in "
            f"{_where(directory)} (checkpoints exist for: {_describe(available_checkpoints(kind, directory))}); "
            f"train them ({TRAIN_COMMAND} "
            f"--sensors {family} --ts {ts_s:g}) or leave checkpoint_family 'auto' (the rule then picks the nearest "
            f"family) [no {wanted}]"
        )
    directories = [directory] + ([default_model_dir()] if directory != default_model_dir() else [])
    periods = [(ts_s, REASON_EXACT_PRESET)] + ([(DEFAULT_TS_S, REASON_FALLBACK)] if allow_ts else [])
    for cand_ts, rule in periods:
        # 1. the run's own sensors (a rig's checkpoints, a preset's, custom ones on the same fields)
        own = _own(kind, sensors, cand_ts, directory, rule)
        if own is not None:
            return own
        # 2. the randomised family, made for any sensor model
        pair = _pair(kind, directory, SENSOR_FAMILY_RANDOMISED, cand_ts)
        if pair is not None:
            why = (
                f"the run's sensors {preset!r} have no checkpoints of their own at Ts = {cand_ts:g} s; the randomised "
                "family is trained on sensor models drawn per data segment"
            )
            if rule == REASON_FALLBACK:
                why = f"allow_ts_mismatch: the {cand_ts:g} s randomised family"
            randomised_rule = REASON_RANDOMISED if rule != REASON_FALLBACK else rule
            return CheckpointChoice(kind, pair[0], pair[1], SENSOR_FAMILY_RANDOMISED, randomised_rule, why)
        # 3. the nearest preset family (this directory first, then the shipped models)
        fallback = rule == REASON_FALLBACK
        near = _nearest(kind, sensors, cand_ts, directories, rule if fallback else REASON_NEAREST, fallback)
        if near is not None:
            return near
    wanted = directory / checkpoint_file_name(kind, AXIS_THETA, preset, ts_s)
    shipped = " or the shipped models" if directory != default_model_dir() else ""
    have = _describe(available_checkpoints(kind, directory))
    raise CheckpointSelectionError(
        f"estimator {kind!r}: no checkpoint at Ts = {ts_s:g} s for the run's sensors {preset!r}, nor a randomised "
        f"family, nor any preset family, in {_where(directory)}{shipped} (checkpoints exist for: {have}); train "
        f"one ({TRAIN_COMMAND} --ts {ts_s:g}, or on the rig's bags: heli-sil train --data BAG...) or pass "
        f"allow_ts_mismatch=True [no {wanted}]"
    )


def choice_for_estimator(
    name: str, ts_s: float, sensors: SensorConfig, options: Mapping[str, Any]
) -> CheckpointChoice | None:
    """The checkpoint choice of estimator ``name`` with its (validated) ``options`` in a run with ``sensors``
    at ``ts_s``; None for an estimator without checkpoints. Raises :class:`CheckpointSelectionError` as the
    estimator's start-up would."""
    if name not in LEARNED_KINDS:
        return None
    return select_checkpoints(
        name,
        sensors,
        ts_s,
        model_dir=options.get("model_dir") or None,
        family=str(options.get("checkpoint_family") or FAMILY_AUTO),
        allow_ts_mismatch=bool(options.get("allow_ts_mismatch", False)),
        allow_sensor_mismatch=bool(options.get("allow_sensor_mismatch", False)),
        given={axis: options.get(f"checkpoint_{axis}") for axis in (AXIS_THETA, AXIS_PSI)},
    )
