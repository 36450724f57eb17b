"""The simulation inside ``heli-sil identify``: the plant's own RK4 period (eq. (6) with the rotor lag,
:func:`heli_plant.core.kernels.integrate_period`) run over recorded inputs for many parameter sets at once.

The fit (:mod:`heli_sim.grey_box`) needs, per cost evaluation, the simulated angles of every experiment for
the current parameters, and per Jacobian one run per perturbed parameter: a batch of R parameter sets (rows
of constants, friction and lag vectors), each simulated over the same recorded input. The per-run loop calls
the plant's kernel, so there is no second copy of eq. (6): the fit simulates exactly what the plant
integrates (same stages, same substeps ``dt``, the applied PWM held over each period).

Multiple shooting on the mechanical state: an experiment is cut into segments (:func:`segment_starts`); at
the first sample of each segment the mechanical state (θ, ψ, θ̇, ψ̇) is set to that segment's initial
state (estimated by the fit), while the rotor-lag states run on from the experiment's start — the lag
depends on the applied PWM alone, so it is continuous and known given τ. Eq. (6) is unstable in pitch above
the horizontal (gravity: one real pole ≈ +0.9 s⁻¹ at θ = 0.5 rad with Table 4), so a free run over minutes
of data would diverge from the measurement for any parameter error; over segments of a few seconds the
simulation error stays a smooth function of the parameters (docs/decisions.md#identification).

Timing (docs/decisions.md#timing-convention): ``u[k]`` is the PWM applied over [t_k, t_{k+1}) — the bag's
``Measurement(k + 1)`` — and ``y[k]`` the angles at t_k. The disturbance is case 1 (φ ≡ 0): a rig does not
know its tail-rotor incidence.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from heli_plant.core.kernels import PHI_NONE, integrate_period

_EMPTY = np.zeros(0)


def segment_starts(n_samples: int, segment_samples: int) -> np.ndarray:
    """First sample of each segment of an experiment of ``n_samples``: every ``segment_samples`` samples,
    the last segment absorbing a remainder shorter than half a segment."""
    if n_samples < 2:
        raise ValueError(f"an experiment needs at least 2 samples, got {n_samples}")
    seg = max(2, int(segment_samples))
    starts = list(range(0, n_samples, seg))
    if len(starts) > 1 and n_samples - starts[-1] < seg // 2:
        starts.pop()
    return np.asarray(starts, dtype=np.int64)


@njit(cache=True, parallel=True)
def simulate_batch(
    u: np.ndarray,
    bounds: np.ndarray,
    starts: np.ndarray,
    x0: np.ndarray,
    lag0: np.ndarray,
    constants: np.ndarray,
    friction: np.ndarray,
    tau_lag: np.ndarray,
    dt: float,
    n_sub: int,
    ts: float,
    out: np.ndarray,
) -> None:
    """Simulated angles of R parameter sets over E experiments laid end to end, into ``out`` (R, n, 2).

    ``u`` (n, 2) the applied PWM of every experiment one after the other (row k held over [t_k, t_{k+1});
    an experiment's last row unused), ``bounds`` (E + 1,) where each experiment's rows begin (and the end),
    ``starts`` (S,) the first row of every segment (each experiment's first row among them), ``x0`` (R, S,
    4) each segment's initial (θ, ψ, θ̇, ψ̇), ``lag0`` (E, 2) the rotor-lag states at each experiment's
    t_0, and per parameter set the constants of eq. (6) (R, 8, :func:`heli_common.model.model_constants`),
    the friction (R, 2) and the lag constants (R, 2). The R × E simulations run in parallel; time restarts at
    0 with each experiment. A state that turns non-finite stays NaN to the end of its segment."""
    n_exp = bounds.shape[0] - 1
    n_seg = starts.shape[0]
    for job in prange(constants.shape[0] * n_exp):
        r = job // n_exp
        e = job % n_exp
        c = constants[r]
        first, last = bounds[e], bounds[e + 1]
        xa = lag0[e, 0]
        xb = lag0[e, 1]
        th = ps = thd = psd = 0.0
        s = np.searchsorted(starts, first)
        for k in range(first, last):
            if s < n_seg and k == starts[s]:
                th, ps, thd, psd = x0[r, s, 0], x0[r, s, 1], x0[r, s, 2], x0[r, s, 3]
                s += 1
            out[r, k, 0] = th
            out[r, k, 1] = ps
            if k + 1 < last:
                th, ps, thd, psd, xa, xb = integrate_period(
                    (k - first) * ts,
                    th,
                    ps,
                    thd,
                    psd,
                    xa,
                    xb,
                    dt,
                    n_sub,
                    u[k, 0],
                    u[k, 1],
                    c,
                    friction[r, 0],
                    friction[r, 1],
                    tau_lag[r, 0],
                    tau_lag[r, 1],
                    PHI_NONE,
                    0.0,
                    0.0,
                    _EMPTY,
                    _EMPTY,
                    _EMPTY,
                )


__all__ = ["segment_starts", "simulate_batch"]
