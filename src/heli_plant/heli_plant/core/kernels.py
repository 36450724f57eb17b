"""The sampled plant, compiled: one control period of every run, written once over a run axis.

Per run (plain floats, one function each): the disturbance φ(t) of cases 1–3 (:func:`phi_at`), the
saturation and slew limit of the command (:func:`limit_command`), and ``n`` RK4 steps of eq. (6)
(:func:`heli_common.model.accel`) with the command held and the first-order rotor lag inside the RK4 state
(:func:`integrate_period`). The batch kernel :func:`advance_batch` loops over runs and calls those per-run
functions (numba inlines them: one fused loop, no temporaries); :class:`heli_plant.core.simulator.PlantSimulator`
(plant node, in-process loop) calls the per-run functions for its one run, the batched engine
(:mod:`heli_sim.batched_plant`) calls :func:`advance_batch` for N. So both engines execute the same
instructions and agree bit for bit.

Rotor lag: τ·u̇_eff = U − u_eff per axis, integrated as RK4 states 5 and 6; an axis with τ = 0 uses U
directly and its lag state stays put. Slew limit: U_k = U_{k−1} + clip(U*_k − U_{k−1}, ±rate·Ts) on the
saturated command, once per control period (rate 0: off).

``cache=True`` keeps the compiled code beside this file, so only the first process compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from heli_common.model import accel, input_entries, torques, torques_from_entries
from heli_common.params import clip_pwm

# Disturbance kinds of the kernel (= the case numbers of heli_plant.core.disturbance).
PHI_NONE, PHI_STEPS, PHI_SINUSOID = 1, 2, 3
STEP_EDGE_TOLERANCE_S = 1e-12  # an RK4 stage time this close to a case-2 edge is on the later side
STEP_CONSTANT_MARGIN_S = 1e-9  # a case-2 edge this close to a period makes its φ time-varying


@njit(cache=True)
def phi_at(
    kind: int, amp: float, freq: float, starts: np.ndarray, ends: np.ndarray, amps: np.ndarray, t: float
) -> float:
    """φ(t) [rad]: case 1 zero, case 2 ``amps[i]`` on [starts[i], ends[i]) (edges within 1e-12 s count as
    reached), case 3 amp·sin(2π·freq·t)."""
    if kind == PHI_NONE:
        return 0.0
    if kind == PHI_SINUSOID:
        return amp * math.sin(2.0 * math.pi * freq * t)
    i = np.searchsorted(starts, t + STEP_EDGE_TOLERANCE_S, side="right") - 1
    if i >= 0 and t < ends[i] - STEP_EDGE_TOLERANCE_S:
        return amps[i]
    return 0.0


@njit(cache=True)
def steps_constant_over(starts: np.ndarray, ends: np.ndarray, t_first: float, t_last: float) -> bool:
    """True when no case-2 edge lies in [t_first − 1e-9, t_last + 1e-9]: φ sampled anywhere in the interval is
    :func:`phi_at` of its first time (the edge tolerance of phi_at is far inside that margin)."""
    i = np.searchsorted(starts, t_first + STEP_EDGE_TOLERANCE_S, side="right") - 1
    lo, hi = t_first - STEP_CONSTANT_MARGIN_S, t_last + STEP_CONSTANT_MARGIN_S
    if i >= 0 and lo <= ends[i] <= hi:
        return False
    return not (i + 1 < starts.shape[0] and starts[i + 1] <= hi)


@njit(cache=True)
def limit_command(
    u_th: float,
    u_ps: float,
    prev_th: float,
    prev_ps: float,
    lo_th: float,
    hi_th: float,
    lo_ps: float,
    hi_ps: float,
    slew_step_th: float,
    slew_step_ps: float,
) -> tuple[float, float]:
    """The applied PWM of a period: the command clipped to [lo, hi], then moved from the previous applied
    PWM by at most ``slew_step`` = rate·Ts per rotor (``slew_step`` 0: no slew limit)."""
    a = clip_pwm(u_th, lo_th, hi_th)
    b = clip_pwm(u_ps, lo_ps, hi_ps)
    if slew_step_th > 0.0:
        a = prev_th + clip_pwm(a - prev_th, -slew_step_th, slew_step_th)
    if slew_step_ps > 0.0:
        b = prev_ps + clip_pwm(b - prev_ps, -slew_step_ps, slew_step_ps)
    return a, b


@njit(cache=True)
def _rhs(
    c: np.ndarray,
    b_th: float,
    b_ps: float,
    u_th: float,
    u_ps: float,
    tau_lag_th: float,
    tau_lag_ps: float,
    b_phi: float,
    d_phi: float,
    th: float,
    thd: float,
    psd: float,
    xa: float,
    xb: float,
) -> tuple[float, float, float, float]:
    """(θ̈, ψ̈, u̇_eff,θ, u̇_eff,ψ): eq. (6) driven by the effective PWM through K(φ) (its entries B(φ), D(φ)),
    plus the rotor lags."""
    if tau_lag_th > 0.0:
        ue_th = xa
        dxa = (u_th - xa) / tau_lag_th
    else:
        ue_th = u_th
        dxa = 0.0
    if tau_lag_ps > 0.0:
        ue_ps = xb
        dxb = (u_ps - xb) / tau_lag_ps
    else:
        ue_ps = u_ps
        dxb = 0.0
    t_th, t_ps = torques_from_entries(c, b_phi, d_phi, ue_th, ue_ps)
    a, b = accel(c, b_th, b_ps, t_th, t_ps, th, thd, psd)
    return a, b, dxa, dxb


@njit(cache=True)
def integrate_period(
    t0: float,
    th: float,
    ps: float,
    thd: float,
    psd: float,
    xa: float,
    xb: float,
    dt: float,
    n: int,
    u_th: float,
    u_ps: float,
    c: np.ndarray,
    b_th: float,
    b_ps: float,
    tau_lag_th: float,
    tau_lag_ps: float,
    kind: int,
    amp: float,
    freq: float,
    starts: np.ndarray,
    ends: np.ndarray,
    amps: np.ndarray,
) -> tuple[float, float, float, float, float, float]:
    """``n`` classic RK4 steps of ``dt`` from ``t0`` with the applied PWM (u_th, u_ps) held and φ sampled at
    the stage times t, t + dt/2, t + dt; returns (θ, ψ, θ̇, ψ̇, u_eff,θ state, u_eff,ψ state)."""
    h = 0.5 * dt
    w = dt / 6.0
    # K(φ)'s entries are recomputed only when φ changes between stage times (φ is piecewise constant in
    # cases 1 and 2): the same numbers as input_entries at every stage, without the repeated sin/cos.
    # φ of a case-2 period without an edge is its value at t0 at every stage time (one search, not 3n).
    constant = kind == PHI_NONE or (kind == PHI_STEPS and steps_constant_over(starts, ends, t0, t0 + n * dt))
    phi_const = phi_at(kind, amp, freq, starts, ends, amps, t0)
    phi_last = 0.0
    bl, dl = input_entries(c, phi_last)
    for i in range(n):
        t = t0 + i * dt
        if constant:
            phi0 = phim = phi1 = phi_const
        else:
            phi0 = phi_at(kind, amp, freq, starts, ends, amps, t)
            phim = phi_at(kind, amp, freq, starts, ends, amps, t + h)
            phi1 = phi_at(kind, amp, freq, starts, ends, amps, t + dt)
        if phi0 != phi_last:
            bl, dl = input_entries(c, phi0)
            phi_last = phi0
        b0, d0 = bl, dl
        if phim != phi_last:
            bl, dl = input_entries(c, phim)
            phi_last = phim
        bm, dm = bl, dl
        if phi1 != phi_last:
            bl, dl = input_entries(c, phi1)
            phi_last = phi1
        b1_, d1_ = bl, dl
        a1, b1, p1, q1 = _rhs(c, b_th, b_ps, u_th, u_ps, tau_lag_th, tau_lag_ps, b0, d0, th, thd, psd, xa, xb)
        th2, thd2, psd2, xa2, xb2 = th + h * thd, thd + h * a1, psd + h * b1, xa + h * p1, xb + h * q1
        a2, b2, p2, q2 = _rhs(c, b_th, b_ps, u_th, u_ps, tau_lag_th, tau_lag_ps, bm, dm, th2, thd2, psd2, xa2, xb2)
        th3, thd3, psd3, xa3, xb3 = th + h * thd2, thd + h * a2, psd + h * b2, xa + h * p2, xb + h * q2
        a3, b3, p3, q3 = _rhs(c, b_th, b_ps, u_th, u_ps, tau_lag_th, tau_lag_ps, bm, dm, th3, thd3, psd3, xa3, xb3)
        th4, thd4, psd4, xa4, xb4 = th + dt * thd3, thd + dt * a3, psd + dt * b3, xa + dt * p3, xb + dt * q3
        a4, b4, p4, q4 = _rhs(c, b_th, b_ps, u_th, u_ps, tau_lag_th, tau_lag_ps, b1_, d1_, th4, thd4, psd4, xa4, xb4)
        th, ps, thd, psd, xa, xb = (
            th + w * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4),
            ps + w * (psd + 2.0 * psd2 + 2.0 * psd3 + psd4),
            thd + w * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            psd + w * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            xa + w * (p1 + 2.0 * p2 + 2.0 * p3 + p4),
            xb + w * (q1 + 2.0 * q2 + 2.0 * q3 + q4),
        )
    return th, ps, thd, psd, xa, xb


@njit(cache=True)
def effective_pwm(u_applied: float, lag_state: float, tau_lag: float) -> float:
    """The PWM whose thrust enters eq. (6): the lag state where the axis lags, else the applied PWM."""
    return lag_state if tau_lag > 0.0 else u_applied


@njit(cache=True)
def advance_batch(
    t0: float,
    dt: float,
    n: int,
    x: np.ndarray,
    u_cmd: np.ndarray,
    u_applied: np.ndarray,
    u_effective: np.ndarray,
    c: np.ndarray,
    friction: np.ndarray,
    limits: np.ndarray,
    slew_step: np.ndarray,
    tau_lag: np.ndarray,
    kind: np.ndarray,
    sine: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    amps: np.ndarray,
    n_edges: np.ndarray,
) -> None:
    """One control period of N runs, in place: x (N, 6) = (θ, ψ, θ̇, ψ̇, lag states), ``u_applied`` (N, 2)
    the last applied PWM (in: previous period's, out: this one's), ``u_effective`` (N, 2) out; per run the
    model constants of eq. (6) ``c`` (N, 8) (:func:`heli_common.model.model_constants`), the friction (N, 2),
    limits (N, 4) = (lo θ, hi θ, lo ψ, hi ψ), slew steps (N, 2), lag constants (N, 2), the disturbance
    (kind (N,), sine (N, 2) = (amplitude, frequency), case-2 steps padded to (N, M) with ``n_edges`` (N,)
    valid entries)."""
    for r in range(x.shape[0]):
        a, b = limit_command(
            u_cmd[r, 0],
            u_cmd[r, 1],
            u_applied[r, 0],
            u_applied[r, 1],
            limits[r, 0],
            limits[r, 1],
            limits[r, 2],
            limits[r, 3],
            slew_step[r, 0],
            slew_step[r, 1],
        )
        m = n_edges[r]
        th, ps, thd, psd, xa, xb = integrate_period(
            t0,
            x[r, 0],
            x[r, 1],
            x[r, 2],
            x[r, 3],
            x[r, 4],
            x[r, 5],
            dt,
            n,
            a,
            b,
            c[r],
            friction[r, 0],
            friction[r, 1],
            tau_lag[r, 0],
            tau_lag[r, 1],
            kind[r],
            sine[r, 0],
            sine[r, 1],
            starts[r, :m],
            ends[r, :m],
            amps[r, :m],
        )
        x[r, 0], x[r, 1], x[r, 2], x[r, 3], x[r, 4], x[r, 5] = th, ps, thd, psd, xa, xb
        u_applied[r, 0], u_applied[r, 1] = a, b
        u_effective[r, 0] = effective_pwm(a, xa, tau_lag[r, 0])
        u_effective[r, 1] = effective_pwm(b, xb, tau_lag[r, 1])


@njit(cache=True)
def truth_batch(
    t: float,
    c: np.ndarray,
    u_effective: np.ndarray,
    kind: np.ndarray,
    sine: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    amps: np.ndarray,
    n_edges: np.ndarray,
    out: np.ndarray,
) -> None:
    """φ(t) and the torques K(φ(t))·u_eff of N runs into ``out`` (N, 3) = (φ, τ_θ, τ_ψ), K of each run's
    constants ``c`` (N, 8)."""
    for r in range(out.shape[0]):
        m = n_edges[r]
        phi = phi_at(kind[r], sine[r, 0], sine[r, 1], starts[r, :m], ends[r, :m], amps[r, :m], t)
        out[r, 0] = phi
        out[r, 1], out[r, 2] = torques(c[r], u_effective[r, 0], u_effective[r, 1], phi)


__all__ = [
    "PHI_NONE",
    "PHI_SINUSOID",
    "PHI_STEPS",
    "advance_batch",
    "effective_pwm",
    "input_entries",
    "integrate_period",
    "limit_command",
    "phi_at",
    "truth_batch",
]
