"""Every built-in estimator for N runs at once (the batched twins of :mod:`heli_estimator.core`), and a
fallback that steps N scalar estimators for anything else (third-party entry points).

* ``truth``: plant truth, as :class:`~heli_estimator.core.truth.TruthEstimator`;
* ``reconstructor``: :class:`~heli_sim.batched_control.BatchedReconstructor`, β̂ = B̄·velocity;
* ``cnn``, ``mlp``, ``dnn``: the eq. (10) rows (N, r₁ + r₂ + 2) pushed by the scalar history's
  :func:`~heli_estimator.core.narx.narx_push` (batch loop), and one batch forward pass per axis and step
  (:func:`~heli_estimator.core.forward_numpy.make_batch_predictor`, honouring the ``backend`` option): for
  the CNNs and MLPs the scalar row kernel's program with the runs innermost
  (:func:`~heli_estimator.core.forward_numpy.forward_columns`, bitwise the scalar β̂), for the DNNs one BLAS
  product per layer (last-bit differences; ``exact_learned``: row by row, bitwise);
* ``backward_difference``, ``levant``, ``kalman``: the scalar estimators' per-run kernels in batch loops
  (:mod:`heli_estimator.core.kernels`).

A batched estimator's :meth:`step` takes the signals of sample k for every run and returns
(β̂θ, β̂ψ, θ̇̂, ψ̇̂, warmed_up) arrays plus the mask of runs whose estimate is not finite (the scalar estimator
raises there; the batch marks that run failed).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.params import HeliParams
from heli_common.sensing import SensorConfig
from heli_common.signals import Measurement, PlantTruth
from heli_estimator.core.base import Estimator
from heli_estimator.core.forward_numpy import BACKEND_NUMPY
from heli_estimator.core.kernels import backward_difference_batch, kalman_batch, levant_batch
from heli_estimator.core.learned import LEARNED_KINDS
from heli_estimator.core.narx import narx_push_batch
from heli_estimator.core.registry import make_estimator
from heli_sim.batched_checks import not_finite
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
    bad, any_bad = not_finite((est.beta_theta, est.beta_psi, est.theta_dot, est.psi_dot))
    if any_bad:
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
        td, pd = self.rec.update(s.theta, s.tau_theta_nom, s.tau_psi_nom)
        return _finite_check(
            EstimateArrays(self.b_bar[0] * td, self.b_bar[1] * pd, td, pd, self._warm), self.name, s.step
        )


class BatchedBackwardDifference:
    """:class:`heli_estimator.core.difference.BackwardDifference` for N runs
    (:func:`~heli_estimator.core.kernels.backward_difference_batch`)."""

    name = "backward_difference"

    def __init__(self, n: int, ts_s: float, params: HeliParams) -> None:
        self.ts_s = ts_s
        self.b_bar = (params.b_theta_nms_rad, params.b_psi_nms_rad)
        self.n = n
        self._last = np.zeros((n, 2))
        self._out = np.zeros((n, 2))
        self._warm = (np.zeros(n, dtype=bool), np.ones(n, dtype=bool))  # warmed_up before / after sample 0
        self._started = False

    def step(self, s: StepSignals) -> EstimateArrays:
        warm = self._warm[self._started]
        backward_difference_batch(not self._started, self._last, s.theta, s.psi, self.ts_s, self._out)
        self._started = True
        td, pd = self._out.T.copy()
        return _finite_check(EstimateArrays(self.b_bar[0] * td, self.b_bar[1] * pd, td, pd, warm), self.name, s.step)


class BatchedLevant:
    """:class:`heli_estimator.core.levant.LevantDifferentiator` for N runs
    (:func:`~heli_estimator.core.kernels.levant_batch`)."""

    name = "levant"

    def __init__(self, n: int, ts_s: float, params: HeliParams, options: dict[str, Any]) -> None:
        from heli_estimator.core.levant import DEFAULT_L_PSI_RAD_S2, DEFAULT_L_THETA_RAD_S2, DEFAULT_SUBSTEPS, gains

        self.substeps = int(options.get("substeps", DEFAULT_SUBSTEPS))
        self.h = ts_s / self.substeps
        self.gains = np.array(
            [
                *gains(float(options.get("lipschitz_theta_rad_s2", DEFAULT_L_THETA_RAD_S2))),
                *gains(float(options.get("lipschitz_psi_rad_s2", DEFAULT_L_PSI_RAD_S2))),
            ]
        )
        self.b_bar = (params.b_theta_nms_rad, params.b_psi_nms_rad)
        self.n = n
        self._state = np.zeros((n, 6))
        self._out = np.zeros((n, 2))
        self._warm = (np.zeros(n, dtype=bool), np.ones(n, dtype=bool))  # warmed_up before / after sample 0
        self._started = False

    def step(self, s: StepSignals) -> EstimateArrays:
        warm = self._warm[self._started]
        levant_batch(not self._started, self._state, s.theta, s.psi, self.h, self.substeps, self.gains, self._out)
        self._started = True
        td, pd = self._out.T.copy()
        return _finite_check(EstimateArrays(self.b_bar[0] * td, self.b_bar[1] * pd, td, pd, warm), self.name, s.step)


class BatchedKalman:
    """:class:`heli_estimator.core.kalman.KalmanEstimator` for N runs
    (:func:`~heli_estimator.core.kernels.kalman_batch`: the scalar filter's per-run
    :func:`~heli_estimator.core.kernels.kalman_run`, restart path included)."""

    name = "kalman"

    def __init__(
        self, n: int, ts_s: float, params: HeliParams, options: dict[str, Any], sensors: Sequence[SensorConfig]
    ) -> None:
        from heli_estimator.core import kalman as k

        floor = float(options.get("min_measurement_stddev_rad", k.DEFAULT_MIN_MEASUREMENT_STDDEV_RAD))
        self.r = np.array(
            [[k.measurement_variance(c.theta, floor), k.measurement_variance(c.psi, floor)] for c in sensors]
        )
        sigma_th = float(options.get("accel_stddev_theta_rad_s2", k.DEFAULT_ACCEL_STDDEV_THETA_RAD_S2))
        sigma_ps = float(options.get("accel_stddev_psi_rad_s2", k.DEFAULT_ACCEL_STDDEV_PSI_RAD_S2))
        self.q = np.array([k.process_noise(sigma_th, ts_s).ravel(), k.process_noise(sigma_ps, ts_s).ravel()])
        self.velocity_var = k.INITIAL_VELOCITY_STDDEV_RAD_S**2
        self.ts_s = ts_s
        self.params = params
        self.n = n
        self._state = np.zeros((n, 12))
        self._out = np.zeros((n, 2))
        self._warm = (np.zeros(n, dtype=bool), np.ones(n, dtype=bool))  # warmed_up before / after sample 0
        self._started = False

    def step(self, s: StepSignals) -> EstimateArrays:
        p = self.params
        warm = self._warm[self._started]
        kalman_batch(
            p.constants,
            p.b_theta_nms_rad,
            p.b_psi_nms_rad,
            self.ts_s,
            self.q,
            self.r,
            self.velocity_var,
            not self._started,
            self._state,
            s.theta,
            s.psi,
            s.tau_theta_nom,
            s.tau_psi_nom,
            self._out,
        )
        self._started = True
        td, pd = self._out.T.copy()
        return _finite_check(
            EstimateArrays(p.b_theta_nms_rad * td, p.b_psi_nms_rad * pd, td, pd, warm), self.name, s.step
        )


# ------------------------------------------------------------------------------------------------ learned
class _LearnedAxis:
    """One axis of N runs: the eq. (10) rows (N, d) (:func:`heli_estimator.core.narx.narx_push_batch`, the
    scalar history's push) and the batch forward pass of the axis' network."""

    def __init__(self, n: int, order: Any, forward: Callable[[np.ndarray], np.ndarray]) -> None:
        self.n1 = order.r1 + 1
        self.x = np.zeros((n, order.n_inputs))
        self.warmup_steps = order.warmup_steps
        self.forward = forward
        self.count = 0

    def push(self, tau: np.ndarray, angle: np.ndarray) -> None:
        narx_push_batch(self.x, self.n1, self.count == 0, tau, angle)
        self.count += 1

    @property
    def warmed_up(self) -> bool:
        return self.count > self.warmup_steps


@dataclass(frozen=True)
class LearnedIdentity:
    """What makes two learned estimators the same in a batch: kind, checkpoints, warm-up policy, backend."""

    kind: str
    checkpoint_theta: str
    checkpoint_psi: str
    warmup: str
    backend: str = BACKEND_NUMPY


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
    backend = str(choice.options.get("backend", BACKEND_NUMPY))
    return LearnedIdentity(
        choice.name, str(est.theta.checkpoint_path), str(est.psi.checkpoint_path), str(est.warmup), backend
    )


_FORWARD_CACHE: dict[tuple[str, str, str, str, bool], Callable[[np.ndarray], np.ndarray]] = {}


def _batch_forward(kind: str, axis: str, path: str, backend: str, exact: bool) -> Callable[[np.ndarray], np.ndarray]:
    """The axis' batch forward pass for ``backend`` (:func:`heli_estimator.core.forward_numpy.make_batch_predictor`);
    ``exact``: the scalar path's arithmetic row by row (bitwise the scalar β̂)."""
    key = (kind, axis, path, backend, exact)
    if key not in _FORWARD_CACHE:
        from heli_estimator.core.checkpoint import load_checkpoint
        from heli_estimator.core.forward_numpy import make_batch_predictor

        net = load_checkpoint(Path(path), expect_axis=axis, expect_kind=kind).net
        _FORWARD_CACHE[key] = make_batch_predictor(net, backend, exact)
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
        self.b_bar = scalar.b_bar  # eq. (7)'s B̄, as the scalar estimator divides (a rig checkpoint: its model's)
        backend = ident.backend
        self.theta = _LearnedAxis(
            n, scalar.theta.order, _batch_forward(choice.name, "theta", ident.checkpoint_theta, backend, exact)
        )
        self.psi = _LearnedAxis(
            n, scalar.psi.order, _batch_forward(choice.name, "psi", ident.checkpoint_psi, backend, exact)
        )
        self._zeros = np.zeros(n)

    def _beta(self, axis: _LearnedAxis) -> np.ndarray:
        if not axis.warmed_up and self.zero_warmup:
            return self._zeros
        return axis.forward(axis.x)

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
