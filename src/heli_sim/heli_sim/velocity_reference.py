"""What a record's velocity and friction estimates are measured against (docs/decisions.md#bags-without-truth):
the plant truth when the record has ``/heli/plant_truth``, else the offline reference of its measurement — never
nothing without saying so.

    ref = velocity_reference(record)              # nominal model and sensors from record.scenario
    ref.table                                     # truth-shaped columns on the record's steps, or None
    ref.label                                     # "truth" / "offline reference (RTS)" — what every table says

A record without truth (every rig's bag) gets the offline reference
(:func:`heli_estimator.core.offline_reference.offline_reference`: an RTS smoother over the whole record from the
measured angles and the applied PWM, docs/decisions.md#offline-reference) computed with the run's nominal model
(the scenario's ``nominal_model``, Table 4 by default: what the run's controller and estimators knew of the
plant, never the plant's own) and its ``sensors`` (R and the delay; ``exact`` by default). Its table has the
columns of plant truth the metrics read — ``theta_dot_rad_s``, ``psi_dot_rad_s``, ``friction_theta_nm`` (β =
B̄·θ̇ of the nominal model), ``friction_psi_nm``, ``theta_rad``, ``psi_rad`` — on the record's steps, NaN on the
steps the reference does not cover (the last ``delay_steps`` of each stretch), which the metrics drop. When the
reference cannot be computed (a column missing, too few steps, a malformed scenario section) the kind is
:data:`NONE` and :attr:`VelocityReference.note` says why, one line.

Here rather than in the analysis because the nominal model and the sensors are read from a scenario mapping
(:mod:`heli_sim.scenario_models`, :func:`heli_common.sensing.sensor_config`); the analysis and the sweeps
receive the table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from heli_common.model_file import RigModel
from heli_common.record import SCENARIO_FILE, RunRecord, Table
from heli_common.sensing import SensorConfig, sensor_config
from heli_sim.scenario_models import NOMINAL_SECTION, ModelSectionError, nominal_model

if TYPE_CHECKING:  # the smoother's modules load numba: only when a reference is computed
    from heli_estimator.core.smoother import SmootherSettings

__all__ = ["NONE", "OFFLINE_REFERENCE", "TRUTH", "VelocityReference", "reference_label", "velocity_reference"]

TRUTH = "truth"
OFFLINE_REFERENCE = "offline reference"
NONE = "none"
REFERENCE_COLUMNS = ("theta_rad", "psi_rad", "theta_dot_rad_s", "psi_dot_rad_s", "friction_theta_nm", "friction_psi_nm")


def reference_label(settings: SmootherSettings | None = None) -> str:
    """``offline reference (RTS)`` (or ``(SAVGOL)``): the label every table and figure gives the reference."""
    if settings is None:
        from heli_estimator.core.smoother import SmootherSettings

        settings = SmootherSettings()
    method = settings.method
    return f"{OFFLINE_REFERENCE} ({method.upper()})"


@dataclass(frozen=True)
class VelocityReference:
    """What the estimates of one record are compared with: ``kind`` :data:`TRUTH`, :data:`OFFLINE_REFERENCE` or
    :data:`NONE`; ``table`` the truth-shaped columns (None for :data:`NONE`); ``note`` how it was made or why
    there is none."""

    kind: str
    table: Table | None
    note: str = ""
    label: str = TRUTH

    @property
    def is_truth(self) -> bool:
        return self.kind == TRUTH

    @property
    def versus(self) -> str:
        """``vs truth`` / ``vs offline reference (RTS)`` / ``no reference (why)``: a heading's words."""
        return f"vs {self.label}" if self.table is not None else f"no reference ({self.note})"


def _nominal_and_sensors(scenario: Mapping[str, Any]) -> tuple[RigModel, SensorConfig]:
    nominal = nominal_model(scenario.get(NOMINAL_SECTION))
    sensors = scenario.get("sensors")
    if sensors is not None and not isinstance(sensors, Mapping):
        raise ValueError(f"field 'sensors' must be a mapping, got {type(sensors).__name__}")
    return nominal, sensor_config(sensors)


def velocity_reference(
    record: RunRecord,
    *,
    nominal: RigModel | None = None,
    sensors: SensorConfig | None = None,
    settings: SmootherSettings | None = None,
) -> VelocityReference:
    """The record's truth, else its offline reference (module docstring); ``nominal`` and ``sensors`` default to
    those of ``record.scenario``."""
    if record.truth is not None:
        return VelocityReference(TRUTH, record.truth, "plant truth (/heli/plant_truth)", TRUTH)
    from heli_estimator.core.offline_reference import OfflineReferenceError, offline_reference
    from heli_estimator.core.smoother import SmootherSettings

    settings = settings if settings is not None else SmootherSettings()
    label = reference_label(settings)
    where = str(record.path / SCENARIO_FILE) if record.path is not None else "the run's scenario"
    try:
        scenario_nominal, scenario_sensors = _nominal_and_sensors(record.scenario)
    except (ModelSectionError, ValueError) as exc:
        return VelocityReference(NONE, None, f"{where}: {exc}", label)
    nominal = nominal if nominal is not None else scenario_nominal
    sensors = sensors if sensors is not None else scenario_sensors
    ts = record.ts_s
    try:
        ref = offline_reference(
            record,
            nominal,
            sensors,
            ts_s=ts if math.isfinite(ts) and ts > 0.0 else None,
            settings=settings,
            where=str(record.path or record.name),
        )
    except OfflineReferenceError as exc:
        return VelocityReference(NONE, None, str(exc), label)
    steps = record.steps
    rows = np.searchsorted(ref.step, steps)
    rows = np.minimum(rows, max(ref.step.size - 1, 0))
    present = ref.step[rows] == steps if ref.step.size else np.zeros(steps.shape, dtype=bool)
    values = {
        "theta_rad": ref.theta_rad,
        "psi_rad": ref.psi_rad,
        "theta_dot_rad_s": ref.theta_dot_rad_s,
        "psi_dot_rad_s": ref.psi_dot_rad_s,
        "friction_theta_nm": ref.friction_theta_nm,
        "friction_psi_nm": ref.friction_psi_nm,
    }
    columns: dict[str, np.ndarray] = {"step": steps.copy()}
    for name in REFERENCE_COLUMNS:
        column = np.full(steps.shape, np.nan)
        column[present] = np.asarray(values[name], dtype=float)[rows[present]]
        columns[name] = column
    note = (
        f"smoothed over the measurement with the nominal model {nominal.name}, sensors {sensors.preset}, "
        f"{ref.n_segments} stretch(es), {int(present.sum())} of {steps.size} steps"
    )
    return VelocityReference(OFFLINE_REFERENCE, Table(columns), note, label)
