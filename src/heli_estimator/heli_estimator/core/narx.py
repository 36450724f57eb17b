"""NARX regressors of eq. (10), built two ways that must agree row for row:

* :func:`build_regressors` — a whole recorded/simulated run at once (data-set building, training);
  :func:`axis_dataset` stacks those rows and their targets over data sets;
* :class:`NarxHistory` — a fixed-size ring buffer updated once per control step (online inference).

Layout (eq. 10, newest first, one flat vector per sample k):

    φ(k) = [τ(k), τ(k−1), …, τ(k−r₁), γ(k), γ(k−1), …, γ(k−r₂)]        (length r₁ + 1 + r₂ + 1)

where, with the timing convention of :mod:`heli_common.signals`, τ(k) is ``Measurement(k).tau_*_nominal_nm``
(the nominal torque of the PWM applied over [t_{k−1}, t_k)) and γ(k) is ``Measurement(k).theta_rad`` or
``psi_rad``. The regression target at k is β(k) = B θ̇_k (``PlantTruth(k).friction_*_nm``).

Warm-up (the first r = max(r₁, r₂) samples after a reset, i.e. k < r when the run starts at k = 0): the
history is not yet full. Both builders then PAD the missing past with the first sample seen (τ(0), γ(0)),
i.e. they assume the rig was at rest with that torque before the first sample, and report
``warmed_up = False``. Whether the estimator publishes the network output on padded rows or zeros is the
estimator's policy (see :mod:`heli_estimator.core.learned`); training uses only full rows (k ≥ r).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit

from heli_common.signals import AXES, AXIS_PSI, AXIS_THETA


class StepColumns(Protocol):
    """What :func:`axis_dataset` reads of a data set: its per-step columns (``step``, the torques, the angles,
    the friction targets), as :class:`heli_estimator.core.dataset.NarxDataset` holds them."""

    @property
    def arrays(self) -> Mapping[str, np.ndarray]: ...


# Section IV-A: regression orders (r₁ torques, r₂ angles).
THETA_R1 = 4
THETA_R2 = 4
PSI_R1 = 18
PSI_R2 = 10

# Field names (Measurement / PlantTruth, also the column names of data sets and bag arrays).
ANGLE_FIELD = {AXIS_THETA: "theta_rad", AXIS_PSI: "psi_rad"}
TAU_FIELD = {AXIS_THETA: "tau_theta_nominal_nm", AXIS_PSI: "tau_psi_nominal_nm"}
TARGET_FIELD = {AXIS_THETA: "friction_theta_nm", AXIS_PSI: "friction_psi_nm"}


@dataclass(frozen=True)
class NarxOrder:
    """Regression orders of eq. (10) for one axis: r₁ past torques and r₂ past angles (plus the current)."""

    r1: int
    r2: int

    def __post_init__(self) -> None:
        if self.r1 < 0 or self.r2 < 0:
            raise ValueError(f"NarxOrder: r1, r2 must be >= 0, got {self.r1}, {self.r2}")

    @property
    def n_inputs(self) -> int:
        return self.r1 + 1 + self.r2 + 1

    @property
    def warmup_steps(self) -> int:
        """Samples after a reset before the history is full: rows k < warmup_steps are padded."""
        return max(self.r1, self.r2)

    def as_dict(self) -> dict[str, int]:
        return {"r1": self.r1, "r2": self.r2}


DEFAULT_ORDERS = {AXIS_THETA: NarxOrder(THETA_R1, THETA_R2), AXIS_PSI: NarxOrder(PSI_R1, PSI_R2)}
# Orders of the committed checkpoints per (sensor preset, Ts in ms) where they differ from DEFAULT_ORDERS
# (docs/decisions.md#training-and-baselines). Orders count samples: with exact angles the paper's orders serve
# every Ts (β = B γ̇ is a function of the two newest angles); with the realistic encoders at 1 ms they are
# lengthened so that the velocity resolution q / (r₂ Ts) of the angle window stays that of 10 ms on θ
# (×10: 40 ms) and ≈ 0.03 rad/s on ψ (×2.5: 25 ms of the finer yaw encoder; ×10 would give the CNN 282
# inputs, out of the training budget).
ORDERS_BY_SENSORS_TS: dict[tuple[str, float], dict[str, NarxOrder]] = {
    ("realistic", 1.0): {AXIS_THETA: NarxOrder(40, 40), AXIS_PSI: NarxOrder(45, 25)},
    ("randomised", 1.0): {AXIS_THETA: NarxOrder(40, 40), AXIS_PSI: NarxOrder(45, 25)},  # encoders, as realistic
}


def default_order(axis: str, ts_s: float, sensor_preset: str = "exact") -> NarxOrder:
    """The eq. (10) orders of the committed checkpoints of ``axis`` for data measured with ``sensor_preset``
    at ``ts_s`` (a checkpoint stores its own, so an estimator always runs with the orders it was trained
    with)."""
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, got {axis!r}")
    for (preset, ms), orders in ORDERS_BY_SENSORS_TS.items():
        if preset == sensor_preset and abs(ts_s * 1000.0 - ms) < 1e-6:
            return orders[axis]
    return DEFAULT_ORDERS[axis]


def build_regressors(
    tau_nm: np.ndarray, angle_rad: np.ndarray, order: NarxOrder, *, pad_warmup: bool = False
) -> np.ndarray:
    """Eq. (10) rows for one contiguous run; returns float64 (n_rows, r₁ + r₂ + 2).

    With ``pad_warmup=False`` the rows are for k = r … N−1 (r = max(r₁, r₂)); with ``True`` for every
    k = 0 … N−1, the missing past padded with sample 0 (the convention of :class:`NarxHistory`).
    """
    tau = np.asarray(tau_nm, dtype=np.float64).ravel()
    angle = np.asarray(angle_rad, dtype=np.float64).ravel()
    if tau.shape != angle.shape:
        raise ValueError(f"build_regressors: tau and angle lengths differ ({tau.size} vs {angle.size})")
    r = order.warmup_steps
    if pad_warmup:
        if tau.size == 0:
            return np.empty((0, order.n_inputs))
        tau = np.concatenate([np.full(r, tau[0]), tau])
        angle = np.concatenate([np.full(r, angle[0]), angle])
    n_rows = tau.size - r
    if n_rows <= 0:
        return np.empty((0, order.n_inputs))
    k = np.arange(r, tau.size)
    tau_cols = np.stack([tau[k - lag] for lag in range(order.r1 + 1)], axis=1)
    angle_cols = np.stack([angle[k - lag] for lag in range(order.r2 + 1)], axis=1)
    return np.concatenate([tau_cols, angle_cols], axis=1)


def contiguous_segments(step: np.ndarray) -> list[slice]:
    """Slices of ``step`` where it increases by exactly 1 (bags may miss samples; a regressor must not span
    a gap)."""
    step = np.asarray(step, dtype=np.int64).ravel()
    if step.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(step) != 1) + 1
    edges = np.concatenate([[0], breaks, [step.size]])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def axis_dataset(
    datasets: Sequence[StepColumns], axis: str, order: NarxOrder | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Stack eq. (10) regressors X (n, r₁+r₂+2) and targets y = β(k) (n,) of ``axis`` over data sets, only
    full rows (k ≥ max(r₁, r₂)) of contiguous segments. float64."""
    order = order if order is not None else DEFAULT_ORDERS[axis]
    xs, ys = [], []
    for dataset in datasets:
        a = dataset.arrays
        for seg in contiguous_segments(a["step"]):
            x = build_regressors(a[TAU_FIELD[axis]][seg], a[ANGLE_FIELD[axis]][seg], order)
            if x.shape[0]:
                xs.append(x)
                ys.append(np.asarray(a[TARGET_FIELD[axis]][seg], dtype=np.float64)[order.warmup_steps :])
    if not xs:
        raise ValueError(f"no full {axis} regressor rows in the given data sets (too short?)")
    return np.concatenate(xs), np.concatenate(ys)


@njit(cache=True)
def narx_push(row: np.ndarray, n1: int, first: bool, tau: float, angle: float) -> None:
    """Push one sample into an eq. (10) row kept newest first (r₁ + 1 torques, then r₂ + 1 angles): each half
    shifts by one and takes the new sample in front; the ``first`` sample fills its half (warm-up padding)."""
    d = row.shape[0]
    if first:
        for j in range(n1):
            row[j] = tau
        for j in range(n1, d):
            row[j] = angle
        return
    for j in range(n1 - 1, 0, -1):
        row[j] = row[j - 1]
    row[0] = tau
    for j in range(d - 1, n1, -1):
        row[j] = row[j - 1]
    row[n1] = angle


@njit(cache=True)
def narx_push_batch(rows: np.ndarray, n1: int, first: bool, tau: np.ndarray, angle: np.ndarray) -> None:
    """:func:`narx_push` for N runs: ``rows`` (N, d), one sample (τ, γ) per run."""
    for r in range(rows.shape[0]):
        narx_push(rows[r], n1, first, tau[r], angle[r])


class NarxHistory:
    """The last r₁ + 1 torques and r₂ + 1 angles of one axis, kept as the eq. (10) row itself (newest first):
    a :meth:`push` shifts each half by one sample (two block moves) and writes the new sample in front, so
    :meth:`regressor` is the row as it stands, no gather.

    During warm-up the row is padded with the first sample, identical to :func:`build_regressors`
    (``pad_warmup=True``) for the same run.
    """

    def __init__(self, order: NarxOrder) -> None:
        self.order = order
        self.warmup_steps = order.warmup_steps  # an attribute: read on every step
        self._n1 = order.r1 + 1
        self._row = np.zeros(order.n_inputs)
        self.reset()

    def reset(self) -> None:
        self.count = 0

    @property
    def warmed_up(self) -> bool:
        """True once the newest row needs no padding (r = max(r₁, r₂) samples after the first)."""
        return self.count > self.warmup_steps

    def push(self, tau_nm: float, angle_rad: float) -> None:
        narx_push(self._row, self._n1, self.count == 0, tau_nm, angle_rad)
        self.count += 1

    def regressor(self, out: np.ndarray | None = None) -> np.ndarray:
        """The eq. (10) row of the newest sample (float64, length r₁ + r₂ + 2). The internal row unless
        ``out`` is given: copy it if you keep it (the next :meth:`push` changes it)."""
        if self.count == 0:
            raise RuntimeError("NarxHistory.regressor() called before any push()")
        if out is None:
            return self._row
        out[:] = self._row
        return out
