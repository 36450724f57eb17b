"""Hidden rigs for the identification studies and tests: plants whose every identifiable parameter is off
Table 4 by up to ±25 %, each with its own encoder resolution and rotor lag, run through the shipped
identification experiment in process (docs/decisions.md#identification).

The rig is built at the core level (:class:`heli_plant.plant_config.PlantSetup` with the rig's
:class:`HeliParams`, sensors and actuators); the controller and estimator keep the nominal Table 4 model, as
they would on a real rig nobody has identified yet. :func:`rig_experiment` returns what ``heli-sil identify``
would read from the run's bag (:func:`heli_sim.identify_data.experiments_from_tables` of its measurement and
command tables).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.record import RunRecord
from heli_common.sensing import AxisSensor, SensorConfig
from heli_sim.grey_box import IDENTIFIABLE, Experiment
from heli_sim.identify_data import experiments_from_tables
from heli_sim.scenario import Scenario, load_scenario
from heli_sim.scenario_run import run_inprocess

SHIPPED_EXPERIMENT = "identification_steps"
SPREAD = 0.25
ENCODER_COUNTS = (2048, 2880, 4096, 8192)  # Quanser's motor, Aero 2 pitch, 2-DOF pitch, yaw encoders
LAG_RANGE_S = (0.01, 0.04)
RIG_STREAM = 0x1D24  # second word of the SeedSequence: the rig draws' own stream


@dataclass(frozen=True)
class HiddenRig:
    """A plant the identification does not know: its parameters, encoders and rotor lags."""

    seed: int
    params: HeliParams
    tau_s: tuple[float, float]
    counts: tuple[int, int]

    def truth(self) -> dict[str, float]:
        """The true values of the identifiable parameters, by file name."""
        out = {n: float(getattr(self.params, n)) for n in IDENTIFIABLE if hasattr(self.params, n)}
        return out | {"tau_theta_s": self.tau_s[0], "tau_psi_s": self.tau_s[1]}

    def sensors(self) -> SensorConfig:
        return SensorConfig(AxisSensor(self.counts[0]), AxisSensor(self.counts[1]), preset="custom")


def hidden_rig(seed: int, spread: float = SPREAD) -> HiddenRig:
    """Rig ``seed``: every identifiable parameter of eq. (6) times 1 + U(−spread, spread) (m_h, L_cm, g at
    Table 4: weighed and measured), an encoder per axis from :data:`ENCODER_COUNTS`, lags from
    :data:`LAG_RANGE_S`."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, RIG_STREAM]))
    base = HeliParams()
    names = [n for n in IDENTIFIABLE if hasattr(base, n)]
    factors = 1.0 + spread * rng.uniform(-1.0, 1.0, len(names))
    params = dataclasses.replace(base, **{n: float(getattr(base, n) * f) for n, f in zip(names, factors, strict=True)})
    tau = rng.uniform(*LAG_RANGE_S, 2)
    counts = rng.choice(ENCODER_COUNTS, 2)
    return HiddenRig(seed, params, (float(tau[0]), float(tau[1])), (int(counts[0]), int(counts[1])))


def experiment_scenario(
    duration_s: float | None = None, reference: Mapping[str, Any] | None = None, source: str | Path | None = None
) -> Scenario:
    """The shipped identification experiment (or ``source``), optionally longer/shorter or with another
    reference."""
    from heli_sim.shipped import scenario_source

    overrides: dict[str, Any] = {}
    if duration_s is not None:
        overrides["duration_s"] = float(duration_s)
    replace = {"reference": dict(reference)} if reference is not None else None
    return load_scenario(scenario_source(source or SHIPPED_EXPERIMENT), overrides, "the study", replace=replace)


def rig_record(rig: HiddenRig, scenario: Scenario, exact: bool = False) -> RunRecord:
    """The scenario run in process on the rig (its parameters, encoders — exact angles with ``exact`` — and
    lags; the scenario's slew limit and everything else kept)."""
    config = scenario.config
    plant = config.plant
    actuators = dataclasses.replace(
        plant.config.actuators, tau_theta_s=rig.tau_s[0], tau_psi_s=rig.tau_s[1], preset="custom"
    )
    sensors = SensorConfig() if exact else rig.sensors()
    plant = dataclasses.replace(
        plant, params=rig.params, config=dataclasses.replace(plant.config, sensors=sensors, actuators=actuators)
    )
    return run_inprocess(dataclasses.replace(config, plant=plant), scenario.mapping())


def record_experiment(record: RunRecord, name: str) -> Experiment:
    """What ``heli-sil identify`` reads from this run's bag (one experiment: no step is missing)."""
    command = record.command.columns if record.command is not None else None
    experiments, *_ = experiments_from_tables(name, record.measurement.columns, command)
    return experiments[0]


def rig_experiment(rig: HiddenRig, scenario: Scenario, name: str, exact: bool = False) -> Experiment:
    return record_experiment(rig_record(rig, scenario, exact), name)


__all__ = ["HiddenRig", "experiment_scenario", "hidden_rig", "record_experiment", "rig_experiment", "rig_record"]
