"""The offline reference of a record without plant truth: θ̇, ψ̇ (and θ, ψ) estimated non-causally over the
whole record from what a rig records, and the friction torques β = B·γ̇ the learned estimators are trained on
(docs/decisions.md#offline-reference).

    ref = offline_reference(record, model, sensors)        # a RunRecord (a bag's, an in-process run's)
    ref = offline_reference(columns, model, sensors)       # or its measurement columns as a mapping
    ref.theta_dot_rad_s, ref.friction_theta_nm, ref.step   # one value per step that has a reference

What it reads: the measurement columns ``step``, ``theta_rad``, ``psi_rad``, ``u_theta_pwm``, ``u_psi_pwm`` (and
a time column, ``t_s`` or ``header.stamp_s``, for Ts unless ``ts_s`` is given) — never plant truth. The model
(a :class:`~heli_common.model_file.RigModel`, e.g. what ``heli-sil identify`` wrote, or :class:`HeliParams`)
gives the smoother's dynamics, the rotor lag and the B of β; the sensor model gives R and the delay. The
record is cut at step gaps and smoothed per contiguous segment (:func:`heli_estimator.core.smoother.smooth_record`).
A sensor delay of d samples is undone first: the angle measured at k is the angle of k − d, so the reference
of step k uses the measurement of k + d, and the last d steps of each segment get none.

Pure: numpy and the compiled kernels; the report of a bag, a replay or the rig training call it alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from heli_common.model_file import RigModel
from heli_common.params import HeliParams
from heli_common.record import RunRecord
from heli_common.sensing import SensorConfig
from heli_estimator.core.narx import contiguous_segments
from heli_estimator.core.smoother import SmootherSettings, smooth_record

__all__ = ["REFERENCE_FIELDS", "OfflineReference", "OfflineReferenceError", "offline_reference"]

REFERENCE_FIELDS = ("step", "theta_rad", "psi_rad", "u_theta_pwm", "u_psi_pwm")
TIME_FIELDS = ("t_s", "header.stamp_s")
# The columns of OfflineReference.columns(), in the names a data set uses for its targets.
FRICTION_FIELDS = {"theta": "friction_theta_nm", "psi": "friction_psi_nm"}


class OfflineReferenceError(ValueError):
    """A record the reference cannot be computed for (a missing column, too short, no Ts); one line."""


@dataclass(frozen=True)
class OfflineReference:
    """The reference of one record, one row per step that has one (``step`` ascending)."""

    step: np.ndarray
    theta_rad: np.ndarray
    psi_rad: np.ndarray
    theta_dot_rad_s: np.ndarray
    psi_dot_rad_s: np.ndarray
    theta_dot_std_rad_s: np.ndarray  # the smoother's own standard deviation (NaN for savgol)
    psi_dot_std_rad_s: np.ndarray
    b_theta_nms_rad: float
    b_psi_nms_rad: float
    ts_s: float
    delay_steps: int
    n_segments: int
    settings: SmootherSettings
    model_name: str

    @property
    def friction_theta_nm(self) -> np.ndarray:
        """β_θ = B_θ·θ̇ of the model."""
        return self.b_theta_nms_rad * self.theta_dot_rad_s

    @property
    def friction_psi_nm(self) -> np.ndarray:
        """β_ψ = B_ψ·ψ̇ of the model."""
        return self.b_psi_nms_rad * self.psi_dot_rad_s

    def columns(self) -> dict[str, np.ndarray]:
        """``step``, the smoothed angles and velocities and the friction targets (``friction_*_nm``)."""
        return {
            "step": self.step,
            "theta_ref_rad": self.theta_rad,
            "psi_ref_rad": self.psi_rad,
            "theta_dot_ref_rad_s": self.theta_dot_rad_s,
            "psi_dot_ref_rad_s": self.psi_dot_rad_s,
            FRICTION_FIELDS["theta"]: self.friction_theta_nm,
            FRICTION_FIELDS["psi"]: self.friction_psi_nm,
        }

    def describe(self) -> dict[str, Any]:
        """What a data set / checkpoint records about how its targets were made."""
        return {
            "kind": "offline reference (non-causal, no plant truth)",
            "smoother": self.settings.as_dict(),
            "b_theta_nms_rad": self.b_theta_nms_rad,
            "b_psi_nms_rad": self.b_psi_nms_rad,
            "model": self.model_name,
            "delay_steps": self.delay_steps,
            "ts_s": self.ts_s,
            "n_segments": self.n_segments,
        }


def _columns(source: RunRecord | Mapping[str, Any]) -> Mapping[str, Any]:
    if isinstance(source, RunRecord):
        return source.measurement.columns
    return source


def columns_ts_s(columns: Mapping[str, Any]) -> float | None:
    """Ts of a measurement table from its time column (median of Δt / Δstep); None without one."""
    steps = np.asarray(columns["step"], dtype=np.int64)
    for name in TIME_FIELDS:
        if name in columns and steps.size > 1:
            t = np.asarray(columns[name], dtype=np.float64)
            dstep = np.diff(steps)
            ok = dstep > 0
            if np.any(ok):
                return float(np.median(np.diff(t)[ok] / dstep[ok]))
    return None


def offline_reference(
    source: RunRecord | Mapping[str, Any],
    model: RigModel | HeliParams,
    sensors: SensorConfig,
    *,
    ts_s: float | None = None,
    settings: SmootherSettings | None = None,
    where: str = "record",
) -> OfflineReference:
    """The offline reference of ``source`` (module docstring) with ``model`` and ``sensors``; ``ts_s`` None:
    from the record's time column. Raises :class:`OfflineReferenceError` naming ``where``."""
    rig = model if isinstance(model, RigModel) else RigModel(params=model, name="params")
    settings = settings if settings is not None else SmootherSettings()
    cols = _columns(source)
    missing = [f for f in REFERENCE_FIELDS if f not in cols]
    if missing:
        raise OfflineReferenceError(f"{where}: the measurement lacks column(s) {missing}")
    steps = np.asarray(cols["step"], dtype=np.int64).ravel()
    order = np.argsort(steps, kind="stable")
    keep = order[np.concatenate([[True], np.diff(steps[order]) != 0])] if steps.size else order
    data = {f: np.asarray(cols[f])[keep] for f in REFERENCE_FIELDS}
    if ts_s is None:
        ts_s = columns_ts_s({**data, **{t: np.asarray(cols[t])[keep] for t in TIME_FIELDS if t in cols}})
    if ts_s is None or not ts_s > 0.0:
        raise OfflineReferenceError(f"{where}: no time column to read Ts from (give ts_s)")
    d = int(sensors.delay_steps)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("step", "th", "ps", "thd", "psd", "ths", "pss")}
    segments = 0
    for seg in contiguous_segments(data["step"]):
        n = seg.stop - seg.start - d
        if n < 3:
            continue
        s = slice(seg.start, seg.start + n)
        z = slice(seg.start + d, seg.stop)
        try:
            run = smooth_record(
                data["theta_rad"][z],
                data["psi_rad"][z],
                data["u_theta_pwm"][s],
                data["u_psi_pwm"][s],
                params=rig.params,
                actuators=rig.actuators,
                sensors=sensors,
                ts_s=float(ts_s),
                settings=settings,
            )
        except ValueError as exc:
            raise OfflineReferenceError(f"{where}: {exc}") from exc
        segments += 1
        parts["step"].append(data["step"][s])
        for key, values in (
            ("th", run.theta_rad),
            ("ps", run.psi_rad),
            ("thd", run.theta_dot_rad_s),
            ("psd", run.psi_dot_rad_s),
            ("ths", run.theta_dot_std_rad_s),
            ("pss", run.psi_dot_std_rad_s),
        ):
            parts[key].append(values)
    if not segments:
        raise OfflineReferenceError(f"{where}: no contiguous stretch of at least {3 + d} samples")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return OfflineReference(
        step=cat["step"].astype(np.int64),
        theta_rad=cat["th"],
        psi_rad=cat["ps"],
        theta_dot_rad_s=cat["thd"],
        psi_dot_rad_s=cat["psd"],
        theta_dot_std_rad_s=cat["ths"],
        psi_dot_std_rad_s=cat["pss"],
        b_theta_nms_rad=float(rig.params.b_theta_nms_rad),
        b_psi_nms_rad=float(rig.params.b_psi_nms_rad),
        ts_s=float(ts_s),
        delay_steps=d,
        n_segments=segments,
        settings=settings,
        model_name=rig.name,
    )
