"""The offline reference's own error, measured where truth exists: simulated bags of a rig's model
(docs/decisions.md#offline-reference).

A rig's bags have no truth, so how good the targets β = B·γ̇ of ``heli-sil train --data`` are is measured on
runs of the identification experiment (:class:`heli_sim.identification.IdentificationExcitation`) simulated
with the rig's model file — its parameters, its actuators (rotor lag, slew limit) and its input limits — and
each of these sensor models: the bags' own, ``exact`` and ``realistic`` (those the bags' are not); when the
model has no rotor lag, also the bags' sensors with a 20 ms lag the model lacks (what an unmodelled lag costs).
On each run the reference is computed exactly as on a bag
(:func:`heli_estimator.core.offline_reference.offline_reference`, from the measurement alone) and compared
with the plant's truth: the RMSE of γ̇ and of β = B·γ̇ per axis, beside the backward difference's and the
Savitzky–Golay derivative's on the same run, and the smoother's own median posterior standard deviation (what
it claims). :func:`measure_reference_error` returns the table that
``train --data`` writes beside the data sets and into every checkpoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from heli_common.model_file import RigModel
from heli_common.record import RunRecord
from heli_common.sensing import ACTUATOR_PRESETS, SENSOR_PRESETS, ActuatorConfig, SensorConfig
from heli_common.signals import AXES, Command, Measurement
from heli_estimator.core.dataset import sensors_meta
from heli_estimator.core.offline_reference import offline_reference
from heli_estimator.core.smoother import METHOD_RTS, METHOD_SAVGOL, SmootherSettings
from heli_plant.core.simulator import PlantConfig, PlantSimulator
from heli_sim.closed_loop import run_open_loop
from heli_sim.identification import IdentificationExcitation

__all__ = ["CHECK_SEEDS", "DEFAULT_CHECK_DURATION_S", "measure_reference_error", "simulate_identification"]

DEFAULT_CHECK_DURATION_S = 60.0
CHECK_SEEDS = (7001,)  # excitation and sensor seeds of the check runs (no data set, study or tuning uses them)
UNMODELLED_LAG_S = ACTUATOR_PRESETS["realistic"].tau_theta_s


def simulate_identification(
    model: RigModel,
    sensors: SensorConfig,
    ts_s: float,
    duration_s: float,
    seed: int,
    *,
    actuators: ActuatorConfig | None = None,
) -> RunRecord:
    """One run of the identification experiment on ``model`` (its parameters, input limits and, unless
    ``actuators`` is given, its actuators) with ``sensors``: measurement, truth and command."""
    config = PlantConfig(
        ts_s=ts_s,
        sensors=sensors,
        actuators=actuators if actuators is not None else model.actuators,
        saturation=model.limits,
        sensor_seed=int(seed),
    )
    plant = PlantSimulator(model.params, config)
    excitation = IdentificationExcitation(seed=int(seed), duration_s=duration_s)
    params = model.params

    def command(m: Measurement) -> Command:
        u_theta, u_psi = excitation.command(m.t_s, m.theta_rad, m.psi_rad, params)
        return Command(m.step, m.t_s, u_theta, u_psi, 0.0, 0.0, u_theta, u_psi)

    return run_open_loop(plant, command, int(round(duration_s / ts_s)))


def _rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(estimate) - np.asarray(truth)) ** 2)))


def _errors(record: RunRecord, model: RigModel, sensors: SensorConfig, ts_s: float, settings: SmootherSettings) -> dict:
    truth = record.truth
    assert truth is not None
    ref = offline_reference(record, model, sensors, ts_s=ts_s, settings=settings, where="check run")
    savgol = offline_reference(
        record, model, sensors, ts_s=ts_s, settings=dataclasses.replace(settings, method=METHOD_SAVGOL)
    )
    rows = np.searchsorted(np.asarray(truth["step"]), ref.step)
    meas = record.measurement
    out: dict[str, Any] = {"n_samples": int(ref.step.size)}
    for axis in AXES:
        b = ref.b_theta_nms_rad if axis == "theta" else ref.b_psi_nms_rad
        true_rate = np.asarray(truth[f"{axis}_dot_rad_s"])[rows]
        rate = ref.theta_dot_rad_s if axis == "theta" else ref.psi_dot_rad_s
        std = ref.theta_dot_std_rad_s if axis == "theta" else ref.psi_dot_std_rad_s
        angle = np.asarray(meas[f"{axis}_rad"], dtype=np.float64)
        backward = np.diff(angle, prepend=angle[0]) / ts_s
        steps = np.asarray(truth["step"])
        out[axis] = {
            "velocity_rmse_rad_s": _rmse(rate, true_rate),
            "friction_rmse_nm": b * _rmse(rate, true_rate),
            "claimed_velocity_std_rad_s": float(np.median(std)) if np.all(np.isfinite(std)) else None,
            "backward_difference_rmse_rad_s": _rmse(backward[1:], np.asarray(truth[f"{axis}_dot_rad_s"])[1:]),
            "savgol_rmse_rad_s": _rmse(
                savgol.theta_dot_rad_s if axis == "theta" else savgol.psi_dot_rad_s,
                np.asarray(truth[f"{axis}_dot_rad_s"])[np.searchsorted(steps, savgol.step)],
            ),
        }
    return out


def measure_reference_error(
    model: RigModel,
    sensors: SensorConfig,
    ts_s: float,
    settings: SmootherSettings | None = None,
    *,
    duration_s: float = DEFAULT_CHECK_DURATION_S,
    seeds: Sequence[int] = CHECK_SEEDS,
) -> dict[str, Any]:
    """The reference's error on simulated runs of ``model`` (module docstring): ``{"conditions": [{label,
    sensors, actuators, per axis RMSE …}], "method", "duration_s", "seeds"}``; per condition the RMSE over every
    run of ``seeds`` pooled (root of the mean of the runs' mean squares)."""
    settings = settings if settings is not None else SmootherSettings()
    conditions: list[tuple[str, SensorConfig, ActuatorConfig]] = [("bags' sensors", sensors, model.actuators)]
    conditions += [
        (preset, SENSOR_PRESETS[preset], model.actuators)
        for preset in ("exact", "realistic")
        if SENSOR_PRESETS[preset] != sensors
    ]
    if not model.actuators.lagged:
        lag = dataclasses.replace(
            model.actuators, tau_theta_s=UNMODELLED_LAG_S, tau_psi_s=UNMODELLED_LAG_S, preset="custom"
        )
        conditions.append((f"bags' sensors, rotor lag {UNMODELLED_LAG_S * 1e3:g} ms not in the model", sensors, lag))
    table = []
    for label, sens, actuators in conditions:
        runs = [
            _errors(
                simulate_identification(model, sens, ts_s, duration_s, seed, actuators=actuators),
                model,
                sens,
                ts_s,
                settings,
            )
            for seed in seeds
        ]
        row: dict[str, Any] = {
            "label": label,
            "sensors": sensors_meta(sens),
            "actuators": dataclasses.asdict(actuators),
            "n_samples": sum(r["n_samples"] for r in runs),
        }
        for axis in AXES:
            row[axis] = {
                key: (
                    None
                    if any(r[axis][key] is None for r in runs)
                    else float(np.sqrt(np.mean([r[axis][key] ** 2 for r in runs])))
                )
                for key in runs[0][axis]
            }
        table.append(row)
    return {
        "method": settings.method,
        "smoother": settings.as_dict(),
        "excitation": "heli_sim.identification.IdentificationExcitation (case 1)",
        "duration_s": float(duration_s),
        "seeds": [int(s) for s in seeds],
        "model": model.name,
        "conditions": table,
        "note": "RMSE against plant truth over every step the reference covers; "
        f"'{METHOD_RTS}' is the smoother, backward difference and Savitzky–Golay for comparison",
    }
