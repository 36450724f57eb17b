"""N sampled plants stepped together: the plant kernels of :mod:`heli_plant.core.kernels` over a run axis —
the batch form of :class:`heli_plant.core.simulator.PlantSimulator`, with no arithmetic of its own.

Every run of a batch is built from its own :class:`~heli_plant.plant_config.PlantSetup` (the whole model of
eq. (6) — inertias, mass, arm, torque constants, friction —, initial state, saturation, sensor and actuator
models, disturbance case and seed may all differ: the constants are an (N, 8) array, the friction (N, 2), and
the nominal model of the measurement's nominal torques (N, 8)); the batch shares Ts, dt and the number of
steps. Per control period one call
of :func:`~heli_plant.core.kernels.advance_batch` saturates, slew-limits and integrates every run (the same
per-run functions the scalar simulator calls, so the same bits), with each run's disturbance φ(t) sampled
by :func:`~heli_plant.core.kernels.phi_at` from its own case-2 schedule (padded to a common width),
sinusoid or zero. The sensors draw from one ``numpy`` Generator per run, seeded exactly as
:class:`heli_plant.core.sensors.SensorModel` seeds it, in blocks (the same stream).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from heli_plant.core.kernels import advance_batch, truth_batch
from heli_plant.core.sensors import SensorBank
from heli_plant.plant_config import PlantSetup
from heli_sim.batched_checks import not_finite


class BatchCompatibilityError(ValueError):
    """Runs that cannot share one batch (different Ts, dt or length)."""


BatchedSensors = SensorBank  # the sensors of N runs: heli_plant.core.sensors, the one implementation


class BatchedPlant:
    """N plants (:class:`heli_plant.core.simulator.PlantSimulator`) stepped together. After :meth:`reset`
    the arrays ``measured``, ``u_applied`` and the state (``theta``, ``psi``, ``theta_dot``, ``psi_dot``,
    fresh arrays every step) describe sample k; :meth:`advance` moves every run to k + 1 and returns the mask
    of runs whose state became non-finite."""

    def __init__(self, setups: Sequence[PlantSetup]) -> None:
        if not setups:
            raise BatchCompatibilityError("a batch needs at least one run")
        first = setups[0]
        c0 = first.config
        for j, s in enumerate(setups):
            c = s.config
            if (c.ts_s, c.dt_s, s.n_steps) != (c0.ts_s, c0.dt_s, first.n_steps):
                raise BatchCompatibilityError(f"run {j}: Ts, dt or n_steps differ from run 0")
        self.n = n = len(setups)
        self.setups = list(setups)
        self.ts_s, self.dt_s, self.substeps, self.n_steps = c0.ts_s, c0.dt_s, c0.substeps, first.n_steps
        # eq. (6)'s constants per run: the true model, and the nominal one of the measurement's K̄(0)·U
        self.constants = np.ascontiguousarray(np.stack([s.params.constants for s in setups]))
        nominal = [s.nominal if s.nominal is not None else s.params for s in setups]
        self.nominal_constants = np.ascontiguousarray(np.stack([p.constants for p in nominal]))
        self.b_theta = np.array([s.params.b_theta_nms_rad for s in setups])
        self.b_psi = np.array([s.params.b_psi_nms_rad for s in setups])
        self._friction = np.ascontiguousarray(np.stack((self.b_theta, self.b_psi), axis=1))
        self._x0 = np.array(
            [
                [s.config.theta0_rad, s.config.psi0_rad, s.config.theta_dot0_rad_s, s.config.psi_dot0_rad_s, 0.0, 0.0]
                for s in setups
            ]
        )
        sat = [s.config.saturation for s in setups]
        self._limits = np.array([[x.u_theta_min_pwm, x.u_theta_max_pwm, x.u_psi_min_pwm, x.u_psi_max_pwm] for x in sat])
        act = [s.config.actuators for s in setups]
        self._slew_step = np.array([[a.slew_theta_pwm_s * self.ts_s, a.slew_psi_pwm_s * self.ts_s] for a in act])
        self._tau_lag = np.array([[a.tau_theta_s, a.tau_psi_s] for a in act])
        self.sensors = BatchedSensors([s.config.sensors for s in setups], [s.config.sensor_seed for s in setups])
        args = [s.simulator().disturbance.kernel_args() for s in setups]
        width = max([len(a[3]) for a in args] + [0])
        self._kind = np.array([a[0] for a in args], dtype=np.int64)
        self._sine = np.array([[a[1], a[2]] for a in args], dtype=float).reshape(n, 2)
        self._n_edges = np.array([len(a[3]) for a in args], dtype=np.int64)
        self._starts, self._ends, self._amps = (np.zeros((n, width)) for _ in range(3))
        for i, a in enumerate(args):
            m = len(a[3])
            self._starts[i, :m], self._ends[i, :m], self._amps[i, :m] = a[3], a[4], a[5]
        self._truth = np.zeros((n, 3))
        self._no_disturbance = np.ones(n, dtype=np.int64)
        self._u_cmd = np.zeros((n, 2))
        self.reset()

    def reset(self) -> None:
        self.step = 0
        self._x = self._x0.copy()
        self._u_applied = np.zeros((self.n, 2))
        self._u_effective = np.zeros((self.n, 2))
        self._truth_step = -1
        self.sensors.reset()
        self._publish()

    def _publish(self) -> None:
        # fresh (N,) rows of one transposed copy each (a batch of few runs pays per numpy call, not per value)
        self.theta, self.psi, self.theta_dot, self.psi_dot = self._x[:, :4].T.copy()
        self.u_applied = self._u_applied.T.copy()
        self.u_effective = self._u_effective.T.copy()
        self.measured = self.sensors.measure(self.theta, self.psi)

    @property
    def t_s(self) -> float:
        return self.step * self.ts_s

    def nominal_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """K̄(0)·U of the applied PWM with each run's nominal model (the measurement's nominal torques), as
        :func:`nominal_torques_nm`."""
        out = self._truth_at(0.0, self._u_applied, nominal=True)
        _, tau_theta, tau_psi = out.T.copy()
        return tau_theta, tau_psi

    def _truth_at(self, t: float, u: np.ndarray, nominal: bool = False) -> np.ndarray:
        out = np.empty((self.n, 3))
        kind = self._no_disturbance if nominal else self._kind  # case 1: φ ≡ 0
        c = self.nominal_constants if nominal else self.constants
        truth_batch(t, c, u, kind, self._sine, self._starts, self._ends, self._amps, self._n_edges, out)
        return out

    def _truth_now(self) -> np.ndarray:
        if self._truth_step != self.step:
            self._truth = self._truth_at(self.t_s, self._u_effective)
            self._truth_step = self.step
        return self._truth

    def phi_now(self) -> np.ndarray:
        """φ(t_k) of every run (the truth's φ at sample k)."""
        return self._truth_now()[:, 0].copy()

    def truth_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """K(φ(t_k))·u_eff: the true torques of the rotors' effective PWM at sample k."""
        out = self._truth_now()
        return out[:, 1].copy(), out[:, 2].copy()

    def advance(self, u_theta: np.ndarray, u_psi: np.ndarray) -> np.ndarray:
        """Hold the commands over [t_k, t_{k+1}): saturate, slew-limit, integrate, measure. Returns the mask of
        runs whose state is not finite afterwards (their lanes keep integrating NaN, harmlessly)."""
        u_cmd = self._u_cmd
        u_cmd[:, 0], u_cmd[:, 1] = u_theta, u_psi
        advance_batch(
            self.t_s,
            self.dt_s,
            self.substeps,
            self._x,
            u_cmd,
            self._u_applied,
            self._u_effective,
            self.constants,
            self._friction,
            self._limits,
            self._slew_step,
            self._tau_lag,
            self._kind,
            self._sine,
            self._starts,
            self._ends,
            self._amps,
            self._n_edges,
        )
        self.step += 1
        self._publish()
        return not_finite((self.theta, self.psi, self.theta_dot, self.psi_dot))[0]
