"""Per-run metrics streamed from the steps of N runs (memory independent of the run length), with the
definitions of :mod:`heli_analysis.metrics` (docs/decisions.md#metric-windows):

* tracking, e = γ − γ*, per axis: IE = ∫e dt, IAE = ∫|e| dt, MSE = mean(e²) over the whole run and from
  ``window_start_s`` (45 s) on (the rectangle rule of the sampled loop: each sample weighs Ts), and max |e|
  from the window start;
* velocity estimates against plant truth after ``velocity_warmup_s`` (1 s): RMSE, max |error|, mean error;
  the convergence time (|error| < ``convergence_tolerance_rad_s`` for every later sample); the RMSE of the
  friction torque β̂ against the true friction — for the velocities the loop used (the estimator's in the
  paper's scheme, the integral reconstructor's in the comparison scheme) and for every shadow estimator;
* PWM: max |U| and the fraction of samples at a limit (``pwm_limit``).

:class:`MetricsAccumulator` buffers ``chunk`` steps of every signal as (chunk, N) arrays and reduces each
chunk, so a sweep keeps a few megabytes per batch whatever its length. :func:`metrics_from_arrays` feeds
whole trajectories (a run record, a bag) through the same accumulator, so a batched run, an in-process run and
a graph run are measured by the same code. Names of the metrics: :func:`metric_names`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from heli_common.signals import AXES

LOOP_SOURCE = "loop"
DEFAULT_CHUNK = 256
SATURATION_TOLERANCE_PWM = 1e-9
OptionalArray = np.ndarray | None


@dataclass(frozen=True)
class MetricSettings:
    """The metrics' parameters (defaults: :mod:`heli_analysis.metrics`, checked equal by the tests)."""

    window_start_s: float = 45.0
    velocity_warmup_s: float = 1.0
    convergence_tolerance_rad_s: float = 0.05
    pwm_limit: float = 100.0


DEFAULT_SETTINGS = MetricSettings()


def source_prefix(source: str) -> str:
    return "" if source == LOOP_SOURCE else f"shadow_{source}_"


def metric_names(sources: Sequence[str] = (LOOP_SOURCE,)) -> list[str]:
    """Every metric of a run with these velocity sources (``loop`` and shadow estimator names)."""
    names = []
    for axis in AXES:
        for metric in ("ie", "iae", "mse"):
            names += [f"{metric}_{axis}_whole", f"{metric}_{axis}_window"]
        names += [f"maxabs_e_{axis}_window", f"u_{axis}_maxabs", f"u_{axis}_sat_fraction"]
    for source in sources:
        pre = source_prefix(source)
        for axis in AXES:
            names += [
                f"{pre}vel_rmse_{axis}",
                f"{pre}vel_maxabs_{axis}",
                f"{pre}vel_mean_{axis}",
                f"{pre}vel_conv_{axis}_s",
                f"{pre}beta_rmse_{axis}",
            ]
    return names


class _Sums:
    def __init__(self, n: int) -> None:
        self.sum = np.zeros(n)
        self.abs = np.zeros(n)
        self.sq = np.zeros(n)
        self.max = np.zeros(n)
        self.count = 0

    def add(self, x: np.ndarray) -> None:
        if x.shape[0] == 0:
            return
        a = np.abs(x)
        self.sum += x.sum(axis=0)
        self.abs += a.sum(axis=0)
        self.sq += (x * x).sum(axis=0)
        self.max = np.maximum(self.max, a.max(axis=0))
        self.count += x.shape[0]


class MetricsAccumulator:
    """Streams the per-step signals of N runs (:meth:`add` once per step, in order from step 0), and
    :meth:`finish` returns one ``{metric: value}`` per run."""

    def __init__(
        self,
        n: int,
        ts_s: float,
        sources: Sequence[str] = (LOOP_SOURCE,),
        settings: MetricSettings = DEFAULT_SETTINGS,
        chunk: int = DEFAULT_CHUNK,
    ) -> None:
        self.n, self.ts_s, self.settings, self.chunk = n, ts_s, settings, chunk
        self.sources = list(sources)
        self._names = ["e_theta", "e_psi", "u_theta", "u_psi", "vt_theta", "vt_psi", "ft_theta", "ft_psi"]
        for s in self.sources:
            self._names += [f"v_{s}_theta", f"v_{s}_psi", f"b_{s}_theta", f"b_{s}_psi"]
        self._buf = {name: np.zeros((chunk, n)) for name in self._names}
        self._row = 0
        self._step0 = 0
        self._steps = 0
        self.whole = {a: _Sums(n) for a in AXES}
        self.window = {a: _Sums(n) for a in AXES}
        self.u_max = {a: np.zeros(n) for a in AXES}
        self.u_sat = {a: np.zeros(n) for a in AXES}
        self.vel = {(s, a): _Sums(n) for s in self.sources for a in AXES}
        self.beta = {(s, a): _Sums(n) for s in self.sources for a in AXES}
        self.last_outside = {(s, a): np.full(n, -1, dtype=np.int64) for s in self.sources for a in AXES}

    def add(
        self,
        e_theta: np.ndarray,
        e_psi: np.ndarray,
        u_theta: np.ndarray,
        u_psi: np.ndarray,
        true_theta_dot: np.ndarray,
        true_psi_dot: np.ndarray,
        friction_theta: np.ndarray,
        friction_psi: np.ndarray,
        estimates: Mapping[str, tuple[np.ndarray, np.ndarray, OptionalArray, OptionalArray]],
    ) -> None:
        """One step: tracking errors, command, true velocities and friction, and per source (θ̇̂, ψ̇̂, β̂θ, β̂ψ)
        (β̂ None when the source has none: NaN)."""
        r = self._row
        b = self._buf
        for name, value in (
            ("e_theta", e_theta),
            ("e_psi", e_psi),
            ("u_theta", u_theta),
            ("u_psi", u_psi),
            ("vt_theta", true_theta_dot),
            ("vt_psi", true_psi_dot),
            ("ft_theta", friction_theta),
            ("ft_psi", friction_psi),
        ):
            b[name][r] = value
        for s in self.sources:
            td, pd, bt, bp = estimates[s]
            b[f"v_{s}_theta"][r] = td
            b[f"v_{s}_psi"][r] = pd
            b[f"b_{s}_theta"][r] = np.nan if bt is None else bt
            b[f"b_{s}_psi"][r] = np.nan if bp is None else bp
        self._row += 1
        self._steps += 1
        if self._row == self.chunk:
            self._reduce()

    def add_block(self, signals: Mapping[str, np.ndarray]) -> None:
        """Many steps at once: ``signals`` maps every buffered signal name (``e_theta``, ``u_psi``, ``vt_theta``,
        ``ft_psi``, ``v_<source>_theta``, ``b_<source>_psi`` …) to a (steps, N) array."""
        total = len(next(iter(signals.values())))
        done = 0
        while done < total:
            rows = min(self.chunk - self._row, total - done)
            for name in self._names:
                self._buf[name][self._row : self._row + rows] = signals[name][done : done + rows]
            self._row += rows
            self._steps += rows
            done += rows
            if self._row == self.chunk:
                self._reduce()

    def _reduce(self) -> None:
        rows = self._row
        if rows == 0:
            return
        st = self.settings
        t = np.arange(self._step0, self._step0 + rows) * self.ts_s
        in_window = t >= st.window_start_s
        after_warmup = t >= 0.0 + st.velocity_warmup_s
        b = {k: v[:rows] for k, v in self._buf.items()}
        tol = SATURATION_TOLERANCE_PWM
        for a in AXES:
            e = b[f"e_{a}"]
            self.whole[a].add(e)
            self.window[a].add(e[in_window])
            u = b[f"u_{a}"]
            self.u_max[a] = np.maximum(self.u_max[a], np.abs(u).max(axis=0))
            self.u_sat[a] += ((u >= st.pwm_limit - tol) | (u <= -st.pwm_limit + tol)).sum(axis=0)
            for s in self.sources:
                err = b[f"v_{s}_{a}"] - b[f"vt_{a}"]
                self.vel[(s, a)].add(err[after_warmup])
                outside = ~(np.abs(err) < st.convergence_tolerance_rad_s)
                any_out = outside.any(axis=0)
                last = rows - 1 - np.argmax(outside[::-1], axis=0)
                self.last_outside[(s, a)] = np.where(any_out, self._step0 + last, self.last_outside[(s, a)])
                self.beta[(s, a)].add((b[f"b_{s}_{a}"] - b[f"ft_{a}"])[after_warmup])
        self._step0 += rows
        self._row = 0

    def finish(self) -> list[dict[str, float]]:
        """The metrics of every run (NaN where a window or source has no sample)."""
        self._reduce()
        ts = self.ts_s
        n_total = self._steps
        cols: dict[str, np.ndarray] = {}
        nan = np.full(self.n, np.nan)

        def mean(total: np.ndarray, count: int) -> np.ndarray:
            return total / count if count else nan

        for a in AXES:
            w, win = self.whole[a], self.window[a]
            cols[f"ie_{a}_whole"], cols[f"iae_{a}_whole"] = w.sum * ts, w.abs * ts
            cols[f"mse_{a}_whole"] = mean(w.sq, w.count)
            cols[f"ie_{a}_window"], cols[f"iae_{a}_window"] = win.sum * ts, win.abs * ts
            cols[f"mse_{a}_window"] = mean(win.sq, win.count)
            cols[f"maxabs_e_{a}_window"] = win.max if win.count else nan
            cols[f"u_{a}_maxabs"] = self.u_max[a] if n_total else nan
            cols[f"u_{a}_sat_fraction"] = mean(self.u_sat[a], n_total)
        for s in self.sources:
            pre = source_prefix(s)
            for a in AXES:
                v, bt = self.vel[(s, a)], self.beta[(s, a)]
                cols[f"{pre}vel_rmse_{a}"] = np.sqrt(mean(v.sq, v.count))
                cols[f"{pre}vel_maxabs_{a}"] = v.max if v.count else nan
                cols[f"{pre}vel_mean_{a}"] = mean(v.sum, v.count)
                last = self.last_outside[(s, a)]
                conv = np.where(last < 0, 0.0, (last + 1) * ts - 0.0)
                cols[f"{pre}vel_conv_{a}_s"] = np.where(last == n_total - 1, np.nan, conv) if n_total else nan
                cols[f"{pre}beta_rmse_{a}"] = np.sqrt(mean(bt.sq, bt.count))
        return [{name: float(values[i]) for name, values in cols.items()} for i in range(self.n)]


def metrics_from_arrays(
    ts_s: float,
    tracking: Mapping[str, np.ndarray],
    command: Mapping[str, np.ndarray],
    truth: Mapping[str, np.ndarray],
    estimates: Mapping[str, Mapping[str, np.ndarray] | None],
    settings: MetricSettings = DEFAULT_SETTINGS,
) -> dict[str, float]:
    """The metrics of one whole run from its tables (``e_theta_rad`` …, ``u_theta_pwm`` …, truth's
    ``theta_dot_rad_s`` / ``friction_theta_nm`` …, and per source ``theta_dot_rad_s`` … and optional
    ``beta_theta_nm`` …), through the same accumulator as a batch."""
    n_steps = len(tracking["e_theta_rad"])
    acc = MetricsAccumulator(1, ts_s, list(estimates), settings)
    nan = np.full(n_steps, np.nan)

    def col(table: Mapping[str, np.ndarray] | None, name: str) -> np.ndarray:
        if table is None or name not in table:
            return nan
        return np.asarray(table[name], dtype=float)

    signals = {
        "e_theta": col(tracking, "e_theta_rad"),
        "e_psi": col(tracking, "e_psi_rad"),
        "u_theta": col(command, "u_theta_pwm"),
        "u_psi": col(command, "u_psi_pwm"),
        "vt_theta": col(truth, "theta_dot_rad_s"),
        "vt_psi": col(truth, "psi_dot_rad_s"),
        "ft_theta": col(truth, "friction_theta_nm"),
        "ft_psi": col(truth, "friction_psi_nm"),
    }
    for source, table in estimates.items():
        for axis in AXES:
            signals[f"v_{source}_{axis}"] = col(table, f"{axis}_dot_rad_s")
            signals[f"b_{source}_{axis}"] = col(table, f"beta_{axis}_nm")
    acc.add_block({k: v[:, None] for k, v in signals.items()})
    return acc.finish()[0]


def nan_metrics(sources: Sequence[str] = (LOOP_SOURCE,)) -> dict[str, float]:
    return dict.fromkeys(metric_names(sources), math.nan)
