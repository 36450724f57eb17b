"""The sampled plant: eq. (6) integrated with RK4 at ``dt_s`` (1 ms), the command held over each control
period ``ts_s`` (10 ms default, 1 ms works), PWM saturated (and slew-limited) before it is applied, the
rotors' lag inside the RK4 state and the angles measured by the sensor model — both models off by default,
so the paper's runs stay exact (:mod:`heli_common.sensing`).

:class:`PlantSimulator` is the one object both the ROS plant node and the in-process loop drive, so the two
produce the same numbers. Timing convention: see :mod:`heli_common.signals`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from heli_common.params import HeliParams, PwmLimits, nominal_torques_nm, torques_nm
from heli_common.sensing import ActuatorConfig, SensorConfig
from heli_common.signals import Measurement, NonFiniteSignal, PlantTruth
from heli_common.timing import DEFAULT_DT_S, DEFAULT_TS_S, is_whole_multiple, substeps
from heli_plant.core.disturbance import Disturbance, NoDisturbance
from heli_plant.core.kernels import effective_pwm, integrate_period, limit_command
from heli_plant.core.sensors import SensorModel

INITIAL_THETA_RAD = 0.92  # Section IV-B
INITIAL_PSI_RAD = 0.0


# The plant's actuator saturation: the same limits type the controller uses for its output.
Saturation = PwmLimits


@dataclass(frozen=True)
class PlantConfig:
    ts_s: float = DEFAULT_TS_S
    dt_s: float = DEFAULT_DT_S
    theta0_rad: float = INITIAL_THETA_RAD
    psi0_rad: float = INITIAL_PSI_RAD
    theta_dot0_rad_s: float = 0.0
    psi_dot0_rad_s: float = 0.0
    saturation: Saturation = field(default_factory=Saturation)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    actuators: ActuatorConfig = field(default_factory=ActuatorConfig)
    sensor_seed: int = 0

    def __post_init__(self) -> None:
        if not (self.dt_s > 0.0 and self.ts_s > 0.0):
            raise ValueError("PlantConfig: ts_s and dt_s must be > 0")
        if not is_whole_multiple(self.ts_s, self.dt_s):
            raise ValueError(f"PlantConfig: ts_s ({self.ts_s}) must be a whole multiple of dt_s ({self.dt_s})")
        for name in ("theta0_rad", "psi0_rad", "theta_dot0_rad_s", "psi_dot0_rad_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"PlantConfig: {name} must be finite")

    @property
    def substeps(self) -> int:
        return substeps(self.ts_s, self.dt_s)


class PlantSimulator:
    """Sampled plant. Call :meth:`measurement`/:meth:`truth` for sample k, then :meth:`advance` with the
    command for sample k to move to k + 1."""

    def __init__(
        self,
        params: HeliParams,
        config: PlantConfig,
        disturbance: Disturbance | None = None,
        nominal: HeliParams | None = None,
    ):
        self.params = params  # the true model
        # the model of the measurement's nominal torques K̄(0)·U (docs/decisions.md#plant-and-nominal-model)
        self.nominal = nominal if nominal is not None else params
        self.config = config
        self.disturbance = disturbance if disturbance is not None else NoDisturbance()
        self.sensors = SensorModel(config.sensors, config.sensor_seed)
        self._constants = params.constants
        self._phi_args = self.disturbance.kernel_args()
        a, sat = config.actuators, config.saturation
        self._limits = (
            sat.u_theta_min_pwm,
            sat.u_theta_max_pwm,
            sat.u_psi_min_pwm,
            sat.u_psi_max_pwm,
            a.slew_theta_pwm_s * config.ts_s,
            a.slew_psi_pwm_s * config.ts_s,
        )
        self.reset()

    def reset(self) -> None:
        c = self.config
        self.step = 0
        self.state = (c.theta0_rad, c.psi0_rad, c.theta_dot0_rad_s, c.psi_dot0_rad_s)
        self.u_applied_pwm = (0.0, 0.0)
        self.u_effective_pwm = (0.0, 0.0)  # the rotors' lagged PWM (= applied without lag)
        self._lag_state = (0.0, 0.0)  # RK4 states 5 and 6 (stay 0 on an axis without lag)
        self.sensors.reset()
        self._measured = self.sensors.measure(self.state[0], self.state[1])

    @property
    def t_s(self) -> float:
        return self.step * self.config.ts_s

    def measurement(self) -> Measurement:
        """What a real rig measures at t_k: the sensor's angles and the PWM applied over the last period, with
        the nominal torques K̄(0)·U its software computes from the PWM (the nominal model's K, not the true)."""
        u_theta, u_psi = self.u_applied_pwm
        tau_theta, tau_psi = nominal_torques_nm(u_theta, u_psi, self.nominal)
        return Measurement(
            self.step, self.t_s, self._measured[0], self._measured[1], u_theta, u_psi, tau_theta, tau_psi
        )

    def truth(self) -> PlantTruth:
        """Ground truth at t_k, for evaluation only (true angles and velocities, friction torques, φ, and the
        true torques K(φ)·u of the rotors' effective PWM)."""
        p = self.params
        theta, psi, theta_dot, psi_dot = self.state
        phi = self.disturbance.phi_rad(self.t_s)
        tau_theta, tau_psi = torques_nm(*self.u_effective_pwm, phi, p)
        return PlantTruth(
            self.step,
            self.t_s,
            theta,
            psi,
            theta_dot,
            psi_dot,
            p.b_theta_nms_rad * theta_dot,
            p.b_psi_nms_rad * psi_dot,
            phi,
            tau_theta,
            tau_psi,
        )

    def advance(self, u_theta_pwm: float, u_psi_pwm: float) -> tuple[float, float]:
        """Saturate (and slew-limit) the command for sample k, integrate [t_k, t_{k+1}) with RK4, return the
        applied PWM.

        Raises :class:`NonFiniteSignal` (and leaves the state untouched) for NaN/inf commands.
        """
        if not (math.isfinite(u_theta_pwm) and math.isfinite(u_psi_pwm)):
            raise NonFiniteSignal(f"command for step {self.step} is not finite: ({u_theta_pwm!r}, {u_psi_pwm!r})")
        c = self.config
        u = limit_command(u_theta_pwm, u_psi_pwm, *self.u_applied_pwm, *self._limits)
        a = c.actuators
        theta, psi, theta_dot, psi_dot = self.state  # by name: mypy maps only one *tuple per call
        lag_theta, lag_psi = self._lag_state
        p = self.params
        *x6, x_a, x_b = integrate_period(
            self.t_s,
            theta,
            psi,
            theta_dot,
            psi_dot,
            lag_theta,
            lag_psi,
            c.dt_s,
            c.substeps,
            u[0],
            u[1],
            self._constants,
            p.b_theta_nms_rad,
            p.b_psi_nms_rad,
            a.tau_theta_s,
            a.tau_psi_s,
            *self._phi_args,
        )
        x = (x6[0], x6[1], x6[2], x6[3])
        u_eff = (effective_pwm(u[0], x_a, a.tau_theta_s), effective_pwm(u[1], x_b, a.tau_psi_s))
        if not all(math.isfinite(v) for v in x):
            raise FloatingPointError(f"plant state diverged to a non-finite value at step {self.step + 1}: {x}")
        self.state = x
        self._lag_state = (x_a, x_b)
        self.u_applied_pwm = u
        self.u_effective_pwm = u_eff
        self.step += 1
        self._measured = self.sensors.measure(self.state[0], self.state[1])
        return u
