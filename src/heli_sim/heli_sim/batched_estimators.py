"""Every built-in estimator for N runs at once (the batched twins of :mod:`heli_estimator.core`), and a
fallback that steps N scalar estimators for anything else (third-party entry points).

* ``truth``: plant truth, as :class:`~heli_estimator.core.truth.TruthEstimator`;
* ``reconstructor``: :class:`~heli_sim.batched_control.BatchedReconstructor`, β̂ = B̄·velocity;
* ``cnn``, ``mlp``, ``dnn``: the eq. (10) histories as (N, r₁ + r₂ + 2) regressor arrays shifted once per
  step, and ONE batched forward pass per axis and step over all N runs — the compiled float64 network of
  :class:`~heli_estimator.core.forward_numpy.NumpyForward` (same matrices), applied to the whole batch;
* ``backward_difference``, ``levant``, ``kalman``: their per-axis recursions on arrays.

A batched estimator's :meth:`step` takes the signals of sample k for every run and returns
(β̂θ, β̂ψ, θ̇̂, ψ̇̂, warmed_up) arrays plus the mask of runs whose estimate is not finite (the scalar estimator
raises there; the batch marks that run failed).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.sensing import SensorConfig
from heli_common.signals import Measurement, PlantTruth
from heli_estimator.core.base import Estimator
from heli_estimator.core.learned import LEARNED_KINDS
from heli_estimator.core.registry import make_estimator
from heli_sim.batched_control import BatchedReconstructor
from heli_sim.config import EstimatorChoice


@dataclass
class StepSignals:
    """Measurement(k) and PlantTruth(k) of every run, as arrays (N,)."""

    step: int
    t_s: float
    theta: np.ndarray
    psi: np.ndarray
    u_theta: np.ndarray
    u_psi: np.ndarray
    tau_theta_nom: np.ndarray
    tau_psi_nom: np.ndarray
    sin_theta: np.ndarray
    cos_theta: np.ndarray
    true_theta: np.ndarray
    true_psi: np.ndarray
    true_theta_dot: np.ndarray
    true_psi_dot: np.ndarray
    friction_theta: np.ndarray
    friction_psi: np.ndarray
    phi: Callable[[], np.ndarray]
    true_torques: Callable[[], tuple[np.ndarray, np.ndarray]]


@dataclass
class EstimateArrays:
    beta_theta: np.ndarray
    beta_psi: np.ndarray
    theta_dot: np.ndarray
    psi_dot: np.ndarray
    warmed_up: np.ndarray
    bad: np.ndarray | None = None  # runs whose estimate is not finite this step
    message: str = ""


def _finite_check(est: EstimateArrays, name: str, step: int) -> EstimateArrays:
    bad = ~np.isfinite(est.beta_theta + est.beta_psi + est.theta_dot + est.psi_dot)
    if bad.any():
        est.bad = bad
        est.message = f"NonFiniteSignal: {name} estimator: non-finite estimate at step {step}"
    return est


class BatchedTruth:
    name = "truth"

    def __init__(self, n: int) -> None:
        self._warm = np.ones(n, dtype=bool)

    def step(self, s: StepSignals) -> EstimateArrays:
        return EstimateArrays(s.friction_theta, s.friction_psi, s.true_theta_dot, s.true_psi_dot, self._warm)


class BatchedReconstructorEstimator:
    name = "reconstructor"

    def __init__(self, n: int, ts_s: float, params: HeliParams, options: dict[str, Any]) -> None:
        self.b_bar = (params.b_theta_nms_rad, params.b_psi_nms_rad)
        self.rec = BatchedReconstructor(
            params,
            ts_s,
            np.full(n, float(options.get("theta_dot0_rad_s", 0.0))),
            np.full(n, float(options.get("psi_dot0_rad_s", 0.0))),
        )
        self._warm = np.ones(n, dtype=bool)

    def step(self, s: StepSignals) -> EstimateArrays:
        td, pd = self.rec.update(s.theta, s.sin_theta, s.cos_theta, s.tau_theta_nom, s.tau_psi_nom)
        return _finite_check(
            EstimateArrays(self.b_bar[0] * td, self.b_bar[1] * pd, td, pd, self._warm), self.name, s.step
        )


class BatchedBackwardDifference:
    name = "backward_difference"

    def __init__(self, n: int, ts_s: float, params: HeliParams) -> None:
        self.ts_s = ts_s
        self.b_bar = (params.b_theta_nms_rad, params.b_psi_nms_rad)
        self.n = n
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def step(self, s: StepSignals) -> EstimateArrays:
        last, self._last = self._last, (s.theta, s.psi)
        if last is None:
            td = pd = np.zeros(self.n)
            warm = np.zeros(self.n, dtype=bool)
        else:
            td = (s.theta - last[0]) / self.ts_s
            pd = (s.psi - last[1]) / self.ts_s
            warm = np.ones(self.n, dtype=bool)
        return _finite_check(EstimateArrays(self.b_bar[0] * td, self.b_bar[1] * pd, td, pd, warm), self.name, s.step)


class _LevantAxis:
    def __init__(self, lipschitz: float, ts_s: float, substeps: int) -> None:
        from heli_estimator.core.levant import GAIN_0, GAIN_1

        self.substeps = substeps
        self.h = ts_s / substeps
        self.c0 = -GAIN_0 * math.sqrt(lipschitz)  # -λ₀·L^½ (the scalar's left-to-right products)
        self.c1 = -GAIN_1 * lipschitz
        self.z0: np.ndarray | None = None

    def update(self, f: np.ndarray) -> np.ndarray:
        if self.z0 is None:
            self.z0, self.z1, self._last_f = f.copy(), np.zeros(f.shape), f
            return self.z1
        h, n_sub = self.h, self.substeps
        z0, z1, f0 = self.z0, self.z1, self._last_f
        df = f - f0
        for i in range(1, n_sub + 1):
            e = z0 - (f0 + df * i / n_sub)
            sign = np.sign(e)
            z0 = z0 + h * (self.c0 * np.sqrt(np.abs(e)) * sign + z1)
            z1 = z1 + h * (self.c1 * sign)
        self.z0, self.z1, self._last_f = z0, z1, f
        return z1


class BatchedLevant:
    name = "levant"

    def __init__(self, n: int, ts_s: float, params: HeliParams, options: dict[str, Any]) -> None:
        from heli_estimator.core.levant import DEFAULT_L_PSI_RAD_S2, DEFAULT_L_THETA_RAD_S2, DEFAULT_SUBSTEPS

        substeps = int(options.get("substeps", DEFAULT_SUBSTEPS))
        self.theta = _LevantAxis(float(options.get("lipschitz_theta_rad_s2", DEFAULT_L_THETA_RAD_S2)), ts_s, substeps)
        self.psi = _LevantAxis(float(options.get("lipschitz_psi_rad_s2", DEFAULT_L_PSI_RAD_S2)), ts_s, substeps)
        self.b_bar = (params.b_theta_nms_rad, params.b_psi_nms_rad)
        self.n = n
        self._started = False

    def step(self, s: StepSignals) -> EstimateArrays:
        warm = np.full(self.n, self._started)
        self._started = True
        td = self.theta.update(s.theta)
        pd = self.psi.update(s.psi)
        return _finite_check(EstimateArrays(self.b_bar[0] * td, self.b_bar[1] * pd, td, pd, warm), self.name, s.step)


class _KalmanAxis:
    """:class:`heli_estimator.core.kalman.AxisKalman` on arrays: state x = (x0, x1), covariance P (2×2)."""

    def __init__(self, ts_s: float, accel_stddev: float, r: np.ndarray) -> None:
        from heli_estimator.core.kalman import process_noise

        self.ts_s = ts_s
        q = process_noise(accel_stddev, ts_s)
        self.q00, self.q01, self.q10, self.q11 = (float(q[0, 0]), float(q[0, 1]), float(q[1, 0]), float(q[1, 1]))
        self.r = r

    def start(self, z: np.ndarray) -> None:
        from heli_estimator.core.kalman import INITIAL_VELOCITY_STDDEV_RAD_S

        self.x0, self.x1 = z.copy(), np.zeros(z.shape)
        self.p00, self.p01, self.p10 = self.r.copy(), np.zeros(z.shape), np.zeros(z.shape)
        self.p11 = np.full(z.shape, INITIAL_VELOCITY_STDDEV_RAD_S**2)

    def step(self, z: np.ndarray, damping: np.ndarray, accel: np.ndarray) -> None:
        t = self.ts_s
        small = damping * t < 1e-9
        safe_b = np.where(small, 1.0, damping)
        e = np.exp(-safe_b * t)
        g1_big = (1.0 - e) / safe_b
        g = np.where(small, t, g1_big)
        e = np.where(small, 1.0, e)
        gamma0 = np.where(small, 0.5 * t * t, (t - g1_big) / safe_b)
        gamma1 = g
        x0 = self.x0 + g * self.x1 + gamma0 * accel
        x1 = e * self.x1 + gamma1 * accel
        a00, a01 = self.p00 + g * self.p10, self.p01 + g * self.p11
        a10, a11 = e * self.p10, e * self.p11
        p00 = a00 + a01 * g + self.q00
        p01 = a01 * e + self.q01
        p10 = a10 + a11 * g + self.q10
        p11 = a11 * e + self.q11
        s = p00 + self.r
        k0, k1 = p00 / s, p10 / s
        innovation = z - x0
        self.x0, self.x1 = x0 + k0 * innovation, x1 + k1 * innovation
        self.p00, self.p01, self.p10, self.p11 = p00 - k0 * p00, p01 - k0 * p01, p10 - k1 * p00, p11 - k1 * p01


class BatchedKalman:
    name = "kalman"

    def __init__(
        self, n: int, ts_s: float, params: HeliParams, options: dict[str, Any], sensors: Sequence[SensorConfig]
    ) -> None:
        from heli_estimator.core import kalman as k

        floor = float(options.get("min_measurement_stddev_rad", k.DEFAULT_MIN_MEASUREMENT_STDDEV_RAD))
        r_th = np.array([k.measurement_variance(c.theta, floor) for c in sensors])
        r_ps = np.array([k.measurement_variance(c.psi, floor) for c in sensors])
        self.theta = _KalmanAxis(
            ts_s, float(options.get("accel_stddev_theta_rad_s2", k.DEFAULT_ACCEL_STDDEV_THETA_RAD_S2)), r_th
        )
        self.psi = _KalmanAxis(
            ts_s, float(options.get("accel_stddev_psi_rad_s2", k.DEFAULT_ACCEL_STDDEV_PSI_RAD_S2)), r_ps
        )
        self.params = params
        self.n = n
        self._started = False
        p = params
        self._ml2 = p.m_h_kg * p.l_cm_m**2
        self._two_ml2 = 2.0 * self._ml2
        self._mgl = p.m_h_kg * p.g_m_s2 * p.l_cm_m
        self._j_p = p.pitch_inertia_kgm2()
        self._damp_theta = p.b_theta_nms_rad / self._j_p

    def step(self, s: StepSignals) -> EstimateArrays:
        p = self.params
        if not self._started:
            self.theta.start(s.theta)
            self.psi.start(s.psi)
            warm = np.zeros(self.n, dtype=bool)
            self._started = True
        else:
            theta, theta_dot, psi_dot = self.theta.x0, self.theta.x1, self.psi.x1
            sin, cos = np.sin(theta), np.cos(theta)
            s_c = sin * cos
            j_y = p.j_eq_y_kgm2 + p.m_h_kg * (cos * p.l_cm_m) ** 2
            a_theta = (s.tau_theta_nom - self._ml2 * s_c * psi_dot**2 - self._mgl * cos) / self._j_p
            a_psi = (s.tau_psi_nom + self._two_ml2 * theta_dot * s_c * psi_dot) / j_y
            self.theta.step(s.theta, np.full(self.n, self._damp_theta), a_theta)
            self.psi.step(s.psi, p.b_psi_nms_rad / j_y, a_psi)
            warm = np.ones(self.n, dtype=bool)
        td, pd = self.theta.x1, self.psi.x1
        return _finite_check(
            EstimateArrays(p.b_theta_nms_rad * td, p.b_psi_nms_rad * pd, td, pd, warm), self.name, s.step
        )


# ------------------------------------------------------------------------------------------------ learned
def _pool_pairs(h: np.ndarray, channels: int, length: int, size: int) -> np.ndarray:
    """Max-pool of channel-major flat maps (N, C·L): the pairs of a size-2 pool over an even L are adjacent
    columns (the same maxima as NumpyForward's reshape + max, faster)."""
    if size == 2 and length % 2 == 0:
        return np.maximum(h[:, 0::2], h[:, 1::2])
    n = h.shape[0]
    keep = (length // size) * size
    h = h.reshape(n, channels, length)[:, :, :keep]
    return h.reshape(n, channels, keep // size, size).max(axis=3).reshape(n, -1)


class BatchForward:
    """A :class:`~heli_estimator.core.forward_numpy.NumpyForward` applied to a whole batch (N, d) → (N,).

    Default: one BLAS matrix product per layer for the N rows (the same compiled float64 matrices; the
    max-pool on adjacent column pairs), equal to the scalar ``predict_one`` to ~1e-13 N·m. ``exact=True``: the
    scalar path's own arithmetic row by row — its compiled single-row kernel (numba) called in one compiled
    loop for the nets that use it, one matrix-vector product per row (as (1, d) @ W is) for the others — so
    β̂ is bitwise the scalar one."""

    def __init__(self, forward: Any) -> None:
        self.forward = forward
        ops = getattr(forward, "_ops", None)
        self._ops = (
            ops
            if isinstance(ops, list) and all(kind in ("affine", "relu", "tanh", "pool") for kind, _ in ops)
            else None
        )
        self._kernel_args = (forward.program, forward.weights) if getattr(forward, "compiled", False) else None

    def __call__(self, x: np.ndarray, exact: bool = False) -> np.ndarray:
        if exact:
            return self._exact(x)
        if self._ops is None:  # an unknown compiled form: the forward pass's own batched call
            return np.asarray(self.forward(x))
        h = x
        for kind, arg in self._ops:
            if kind == "affine":
                h = h @ arg.weight_t + arg.bias
            elif kind == "relu":
                h = np.maximum(h, 0.0)
            elif kind == "tanh":
                h = np.tanh(h)
            else:
                h = _pool_pairs(h, arg.channels, arg.length, arg.size)
        return h[:, 0]

    def _exact(self, x: np.ndarray) -> np.ndarray:
        if self._kernel_args is not None:
            return _rows_kernel()(*self._kernel_args, np.ascontiguousarray(x))
        if self._ops is None:
            return np.array([self.forward.predict_one(row) for row in x])
        h = x
        for kind, arg in self._ops:
            if kind == "affine":  # N matrix-vector products, each the (1, d) @ W of the scalar path
                h = np.matmul(h[:, None, :], arg.weight_t)[:, 0, :] + arg.bias
            elif kind == "relu":
                h = np.maximum(h, 0.0)
            elif kind == "tanh":
                h = np.tanh(h)
            else:
                h = _pool_pairs(h, arg.channels, arg.length, arg.size)
        return h[:, 0]


_ROWS_KERNEL: Any = None


def _rows_kernel() -> Any:
    """The scalar single-row forward kernel of heli_estimator, called once per row inside one compiled loop."""
    global _ROWS_KERNEL
    if _ROWS_KERNEL is None:
        from numba import njit

        from heli_estimator.core.forward_numpy import forward_row

        @njit(cache=False)
        def rows(program, weights, x):  # noqa: ANN001
            out = np.empty(x.shape[0])
            for i in range(x.shape[0]):
                out[i] = forward_row(program, weights, x[i])
            return out

        _ROWS_KERNEL = rows
    return _ROWS_KERNEL


class _LearnedAxis:
    def __init__(self, n: int, order: Any, forward: BatchForward) -> None:
        self.n1 = order.r1 + 1
        self.x = np.zeros((n, order.n_inputs))
        self.warmup_steps = order.warmup_steps
        self.forward = forward
        self.count = 0

    def push(self, tau: np.ndarray, angle: np.ndarray) -> None:
        x, n1 = self.x, self.n1
        if self.count == 0:
            x[:, :n1] = tau[:, None]
            x[:, n1:] = angle[:, None]
        else:
            x[:, 1:n1] = x[:, : n1 - 1]
            x[:, 0] = tau
            x[:, n1 + 1 :] = x[:, n1:-1]
            x[:, n1] = angle
        self.count += 1

    @property
    def warmed_up(self) -> bool:
        return self.count > self.warmup_steps


@dataclass(frozen=True)
class LearnedIdentity:
    """What makes two learned estimators the same in a batch: kind, checkpoints, warm-up policy."""

    kind: str
    checkpoint_theta: str
    checkpoint_psi: str
    warmup: str


_SCALAR_CACHE: dict[tuple[Any, ...], Any] = {}


def _scalar_learned(choice: EstimatorChoice, ts_s: float, params: HeliParams, sensors: SensorConfig) -> Any:
    """The scalar learned estimator of a run, built exactly as the in-process loop builds it (cached per
    estimator, options, Ts and sensors), for its checkpoint choice and compiled networks."""
    key = (choice.name, tuple(sorted((k, repr(v)) for k, v in choice.options.items())), ts_s, sensors, params)
    if key not in _SCALAR_CACHE:
        _SCALAR_CACHE[key] = make_estimator(
            choice.name, ts_s=ts_s, params=params, options=choice.options, sensors=sensors
        )
    return _SCALAR_CACHE[key]


def learned_identity(
    choice: EstimatorChoice, ts_s: float, params: HeliParams, sensors: SensorConfig
) -> LearnedIdentity:
    est = _scalar_learned(choice, ts_s, params, sensors)
    return LearnedIdentity(choice.name, str(est.theta.checkpoint_path), str(est.psi.checkpoint_path), str(est.warmup))


_FORWARD_CACHE: dict[tuple[str, str, str], BatchForward] = {}


def _batch_forward(kind: str, axis: str, path: str) -> BatchForward:
    key = (kind, axis, path)
    if key not in _FORWARD_CACHE:
        from heli_estimator.core.checkpoint import load_checkpoint
        from heli_estimator.core.forward_numpy import NumpyForward

        _FORWARD_CACHE[key] = BatchForward(
            NumpyForward(load_checkpoint(Path(path), expect_axis=axis, expect_kind=kind).net)
        )
    return _FORWARD_CACHE[key]


class BatchedLearned:
    """``cnn`` / ``mlp`` / ``dnn`` for N runs that share checkpoints (eqs. (7), (9), (10))."""

    def __init__(
        self,
        n: int,
        choices: Sequence[EstimatorChoice],
        ts_s: float,
        params: HeliParams,
        sensors: Sequence[SensorConfig],
        exact: bool = False,
    ) -> None:
        from heli_estimator.core.learned import WARMUP_ZERO

        distinct = {(repr(sorted(c.options.items())), s): (c, s) for c, s in zip(choices, sensors, strict=True)}
        identities = {learned_identity(c, ts_s, params, s) for c, s in distinct.values()}
        if len(identities) != 1:
            raise ValueError(
                f"estimator {choices[0].name!r}: the runs of one batch use different checkpoints "
                f"{sorted(identities, key=str)}"
            )
        ident = identities.pop()
        choice = choices[0]
        scalar = _scalar_learned(choice, ts_s, params, sensors[0])
        self.name = choice.name
        self.n = n
        self.zero_warmup = ident.warmup == WARMUP_ZERO
        self.exact = exact
        self.b_bar = (params.b_theta_nms_rad, params.b_psi_nms_rad)
        self.theta = _LearnedAxis(n, scalar.theta.order, _batch_forward(choice.name, "theta", ident.checkpoint_theta))
        self.psi = _LearnedAxis(n, scalar.psi.order, _batch_forward(choice.name, "psi", ident.checkpoint_psi))
        self._zeros = np.zeros(n)

    def _beta(self, axis: _LearnedAxis) -> np.ndarray:
        if not axis.warmed_up and self.zero_warmup:
            return self._zeros
        return axis.forward(axis.x, self.exact)

    def step(self, s: StepSignals) -> EstimateArrays:
        self.theta.push(s.tau_theta_nom, s.theta)
        self.psi.push(s.tau_psi_nom, s.psi)
        beta_th, beta_ps = self._beta(self.theta), self._beta(self.psi)
        warm = np.full(self.n, self.theta.warmed_up and self.psi.warmed_up)
        return _finite_check(
            EstimateArrays(beta_th, beta_ps, beta_th / self.b_bar[0], beta_ps / self.b_bar[1], warm), self.name, s.step
        )


# ------------------------------------------------------------------------------------------------ fallback
class ScalarEstimators:
    """N scalar estimators (any :class:`~heli_estimator.core.base.Estimator`, e.g. a third-party entry point)
    stepped one by one: correct for everything, fast for nothing."""

    def __init__(self, estimators: Sequence[Estimator]) -> None:
        self.estimators = list(estimators)
        self.name = self.estimators[0].name
        self.n = len(self.estimators)
        self.failed = np.zeros(self.n, dtype=bool)

    def step(self, s: StepSignals) -> EstimateArrays:
        out = np.zeros((4, self.n))
        warm = np.zeros(self.n, dtype=bool)
        bad = np.zeros(self.n, dtype=bool)
        message = ""
        phi = s.phi() if any(e.needs_truth for e in self.estimators) else None
        torques = s.true_torques() if phi is not None else None
        for i, est in enumerate(self.estimators):
            if self.failed[i]:
                bad[i] = True
                continue
            m = Measurement(
                s.step,
                s.t_s,
                float(s.theta[i]),
                float(s.psi[i]),
                float(s.u_theta[i]),
                float(s.u_psi[i]),
                float(s.tau_theta_nom[i]),
                float(s.tau_psi_nom[i]),
            )
            truth = None
            if est.needs_truth:
                assert phi is not None and torques is not None
                truth = PlantTruth(
                    s.step,
                    s.t_s,
                    float(s.true_theta[i]),
                    float(s.true_psi[i]),
                    float(s.true_theta_dot[i]),
                    float(s.true_psi_dot[i]),
                    float(s.friction_theta[i]),
                    float(s.friction_psi[i]),
                    float(phi[i]),
                    float(torques[0][i]),
                    float(torques[1][i]),
                )
            try:
                e = est.update(m, truth)
            except (ValueError, ArithmeticError) as exc:  # NonFiniteSignal is a ValueError
                self.failed[i] = bad[i] = True
                message = message or f"{type(exc).__name__}: {exc}"
                continue
            out[:, i] = (e.beta_theta_nm, e.beta_psi_nm, e.theta_dot_rad_s, e.psi_dot_rad_s)
            warm[i] = e.warmed_up
        return EstimateArrays(out[0], out[1], out[2], out[3], warm, bad if bad.any() else None, message)


def make_batched_estimator(
    choices: Sequence[EstimatorChoice],
    ts_s: float,
    params: HeliParams,
    sensors: Sequence[SensorConfig],
    vectorised: bool = True,
    exact_learned: bool = False,
) -> Any:
    """The batched estimator of the runs' estimator choices (one name; equal options, or for a learned
    estimator the same checkpoints) for runs with these sensor models (``vectorised=False``: N scalar
    estimators, for checking)."""
    n = len(sensors)
    choice = choices[0]
    options = dict(choice.options)
    if vectorised:
        if choice.name == "truth":
            return BatchedTruth(n)
        if choice.name == "reconstructor":
            return BatchedReconstructorEstimator(n, ts_s, params, options)
        if choice.name in LEARNED_KINDS:
            return BatchedLearned(n, choices, ts_s, params, sensors, exact_learned)
        if choice.name == "backward_difference":
            return BatchedBackwardDifference(n, ts_s, params)
        if choice.name == "levant":
            return BatchedLevant(n, ts_s, params, options)
        if choice.name == "kalman":
            return BatchedKalman(n, ts_s, params, options, sensors)
    return ScalarEstimators(
        [
            make_estimator(c.name, ts_s=ts_s, params=params, options=c.options, sensors=s)
            for c, s in zip(choices, sensors, strict=True)
        ]
    )
