"""Learned estimators 'cnn', 'mlp', 'dnn': β̂ = NET[φ(k)] (eq. 9) per axis, θ̇̂ = β̂θ / B̄θ, ψ̇̂ = β̂ψ / B̄ψ (eq. 7).

Each axis has its own checkpoint (trained by :mod:`heli_estimator.train`), its own eq. (10) ring buffer
(:class:`~heli_estimator.core.narx.NarxHistory`, with the checkpoint's orders) and a per-step inference
backend ('numpy' default, fastest; 'torch' eager; 'torchscript'). Only measurements are used; ``truth`` is
ignored.

Checkpoint choice: one checkpoint pair per (sensor preset, Ts) — a network learns the regressor → friction
map of angles measured by particular sensors at a particular rate — plus the ``randomised`` family, trained on
sensor models drawn per data segment. The entries ``uses_sensors``, so the run's sensor model arrives as
``sensors`` (:class:`~heli_common.sensing.SensorConfig`); which checkpoints load, and why, is the rule of
:mod:`heli_estimator.core.checkpoint_selection` (a preset with checkpoints of its own: those; any other sensor
model: the randomised family), recorded as :attr:`LearnedEstimator.checkpoint_choice`. Committed: exact and
realistic sensors and the randomised family at 10 ms and 1 ms.

Factory options (``make_estimator('cnn', ts_s=..., params=..., options={...}, sensors=...)``):

* ``checkpoint_theta``, ``checkpoint_psi``: checkpoint paths (default: the checkpoint of the run's sensor
  preset and Ts in ``model_dir``: ``<kind>_<axis>.pt`` for exact sensors at 10 ms,
  ``<kind>_<axis>_realistic.pt``, ``<kind>_<axis>_ts1ms.pt``, ``<kind>_<axis>_realistic_ts1ms.pt``); a
  given path is checked against the run's Ts and sensors like a default one;
* ``model_dir``: directory of the default checkpoints (default :func:`default_model_dir`: the installed
  ``share/heli_estimator/models`` via the ament index, else ``src/heli_estimator/models``);
* ``backend``: 'numpy' | 'torch' | 'torchscript' (default 'numpy');
* ``warmup``: 'zero' (default) | 'network' — what is published while an axis' history is not yet full
  (the first r = max(r₁, r₂) samples after a start/reset, with the checkpoint's orders: θ 4 samples, ψ 18
  samples). 'zero': β̂ = 0 and velocity 0 for that axis (the documented initial state is at rest, Section
  IV-B); 'network': the network's output on the history padded with the first sample. In both cases
  ``Estimate.warmed_up`` is False until BOTH axes are full;
* ``allow_ts_mismatch``: False (default) — a checkpoint trained at another Ts is refused (the NARX
  regressor of eq. 10 is sampled-data specific; train one with ``--ts``); True accepts one and, when the
  run's Ts has no default checkpoint, falls back to the 10 ms one;
* ``allow_sensor_mismatch``: False (default) — a checkpoint trained on angles measured with another sensor
  preset than the run's (for ``custom`` sensors: other sensor fields) is refused (a randomised checkpoint is
  made for any sensors); True accepts one and, when neither the run's preset nor the randomised family has a
  checkpoint, falls back to the exact-sensor one;
* ``checkpoint_family``: 'auto' (default: the rule) | a preset | 'randomised' — that family's checkpoints
  (for experiments, e.g. the preset-trained CNN on other sensors with ``allow_sensor_mismatch``).

Sensors without checkpoints of their own and no randomised family at the run's Ts get the nearest preset
family (named in the choice, with why); no checkpoint at the run's Ts at all, or a pinned
``checkpoint_family`` that is missing, is a start-up error (:class:`CheckpointSelectionError`, a ValueError)
that names what exists in ``model_dir``; so is a mismatch of given files, naming both presets or both Ts.

A checkpoint trained on a rig's own bags (``heli-sil train --data``) records the rig's model file; eq. (7)
then divides by that file's B, which its targets β = B·γ̇ were computed with (docs/decisions.md#rig-training).

Step gaps: if ``measurement.step`` is not the previous step + 1 (a dropped sample, a replay restarting),
the histories restart from that sample (warm-up again, ``warmed_up`` False) instead of mixing unrelated
samples into one regressor; :attr:`LearnedEstimator.history_restarts` counts such restarts.

Non-finite values are never published silently: a non-finite measurement raises
:class:`~heli_common.signals.NonFiniteSignal` (from ``Measurement.check_finite``), and so does a
non-finite network output; the node must not publish on that exception.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.sensing import PRESET_CUSTOM, SENSOR_FAMILY_RANDOMISED, SENSOR_PRESET_EXACT, SensorConfig
from heli_common.signals import Estimate, Measurement, NonFiniteSignal, PlantTruth
from heli_common.timing import DEFAULT_TS_S, same_ts
from heli_estimator.core.checkpoint_format import checkpoint_file_name
from heli_estimator.core.checkpoint_selection import (
    FAMILY_AUTO,
    TRAIN_COMMAND,
    CheckpointChoice,
    CheckpointSelectionError,
    available_checkpoints,
    select_checkpoints,
)
from heli_estimator.core.defaults import WARMUP_NETWORK as WARMUP_NETWORK
from heli_estimator.core.defaults import WARMUP_POLICIES as WARMUP_POLICIES
from heli_estimator.core.defaults import WARMUP_ZERO as WARMUP_ZERO
from heli_estimator.core.kinds import KINDS
from heli_estimator.core.narx import AXIS_PSI, AXIS_THETA, NarxHistory, NarxOrder
from heli_estimator.core.paths import default_model_dir

LEARNED_KINDS = KINDS  # each network kind is an estimator of the same name
DEFAULT_BACKEND = "numpy"
OPTION_NAMES = (
    "checkpoint_theta",
    "checkpoint_psi",
    "model_dir",
    "backend",
    "warmup",
    "allow_ts_mismatch",
    "allow_sensor_mismatch",
    "checkpoint_family",
)

__all__ = [
    "LEARNED_KINDS",
    "LearnedEstimator",
    "AxisModel",
    "CheckpointSelectionError",
    "default_model_dir",
    "default_checkpoint_path",
    "available_checkpoints",
    "make_learned",
    "make_cnn",
    "make_mlp",
    "make_dnn",
]


def default_checkpoint_path(
    kind: str,
    axis: str,
    model_dir: str | os.PathLike | None = None,
    *,
    sensor_preset: str = SENSOR_PRESET_EXACT,
    ts_s: float = DEFAULT_TS_S,
) -> Path:
    """``<model_dir>/<kind>_<axis>[_<preset>][_ts<ms>ms].pt`` (the name is
    :func:`heli_estimator.core.checkpoint_format.checkpoint_file_name`; default directory:
    :func:`default_model_dir`)."""
    directory = Path(model_dir if model_dir is not None else default_model_dir())
    return directory / checkpoint_file_name(kind, axis, sensor_preset, ts_s)


@dataclass
class AxisModel:
    """One axis: its eq. (10) history and a per-step predictor raw row → β̂ [N·m]."""

    axis: str
    order: NarxOrder
    predict: Callable[[np.ndarray], float]
    checkpoint_path: Path
    test_mse_nm2: float | None = None
    sensor_preset: str = SENSOR_PRESET_EXACT  # of the checkpoint's training data
    ts_s: float = DEFAULT_TS_S  # of the checkpoint
    # B of the targets of a checkpoint trained on a rig's own bags (its model file's); None: the nominal B̄
    target_friction_nms_rad: float | None = None

    def __post_init__(self) -> None:
        self.history = NarxHistory(self.order)
        # One forward pass now, discarded: the compiled kernel's load (1-3 s under load) happens when the
        # estimator is built, before its node reports ready, not inside the run's first estimate (where it
        # also delayed any stop by as much).
        self.predict(np.zeros(self.order.n_inputs))


class LearnedEstimator:
    """Estimator contract of :mod:`heli_estimator.core.base` for a pair of NARX networks (θ, ψ)."""

    needs_truth = False

    def __init__(
        self, name: str, theta: AxisModel, psi: AxisModel, params: HeliParams, *, warmup: str = WARMUP_ZERO
    ) -> None:
        if warmup not in WARMUP_POLICIES:
            raise ValueError(f"warmup must be one of {WARMUP_POLICIES}, got {warmup!r}")
        if params.b_theta_nms_rad <= 0.0 or params.b_psi_nms_rad <= 0.0:
            raise ValueError("eq. (7) needs nominal B̄θ, B̄ψ > 0 to turn β̂ into a velocity")
        self.name = name
        self.theta, self.psi = theta, psi
        # B̄ of eq. (7): the nominal model's, or for a checkpoint trained on a rig's own bags the B of its model
        # file, which its targets β = B·γ̇ were computed with (docs/decisions.md#rig-training)
        self._b_theta = theta.target_friction_nms_rad or params.b_theta_nms_rad
        self._b_psi = psi.target_friction_nms_rad or params.b_psi_nms_rad
        self.warmup = warmup
        self.history_restarts = 0
        # Which checkpoints and why (make_learned sets it; heli_estimator.core.checkpoint_selection).
        self.checkpoint_choice: CheckpointChoice | None = None
        self.reset()

    def reset(self) -> None:
        self.theta.history.reset()
        self.psi.history.reset()
        self._last_step: int | None = None

    @property
    def warmup_steps(self) -> int:
        return max(self.theta.order.warmup_steps, self.psi.order.warmup_steps)

    @property
    def b_bar(self) -> tuple[float, float]:
        """(B̄θ, B̄ψ) that eq. (7) divides β̂ by."""
        return self._b_theta, self._b_psi

    def _beta(self, model: AxisModel, step: int) -> float:
        hist = model.history
        if hist.count <= hist.warmup_steps and self.warmup == WARMUP_ZERO:
            return 0.0
        beta = model.predict(hist.regressor())
        if not math.isfinite(beta):
            raise NonFiniteSignal(
                f"{self.name} estimator: non-finite β̂_{model.axis} ({beta!r}) at step {step} "
                f"(checkpoint {model.checkpoint_path})"
            )
        return beta

    def update(self, measurement: Measurement, truth: PlantTruth | None = None) -> Estimate:
        """Estimate(k) from Measurement(0..k) (truth is ignored)."""
        del truth
        measurement.check_finite()
        k = int(measurement.step)
        theta, psi = self.theta, self.psi
        if self._last_step is not None and k != self._last_step + 1:
            theta.history.reset()
            psi.history.reset()
            self.history_restarts += 1
        self._last_step = k
        theta.history.push(float(measurement.tau_theta_nominal_nm), float(measurement.theta_rad))
        psi.history.push(float(measurement.tau_psi_nominal_nm), float(measurement.psi_rad))
        beta_theta = self._beta(theta, k)
        beta_psi = self._beta(psi, k)
        estimate = Estimate(
            k,
            measurement.t_s,
            beta_theta,
            beta_psi,
            beta_theta / self._b_theta,
            beta_psi / self._b_psi,
            self.name,
            theta.history.warmed_up and psi.history.warmed_up,
        )
        estimate.check_finite()
        return estimate


def _sensor_fields(sensors: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in sensors.items() if k != "preset"}


def _load_axis(
    kind: str,
    axis: str,
    path: Path,
    backend: str,
    ts_s: float,
    sensors: SensorConfig,
    allow_ts_mismatch: bool,
    allow_sensor_mismatch: bool,
) -> AxisModel:
    from heli_estimator.core.checkpoint_format import CheckpointInfo, load_checkpoint_weights
    from heli_estimator.core.dataset import sensors_meta
    from heli_estimator.core.forward_numpy import BACKEND_NUMPY, NumpyForward

    ckpt: CheckpointInfo
    predict: Callable[[np.ndarray], float]
    if backend == BACKEND_NUMPY:  # the default: the weights as numpy arrays, no torch in the process
        ckpt = load_checkpoint_weights(path, expect_axis=axis, expect_kind=kind)
        predict = NumpyForward(ckpt.weights).predict_one
    else:
        from heli_estimator.core.checkpoint import load_checkpoint
        from heli_estimator.core.forward_numpy import make_predictor

        ckpt = loaded = load_checkpoint(path, expect_axis=axis, expect_kind=kind)
        predict = make_predictor(loaded.net, backend)
    if not same_ts(ckpt.ts_s, ts_s) and not allow_ts_mismatch:
        raise CheckpointSelectionError(
            f"checkpoint {path} was trained at Ts = {ckpt.ts_s:g} s but the estimator runs at Ts = {ts_s:g} s; "
            f"use the checkpoint of this Ts, train one ({TRAIN_COMMAND} --ts {ts_s:g}) or pass "
            f"allow_ts_mismatch=True"
        )
    # The randomised family is made for any sensor model (docs/decisions.md#randomised-sensor-training).
    same_sensors = ckpt.sensor_preset == SENSOR_FAMILY_RANDOMISED or (
        ckpt.sensor_preset == sensors.preset
        and (sensors.preset != PRESET_CUSTOM or _sensor_fields(ckpt.sensors) == _sensor_fields(sensors_meta(sensors)))
    )
    if not same_sensors and not allow_sensor_mismatch:
        trained = (
            f"other {PRESET_CUSTOM!r} sensors"
            if ckpt.sensor_preset == sensors.preset
            else f"sensors {ckpt.sensor_preset!r}"
        )
        raise CheckpointSelectionError(
            f"checkpoint {path} was trained on angles measured with {trained} but the run's sensors are "
            f"{sensors.preset!r}; use the checkpoint of the run's sensors or pass allow_sensor_mismatch=True"
        )
    return AxisModel(
        axis, ckpt.order, predict, path, ckpt.test_mse_nm2, ckpt.sensor_preset, ckpt.ts_s, ckpt.target_friction_nms_rad
    )


def make_learned(
    kind: str, ts_s: float, params: HeliParams, sensors: SensorConfig | None = None, **options: Any
) -> LearnedEstimator:
    """Factory shared by 'cnn', 'mlp', 'dnn' (options: module docstring); ``sensors`` (default exact): the
    run's sensor model, which picks the default checkpoints and is checked against every checkpoint."""
    unknown = sorted(set(options) - set(OPTION_NAMES))
    if unknown:
        raise ValueError(f"estimator {kind!r}: unknown option(s) {unknown}; known: {list(OPTION_NAMES)}")
    sensors = sensors if sensors is not None else SensorConfig()
    model_dir = options.get("model_dir") or None  # '' (a ROS parameter's empty default) = the default directory
    backend = str(options.get("backend", DEFAULT_BACKEND))
    allow_ts = bool(options.get("allow_ts_mismatch", False))
    allow_sensors = bool(options.get("allow_sensor_mismatch", False))
    choice = select_checkpoints(
        kind,
        sensors,
        float(ts_s),
        model_dir=model_dir,
        family=str(options.get("checkpoint_family") or FAMILY_AUTO),
        allow_ts_mismatch=allow_ts,
        allow_sensor_mismatch=allow_sensors,
        given={axis: options.get(f"checkpoint_{axis}") for axis in (AXIS_THETA, AXIS_PSI)},
    )
    # The nearest preset family is chosen for other sensors on purpose (the selection says why).
    accept_sensors = allow_sensors or choice.sensors_differ
    models = {
        axis: _load_axis(kind, axis, choice.path(axis), backend, float(ts_s), sensors, allow_ts, accept_sensors)
        for axis in (AXIS_THETA, AXIS_PSI)
    }
    estimator = LearnedEstimator(
        kind, models[AXIS_THETA], models[AXIS_PSI], params, warmup=str(options.get("warmup", WARMUP_ZERO))
    )
    estimator.checkpoint_choice = choice
    return estimator


def make_cnn(ts_s: float, params: HeliParams, sensors: SensorConfig | None = None, **options: Any) -> LearnedEstimator:
    """The 'cnn' estimator (options: module docstring)."""
    return make_learned("cnn", ts_s, params, sensors, **options)


def make_mlp(ts_s: float, params: HeliParams, sensors: SensorConfig | None = None, **options: Any) -> LearnedEstimator:
    """The 'mlp' estimator (options: module docstring)."""
    return make_learned("mlp", ts_s, params, sensors, **options)


def make_dnn(ts_s: float, params: HeliParams, sensors: SensorConfig | None = None, **options: Any) -> LearnedEstimator:
    """The 'dnn' estimator (options: module docstring)."""
    return make_learned("dnn", ts_s, params, sensors, **options)
