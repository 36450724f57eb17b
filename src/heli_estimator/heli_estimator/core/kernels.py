"""The classical estimators' recursions, compiled and written once over a run axis: backward difference,
Levant's differentiator, the Kalman filter.

Same pattern as :mod:`heli_plant.core.kernels` and :mod:`heli_controller.core.kernels`: a per-run function of
plain floats (one axis, one sample), and a batch kernel that loops over N runs calling it on rows of
(N, …) state arrays in place. The scalar estimators (:mod:`heli_estimator.core.difference`,
:mod:`~heli_estimator.core.levant`, :mod:`~heli_estimator.core.kalman`: estimator node, in-process loop) call
the per-run functions; the batched engine (:mod:`heli_sim.batched_estimators`) calls the batch kernels. A
restart (the first sample, or a step gap in the scalar estimators) is the same per-run path in both.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from heli_common.model import accel, pitch_inertia, yaw_inertia

# --------------------------------------------------------------------------------------- backward difference


@njit(cache=True)
def backward_difference(z: float, z_last: float, ts: float) -> float:
    """(γ_k − γ_{k−1}) / Ts."""
    return (z - z_last) / ts


@njit(cache=True)
def backward_difference_batch(
    restart: bool, last: np.ndarray, theta: np.ndarray, psi: np.ndarray, ts: float, out: np.ndarray
) -> None:
    """N runs: ``last`` (N, 2) the previous angles (replaced by these), ``out`` (N, 2) the velocities (0 on a
    restart)."""
    for r in range(theta.shape[0]):
        if restart:
            out[r, 0] = 0.0
            out[r, 1] = 0.0
        else:
            out[r, 0] = backward_difference(theta[r], last[r, 0], ts)
            out[r, 1] = backward_difference(psi[r], last[r, 1], ts)
        last[r, 0], last[r, 1] = theta[r], psi[r]


# ---------------------------------------------------------------------------------------------------- Levant


@njit(cache=True)
def levant_step(
    z0: float, z1: float, f0: float, f: float, h: float, substeps: int, c0: float, c1: float
) -> tuple[float, float]:
    """One sample of the super-twisting differentiator on the first-order hold from f0 to f: ``substeps``
    Euler steps of h of ż₀ = c0·|e|^½ sign e + z₁, ż₁ = c1·sign e (e = z₀ − f(t); c0 = −λ₀ L^½, c1 = −λ₁ L)."""
    df = f - f0
    for i in range(1, substeps + 1):
        e = z0 - (f0 + df * i / substeps)
        s = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
        z0 = z0 + h * (c0 * math.sqrt(abs(e)) * s + z1)
        z1 = z1 + h * (c1 * s)
    return z0, z1


@njit(cache=True)
def levant_batch(
    restart: bool,
    state: np.ndarray,
    theta: np.ndarray,
    psi: np.ndarray,
    h: float,
    substeps: int,
    gains: np.ndarray,
    out: np.ndarray,
) -> None:
    """N runs: ``state`` (N, 6) = θ (z₀, z₁, f), ψ (z₀, z₁, f) in place, ``gains`` (4,) = θ (c0, c1), ψ (c0, c1);
    ``out`` (N, 2) = (z₁,θ, z₁,ψ). A restart sets z₀ = f, z₁ = 0."""
    for r in range(theta.shape[0]):
        for a in range(2):
            f = theta[r] if a == 0 else psi[r]
            j = 3 * a
            if restart:
                z0, z1 = f, 0.0
            else:
                z0, z1 = levant_step(
                    state[r, j], state[r, j + 1], state[r, j + 2], f, h, substeps, gains[2 * a], gains[2 * a + 1]
                )
            state[r, j], state[r, j + 1], state[r, j + 2] = z0, z1, f
            out[r, a] = z1


# ---------------------------------------------------------------------------------------------------- Kalman


@njit(cache=True)
def zoh_entries(damping: float, ts: float) -> tuple[float, float, float, float]:
    """(Φ₀₁, Φ₁₁, Γ₀, Γ₁) of ẋ = [[0, 1], [0, −b]] x + [0, 1]ᵀ a with a held over Ts (Φ₀₀ = 1, Φ₁₀ = 0;
    b·Ts < 1e-9: the double integrator)."""
    if damping * ts < 1e-9:
        return ts, 1.0, 0.5 * ts * ts, ts
    e = math.exp(-damping * ts)
    g1 = (1.0 - e) / damping
    return g1, e, (ts - g1) / damping, g1


@njit(cache=True)
def kalman_start(z: float, r: float, velocity_var: float) -> tuple[float, float, float, float, float, float]:
    """x = (z, 0), P = diag(R, σ_v²) as (x₀, x₁, P₀₀, P₀₁, P₁₀, P₁₁)."""
    return z, 0.0, r, 0.0, 0.0, velocity_var


@njit(cache=True)
def kalman_step(
    x0: float,
    x1: float,
    p00: float,
    p01: float,
    p10: float,
    p11: float,
    z: float,
    damping: float,
    acc: float,
    ts: float,
    q00: float,
    q01: float,
    q10: float,
    q11: float,
    r: float,
) -> tuple[float, float, float, float, float, float]:
    """Predict over one period with the held acceleration input (x ← Φx + Γa, P ← ΦPΦᵀ + Q), then update with
    the sample z (K = P[:, 0] / (P₀₀ + R), x ← x + K (z − x₀), P ← P − K P[0, :])."""
    g, e, gam0, gam1 = zoh_entries(damping, ts)
    px0 = x0 + g * x1 + gam0 * acc
    px1 = e * x1 + gam1 * acc
    a00, a01 = p00 + g * p10, p01 + g * p11
    a10, a11 = e * p10, e * p11
    n00 = a00 + a01 * g + q00
    n01 = a01 * e + q01
    n10 = a10 + a11 * g + q10
    n11 = a11 * e + q11
    s = n00 + r
    k0, k1 = n00 / s, n10 / s
    innovation = z - px0
    return px0 + k0 * innovation, px1 + k1 * innovation, n00 - k0 * n00, n01 - k0 * n01, n10 - k1 * n00, n11 - k1 * n01


@njit(cache=True)
def kalman_inputs(
    c: np.ndarray,
    b_theta: float,
    b_psi: float,
    theta: float,
    theta_dot: float,
    psi_dot: float,
    tau_theta: float,
    tau_psi: float,
) -> tuple[float, float, float, float]:
    """(a_θ, b_θ / J_p, a_ψ, b_ψ / J_y(θ)): the known acceleration inputs — eq. (6) without friction
    (:func:`heli_common.model.accel` with B = 0) at the previous estimate — and the damping of each axis."""
    a_th, a_ps = accel(c, 0.0, 0.0, tau_theta, tau_psi, theta, theta_dot, psi_dot)
    return a_th, b_theta / pitch_inertia(c), a_ps, b_psi / yaw_inertia(c, math.cos(theta))


@njit(cache=True)
def kalman_run(
    c: np.ndarray,
    b_theta: float,
    b_psi: float,
    ts: float,
    q: np.ndarray,
    r_theta: float,
    r_psi: float,
    velocity_var: float,
    restart: bool,
    s: np.ndarray,
    theta: float,
    psi: float,
    tau_theta: float,
    tau_psi: float,
) -> None:
    """Sample k of one run, both axes, state ``s`` (12,) = θ (x₀, x₁, P₀₀, P₀₁, P₁₀, P₁₁), ψ (…) in place;
    ``q`` (2, 4) the two axes' Q (row-major). ``restart``: start from this sample."""
    if restart:
        s[0], s[1], s[2], s[3], s[4], s[5] = kalman_start(theta, r_theta, velocity_var)
        s[6], s[7], s[8], s[9], s[10], s[11] = kalman_start(psi, r_psi, velocity_var)
        return
    a_th, d_th, a_ps, d_ps = kalman_inputs(c, b_theta, b_psi, s[0], s[1], s[7], tau_theta, tau_psi)
    s[0], s[1], s[2], s[3], s[4], s[5] = kalman_step(
        s[0], s[1], s[2], s[3], s[4], s[5], theta, d_th, a_th, ts, q[0, 0], q[0, 1], q[0, 2], q[0, 3], r_theta
    )
    s[6], s[7], s[8], s[9], s[10], s[11] = kalman_step(
        s[6], s[7], s[8], s[9], s[10], s[11], psi, d_ps, a_ps, ts, q[1, 0], q[1, 1], q[1, 2], q[1, 3], r_psi
    )


@njit(cache=True)
def kalman_batch(
    c: np.ndarray,
    b_theta: float,
    b_psi: float,
    ts: float,
    q: np.ndarray,
    r: np.ndarray,
    velocity_var: float,
    restart: bool,
    state: np.ndarray,
    theta: np.ndarray,
    psi: np.ndarray,
    tau_theta: np.ndarray,
    tau_psi: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`kalman_run` for N runs: ``state`` (N, 12), ``r`` (N, 2); ``out`` (N, 2) = (θ̇̂, ψ̇̂)."""
    for i in range(theta.shape[0]):
        s = state[i]
        kalman_run(
            c,
            b_theta,
            b_psi,
            ts,
            q,
            r[i, 0],
            r[i, 1],
            velocity_var,
            restart,
            s,
            theta[i],
            psi[i],
            tau_theta[i],
            tau_psi[i],
        )
        out[i, 0], out[i, 1] = s[1], s[7]
