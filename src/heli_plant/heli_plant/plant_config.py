"""Plant node parameters (names, units, ranges) and the plant core built from them. Pure Python: shared by
the ROS node, the scenario validation and the in-process reference, so all three build the same simulator."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from heli_common.execution import MODES
from heli_common.model_file import MODEL_FIELDS
from heli_common.model_params import NOMINAL_PARAMS, nominal_from_parameters, plant_specs
from heli_common.params import HeliParams
from heli_common.paramspec import ParameterValidationError, ParamSpec, min_subscriber_specs
from heli_common.sensing import ACTUATOR_PARAMS, SENSOR_PARAMS, actuator_from_parameters, sensor_from_parameters
from heli_common.timing import DEFAULT_DT_S, DEFAULT_TS_S
from heli_plant.core import PlantConfig, PlantSimulator, Saturation, make_disturbance
from heli_plant.core.disturbance import (
    CASE_RANDOM_STEPS,
    CASE_SINUSOID,
    SINUSOID_AMPLITUDE_RAD,
    SINUSOID_FREQUENCY_HZ,
    STEP_AMPLITUDE_RANGE_RAD,
    STEP_DURATION_RANGE_S,
    STEP_FIRST_AFTER_S,
    STEP_GAP_RANGE_S,
)
from heli_plant.core.simulator import INITIAL_PSI_RAD, INITIAL_THETA_RAD

# The shape of the tail-rotor disturbance (Section IV-B; defaults: docs/decisions.md#disturbance-cases), one
# parameter per number so that a sweep can vary each: case 2's random incidence steps (amplitude, duration
# and gap drawn uniformly from [min, max]) and case 3's sinusoid.
DISTURBANCE_SHAPE_PARAMS = (
    ParamSpec(
        "disturbance_step_amplitude_min_rad", STEP_AMPLITUDE_RANGE_RAD[0], "case 2: smallest step [rad]", 0.0, 1.5
    ),
    ParamSpec(
        "disturbance_step_amplitude_max_rad", STEP_AMPLITUDE_RANGE_RAD[1], "case 2: largest step [rad]", 0.0, 1.5
    ),
    ParamSpec("disturbance_step_duration_min_s", STEP_DURATION_RANGE_S[0], "case 2: shortest step [s]", 1e-3, 3600.0),
    ParamSpec("disturbance_step_duration_max_s", STEP_DURATION_RANGE_S[1], "case 2: longest step [s]", 1e-3, 3600.0),
    ParamSpec("disturbance_gap_min_s", STEP_GAP_RANGE_S[0], "case 2: shortest gap between steps [s]", 1e-3, 3600.0),
    ParamSpec("disturbance_gap_max_s", STEP_GAP_RANGE_S[1], "case 2: longest gap between steps [s]", 1e-3, 3600.0),
    ParamSpec("disturbance_first_after_s", STEP_FIRST_AFTER_S, "case 2: time of the first step [s]", 0.0, 1e6),
    ParamSpec("disturbance_sine_amplitude_rad", SINUSOID_AMPLITUDE_RAD, "case 3: sinusoid amplitude [rad]", 0.0, 1.5),
    ParamSpec("disturbance_sine_frequency_hz", SINUSOID_FREQUENCY_HZ, "case 3: sinusoid frequency [Hz]", 0.0, 100.0),
)
# (min, max) pairs of the shape that must be ordered
DISTURBANCE_RANGES = (
    ("disturbance_step_amplitude_min_rad", "disturbance_step_amplitude_max_rad"),
    ("disturbance_step_duration_min_s", "disturbance_step_duration_max_s"),
    ("disturbance_gap_min_s", "disturbance_gap_max_s"),
)


def disturbance_options(p: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    """The ``make_disturbance`` options of the run's case from plant parameter values (case 1: none)."""
    for lo, hi in DISTURBANCE_RANGES:
        if p[lo] > p[hi]:
            raise ParameterValidationError(f"parameter '{lo}' ({p[lo]}) must not exceed '{hi}' ({p[hi]})")
    case = int(p["disturbance_case"])
    if case == CASE_RANDOM_STEPS:
        return (
            ("amplitude_range_rad", (p["disturbance_step_amplitude_min_rad"], p["disturbance_step_amplitude_max_rad"])),
            ("step_duration_range_s", (p["disturbance_step_duration_min_s"], p["disturbance_step_duration_max_s"])),
            ("gap_range_s", (p["disturbance_gap_min_s"], p["disturbance_gap_max_s"])),
            ("first_after_s", p["disturbance_first_after_s"]),
        )
    if case == CASE_SINUSOID:
        return (
            ("amplitude_rad", p["disturbance_sine_amplitude_rad"]),
            ("frequency_hz", p["disturbance_sine_frequency_hz"]),
        )
    return ()


WATCHDOG_PERIOD_S = 0.05
DEFAULT_COMMAND_TIMEOUT_S = 5.0
DEFAULT_STEPS = 12000

PLANT_PARAMS = (
    [
        ParamSpec("n_steps", DEFAULT_STEPS, "number of control steps to simulate [samples]", 1, 10_000_000),
        ParamSpec("ts_s", DEFAULT_TS_S, "control / estimation sample period Ts [s]", 1e-4, 1.0),
        ParamSpec("dt_s", DEFAULT_DT_S, "RK4 integration step; Ts must be a whole multiple of it [s]", 1e-5, 0.1),
        ParamSpec(
            "mode",
            "lockstep",
            "lockstep: advance only on the command for the current step; "
            "realtime: wall-clock stepping with the latest command held",
            choices=MODES,
        ),
        ParamSpec(
            "command_timeout_s",
            DEFAULT_COMMAND_TIMEOUT_S,
            "lockstep: wall-clock time to wait for the command of the current step [s]",
            0.01,
            3600.0,
        ),
        ParamSpec(
            "watchdog_s",
            0.0,
            "realtime: no valid command within this wall time -> zero PWM, held, and the run stops "
            "(exit 5; docs/decisions.md#command-watchdog); 0: 2*ts_s [s]",
            0.0,
            3600.0,
        ),
        ParamSpec(
            "max_rejected_commands",
            0,
            "rejected (non-finite / wrong-step) commands tolerated before the run stops [count]",
            0,
            1_000_000,
        ),
        ParamSpec(
            "autostart",
            True,
            "start stepping as soon as each publisher has its min_subscribers.* matched (by default one "
            "reader of /heli/measurement, e.g. ros2 topic echo; false: wait for the ~/start service, as the "
            "bringup does)",
        ),
        ParamSpec(
            "disturbance_case",
            1,
            "tail-rotor disturbance case of Section IV-B (1 none, 2 random steps, 3 sinusoid)",
            1,
            3,
        ),
        ParamSpec("disturbance_seed", 0, "seed of the case-2 random step schedule", 0, 2**31 - 1),
        *DISTURBANCE_SHAPE_PARAMS,
        ParamSpec("theta0_rad", INITIAL_THETA_RAD, "initial pitch angle [rad]", -math.pi, math.pi),
        ParamSpec("psi0_rad", INITIAL_PSI_RAD, "initial yaw angle [rad]", -math.pi, math.pi),
        ParamSpec("theta_dot0_rad_s", 0.0, "initial pitch rate [rad/s]", -50.0, 50.0),
        ParamSpec("psi_dot0_rad_s", 0.0, "initial yaw rate [rad/s]", -50.0, 50.0),
        # The TRUE model (eq. (6), the input limits; the actuators below): the one table of heli_common.model_params.
        *plant_specs(),
        ParamSpec("sensor_seed", 0, "seed of the sensor model's bias and noise draws", 0, 2**31 - 1),
    ]
    + SENSOR_PARAMS
    + ACTUATOR_PARAMS
    # The nominal model: the measurement's nominal torques K̄(0)·U are the rig software's, computed with it.
    + NOMINAL_PARAMS
    # Started by hand (autostart), the plant waits for a reader of what it measures only, as a ROS user expects
    # (`ros2 topic echo /heli/measurement` is enough); the bringup sets all three from the graph it starts.
    + min_subscriber_specs(("measurement",))
    + min_subscriber_specs(("truth", "clock"), default=0)
    + [
        ParamSpec(
            "min_publishers.command",
            0,
            "matched /heli/command publishers required before the node reports ready (1 when the controller "
            "is an external node the bringup does not start)",
            0,
            64,
        )
    ]
)


@dataclass(frozen=True)
class PlantSetup:
    """Everything that decides the simulated physics of a run: the plant core is built from this alone, by
    the ``plant`` node and by the in-process simulation alike."""

    params: HeliParams  # the TRUE model of eq. (6)
    config: PlantConfig
    disturbance_case: int
    disturbance_seed: int
    n_steps: int
    disturbance_options: tuple[tuple[str, Any], ...] = ()  # make_disturbance options (disturbance_options())
    # The nominal model the measurement's nominal torques K̄(0)·U are computed with (None: the true one);
    # docs/decisions.md#plant-and-nominal-model.
    nominal: HeliParams | None = None

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> PlantSetup:
        """From validated ``plant`` node parameter values (:data:`PLANT_PARAMS`)."""
        try:
            saturation = Saturation(p["u_theta_min_pwm"], p["u_theta_max_pwm"], p["u_psi_min_pwm"], p["u_psi_max_pwm"])
            config = PlantConfig(
                ts_s=p["ts_s"],
                dt_s=p["dt_s"],
                theta0_rad=p["theta0_rad"],
                psi0_rad=p["psi0_rad"],
                theta_dot0_rad_s=p["theta_dot0_rad_s"],
                psi_dot0_rad_s=p["psi_dot0_rad_s"],
                saturation=saturation,
                sensors=sensor_from_parameters(p),
                actuators=actuator_from_parameters(p),
                sensor_seed=int(p["sensor_seed"]),
            )
            params = HeliParams(**{f: float(p[f]) for f in MODEL_FIELDS})
            nominal = nominal_from_parameters(p).params
            shape = disturbance_options(p)
        except ValueError as exc:  # ParameterValidationError is one
            raise ParameterValidationError(f"plant parameters: {exc}") from exc
        return cls(
            params, config, int(p["disturbance_case"]), int(p["disturbance_seed"]), int(p["n_steps"]), shape, nominal
        )

    def simulator(self) -> PlantSimulator:
        """A fresh plant core at its initial state."""
        duration_s = self.n_steps * self.config.ts_s
        disturbance = make_disturbance(
            self.disturbance_case,
            seed=self.disturbance_seed,
            duration_s=duration_s,
            dt_s=self.config.dt_s,
            options=dict(self.disturbance_options),
        )
        return PlantSimulator(self.params, self.config, disturbance, self.nominal)
