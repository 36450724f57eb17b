"""The baseline controllers ``pid`` and ``lqr`` for N runs at once: the batched engine calls the same law
functions as the scalar controllers (:func:`heli_controller.core.pid.pid_law`,
:func:`heli_controller.core.lqr.lqr_law`, written once over a run axis), with arrays of shape (N,).

All runs of one batched baseline share the controller, its options and PWM limits (part of the batch key,
:func:`heli_sim.batched.batch_key`); the references are evaluated as for the GPI
(:class:`heli_sim.batched_control.BatchedReference`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from heli_common import model
from heli_common.params import HeliParams, PwmLimits
from heli_controller.core.lqr import gain_schedule, lqr_law
from heli_controller.core.pid import pid_axis_gains, pid_law
from heli_controller.core.reference import ReferenceConfig
from heli_sim.batched_control import BatchedReference, ControlStep

BATCHED_BASELINES = ("pid", "lqr")


class BatchedBaseline:
    """``pid`` or ``lqr`` for N runs (the same options and limits for all of them)."""

    def __init__(
        self,
        name: str,
        options: Mapping[str, Any],
        limits: PwmLimits,
        ts_s: float,
        references: Sequence[ReferenceConfig],
        params: HeliParams,
    ) -> None:
        if name not in BATCHED_BASELINES:
            raise ValueError(f"no batched form of controller {name!r}; batched: {list(BATCHED_BASELINES)}")
        self.name, self.params, self.limits, self.ts_s = name, params, limits, ts_s
        self.anti_windup = bool(options["anti_windup"])
        n = self.n = len(references)
        self.reference = BatchedReference(list(references), n)
        if name == "pid":
            self.g_theta, self.g_psi = pid_axis_gains(params, options["omega_theta_rad_s"], options["omega_psi_rad_s"])
        else:
            self.schedule = gain_schedule(params, ts_s, dict(options))
        self._constants = params.constants  # eq. (6)'s constants: the gravity torque of heli_common.model
        self.i_theta = np.zeros(n)
        self.i_psi = np.zeros(n)
        self._zero = np.zeros(n)

    def step(
        self,
        t_s: float,
        theta: np.ndarray,
        psi: np.ndarray,
        tau_theta_nom: np.ndarray,
        tau_psi_nom: np.ndarray,
        estimate: tuple[np.ndarray, ...] | None,
    ) -> ControlStep:
        """Command(k), Tracking(k) from Measurement(k) and Estimate(k) = (β̂θ, β̂ψ, θ̇̂, ψ̇̂)."""
        del tau_theta_nom, tau_psi_nom
        assert estimate is not None
        _beta_th, _beta_ps, vel_th, vel_ps = estimate
        # θ*, θ̇*, θ̈*, ψ*, ψ̇*, ψ̈*: floats when the runs share their reference (the law then takes the
        # scalar controller's path for the reference terms — the same numbers in every run, fewer array
        # operations per step), else (N,) arrays
        ref: tuple[Any, ...] | None = self.reference.shared(t_s)
        if ref is None:
            ref = tuple(self.reference.at(t_s).T.copy())
        th_pos, th_vel, _th_acc, ps_pos, ps_vel, _ps_acc = ref
        e_th = theta - th_pos
        e_ps = psi - ps_pos
        if self.name == "pid":
            u_th, u_ps, uu_th, uu_ps, self.i_theta, self.i_psi = pid_law(
                self.params,
                self.limits,
                self.ts_s,
                model.gravity_torque_batch(self._constants, np.cos(theta)),
                e_th,
                e_ps,
                vel_th - th_vel,
                vel_ps - ps_vel,
                self.i_theta,
                self.i_psi,
                self.g_theta,
                self.g_psi,
                self.anti_windup,
            )
        else:
            x = (e_th, e_ps, vel_th - th_vel, vel_ps - ps_vel, self.i_theta, self.i_psi)
            u_th, u_ps, uu_th, uu_ps, self.i_theta, self.i_psi = lqr_law(
                self.params, self.limits, self.ts_s, self.schedule.at(th_pos), th_pos, x, self.anti_windup
            )
        return ControlStep(u_th, u_ps, self._zero, self._zero, uu_th, uu_ps, ref, e_th, e_ps, vel_th, vel_ps)
