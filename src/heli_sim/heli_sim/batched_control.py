"""The feedforward-GPI controller (both schemes) and the integral reconstructor for N runs at once: the batch
callers of the compiled kernels :func:`heli_controller.core.kernels.feedforward_gpi_batch` and
:func:`heli_common.reconstructor.reconstructor_batch`, the same per-run functions the scalar
:class:`heli_controller.core.controller.Controller` and :class:`heli_common.reconstructor.IntegralReconstructor`
call (no arithmetic of their own).

Per-run settings (gains, PWM limits, anti-windup, the reconstructor's constants of integration) are packed
into arrays once; the references of Table 3 are evaluated with the scalar :func:`evaluate_reference` once per
step for every distinct reference configuration of the batch. All runs of one batched controller share one
scheme (the batch is split by scheme, :mod:`heli_sim.batched`).

A new controller plugs in the same way: a per-run ``@njit`` law and its batch loop in
``heli_controller.core.kernels`` (or a module beside it), the scalar controller calling the per-run law, and a
class here with ``step(t_s, theta, psi, tau_theta_nom, tau_psi_nom, estimate) -> ControlStep`` calling the
batch loop, chosen by scheme where :func:`heli_sim.batched.run_batch` builds the controller
(docs/decisions.md#one-model-many-engines).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.reconstructor import reconstructor_batch
from heli_common.schemes import SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_controller.core.controller import ControllerConfig
from heli_controller.core.kernels import feedforward_gpi_batch
from heli_controller.core.reference import ReferenceConfig, evaluate_reference


class BatchedReconstructor:
    """:class:`heli_common.reconstructor.IntegralReconstructor` for N runs (consecutive steps from step 0)."""

    def __init__(self, params: HeliParams, ts_s: float, theta_dot0: np.ndarray, psi_dot0: np.ndarray) -> None:
        self.params = params
        self.ts_s = ts_s
        self._v0 = np.ascontiguousarray(np.stack((np.asarray(theta_dot0, float), np.asarray(psi_dot0, float)), axis=1))
        self._state = np.zeros((len(self._v0), 5))
        self._out = np.zeros((len(self._v0), 2))
        self._started = False

    def update(
        self, theta: np.ndarray, tau_theta_nom: np.ndarray, tau_psi_nom: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(θ̇_rec, ψ̇_rec) of Measurement(k) (θ and the nominal torques), fresh arrays."""
        reconstructor_batch(
            self.params.constants,
            self.ts_s,
            self._started,
            self._state,
            self._v0,
            theta,
            tau_theta_nom,
            tau_psi_nom,
            self._out,
        )
        self._started = True
        return self._out[:, 0].copy(), self._out[:, 1].copy()


@dataclass
class ControlStep:
    """Command(k) and Tracking(k) of every run (the fields of :mod:`heli_common.signals`), and the
    velocities that entered ê̇ of eq. (26)."""

    u_theta: np.ndarray
    u_psi: np.ndarray
    v_theta: np.ndarray
    v_psi: np.ndarray
    u_theta_unsat: np.ndarray
    u_psi_unsat: np.ndarray
    ref: tuple[Any, ...]  # θ*, θ̇*, θ̈*, ψ*, ψ̇*, ψ̈*: (N,) arrays, or floats shared by every run
    e_theta: np.ndarray
    e_psi: np.ndarray
    velocity_theta: np.ndarray
    velocity_psi: np.ndarray


class BatchedReference:
    """Table 3 references of every run at t_k, from the scalar :func:`evaluate_reference` (one call per
    distinct :class:`ReferenceConfig` per step)."""

    def __init__(self, configs: Sequence[ReferenceConfig], n: int) -> None:
        groups: dict[ReferenceConfig, list[int]] = {}
        for i, c in enumerate(configs):
            groups.setdefault(c, []).append(i)
        self.n = n
        self.single = configs[0] if len(groups) == 1 else None
        self.groups = [(c, np.array(idx, dtype=np.intp)) for c, idx in groups.items()]

        self._out = np.empty((n, 6))

    def shared(self, t_s: float) -> tuple[float, float, float, float, float, float] | None:
        """θ*, θ̇*, θ̈*, ψ*, ψ̇*, ψ̈* at t_s as floats when every run of the batch has the same reference (a
        tuning trial, a sweep over plants), else None: the values :meth:`at` puts in every row."""
        if self.single is None:
            return None
        th, ps = evaluate_reference(self.single, t_s)
        return th.pos_rad, th.vel_rad_s, th.acc_rad_s2, ps.pos_rad, ps.vel_rad_s, ps.acc_rad_s2

    def at(self, t_s: float) -> np.ndarray:
        """(N, 6) = θ*, θ̇*, θ̈*, ψ*, ψ̇*, ψ̈* of every run at t_s."""
        for config, idx in self.groups:
            th, ps = evaluate_reference(config, t_s)
            self._out[idx] = (th.pos_rad, th.vel_rad_s, th.acc_rad_s2, ps.pos_rad, ps.vel_rad_s, ps.acc_rad_s2)
        return self._out


class BatchedController:
    """:class:`heli_controller.core.controller.Controller` for N runs of one scheme."""

    def __init__(self, configs: Sequence[ControllerConfig], params: HeliParams) -> None:
        schemes = {c.scheme for c in configs}
        if len(schemes) != 1:
            raise ValueError(f"a batched controller runs one scheme, got {sorted(schemes)}")
        ts = {c.ts_s for c in configs}
        if len(ts) != 1:
            raise ValueError("a batched controller runs one Ts")
        self.scheme = schemes.pop()
        self.ts_s = ts.pop()
        self.params = params
        n = self.n = len(configs)
        self._gains = np.array(
            [[getattr(g, f) for g in (c.theta_gains, c.psi_gains) for f in ("k3", "k2", "k1", "k0")] for c in configs]
        )
        self._limits = np.array(
            [
                [
                    c.pwm_limits.u_theta_min_pwm,
                    c.pwm_limits.u_theta_max_pwm,
                    c.pwm_limits.u_psi_min_pwm,
                    c.pwm_limits.u_psi_max_pwm,
                ]
                for c in configs
            ]
        )
        self._anti_windup = np.array([c.anti_windup for c in configs], dtype=np.bool_)
        self.reference = BatchedReference([c.reference for c in configs], n)
        self.reconstructor = None
        if self.scheme == SCHEME_INTEGRAL_RECONSTRUCTOR:
            self.reconstructor = BatchedReconstructor(
                params,
                self.ts_s,
                np.array([c.theta_dot0_rad_s for c in configs]),
                np.array([c.psi_dot0_rad_s for c in configs]),
            )
        self._integrators = np.zeros((n, 4))
        self._out = np.zeros((n, 8))
        self._zeros = np.zeros(n)

    def step(
        self,
        t_s: float,
        theta: np.ndarray,
        psi: np.ndarray,
        tau_theta_nom: np.ndarray,
        tau_psi_nom: np.ndarray,
        estimate: tuple[np.ndarray, ...] | None,
    ) -> ControlStep:
        """Command(k), Tracking(k) from Measurement(k) (θ, ψ, nominal torques) and, in scheme
        ``feedforward_estimates``, Estimate(k) = (β̂θ, β̂ψ, θ̇̂, ψ̇̂)."""
        ref = self.reference.at(t_s)
        if self.reconstructor is not None:
            vel_th, vel_ps = self.reconstructor.update(theta, tau_theta_nom, tau_psi_nom)
            beta_th = beta_ps = self._zeros
        else:
            assert estimate is not None
            beta_th, beta_ps, vel_th, vel_ps = estimate
        out = self._out
        feedforward_gpi_batch(
            self.params.constants,
            self.ts_s,
            self._gains,
            self._limits,
            self._anti_windup,
            self.reconstructor is None,
            self._integrators,
            theta,
            psi,
            ref,
            vel_th,
            vel_ps,
            beta_th,
            beta_ps,
            out,
        )
        u_th, u_ps, v_th, v_ps, uu_th, uu_ps, e_th, e_ps = out.T.copy()  # one copy, eight (N,) rows
        refs = tuple(ref.T.copy())
        return ControlStep(u_th, u_ps, v_th, v_ps, uu_th, uu_ps, refs, e_th, e_ps, vel_th, vel_ps)
