"""The angle sensors of the rig applied to the true angles (configuration: :mod:`heli_common.sensing`).

y_k = Q(γ_{k−d} + b + n_k): the true angle d samples ago (the first sample is held until d samples exist),
a bias b drawn once per run from N(bias_mean, bias_stddev²), white Gaussian noise n_k, and rounding to a
multiple of the encoder's precision 2π/counts. Every draw comes from one generator per run seeded by the run
seed (its own stream, so changing the sensors never changes the disturbance schedule), so a run is
reproducible and the in-process loop, the graph and the batched engine measure the same numbers.

One implementation over a run axis: :class:`SensorBank` measures N runs (the batched engine) with the
compiled :func:`measure_batch`; :class:`SensorModel` is the bank of one run (the plant node, the in-process
loop). The noise is drawn ``NOISE_BLOCK`` samples at a time from each run's generator: the same stream as
one draw of two values per sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from heli_common.sensing import SensorConfig

SENSOR_STREAM = 0x5E4505  # second word of the SeedSequence: the sensors' own stream of the run seed
NOISE_BLOCK = 512  # noise drawn this many samples at a time (the same stream as one draw per sample)


@njit(cache=True)
def quantise(value: float, precision: float) -> float:
    """``value`` rounded to the nearest multiple of ``precision`` (halves up); 0 precision: unchanged."""
    return precision * math.floor(value / precision + 0.5) if precision > 0.0 else value


@njit(cache=True)
def measure_value(value: float, bias: float, stddev: float, unit_noise: float, precision: float) -> float:
    """Q(γ + b + σ·n) of one axis."""
    return quantise(value + bias + stddev * unit_noise, precision)


@njit(cache=True)
def measure_batch(
    k: int,
    theta: np.ndarray,
    psi: np.ndarray,
    ring: np.ndarray,
    delay: np.ndarray,
    exact: np.ndarray,
    bias: np.ndarray,
    stddev: np.ndarray,
    noise: np.ndarray,
    precision: np.ndarray,
    out: np.ndarray,
) -> None:
    """Sample k of N runs into ``out`` (N, 2): the true angles pushed into the delay ring (D + 1, N, 2), the
    one of sample max(k − d, 0) measured; exact runs return the true angles."""
    size = ring.shape[0]
    row_in = k % size
    for r in range(theta.shape[0]):
        if exact[r]:
            out[r, 0], out[r, 1] = theta[r], psi[r]
            continue
        ring[row_in, r, 0], ring[row_in, r, 1] = theta[r], psi[r]
        row = max(k - delay[r], 0) % size
        out[r, 0] = measure_value(ring[row, r, 0], bias[r, 0], stddev[r, 0], noise[r, 0], precision[r, 0])
        out[r, 1] = measure_value(ring[row, r, 1], bias[r, 1], stddev[r, 1], noise[r, 1], precision[r, 1])


class SensorBank:
    """The sensors of N runs. :meth:`reset` restarts the delay lines and redraws the same biases."""

    def __init__(self, configs: Sequence[SensorConfig], seeds: Sequence[int]) -> None:
        self.n = len(configs)
        self.configs = list(configs)
        self.seeds = [int(s) for s in seeds]
        self.exact = np.array([c.exact for c in configs], dtype=np.bool_)
        self.all_exact = bool(self.exact.all())
        self.delay = np.array([0 if c.exact else c.delay_steps for c in configs], dtype=np.int64)
        self.max_delay = int(self.delay.max()) if self.n else 0
        self.precision = np.array([[c.theta.precision_rad, c.psi.precision_rad] for c in configs]).reshape(-1, 2)
        self.stddev = np.array([[c.theta.noise_stddev_rad, c.psi.noise_stddev_rad] for c in configs]).reshape(-1, 2)
        self.noisy_runs = [
            i
            for i, c in enumerate(configs)
            if not c.exact and (c.theta.noise_stddev_rad > 0.0 or c.psi.noise_stddev_rad > 0.0)
        ]
        self.reset()

    def reset(self) -> None:
        self.bias = np.zeros((self.n, 2))
        self._rngs: dict[int, np.random.Generator] = {}
        for i, c in enumerate(self.configs):
            if c.exact:
                continue
            rng = np.random.default_rng(np.random.SeedSequence([self.seeds[i], SENSOR_STREAM]))
            draw = rng.standard_normal(2)
            self.bias[i, 0] = c.theta.bias_mean_rad + c.theta.bias_stddev_rad * float(draw[0])
            self.bias[i, 1] = c.psi.bias_mean_rad + c.psi.bias_stddev_rad * float(draw[1])
            self._rngs[i] = rng
        self._noise = np.zeros((NOISE_BLOCK, self.n, 2))
        self._noise_index = NOISE_BLOCK
        self._count = 0
        self._ring = np.zeros((self.max_delay + 1, self.n, 2))
        self._out = np.zeros((self.n, 2))

    def _unit_noise(self) -> np.ndarray:
        if self._noise_index == NOISE_BLOCK:
            for i in self.noisy_runs:
                self._noise[:, i, :] = self._rngs[i].standard_normal(2 * NOISE_BLOCK).reshape(NOISE_BLOCK, 2)
            self._noise_index = 0
        row = self._noise[self._noise_index]
        self._noise_index += 1
        return row

    def measure_into(self, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """The measured angles (N, 2) of this sample (call once per sample, in order, from the reset state)."""
        k = self._count
        self._count += 1
        noise = self._unit_noise() if self.noisy_runs else self._noise[0]
        measure_batch(
            k, theta, psi, self._ring, self.delay, self.exact, self.bias, self.stddev, noise, self.precision, self._out
        )
        return self._out

    def measure(self, theta: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured (θ, ψ) arrays of this sample (fresh arrays; the true ones when every run is exact)."""
        if self.all_exact:
            self._count += 1
            return theta, psi
        out = self.measure_into(theta, psi)
        return out[:, 0].copy(), out[:, 1].copy()


class SensorModel:
    """The sensors of one run (:class:`SensorBank` with N = 1); :meth:`measure` takes and returns floats."""

    def __init__(self, config: SensorConfig, seed: int) -> None:
        self.config = config
        self.seed = int(seed)
        self._bank = SensorBank([config], [seed])
        self._theta = np.zeros(1)
        self._psi = np.zeros(1)

    def reset(self) -> None:
        self._bank.reset()

    @property
    def bias_rad(self) -> tuple[float, float]:
        return float(self._bank.bias[0, 0]), float(self._bank.bias[0, 1])

    def measure(self, theta_rad: float, psi_rad: float) -> tuple[float, float]:
        """The measured angles of this sample from the true ones (call once per sample, in order)."""
        if self._bank.all_exact:
            return theta_rad, psi_rad
        self._theta[0], self._psi[0] = theta_rad, psi_rad
        out = self._bank.measure_into(self._theta, self._psi)
        return float(out[0, 0]), float(out[0, 1])
