"""Which checkpoints a learned estimator (``cnn``, ``mlp``, ``dnn``) loads, and why
(docs/decisions.md#randomised-sensor-training).

The rule, without overrides (option ``checkpoint_family: auto``, the default):

1. the run's sensors are a preset (``exact``, ``realistic``, ``noisy``: :func:`heli_common.sensing.sensor_config`
   names a configuration by its preset only when it equals it) with checkpoints of its own at the run's Ts:
   those (``exact-preset``; likewise ``custom`` checkpoints a user trained on recorded data of the same
   custom sensors);
2. any other sensor model (a preset without checkpoints, any ``custom`` set): the ``randomised`` family at
   the run's Ts, trained on data whose sensor model is drawn per segment (``randomised``);
3. otherwise the fall-backs the ``allow_*`` options open (the 10 ms checkpoint of the same sensors, the
   exact-sensor one), else a :class:`CheckpointSelectionError` naming what exists.

Overrides, for experiments: ``checkpoint_theta`` / ``checkpoint_psi`` (given files), or ``checkpoint_family``
= a preset or ``randomised`` (that family's checkpoints; a preset other than the run's still needs
``allow_sensor_mismatch``, which the load checks). :class:`CheckpointChoice` records the files, the family
and the reason; the estimator node logs it, the bringup prints it in the run summary and stores it in the
bag's metadata (:func:`choice_for_estimator` answers for any estimator name and its options).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from heli_common.sensing import (
    SENSOR_FAMILY_RANDOMISED,
    SENSOR_PRESET_EXACT,
    TRAINING_SENSOR_SETS,
    SensorConfig,
)
from heli_common.signals import AXIS_PSI, AXIS_THETA
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.checkpoint_format import (
    CHECKPOINT_SUFFIX,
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
    "REASON_RANDOMISED",
    "CheckpointChoice",
    "CheckpointSelectionError",
    "available_checkpoints",
    "choice_for_estimator",
    "select_checkpoints",
]

FAMILY_AUTO = "auto"
FAMILY_CHOICES = (FAMILY_AUTO, *TRAINING_SENSOR_SETS)
TRAIN_COMMAND = "python -m heli_estimator.train"

REASON_EXACT_PRESET = "exact-preset"
REASON_RANDOMISED = "randomised"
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
    follows the rule)."""
    if family not in FAMILY_CHOICES:
        raise CheckpointSelectionError(f"checkpoint_family {family!r} is not one of {list(FAMILY_CHOICES)}")
    directory = Path(model_dir) if model_dir else default_model_dir()
    paths: dict[str, Path] = {a: Path(p) for a, p in (given or {}).items() if p}
    ts_s = float(ts_s)
    rule_choice = (
        _by_rule(kind, sensors, ts_s, directory, family, allow_ts_mismatch, allow_sensor_mismatch)
        if len(paths) < 2
        else None
    )
    if not paths:
        assert rule_choice is not None
        return rule_choice
    theta = paths.get(AXIS_THETA) or (rule_choice.theta if rule_choice else None)
    psi = paths.get(AXIS_PSI) or (rule_choice.psi if rule_choice else None)
    assert theta is not None and psi is not None
    axes = " and ".join(f"checkpoint_{a}" for a in (AXIS_THETA, AXIS_PSI) if a in paths)
    return CheckpointChoice(kind, theta, psi, "", REASON_GIVEN, f"{axes} set by the estimator's options")


def _by_rule(
    kind: str,
    sensors: SensorConfig,
    ts_s: float,
    directory: Path,
    family: str,
    allow_ts: bool,
    allow_sensors: bool,
) -> CheckpointChoice:
    preset = sensors.preset
    if family != FAMILY_AUTO:
        candidates = [(family, ts_s, REASON_FAMILY_OPTION, f"checkpoint_family = {family!r}")]
        if allow_ts:
            candidates.append(
                (family, DEFAULT_TS_S, REASON_FAMILY_OPTION, f"checkpoint_family = {family!r}, allow_ts_mismatch")
            )
    else:
        # A preset's own checkpoints; for 'custom' sensors, checkpoints a user trained on them (the load
        # checks that their sensor fields are the run's).
        candidates = [
            (preset, ts_s, REASON_EXACT_PRESET, f"the run's sensors {preset!r} have checkpoints of their own")
        ]
        candidates.append(
            (
                SENSOR_FAMILY_RANDOMISED,
                ts_s,
                REASON_RANDOMISED,
                f"the run's sensors {preset!r} have no checkpoints of their own at Ts = {ts_s:g} s; the randomised "
                "family is trained on sensor models drawn per data segment",
            )
        )
        if allow_ts:
            candidates.append((preset, DEFAULT_TS_S, REASON_FALLBACK, "allow_ts_mismatch: the 10 ms checkpoints"))
            candidates.append(
                (
                    SENSOR_FAMILY_RANDOMISED,
                    DEFAULT_TS_S,
                    REASON_FALLBACK,
                    "allow_ts_mismatch: the 10 ms randomised family",
                )
            )
        if allow_sensors:
            candidates.append(
                (SENSOR_PRESET_EXACT, ts_s, REASON_FALLBACK, "allow_sensor_mismatch: the exact-sensor checkpoints")
            )
        if allow_ts and allow_sensors:
            candidates.append(
                (SENSOR_PRESET_EXACT, DEFAULT_TS_S, REASON_FALLBACK, "allow_*_mismatch: the exact-sensor 10 ms ones")
            )
    for cand_family, cand_ts, rule, why in candidates:
        pair = _pair(kind, directory, cand_family, cand_ts)
        if pair is not None:
            return CheckpointChoice(kind, pair[0], pair[1], cand_family, rule, why)
    wanted_family = family if family != FAMILY_AUTO else preset
    wanted = directory / checkpoint_file_name(
        kind, AXIS_THETA, wanted_family if wanted_family in TRAINING_SENSOR_SETS else SENSOR_FAMILY_RANDOMISED, ts_s
    )
    have = available_checkpoints(kind, directory)
    have_presets = sorted({p for p, _ in have})
    if wanted_family not in have_presets:
        message = (
            f"estimator {kind!r}: no checkpoints for the run's sensors {wanted_family!r} (nor a randomised family "
            f"at Ts = {ts_s:g} s); only the sensor presets {have_presets} have checkpoints ({_describe(have)}). "
            f"Train one on data measured with these sensors ({TRAIN_COMMAND} --data-source BAG... "
            f"--test-source BAG...), or pass checkpoint_theta / checkpoint_psi with allow_sensor_mismatch=True"
        )
    else:
        message = (
            f"estimator {kind!r}: no checkpoint for sensors {wanted_family!r} at Ts = {ts_s:g} s "
            f"(checkpoints exist for: {_describe(have)}); train one ({TRAIN_COMMAND} --sensors "
            f"{wanted_family} --ts {ts_s:g}) or pass allow_ts_mismatch=True"
        )
    raise CheckpointSelectionError(f"{message} [no {wanted}]")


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
