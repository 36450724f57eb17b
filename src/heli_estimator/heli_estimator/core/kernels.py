"""The classical estimators' recursions, compiled and written once over a run axis: backward difference,
Levant's differentiator, the Kalman filter.

Same pattern as :mod:`heli_plant.core.kernels` and :mod:`heli_controller.core.kernels`: a per-run function of
plain floats (one axis, one sample), and a batch kernel that loops over N runs calling it on rows of
(N, …) state arrays in place. The scalar estimators (:mod:`heli_estimator.core.difference`,
:mod:`~heli_estimator.core.levant`, :mod:`~heli_estimator.core.kalman`: estimator node, in-process loop) call
the per-run functions; the batched engine (:mod:`heli_sim.batched_estimators`) calls the batch kernels. A
restart (the first sample, or a step gap in the scalar estimators) is the same per-run path in both.

The offline reference's Rauch–Tung–Striebel smoother (:func:`rts_smooth`, used by
:mod:`heli_estimator.core.smoother`) runs the Kalman filter's own predict and update forward over a whole
record, then its backward pass.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from heli_common.model import accel, pitch_inertia, torques, yaw_inertia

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
def kalman_predict(
    x0: float,
    x1: float,
    p00: float,
    p01: float,
    p10: float,
    p11: float,
    damping: float,
    acc: float,
    ts: float,
    q00: float,
    q01: float,
    q10: float,
    q11: float,
) -> tuple[float, float, float, float, float, float]:
    """Predict over one period with the held acceleration input: x ← Φx + Γa, P ← ΦPΦᵀ + Q (Φ, Γ of
    :func:`zoh_entries`), as (x₀, x₁, P₀₀, P₀₁, P₁₀, P₁₁)."""
    g, e, gam0, gam1 = zoh_entries(damping, ts)
    px0 = x0 + g * x1 + gam0 * acc
    px1 = e * x1 + gam1 * acc
    a00, a01 = p00 + g * p10, p01 + g * p11
    a10, a11 = e * p10, e * p11
    n00 = a00 + a01 * g + q00
    n01 = a01 * e + q01
    n10 = a10 + a11 * g + q10
    n11 = a11 * e + q11
    return px0, px1, n00, n01, n10, n11


@njit(cache=True)
def kalman_update(
    px0: float, px1: float, n00: float, n01: float, n10: float, n11: float, z: float, r: float
) -> tuple[float, float, float, float, float, float]:
    """Update a prediction with the sample z: K = P[:, 0] / (P₀₀ + R), x ← x + K (z − x₀), P ← P − K P[0, :]."""
    s = n00 + r
    k0, k1 = n00 / s, n10 / s
    innovation = z - px0
    return px0 + k0 * innovation, px1 + k1 * innovation, n00 - k0 * n00, n01 - k0 * n01, n10 - k1 * n00, n11 - k1 * n01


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
    """Predict over one period with the held acceleration input (:func:`kalman_predict`), then update with
    the sample z (:func:`kalman_update`)."""
    px0, px1, n00, n01, n10, n11 = kalman_predict(x0, x1, p00, p01, p10, p11, damping, acc, ts, q00, q01, q10, q11)
    return kalman_update(px0, px1, n00, n01, n10, n11, z, r)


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


# ------------------------------------------------------------------------------ Rauch–Tung–Striebel smoother
# The offline reference (heli_estimator.core.smoother): the Kalman filter above run forward over a whole
# contiguous record, its predictions kept, then the RTS backward pass. The forward pass is kalman_run's
# arithmetic (kalman_inputs, kalman_predict, kalman_update), so its filtered states are the filter's.

SMOOTHED_COLUMNS = 8  # θ, θ̇, ψ, ψ̇, then the variances of each


@njit(cache=True)
def lagged_torques(
    c: np.ndarray,
    u_theta: np.ndarray,
    u_psi: np.ndarray,
    tau_theta_s: float,
    tau_psi_s: float,
    ts: float,
    out: np.ndarray,
) -> None:
    """``out`` (n, 2): the nominal torques K(0)·ū of the rotors' effective PWM averaged over each period, for
    a contiguous record whose sample k holds the PWM U_k applied over [t_{k−1}, t_k) (the timing convention):
    the first-order lag τ u̇ = U − u of the plant's actuator model, started at u = U₀ (the rotors in steady
    state before the first sample), over a period with U held has the mean U + (u − U)·(τ/Ts)(1 − e^{−Ts/τ})
    and ends at U + (u − U) e^{−Ts/τ}. τ = 0: ū = U (the measurement's own K(0)·U)."""
    n = u_theta.shape[0]
    x_th, x_ps = u_theta[0], u_psi[0]
    for k in range(n):
        mean_th, mean_ps = u_theta[k], u_psi[k]
        if k > 0:
            if tau_theta_s > 0.0:
                e = math.exp(-ts / tau_theta_s)
                mean_th = u_theta[k] + (x_th - u_theta[k]) * (tau_theta_s / ts) * (1.0 - e)
                x_th = u_theta[k] + (x_th - u_theta[k]) * e
            if tau_psi_s > 0.0:
                e = math.exp(-ts / tau_psi_s)
                mean_ps = u_psi[k] + (x_ps - u_psi[k]) * (tau_psi_s / ts) * (1.0 - e)
                x_ps = u_psi[k] + (x_ps - u_psi[k]) * e
        out[k, 0], out[k, 1] = torques(c, mean_th, mean_ps, 0.0)


@njit(cache=True)
def _rts_axis(
    fx: np.ndarray, fp: np.ndarray, px: np.ndarray, pp: np.ndarray, phi: np.ndarray, out: np.ndarray, col: int
) -> None:
    """The RTS backward pass of one axis: filtered (x, P) ``fx`` (n, 2), ``fp`` (n, 4), predicted ``px``,
    ``pp`` (of sample k from k − 1), the transition (Φ₀₁, Φ₁₁) into sample k ``phi`` (n, 2); smoothed
    (γ, γ̇) into ``out[:, col:col + 2]`` and their variances into ``out[:, col + 4:col + 6]``.

    C_k = P_k|k Φᵀ P_k+1|k⁻¹, x_k|N = x_k|k + C_k (x_k+1|N − x_k+1|k), P_k|N = P_k|k + C_k (P_k+1|N − P_k+1|k) C_kᵀ."""
    n = fx.shape[0]
    s0, s1 = fx[n - 1, 0], fx[n - 1, 1]
    s00, s01, s10, s11 = fp[n - 1, 0], fp[n - 1, 1], fp[n - 1, 2], fp[n - 1, 3]
    out[n - 1, col], out[n - 1, col + 1] = s0, s1
    out[n - 1, col + 4], out[n - 1, col + 5] = s00, s11
    for k in range(n - 2, -1, -1):
        g, e = phi[k + 1, 0], phi[k + 1, 1]
        f00, f01, f10, f11 = fp[k, 0], fp[k, 1], fp[k, 2], fp[k, 3]
        # P_k|k Φᵀ with Φ = [[1, g], [0, e]]
        m00, m01 = f00 + f01 * g, f01 * e
        m10, m11 = f10 + f11 * g, f11 * e
        q00, q01, q10, q11 = pp[k + 1, 0], pp[k + 1, 1], pp[k + 1, 2], pp[k + 1, 3]
        det = q00 * q11 - q01 * q10
        i00, i01, i10, i11 = q11 / det, -q01 / det, -q10 / det, q00 / det
        c00, c01 = m00 * i00 + m01 * i10, m00 * i01 + m01 * i11
        c10, c11 = m10 * i00 + m11 * i10, m10 * i01 + m11 * i11
        d0, d1 = s0 - px[k + 1, 0], s1 - px[k + 1, 1]
        s0 = fx[k, 0] + c00 * d0 + c01 * d1
        s1 = fx[k, 1] + c10 * d0 + c11 * d1
        e00, e01, e10, e11 = s00 - q00, s01 - q01, s10 - q10, s11 - q11
        # C (P_k+1|N − P_k+1|k) Cᵀ
        t00, t01 = c00 * e00 + c01 * e10, c00 * e01 + c01 * e11
        t10, t11 = c10 * e00 + c11 * e10, c10 * e01 + c11 * e11
        s00 = f00 + t00 * c00 + t01 * c01
        s01 = f01 + t00 * c10 + t01 * c11
        s10 = f10 + t10 * c00 + t11 * c01
        s11 = f11 + t10 * c10 + t11 * c11
        out[k, col], out[k, col + 1] = s0, s1
        out[k, col + 4], out[k, col + 5] = s00, s11


@njit(cache=True)
def rts_smooth(
    c: np.ndarray,
    b_theta: float,
    b_psi: float,
    ts: float,
    q: np.ndarray,
    r_theta: float,
    r_psi: float,
    velocity_var: float,
    theta: np.ndarray,
    psi: np.ndarray,
    tau_theta: np.ndarray,
    tau_psi: np.ndarray,
    out: np.ndarray,
    filtered: np.ndarray,
) -> None:
    """One contiguous record (n samples, both axes): the Kalman filter of :func:`kalman_run` forward (a start on
    sample 0), its filtered (θ, θ̇, ψ, ψ̇) into ``filtered`` (n, 4), then the RTS backward pass; ``out`` (n, 8)
    = smoothed θ, θ̇, ψ, ψ̇ and their variances (:data:`SMOOTHED_COLUMNS`)."""
    n = theta.shape[0]
    fx = np.empty((2, n, 2))
    fp = np.empty((2, n, 4))
    px = np.empty((2, n, 2))
    pp = np.empty((2, n, 4))
    phi = np.empty((2, n, 2))
    s = np.empty(12)
    s[0], s[1], s[2], s[3], s[4], s[5] = kalman_start(theta[0], r_theta, velocity_var)
    s[6], s[7], s[8], s[9], s[10], s[11] = kalman_start(psi[0], r_psi, velocity_var)
    for k in range(n):
        if k > 0:
            a_th, d_th, a_ps, d_ps = kalman_inputs(c, b_theta, b_psi, s[0], s[1], s[7], tau_theta[k], tau_psi[k])
            for a in range(2):
                j = 6 * a
                damping, acc, z, r = (d_th, a_th, theta[k], r_theta) if a == 0 else (d_ps, a_ps, psi[k], r_psi)
                g, e, _, _ = zoh_entries(damping, ts)
                phi[a, k, 0], phi[a, k, 1] = g, e
                x0, x1, p00, p01, p10, p11 = s[j], s[j + 1], s[j + 2], s[j + 3], s[j + 4], s[j + 5]
                p0, p1, n00, n01, n10, n11 = kalman_predict(
                    x0, x1, p00, p01, p10, p11, damping, acc, ts, q[a, 0], q[a, 1], q[a, 2], q[a, 3]
                )
                px[a, k, 0], px[a, k, 1] = p0, p1
                pp[a, k, 0], pp[a, k, 1], pp[a, k, 2], pp[a, k, 3] = n00, n01, n10, n11
                s[j], s[j + 1], s[j + 2], s[j + 3], s[j + 4], s[j + 5] = kalman_update(p0, p1, n00, n01, n10, n11, z, r)
        for a in range(2):
            j = 6 * a
            fx[a, k, 0], fx[a, k, 1] = s[j], s[j + 1]
            fp[a, k, 0], fp[a, k, 1], fp[a, k, 2], fp[a, k, 3] = s[j + 2], s[j + 3], s[j + 4], s[j + 5]
            filtered[k, 2 * a], filtered[k, 2 * a + 1] = s[j], s[j + 1]
    for a in range(2):
        _rts_axis(fx[a], fp[a], px[a], pp[a], phi[a], out, 2 * a)
