"""Plant node parameters (names, units, ranges) and the plant core built from them. Pure Python: shared by
the ROS node, the scenario validation and the in-process reference, so all three build the same simulator."""
from __future__ import annotations

import math

from heli_common.params import DEFAULT_PWM_LIMIT, HeliParams
from heli_common.paramspec import ParamSpec, ParameterValidationError, min_subscriber_specs
from heli_plant.core import PlantConfig, PlantSimulator, Saturation, make_disturbance
from heli_plant.core.simulator import DEFAULT_DT_S, DEFAULT_TS_S, INITIAL_PSI_RAD, INITIAL_THETA_RAD

MODES = ("lockstep", "realtime")
WATCHDOG_PERIOD_S = 0.05
DEFAULT_COMMAND_TIMEOUT_S = 5.0
DEFAULT_STEPS = 12000

PLANT_PARAMS = [
    ParamSpec("n_steps", DEFAULT_STEPS, "number of control steps to simulate [samples]", 1, 10_000_000),
    ParamSpec("ts_s", DEFAULT_TS_S, "control / estimation sample period Ts [s]", 1e-4, 1.0),
    ParamSpec("dt_s", DEFAULT_DT_S, "RK4 integration step; Ts must be a whole multiple of it [s]", 1e-5, 0.1),
    ParamSpec("mode", "lockstep", "lockstep: advance only on the command for the current step; "
              "realtime: wall-clock stepping with the latest command held", choices=MODES),
    ParamSpec("command_timeout_s", DEFAULT_COMMAND_TIMEOUT_S,
              "lockstep: wall-clock time to wait for the command of the current step [s]", 0.01, 3600.0),
    ParamSpec("max_rejected_commands", 0, "rejected (non-finite / wrong-step) commands tolerated before the "
              "run stops [count]", 0, 1_000_000),
    ParamSpec("autostart", True, "start stepping as soon as this node's publishers are matched (false: wait "
              "for the ~/start service, as the bringup does)"),
    ParamSpec("disturbance_case", 1, "tail-rotor disturbance case of Section IV-B (1 none, 2 random steps, "
              "3 sinusoid)", 1, 3),
    ParamSpec("disturbance_seed", 0, "seed of the case-2 random step schedule", 0, 2**31 - 1),
    ParamSpec("theta0_rad", INITIAL_THETA_RAD, "initial pitch angle [rad]", -math.pi, math.pi),
    ParamSpec("psi0_rad", INITIAL_PSI_RAD, "initial yaw angle [rad]", -math.pi, math.pi),
    ParamSpec("theta_dot0_rad_s", 0.0, "initial pitch rate [rad/s]", -50.0, 50.0),
    ParamSpec("psi_dot0_rad_s", 0.0, "initial yaw rate [rad/s]", -50.0, 50.0),
    ParamSpec("u_theta_min_pwm", -DEFAULT_PWM_LIMIT, "main-rotor PWM lower saturation [%PWM]", -100.0, 100.0),
    ParamSpec("u_theta_max_pwm", DEFAULT_PWM_LIMIT, "main-rotor PWM upper saturation [%PWM]", -100.0, 100.0),
    ParamSpec("u_psi_min_pwm", -DEFAULT_PWM_LIMIT, "tail-rotor PWM lower saturation [%PWM]", -100.0, 100.0),
    ParamSpec("u_psi_max_pwm", DEFAULT_PWM_LIMIT, "tail-rotor PWM upper saturation [%PWM]", -100.0, 100.0),
    ParamSpec("b_theta_nms_rad", HeliParams.b_theta_nms_rad, "true pitch viscous friction B_theta [N*m*s/rad]",
              0.0, 100.0),
    ParamSpec("b_psi_nms_rad", HeliParams.b_psi_nms_rad, "true yaw viscous friction B_psi [N*m*s/rad]", 0.0, 100.0),
] + min_subscriber_specs(("measurement", "truth", "clock"))


def build_simulator(p: dict) -> PlantSimulator:
    """The plant core from validated parameter values (shared with the in-process reference)."""
    try:
        saturation = Saturation(p["u_theta_min_pwm"], p["u_theta_max_pwm"], p["u_psi_min_pwm"], p["u_psi_max_pwm"])
        config = PlantConfig(ts_s=p["ts_s"], dt_s=p["dt_s"], theta0_rad=p["theta0_rad"], psi0_rad=p["psi0_rad"],
                             theta_dot0_rad_s=p["theta_dot0_rad_s"], psi_dot0_rad_s=p["psi_dot0_rad_s"],
                             saturation=saturation)
        params = HeliParams(b_theta_nms_rad=p["b_theta_nms_rad"], b_psi_nms_rad=p["b_psi_nms_rad"])
    except ValueError as exc:
        raise ParameterValidationError(f"plant parameters: {exc}") from exc
    duration_s = p["n_steps"] * p["ts_s"]
    disturbance = make_disturbance(p["disturbance_case"], seed=p["disturbance_seed"], duration_s=duration_s,
                                   dt_s=p["dt_s"])
    return PlantSimulator(params, config, disturbance)
