"""The controller's arithmetic, compiled and written once over a run axis: feedforward (25) + GPI (26) with
conditional-integration anti-windup.

Structure (the pattern a new controller follows, e.g. PID or LQR):

1. **Per-run functions** of plain floats (``@njit``): here :func:`gpi_output` (26), :func:`gpi_increments`
   (the exact-ZOH integrators), :func:`feedforward_torques` (25), :func:`integrator_update` (every
   controller's integrators with conditional-integration anti-windup; a ufunc, so the array laws of PID and
   LQR call it too), :func:`input_sensitivity` and :func:`feedforward_gpi_step`, the
   whole law of one run for one sample: (settings, state, measurement, reference, estimate) → (command,
   next state). The settings (gains, limits, flags) are arguments read every call, never compiled-in
   constants, so a live parameter change takes effect at the next step.
2. **A batch kernel** (:func:`feedforward_gpi_batch`): ``for r in range(N)`` calling the per-run function
   on row r of (N, …) arrays, writing the results in place — numba inlines the call, one fused loop.
3. **Two thin callers**: the scalar :class:`heli_controller.core.controller.Controller` (controller node,
   in-process loop) calls the per-run function with its config's floats; the batched engine
   (:class:`heli_sim.batched_control.BatchedController`) packs the runs' settings into arrays once and calls
   the batch kernel per step. Both execute the same instructions: bitwise the same commands.

Packed layouts used by the batch kernel: ``gains`` (N, 8) = θ (K3, K2, K1, K0), ψ (K3, K2, K1, K0);
``limits`` (N, 4) = (U_θ min, U_θ max, U_ψ min, U_ψ max); ``integrators`` (N, 4) = θ (I1, I2), ψ (I1, I2);
``ref`` (N, 6) = θ*, θ̇*, θ̈*, ψ*, ψ̇*, ψ̈*; ``out`` (N, 8) = U_θ, U_ψ, V_θ, V_ψ, U_θ unsat, U_ψ unsat,
e_θ, e_ψ.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, vectorize

from heli_common.model import K_PP as _A
from heli_common.model import K_YY as _D
from heli_common.model import (
    centripetal_torque,
    coriolis_torque,
    gravity_torque,
    nominal_determinant,
    pitch_inertia,
    solve_nominal,
    yaw_inertia,
)
from heli_common.params import PwmLimits, clip_pwm

OUT_FIELDS = ("u_theta", "u_psi", "v_theta", "v_psi", "u_theta_unsat", "u_psi_unsat", "e_theta", "e_psi")


@njit(cache=True)
def gpi_output(
    k3: float, k2: float, k1: float, k0: float, i1: float, i2: float, e: float, e_dot: float, acc: float
) -> float:
    """V of eq. (26): γ̈* − K3 ê̇ − K2 e − K1 I1 − K0 I2."""
    return acc - k3 * e_dot - k2 * e - k1 * i1 - k0 * i2


@njit(cache=True)
def gpi_increments(ts: float, i1: float, e: float) -> tuple[float, float]:
    """(ΔI1, ΔI2) of the exact zero-order-hold integrators with e held over Ts: (Ts e, Ts I1 + Ts²/2 e)."""
    return ts * e, ts * i1 + 0.5 * ts * ts * e


@njit(cache=True)
def feedforward_torques(
    c: np.ndarray,
    sin_theta: float,
    cos_theta: float,
    v_theta: float,
    v_psi: float,
    beta_theta: float,
    beta_psi: float,
    vel_theta: float,
    vel_psi: float,
    velocity_terms: bool,
) -> tuple[float, float]:
    """Right-hand side of (25) with φ = 0: inertia·V + gravity, plus (``velocity_terms``, the paper's scheme)
    the friction estimates and the Coriolis/centripetal terms in the estimated velocities."""
    tau_th = pitch_inertia(c) * v_theta + gravity_torque(c, cos_theta)
    tau_ps = yaw_inertia(c, cos_theta) * v_psi
    if velocity_terms:
        sc = sin_theta * cos_theta
        tau_th = tau_th + (beta_theta + centripetal_torque(c, sc, vel_psi))
        tau_ps = tau_ps + (beta_psi - coriolis_torque(c, sc, vel_theta, vel_psi))
    return tau_th, tau_ps


@vectorize(cache=True)
def integrator_update(i: float, di: float, u_unsat: float, lo: float, hi: float, du: float, anti_windup: bool) -> float:
    """I + ΔI, the integrator of the next step — or I kept (conditional-integration anti-windup) when
    ``anti_windup`` and the update, whose effect on U is ``du``, would push a saturated U (``u_unsat`` beyond
    [lo, hi]) further into its limit. The one update of every controller's integrators: the GPI kernel's I1 and
    I2 (:func:`feedforward_gpi_step`), :func:`heli_controller.core.pid.pid_law`,
    :func:`heli_controller.core.lqr.lqr_law`. A compiled ufunc: per run in a compiled caller, elementwise on
    (N,) arrays."""
    if anti_windup and ((u_unsat > hi and du > 0.0) or (u_unsat < lo and du < 0.0)):
        return i
    return i + di


# The numpy ufunc behind integrator_update (float64 loop compiled at import) for the Python callers
# (:func:`error_integrals_next`): no DUFunc wrapper checks per call (see heli_common.params.CLIP_PWM_UFUNC).
integrator_update.add("float64(float64, float64, float64, float64, float64, float64, boolean)")
INTEGRATOR_UPDATE_UFUNC = integrator_update.ufunc


def error_integrals_next(
    limits: PwmLimits,
    ts_s: float,
    e: tuple[Any, Any],
    integrals: tuple[Any, Any],
    u_unsat: tuple[Any, Any],
    gains: tuple[Any, Any],
    anti_windup: bool,
) -> tuple[Any, Any]:
    """(I_θ, I_ψ) of the next step of a law with error integrals I_{k+1} = I_k + Ts e_k whose command moves
    by −gain·I (PID: ∂U/∂τ·Ki, LQR: the integral's gain): :func:`integrator_update` of each axis, the
    update's effect on U being −gain·Ts·e; every argument per axis a float or an (N,) array (the PID and LQR
    laws, plain Python)."""
    bounds = ((limits.u_theta_min_pwm, limits.u_theta_max_pwm), (limits.u_psi_min_pwm, limits.u_psi_max_pwm))
    i_theta, i_psi = (
        INTEGRATOR_UPDATE_UFUNC(i, ts_s * err, u, lo, hi, -k * ts_s * err, anti_windup)
        for i, err, u, (lo, hi), k in zip(integrals, e, u_unsat, bounds, gains, strict=True)
    )
    return i_theta, i_psi


@njit(cache=True)
def input_sensitivity(c: np.ndarray, cos_theta: float) -> tuple[float, float]:
    """(∂U_θ/∂V_θ, ∂U_ψ/∂V_ψ) of the feedforward (25), ignoring the cross-coupling of K(0): k_yy·J_p/det,
    k_pp·J_y(θ)/det — the sign tells the anti-windup which way an integrator update pushes each input."""
    det = nominal_determinant(c)
    return c[_D] * pitch_inertia(c) / det, c[_A] * yaw_inertia(c, cos_theta) / det


@njit(cache=True)
def feedforward_gpi_step(
    c: np.ndarray,
    ts: float,
    k3_th: float,
    k2_th: float,
    k1_th: float,
    k0_th: float,
    k3_ps: float,
    k2_ps: float,
    k1_ps: float,
    k0_ps: float,
    lo_th: float,
    hi_th: float,
    lo_ps: float,
    hi_ps: float,
    anti_windup: bool,
    velocity_terms: bool,
    i1_th: float,
    i2_th: float,
    i1_ps: float,
    i2_ps: float,
    theta: float,
    psi: float,
    ref_th: float,
    ref_th_dot: float,
    ref_th_acc: float,
    ref_ps: float,
    ref_ps_dot: float,
    ref_ps_acc: float,
    vel_th: float,
    vel_ps: float,
    beta_th: float,
    beta_ps: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float, float]:
    """One sample of one run: (U_θ, U_ψ, V_θ, V_ψ, U_θ unsat, U_ψ unsat, e_θ, e_ψ, I1_θ, I2_θ, I1_ψ, I2_ψ)
    — the command of (25)/(26), clipped to the limits, and the integrators of the next step (frozen on an
    axis whose saturated command their update would push further, when ``anti_windup``)."""
    e_th = theta - ref_th
    e_ps = psi - ref_ps
    v_th = gpi_output(k3_th, k2_th, k1_th, k0_th, i1_th, i2_th, e_th, vel_th - ref_th_dot, ref_th_acc)
    v_ps = gpi_output(k3_ps, k2_ps, k1_ps, k0_ps, i1_ps, i2_ps, e_ps, vel_ps - ref_ps_dot, ref_ps_acc)
    sin_th = math.sin(theta)
    cos_th = math.cos(theta)
    tau_th, tau_ps = feedforward_torques(
        c, sin_th, cos_th, v_th, v_ps, beta_th, beta_ps, vel_th, vel_ps, velocity_terms
    )
    uu_th, uu_ps = solve_nominal(c, tau_th, tau_ps)
    u_th = clip_pwm(uu_th, lo_th, hi_th)
    u_ps = clip_pwm(uu_ps, lo_ps, hi_ps)
    d1_th, d2_th = gpi_increments(ts, i1_th, e_th)
    d1_ps, d2_ps = gpi_increments(ts, i1_ps, e_ps)
    # the effect of the update on U: ∂U/∂V times the change of V, −K1 ΔI1 − K0 ΔI2 (I1 and I2 freeze together)
    sens_th, sens_ps = input_sensitivity(c, cos_th)
    du_th = sens_th * (-k1_th * d1_th - k0_th * d2_th)
    du_ps = sens_ps * (-k1_ps * d1_ps - k0_ps * d2_ps)
    return (
        u_th,
        u_ps,
        v_th,
        v_ps,
        uu_th,
        uu_ps,
        e_th,
        e_ps,
        integrator_update(i1_th, d1_th, uu_th, lo_th, hi_th, du_th, anti_windup),
        integrator_update(i2_th, d2_th, uu_th, lo_th, hi_th, du_th, anti_windup),
        integrator_update(i1_ps, d1_ps, uu_ps, lo_ps, hi_ps, du_ps, anti_windup),
        integrator_update(i2_ps, d2_ps, uu_ps, lo_ps, hi_ps, du_ps, anti_windup),
    )


@njit(cache=True)
def feedforward_gpi_batch(
    c: np.ndarray,
    ts: float,
    gains: np.ndarray,
    limits: np.ndarray,
    anti_windup: np.ndarray,
    velocity_terms: bool,
    integrators: np.ndarray,
    theta: np.ndarray,
    psi: np.ndarray,
    ref: np.ndarray,
    vel_th: np.ndarray,
    vel_ps: np.ndarray,
    beta_th: np.ndarray,
    beta_ps: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`feedforward_gpi_step` for N runs (layouts in the module docstring); ``integrators`` advance in
    place, the command fields go to ``out``."""
    for r in range(theta.shape[0]):
        g = gains[r]
        lim = limits[r]
        s = integrators[r]
        q = ref[r]
        res = feedforward_gpi_step(
            c,
            ts,
            g[0],
            g[1],
            g[2],
            g[3],
            g[4],
            g[5],
            g[6],
            g[7],
            lim[0],
            lim[1],
            lim[2],
            lim[3],
            anti_windup[r],
            velocity_terms,
            s[0],
            s[1],
            s[2],
            s[3],
            theta[r],
            psi[r],
            q[0],
            q[1],
            q[2],
            q[3],
            q[4],
            q[5],
            vel_th[r],
            vel_ps[r],
            beta_th[r],
            beta_ps[r],
        )
        for j in range(8):
            out[r, j] = res[j]
        s[0], s[1], s[2], s[3] = res[8], res[9], res[10], res[11]
